//! zenoh-bridge: republishes local iceoryx2 topics of one robot to Zenoh key
//! expressions of the same names (`hipponav/<robot>/core/spikes`, JSON envelope
//! `{"v":1,"topic":...,"msg":...}`, encoding application/json), and carries an
//! explicit allow-list of topics from Zenoh back into the local bus.
use anyhow::Context;
use bus::zenoh::{known_topics, Bridge, BridgeConfig, Security, Tls, ZenohConfig};
use clap::Parser;
use protocol::{topics, ServiceState};
use runtime::service::{CommonArgs, Service};
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::Duration;

/// Bridge hipponav topics to Zenoh for remote viewers.
///
/// By default Zenoh listens on tcp/127.0.0.1:7447 only, with multicast scouting
/// off, and nothing is accepted from Zenoh. Open other endpoints with --listen
/// (e.g. tcp/0.0.0.0:7447) and accept topics with --in; robot commands
/// additionally need --allow-robot-cmd. TLS (--tls-cert/--tls-key, mutual with
/// --tls-ca --mutual-tls true), user/password authentication (--users FILE) and
/// roles (--viewers, --operators) are zenoh's own: docs/remote.md.
#[derive(Parser, Debug)]
#[command(name = "zenoh-bridge", version, about, long_about)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// Zenoh endpoints to listen on (comma-separated or repeated). Empty entries are ignored.
    #[arg(long, value_delimiter = ',', default_value = bus::zenoh::DEFAULT_ENDPOINT)]
    listen: Vec<String>,
    /// Zenoh endpoints to connect to (e.g. a router), comma-separated or repeated.
    #[arg(long, value_delimiter = ',')]
    connect: Vec<String>,
    /// Zenoh mode: peer or client.
    #[arg(long, default_value = "peer")]
    mode: String,
    /// Enable UDP multicast scouting (discovery on the LAN).
    #[arg(long)]
    multicast_scouting: bool,
    /// Local topics to publish on Zenoh (suffixes, e.g. core/spikes,robot/pose).
    /// Default: every topic except core/weights and map/checkpoint.
    #[arg(long = "out", value_delimiter = ',')]
    out_topics: Vec<String>,
    /// Topics accepted from Zenoh and published locally (allow-list). Removed from --out.
    #[arg(long = "in", value_delimiter = ',')]
    in_topics: Vec<String>,
    /// Allow robot/cmd in --in (remote peers may then drive the robot).
    #[arg(long)]
    allow_robot_cmd: bool,
    /// Launch-manifest form: `true` accepts robot/cmd from Zenoh (same as
    /// `--in robot/cmd --allow-robot-cmd`).
    #[arg(long, value_name = "BOOL", default_value_t = false, action = clap::ArgAction::Set)]
    allow_remote_commands: bool,
    /// TLS certificate (PEM) of this bridge, for tls/HOST:PORT endpoints (docs/remote.md).
    #[arg(long, value_name = "FILE", default_value = "")]
    tls_cert: String,
    /// Private key (PEM) of --tls-cert.
    #[arg(long, value_name = "FILE", default_value = "")]
    tls_key: String,
    /// CA certificate (PEM) that signs the clients (mutual TLS) and remote servers.
    #[arg(long, value_name = "FILE", default_value = "")]
    tls_ca: String,
    /// Mutual TLS: clients must present a certificate signed by --tls-ca.
    #[arg(long, value_name = "BOOL", default_value_t = false, action = clap::ArgAction::Set)]
    mutual_tls: bool,
    /// Zenoh user/password file (`user:password` lines): every peer must authenticate.
    /// Passwords are never taken on the command line.
    #[arg(long, value_name = "FILE", default_value = "")]
    users: String,
    /// Users of the viewer role (comma-separated): subscribe, query the map. With
    /// --viewers or --operators, everything not granted is denied.
    #[arg(long, value_delimiter = ',')]
    viewers: Vec<String>,
    /// Users of the operator role: as viewers, and may send robot/cmd (accepted
    /// into the local bus).
    #[arg(long, value_delimiter = ',')]
    operators: Vec<String>,
    /// Log bridge counters every N seconds (0: only at exit).
    #[arg(long, default_value_t = 10)]
    stats_interval: u64,
    /// Print the known topics and exit.
    #[arg(long)]
    list_topics: bool,
}

fn nonempty(v: Vec<String>) -> Vec<String> {
    v.into_iter()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .collect()
}

fn main() {
    let a = runtime::exit::parse_args::<Args>();
    runtime::service::main("zenoh-bridge", a.common.clone(), |svc| run(a, svc))
}

