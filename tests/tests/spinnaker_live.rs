//! sPyNNaker's LiveEventConnection (spinnfrontendcommon from PyPI) against
//! hipponav's board side (`spinnaker-link board-emu`): database, SCP IP tag,
//! injection, live output. Runs tests/python/spinnaker_live.py.
use system_tests::{bin, loopback_ip, run_peer_check};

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
    run_peer_check(
        "spinnaker_live.py",
        [exe.as_os_str(), ip.as_ref()],
        r#"pip install "spinnman==1!7.4.1" "spinnfrontendcommon==1!7.4.1""#,
    );
}
