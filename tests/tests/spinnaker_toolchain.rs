//! The real sPyNNaker tool chain (PyPI `spynnaker`, virtual board) runs the script
//! `hipponav export pynn` writes, notifies our host side, and the `eieio` crate must
//! read its database exactly as the reference DatabaseReader does
//! (tests/python/spinnaker_toolchain.py). Slow (sPyNNaker mapping, and a pip install
//! of spynnaker the first time), so opt-in:
//! `cargo test -p hipponav-system-tests --test spinnaker_toolchain -- --ignored`.
use std::process::Command;
use system_tests::{bin, run_peer_check};

#[test]
#[ignore = "slow: runs sPyNNaker's mapping on a virtual board (pip installs spynnaker)"]
fn spynnaker_toolchain_notifies_and_we_read_its_database() {
    let (hipponav, codec) = (bin("hipponav"), bin("eieio-codec"));
    for b in [&hipponav, &codec] {
        assert!(
            b.exists(),
            "{} missing: run `cargo build --workspace --bins` first",
            b.display()
        );
    }
    let dir = tempfile::tempdir().unwrap();
    let script = dir.path().join("test4x4simple_pynn.py");
    let world = system_tests::repo_root().join("launch/worlds/test4x4simple.toml");
    let st = Command::new(&hipponav)
        .args(["export", "pynn", "--world"])
        .arg(&world)
        .arg("--out")
        .arg(&script)
        .status()
        .unwrap();
    assert!(st.success());
    run_peer_check(
        "spinnaker_toolchain.py",
        [&script, &codec],
        r#"pip install "spynnaker==1!7.4.1""#,
    );
}