fn run(args: Args, svc: &mut Service) -> anyhow::Result<i32> {
    if args.list_topics {
        for t in known_topics() {
            println!("{t}");
        }
        return Ok(runtime::exit::OK);
    }
    let stop = svc.stop();
    let file = |s: &str| Some(PathBuf::from(s.trim())).filter(|_| !s.trim().is_empty());
    let (cert, key, ca) = (
        file(&args.tls_cert),
        file(&args.tls_key),
        file(&args.tls_ca),
    );
    let any_tls = cert.is_some() || key.is_some() || ca.is_some() || args.mutual_tls;
    let tls = any_tls.then_some(Tls {
        cert,
        key,
        ca,
        mutual: args.mutual_tls,
    });
    let mut roles = std::collections::BTreeMap::new();
    for (role, users) in [("viewer", &args.viewers), ("operator", &args.operators)] {
        let users = nonempty(users.clone());
        if !users.is_empty() {
            roles.insert(role.to_string(), users);
        }
    }
    let security = Security {
        tls,
        users_file: file(&args.users),
        credentials_file: None,
        roles,
        robot: args.common.robot.clone(),
    };
    let operators = !security.operators().is_empty();
    if args.allow_remote_commands && !security.roles.is_empty() && !operators {
        anyhow::bail!(
            "--allow-remote-commands true but no --operators: with roles, only operators may command"
        );
    }
    let zenoh = ZenohConfig {
        mode: args.mode.clone(),
        listen: nonempty(args.listen),
        connect: nonempty(args.connect),
        multicast_scouting: args.multicast_scouting,
        security,
    };
    let mut cfg = BridgeConfig::new(zenoh);
    let outs = nonempty(args.out_topics);
    if !outs.is_empty() {
        cfg.out_topics = outs;
    }
    let mut ins = nonempty(args.in_topics);
    // An operator role is the manifest's "remote commands allowed" (docs/remote.md):
    // zenoh's access rules then let operators, and only them, put robot/cmd.
    let remote_commands = args.allow_remote_commands || operators;
    cfg.allow_robot_cmd = args.allow_robot_cmd || remote_commands;
    if remote_commands && !ins.iter().any(|t| t == topics::ROBOT_CMD.suffix) {
        ins.push(topics::ROBOT_CMD.suffix.to_string());
    }
    let cfg = cfg.with_in(&ins);

    let bus = svc.observer_bus().context("opening the local bus")?;
    // A start failure is published as Status `failed` by runtime::service::main.
    let bridge = Bridge::start(&bus, cfg.clone()).context("starting the bridge")?;
    let detail = format!(
        "listen {:?} out {:?} in {:?}",
        cfg.zenoh.listen, cfg.out_topics, cfg.in_topics
    );
    let sec = &cfg.zenoh.security;
    tracing::info!(
        tls = sec.tls.is_some(),
        mutual_tls = sec.tls.as_ref().is_some_and(|t| t.mutual),
        auth = sec.users_file.is_some(),
        roles = ?sec.role_lines(),
        "remote access"
    );
    svc.ready(&detail);

    let mut last_log = std::time::Instant::now();
    let mut acl_seen = 0;
    while !stop.load(Ordering::Relaxed) {
        runtime::shutdown::sleep(Duration::from_millis(200));
        acl_seen = log_acl_refusals(acl_seen);
        if args.stats_interval > 0 && last_log.elapsed() >= Duration::from_secs(args.stats_interval)
        {
            log_stats(&bridge);
            last_log = std::time::Instant::now();
        }
    }
    svc.publish(ServiceState::Stopping, "");
    log_stats(&bridge);
    bridge.stop();
    svc.publish(ServiceState::Done, "");
    Ok(runtime::exit::OK)
}

/// Warns when zenoh's access rules refused something since `seen` (first ten,
/// then at powers of two); the new count.
fn log_acl_refusals(seen: u64) -> u64 {
    let (n, last) = bus::zenoh::secure::acl_refusals();
    if n > seen && (seen < 10 || (seen + 1..=n).any(u64::is_power_of_two)) {
        tracing::warn!(
            acl_refused = n,
            last = last.as_deref().unwrap_or(""),
            "refused by the access rules"
        );
    }
    n
}

fn log_stats(b: &Bridge) {
    let s = b.stats();
    tracing::info!(
        out = s.out_msgs.load(Ordering::Relaxed),
        r#in = s.in_msgs.load(Ordering::Relaxed),
        refused = s.refused.load(Ordering::Relaxed),
        acl_refused = bus::zenoh::secure::acl_refusals().0,
        bad = s.bad_payloads.load(Ordering::Relaxed),
        errors = s.errors.load(Ordering::Relaxed),
        "bridge counters"
    );
}
