//! zenoh-bridge: republishes local iceoryx2 topics of one robot to Zenoh key
//! expressions of the same names (`hipponav/<robot>/core/spikes`, JSON envelope
//! `{"v":1,"topic":...,"msg":...}`, encoding application/json), and carries an
//! explicit allow-list of topics from Zenoh back into the local bus.
use anyhow::Context;
use bus::zenoh::{known_topics, Bridge, BridgeConfig, ZenohConfig};
use clap::Parser;
use protocol::{topics, ServiceState};
use runtime::service::{CommonArgs, Service};
use std::sync::atomic::Ordering;
use std::time::Duration;

/// Bridge hipponav topics to Zenoh for remote viewers.
///
/// By default Zenoh listens on tcp/127.0.0.1:7447 only, with multicast scouting
/// off, and nothing is accepted from Zenoh. Open other endpoints with --listen
/// (e.g. tcp/0.0.0.0:7447) and accept topics with --in; robot commands
/// additionally need --allow-robot-cmd.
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
    let zenoh = ZenohConfig {
        mode: args.mode.clone(),
        listen: nonempty(args.listen),
        connect: nonempty(args.connect),
        multicast_scouting: args.multicast_scouting,
    };
    let mut cfg = BridgeConfig::new(zenoh);
    let outs = nonempty(args.out_topics);
    if !outs.is_empty() {
        cfg.out_topics = outs;
    }
    let mut ins = nonempty(args.in_topics);
    cfg.allow_robot_cmd = args.allow_robot_cmd || args.allow_remote_commands;
    if args.allow_remote_commands && !ins.iter().any(|t| t == topics::ROBOT_CMD.suffix) {
        ins.push(topics::ROBOT_CMD.suffix.to_string());
    }
    let cfg = cfg.with_in(&ins);

    let bus = svc.bus().context("opening the local bus")?;
    // A start failure is published as Status `failed` by runtime::service::main.
    let bridge = Bridge::start(&bus, cfg.clone()).context("starting the bridge")?;
    let detail = format!(
        "listen {:?} out {:?} in {:?}",
        cfg.zenoh.listen, cfg.out_topics, cfg.in_topics
    );
    svc.ready(&detail);

    let mut last_log = std::time::Instant::now();
    while !stop.load(Ordering::Relaxed) {
        runtime::shutdown::sleep(Duration::from_millis(200));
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

fn log_stats(b: &Bridge) {
    let s = b.stats();
    tracing::info!(
        out = s.out_msgs.load(Ordering::Relaxed),
        r#in = s.in_msgs.load(Ordering::Relaxed),
        refused = s.refused.load(Ordering::Relaxed),
        bad = s.bad_payloads.load(Ordering::Relaxed),
        errors = s.errors.load(Ordering::Relaxed),
        "bridge counters"
    );
}
