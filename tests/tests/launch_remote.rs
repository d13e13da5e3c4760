//! The remote door (docs/remote.md), all on 127.0.0.1: a zenoh-bridge with TLS,
//! mutual TLS, user/password authentication and roles, fed live spikes on its
//! local bus, and Python eclipse-zenoh peers (tests/python/zenoh_secure_peer.py)
//! with the right and the wrong certificates and credentials. Certificates come
//! from `hipponav certs`. Then the same through `hipponav launch` (a whole run,
//! `--dry-run`'s exposure table, and bad input stopping the launch).
//!
//! Needs `pip install eclipse-zenoh==1.10.2`.
use protocol::{topics, Population, SpikeBatch};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use system_tests::*;

const PIP_LINE: &str = "pip install eclipse-zenoh==1.10.2";

/// Certificates (`hipponav certs`), a second, unrelated CA, users and
/// credential files.
struct Lab {
    _dir: tempfile::TempDir,
    certs: PathBuf,
    other: PathBuf,
    users: PathBuf,
    root: PathBuf,
}

fn certs(out: &Path) {
    let o = Command::new(bin("hipponav"))
        .args(["certs", "--out"])
        .arg(out)
        .args(["--client", "laptop"])
        .output()
        .unwrap();
    let (so, se) = text(&o);
    assert!(o.status.success(), "hipponav certs failed\n{so}\n{se}");
    for f in [
        "ca.pem",
        "ca.key",
        "server.pem",
        "server.key",
        "client.pem",
        "client.key",
    ] {
        assert!(out.join(f).is_file(), "{f} missing\n{so}");
    }
}

fn lab() -> Lab {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().to_path_buf();
    let (c, o) = (root.join("certs"), root.join("other"));
    certs(&c);
    certs(&o);
    let users = root.join("users.txt");
    std::fs::write(&users, "alice:alice-pw\nbob:bob-pw\ncarol:carol-pw\n").unwrap();
    for (name, line) in [
        ("alice", "alice:alice-pw"),
        ("bob", "bob:bob-pw"),
        ("carol", "carol:carol-pw"),
        ("alice-wrong", "alice:not-her-password"),
    ] {
        std::fs::write(root.join(format!("{name}.cred")), format!("{line}\n")).unwrap();
    }
    Lab {
        _dir: dir,
        certs: c,
        other: o,
        users,
        root,
    }
}

impl Lab {
    fn cred(&self, who: &str) -> PathBuf {
        self.root.join(format!("{who}.cred"))
    }
    /// Peer arguments: this lab's CA and client certificate, `who`'s credentials.
    fn good(&self, who: &str) -> Vec<String> {
        let c = &self.certs;
        vec![
            "--ca".into(),
            c.join("ca.pem").display().to_string(),
            "--cert".into(),
            c.join("client.pem").display().to_string(),
            "--key".into(),
            c.join("client.key").display().to_string(),
            "--credentials".into(),
            self.cred(who).display().to_string(),
        ]
    }
}

/// A secured zenoh-bridge of its own robot, and a thread feeding spikes into its
/// local bus; `cmds` receives what the bridge lets in on robot/cmd.
struct Door {
    endpoint: String,
    robot: String,
    log: PathBuf,
    stop: Arc<AtomicBool>,
    feeder: Option<std::thread::JoinHandle<()>>,
    cmds: bus::Subscriber<protocol::RobotCmd>,
    _bridge: Proc,
}

impl Drop for Door {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.feeder.take() {
            let _ = t.join();
        }
    }
}

fn door(lab: &Lab, roles: &[&str]) -> Door {
    let robot = unique("rd");
    let prefix = unique("rdp");
    let endpoint = format!("tls/127.0.0.1:{}", free_tcp_port());
    let log = lab.root.join(format!("{robot}.log"));
    let c = &lab.certs;
    let mut cmd = Command::new(bin("zenoh-bridge"));
    cmd.args([
        "--robot",
        &robot,
        "--listen",
        &endpoint,
        "--stats-interval",
        "1",
    ])
    .arg("--tls-cert")
    .arg(c.join("server.pem"))
    .arg("--tls-key")
    .arg(c.join("server.key"))
    .arg("--tls-ca")
    .arg(c.join("ca.pem"))
    .args(["--mutual-tls", "true", "--users"])
    .arg(&lab.users)
    .args(roles)
    .env("HIPPONAV_BUS_PREFIX", &prefix)
    .env("NO_COLOR", "1")
    .stdin(Stdio::null())
    .stdout(Stdio::null())
    .stderr(std::fs::File::create(&log).unwrap());
    let bridge = Proc(cmd.spawn().unwrap());
    wait_for("the bridge to run", Duration::from_secs(30), || {
        std::fs::read_to_string(&log).is_ok_and(|l| l.contains("zenoh bridge running"))
    });
    let cfg = bus::BusConfig {
        prefix: Some(prefix),
        ..Default::default()
    };
    let b = bus::Bus::iceoryx2_with(&robot, "remote-test", cfg).unwrap();
    let cmds = b.subscriber(topics::ROBOT_CMD).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let s2 = stop.clone();
    let spikes = b.publisher(topics::CORE_SPIKES).unwrap();
    let feeder = std::thread::spawn(move || {
        let _bus = b;
        let mut tick = 0;
        while !s2.load(Ordering::Relaxed) {
            let mut m = SpikeBatch::new(tick, Population::PpcOut);
            m.neurons.push(1).unwrap();
            let _ = spikes.send(&m);
            tick += 1;
            std::thread::sleep(Duration::from_millis(20));
        }
    });
    Door {
        endpoint,
        robot,
        log,
        stop,
        feeder: Some(feeder),
        cmds,
        _bridge: bridge,
    }
}

