//! ROS 2 view of a live run (docs/ros2.md): `hipponav launch launch/sim-6x6.toml
//! --set ros2.enabled=true` with the ros2-bridge connecting to a Zenoh router
//! played by `tests/python/ros2_viewer.py` (eclipse-zenoh + rosbags, no ROS
//! install), which checks key expressions, liveliness tokens, attachments,
//! decoded content against final_map.txt and a late joiner. Bad ROS config is
//! refused at start.
//!
//! Needs `pip install eclipse-zenoh==1.10.2 rosbags==0.11.9`.
use std::process::{Command, Stdio};
use std::time::Duration;
use system_tests::*;

const LIMIT: Duration = Duration::from_secs(240);

fn python_with_rosbags() -> String {
    system_tests::python_with(
        "zenoh, rosbags",
        "pip install eclipse-zenoh==1.10.2 rosbags==0.11.9",
    )
}

#[test]
fn python_ros2_viewer_sees_map_pose_path_tf_and_a_late_joiner_gets_the_map() {
    let py = python_with_rosbags();
    let router = format!("tcp/127.0.0.1:{}", system_tests::free_tcp_port());
    let zenoh_listen = format!("tcp/127.0.0.1:{}", system_tests::free_tcp_port());
    let out = tempfile::tempdir().unwrap();
    let done = out.path().join("viewer-done");
    // The viewer plays rmw_zenohd: it listens, the bridge connects.
    let mut viewer = Command::new(&py)
        .arg(repo().join("tests/python/ros2_viewer.py"))
        .args(["--listen", &router, "--robot", "r1", "--goal", "5,5"])
        .arg("--done-file")
        .arg(&done)
        .arg("--final-map")
        .arg(out.path().join("final_map.txt"))
        .args(["--timeout", "180"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait for the router to listen.
    {
        use std::io::BufRead;
        let stdout = viewer.stdout.as_mut().unwrap();
        let mut line = String::new();
        std::io::BufReader::new(stdout)
            .read_line(&mut line)
            .unwrap();
        assert!(line.starts_with("LISTENING"), "viewer: {line}");
    }
    let launch = Command::new(bin("hipponav"))
        .args(["launch", "launch/sim-6x6.toml", "--out"])
        .arg(out.path())
        .args(["--set", "ros2.enabled=true"])
        .args(["--set", &format!("ros2.router={router}")])
        .args(["--set", "ros2_linger_ms=3000"])
        .args(["--set", &format!("zenoh.listen={zenoh_listen}")])
        .args(["--set", "sim_move_delay_ms=50"])
        .env("HIPPONAV_BUS_PREFIX", format!("hnr{}", std::process::id()))
        .env("NO_COLOR", "1")
        .current_dir(repo())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let l = wait_output(launch, LIMIT);
    std::fs::write(&done, "").unwrap();
    let v = wait_output(viewer, LIMIT);
    let (vout, verr) = text(&v);
    let (lout, lerr) = text(&l);
    assert!(l.status.success(), "launch failed\n{lout}\n{lerr}");
    assert!(
        v.status.success(),
        "viewer failed ({:?})\n{vout}\n{verr}\nlaunch:\n{lout}",
        v.status
    );
    let line = vout
        .lines()
        .rev()
        .find(|l| l.starts_with("{\"counts\""))
        .unwrap_or_else(|| panic!("no summary: {vout}"));
    let s: serde_json::Value = serde_json::from_str(line).unwrap();
    assert_eq!(s["errors"], serde_json::json!([]), "{vout}");
    assert!(s["late_join_maps"].as_u64().unwrap() >= 1, "{vout}");
    for k in ["map", "map_states", "pose", "path", "tf", "status"] {
        assert!(s["counts"][k].as_u64().unwrap_or(0) > 0, "{k}: {vout}");
    }
    // The figures for docs/ros2.md: latency and the bridge's CPU share.
    let log = std::fs::read_to_string(out.path().join("logs/ros2-bridge.log")).unwrap();
    let cpu = log
        .lines()
        .rev()
        .find(|l| l.contains("ros2 bridge done"))
        .unwrap_or("");
    eprintln!("ROS2 FIGURES {line}\nROS2 BRIDGE {cpu}");
}

#[test]
fn bad_ros2_config_is_refused_at_start() {
    let run = |sets: &[&str]| {
        let mut c = Command::new(bin("hipponav"));
        c.args(["launch", "launch/sim-6x6.toml", "-q"]);
        let out = tempfile::tempdir().unwrap();
        c.arg("--out").arg(out.path());
        c.args(["--set", "ros2.enabled=true"]);
        c.args([
            "--set",
            &format!(
                "zenoh.listen=tcp/127.0.0.1:{}",
                system_tests::free_tcp_port()
            ),
        ]);
        for s in sets {
            c.args(["--set", s]);
        }
        c.env(
            "HIPPONAV_BUS_PREFIX",
            format!("hnb{}{}", std::process::id(), system_tests::free_tcp_port()),
        )
        .env("NO_COLOR", "1")
        .current_dir(repo())
        .stdin(Stdio::null());
        let o = wait_output(
            c.stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap(),
            Duration::from_secs(60),
        );
        let (a, b) = text(&o);
        (o.status.code(), format!("{a}\n{b}"))
    };
    let (code, msg) = run(&["ros2.domain_id=300"]);
    assert_ne!(code, Some(0));
    assert!(
        msg.contains("ros2.domain_id: 300: expected 0..=232"),
        "{msg}"
    );
    let (code, msg) = run(&["ros2.prefix=hippo-nav"]);
    assert_ne!(code, Some(0));
    assert!(msg.contains("ros2.prefix"), "{msg}");
    // Nobody listens on this port: the bridge fails at start, permanently.
    let (code, msg) = run(&[&format!(
        "ros2.router=tcp/127.0.0.1:{}",
        system_tests::free_tcp_port()
    )]);
    assert_eq!(code, Some(78), "{msg}");
    assert!(msg.contains("cannot reach the ROS 2 router"), "{msg}");
}
