//! sPyNNaker's LiveEventConnection (spinnfrontendcommon from PyPI) against
//! hipponav's board side (`spinnaker-link board-emu`): database, SCP IP tag,
//! injection, live output. Runs tests/python/spinnaker_live.py.
use std::path::PathBuf;
use std::process::Command;

fn bin(name: &str) -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| system_tests::repo_root().join("target"));
    target.join("debug").join(name)
}

#[test]
fn live_event_connection_talks_to_board_side() {
    let exe = bin("spinnaker-link");
    assert!(
        exe.exists(),
        "{} missing: run `cargo build -p spinnaker-link` first",
        exe.display()
    );
    if Command::new("python3").arg("--version").output().is_err() {
        eprintln!("SKIP: python3 not available");
        return;
    }
    // A loopback address of its own: the SCAMP port is fixed (17893) in the reference client.
    let pid = std::process::id();
    let ip = format!("127.{}.{}.9", 10 + pid % 200, pid / 200 % 250);
    let script = system_tests::repo_root().join("tests/python/spinnaker_live.py");
    let out = Command::new("python3")
        .arg(&script)
        .arg(&exe)
        .arg(&ip)
        .output()
        .expect("running python3");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!("{stdout}");
    assert!(
        out.status.success(),
        "live script failed:\n{stdout}\n{stderr}"
    );
    assert!(
        stdout.contains(" passed, 0 failed") || stdout.contains("SKIP"),
        "{stdout}"
    );
}