/// Runs the peer; its exit code and summary line.
fn peer(d: &Door, args: &[String], action: &str, extra: &[&str]) -> (i32, serde_json::Value) {
    let py = python_with("zenoh", PIP_LINE);
    let o = Command::new(py)
        .arg(repo().join("tests/python/zenoh_secure_peer.py"))
        .args(["--connect", &d.endpoint, "--robot", &d.robot])
        .args(args)
        .args(extra)
        .arg(action)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let (so, se) = text(&o);
    let line = so
        .lines()
        .rev()
        .find(|l| l.starts_with('{'))
        .unwrap_or_else(|| panic!("no summary from the peer\n{so}\n{se}"));
    let v: serde_json::Value = serde_json::from_str(line).unwrap();
    (o.status.code().unwrap_or(-1), v)
}

fn watch(d: &Door, args: &[String], timeout: &str) -> (i32, serde_json::Value) {
    peer(
        d,
        args,
        "watch",
        &["--need", "core/spikes", "--timeout", timeout],
    )
}

/// The right client sees live spikes on this door (so "nothing" below is the
/// credentials' doing), and the one with `bad` arguments gets nothing.
fn assert_gets_nothing(d: &Door, lab: &Lab, bad: &[String], why: &str) {
    let (rc, v) = watch(d, &lab.good("alice"), "30");
    assert_eq!(rc, 0, "control client failed: {v}");
    let (rc, v) = watch(d, bad, "6");
    assert_ne!(rc, 0, "{why}: the peer should get nothing: {v}");
    assert_eq!(v["connected"], false, "{why}: {v}");
    assert!(
        v["counts"].as_object().unwrap().is_empty(),
        "{why}: samples received: {v}"
    );
}

fn viewer_and_operator() -> Vec<&'static str> {
    vec!["--viewers", "alice,carol", "--operators", "bob"]
}

#[test]
fn right_certificate_and_credentials_receive_live_data() {
    let lab = lab();
    let d = door(&lab, &viewer_and_operator());
    let (rc, v) = watch(&d, &lab.good("alice"), "30");
    assert_eq!(rc, 0, "{v}");
    assert!(v["counts"]["core/spikes"].as_u64().unwrap() > 0, "{v}");
}

#[test]
fn no_client_certificate_gets_nothing() {
    let lab = lab();
    let d = door(&lab, &viewer_and_operator());
    let mut bad = lab.good("alice");
    bad.drain(2..6); // drop --cert and --key, keep the CA and the credentials
    assert_gets_nothing(&d, &lab, &bad, "no client certificate (mutual TLS)");
}

#[test]
fn wrong_ca_gets_nothing() {
    let lab = lab();
    let d = door(&lab, &viewer_and_operator());
    // A complete but unrelated PKI: its CA does not know the bridge, nor the
    // bridge its client certificate.
    let o = &lab.other;
    let bad: Vec<String> = [
        "--ca".into(),
        o.join("ca.pem").display().to_string(),
        "--cert".into(),
        o.join("client.pem").display().to_string(),
        "--key".into(),
        o.join("client.key").display().to_string(),
        "--credentials".into(),
        lab.cred("alice").display().to_string(),
    ]
    .to_vec();
    assert_gets_nothing(&d, &lab, &bad, "wrong CA");
}

#[test]
fn wrong_password_gets_nothing() {
    let lab = lab();
    let d = door(&lab, &viewer_and_operator());
    let mut bad = lab.good("alice");
    let n = bad.len();
    bad[n - 1] = lab.cred("alice-wrong").display().to_string();
    assert_gets_nothing(&d, &lab, &bad, "wrong password");
}

#[test]
fn no_credentials_gets_nothing() {
    let lab = lab();
    let d = door(&lab, &viewer_and_operator());
    let mut bad = lab.good("alice");
    bad.truncate(6);
    assert_gets_nothing(&d, &lab, &bad, "no credentials");
}

