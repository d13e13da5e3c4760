//! sPyNNaker's LiveEventConnection (spinnfrontendcommon from PyPI) against
//! hipponav's board side (`spinnaker-link board-emu`): database, SCP IP tag,
//! injection, live output. Runs tests/python/spinnaker_live.py.
use system_tests::{bin, loopback_ip, run_python, script_skipped};

#[test]
fn live_event_connection_talks_to_board_side() {
    let exe = bin("spinnaker-link");
    assert!(
        exe.exists(),
        "{} missing: run `cargo build -p hipponav-spinnaker-link` first",
        exe.display()
    );
    // A loopback address of its own: the SCAMP port is fixed (17893) in the reference client.
    let ip = loopback_ip(9);
    let Some((out, stdout, stderr)) =
        run_python("spinnaker_live.py", [exe.as_os_str(), ip.as_ref()])
    else {
        return;
    };
    assert!(
        out.status.success(),
        "live script failed:\n{stdout}\n{stderr}"
    );
    if script_skipped(
        &stdout,
        r#"pip install "spinnman==1!7.4.1" "spinnfrontendcommon==1!7.4.1""#,
    ) {
        return;
    }
    assert!(stdout.contains(" passed, 0 failed"), "{stdout}");
}