/// robot/cmd messages the bridge let into the local bus within `wait`.
fn commands_in(d: &Door, wait: Duration) -> usize {
    let t0 = Instant::now();
    let mut n = 0;
    while t0.elapsed() < wait {
        while let Ok(Some(c)) = d.cmds.try_recv() {
            assert!(c.seq >= 900000, "{c:?}");
            n += 1;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    n
}

fn acl_refused(log: &Path) -> u64 {
    let text = std::fs::read_to_string(log).unwrap();
    text.lines()
        .filter_map(|l| l.split("acl_refused=").nth(1))
        .filter_map(|r| r.split_whitespace().next()?.parse().ok())
        .max()
        .unwrap_or(0)
}

#[test]
fn a_viewers_commands_are_refused_by_the_access_rules_and_counted() {
    let lab = lab();
    // Commands are enabled (bob is an operator): the refusal is alice's role.
    let d = door(&lab, &viewer_and_operator());
    let (rc, v) = peer(&d, &lab.good("alice"), "command", &["--count", "20"]);
    assert_eq!(rc, 0, "{v}");
    assert_eq!(v["sent"], 20, "{v}");
    assert_eq!(commands_in(&d, Duration::from_secs(2)), 0);
    wait_for(
        "the bridge to log the refusals",
        Duration::from_secs(10),
        || acl_refused(&d.log) >= 1,
    );
    let log = std::fs::read_to_string(&d.log).unwrap();
    assert!(log.contains("refused by the access rules"), "{log}");
    assert!(log.contains("robot/cmd"), "{log}");
}

#[test]
fn an_operators_commands_are_accepted_only_with_an_operator_role() {
    let lab = lab();
    let d = door(&lab, &viewer_and_operator());
    let (rc, v) = peer(&d, &lab.good("bob"), "command", &["--count", "20"]);
    assert_eq!(rc, 0, "{v}");
    let n = commands_in(&d, Duration::from_secs(2));
    // Remote puts use congestion control Drop: most, not necessarily all, arrive.
    assert!(n >= 10, "operator commands accepted: {n} of 20");
    // The Python publisher also declares a liveliness subscriber, which the rules
    // refuse (counted); no put of the operator may be.
    let log = std::fs::read_to_string(&d.log).unwrap();
    assert!(
        !log.lines()
            .any(|l| l.contains("refused by the access rules") && l.contains("Put (ingress)")),
        "{log}"
    );
    drop(d);

    // Without an operator role (bob only a viewer) the same commands are refused.
    let d = door(&lab, &["--viewers", "alice,bob"]);
    let (rc, v) = peer(&d, &lab.good("bob"), "command", &["--count", "20"]);
    assert_eq!(rc, 0, "{v}");
    assert_eq!(commands_in(&d, Duration::from_secs(2)), 0);
    wait_for("the refusals", Duration::from_secs(10), || {
        acl_refused(&d.log) >= 1
    });
}

#[test]
fn a_user_without_a_role_gets_nothing() {
    let lab = lab();
    // carol can authenticate (she is in the users file) but has no role.
    let d = door(&lab, &["--viewers", "alice", "--operators", "bob"]);
    let (rc, v) = watch(&d, &lab.good("alice"), "30");
    assert_eq!(rc, 0, "{v}");
    let (rc, v) = watch(&d, &lab.good("carol"), "6");
    assert_ne!(rc, 0, "{v}");
    assert!(v["counts"].as_object().unwrap().is_empty(), "{v}");
}

// ------------------------------------------------------------------ hipponav launch

fn secure_sets(lab: &Lab, endpoint: &str) -> Vec<String> {
    let c = &lab.certs;
    vec![
        format!("zenoh.listen={endpoint}"),
        format!("zenoh.tls.cert={}", c.join("server.pem").display()),
        format!("zenoh.tls.key={}", c.join("server.key").display()),
        format!("zenoh.tls.ca={}", c.join("ca.pem").display()),
        "zenoh.tls.mutual=true".into(),
        format!("zenoh.users={}", lab.users.display()),
        "zenoh.roles.viewer=alice".into(),
    ]
}

fn launch_with(sets: &[String], extra: &[&str], out: &Path) -> std::process::Child {
    let mut c = sim6x6_launch(out, "rdl");
    for s in sets {
        c.arg("--set").arg(s);
    }
    c.args(extra).spawn().unwrap()
}

#[test]
fn dry_run_prints_the_exposure_table() {
    let lab = lab();
    let out = tempfile::tempdir().unwrap();
    let mut sets = secure_sets(&lab, "tls/0.0.0.0:17447");
    sets.push("zenoh.roles.operator=bob".into());
    let o = wait_output(
        launch_with(&sets, &["--dry-run"], out.path()),
        Duration::from_secs(60),
    );
    let (so, se) = text(&o);
    assert!(o.status.success(), "{so}\n{se}");
    assert!(so.contains("remote exposure (zenoh-bridge):"), "{so}");
    assert!(
        so.lines().any(|l| l.contains("tls/0.0.0.0:17447")
            && l.contains("network")
            && l.contains("on (mutual)")
            && l.contains("on (users")),
        "{so}"
    );
    assert!(so.contains("viewer (alice)"), "{so}");
    assert!(
        so.contains("operator (bob)") && so.contains("put hipponav/r1/robot/cmd"),
        "{so}"
    );
    assert!(
        so.contains("everyone else") && so.contains("denied"),
        "{so}"
    );
    assert!(so.contains("accepted from operators (bob)"), "{so}");
    assert!(!so.contains("without TLS"), "{so}");

    // Beyond loopback in plaintext: warned.
    let o = wait_output(
        launch_with(
            &["zenoh.listen=tcp/0.0.0.0:17448".to_string()],
            &["--dry-run"],
            out.path(),
        ),
        Duration::from_secs(60),
    );
    let (so, _) = text(&o);
    assert!(
        so.contains("warning: zenoh listens on tcp/0.0.0.0:17448, beyond loopback without TLS and authentication"),
        "{so}"
    );
    // The default: loopback, nothing to warn about.
    let o = wait_output(
        launch_with(&[], &["--dry-run"], out.path()),
        Duration::from_secs(60),
    );
    let (so, _) = text(&o);
    assert!(o.status.success(), "{so}");
    assert!(
        so.contains("tcp/127.0.0.1:7447") && so.contains("loopback"),
        "{so}"
    );
    assert!(!so.contains("warning: zenoh"), "{so}");
}

#[test]
fn bad_certificates_keys_and_rules_stop_the_launch_naming_them() {
    let lab = lab();
    let out = tempfile::tempdir().unwrap();
    let c = &lab.certs;
    let cases: Vec<(String, String)> = vec![
        (
            format!("zenoh.tls.cert={}", c.join("missing.pem").display()),
            "missing.pem".into(),
        ),
        (
            format!("zenoh.tls.key={}", c.join("client.key").display()),
            "does not match the key".into(),
        ),
        (
            "zenoh.roles.viewer=dave".into(),
            "user \"dave\" is not in the users file".into(),
        ),
        ("zenoh.roles.viewer=al ice".into(), "is malformed".into()),
    ];
    for (set, want) in cases {
        let mut sets = secure_sets(&lab, "tls/127.0.0.1:17449");
        sets.push(set.clone());
        for extra in [&["--dry-run"][..], &[][..]] {
            let o = wait_output(
                launch_with(&sets, extra, out.path()),
                Duration::from_secs(60),
            );
            let (so, se) = text(&o);
            assert_eq!(o.status.code(), Some(78), "{set} {extra:?}\n{so}\n{se}");
            assert!(
                se.contains(&want),
                "{set} {extra:?}: want {want:?}\n{so}\n{se}"
            );
        }
    }
    // A tls/ endpoint without certificates is refused, not served in plaintext.
    let o = wait_output(
        launch_with(
            &["zenoh.listen=tls/127.0.0.1:17450".to_string()],
            &[],
            out.path(),
        ),
        Duration::from_secs(60),
    );
    let (so, se) = text(&o);
    assert_eq!(o.status.code(), Some(78), "{so}\n{se}");
    assert!(se.contains("no certificate and key are set"), "{se}");
}

#[test]
fn a_launched_run_serves_a_tls_viewer_with_credentials() {
    let lab = lab();
    let out = tempfile::tempdir().unwrap();
    let endpoint = format!("tls/127.0.0.1:{}", free_tcp_port());
    let mut sets = secure_sets(&lab, &endpoint);
    sets.push("sim_move_delay_ms=300".into());
    let launch = launch_with(&sets, &[], out.path());
    let py = python_with("zenoh", PIP_LINE);
    let o = Command::new(py)
        .arg(repo().join("tests/python/zenoh_secure_peer.py"))
        .args(["--connect", &endpoint, "--robot", "r1"])
        .args(lab.good("alice"))
        .args([
            "--need",
            "core/spikes,robot/pose,map/update",
            "--timeout",
            "90",
            "watch",
        ])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let l = wait_output(launch, Duration::from_secs(240));
    let (vo, ve) = text(&o);
    let (lo, le) = text(&l);
    assert!(
        o.status.success(),
        "viewer failed\n{vo}\n{ve}\nlaunch:\n{lo}\n{le}"
    );
    assert!(l.status.success(), "launch failed\n{lo}\n{le}");
    let report = read_json(&out.path().join("launch.json"));
    assert!(
        proc(&report, "zenoh-bridge")["state"] != "failed",
        "{report:#}"
    );
}
