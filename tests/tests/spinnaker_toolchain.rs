//! The real sPyNNaker tool chain (PyPI `spynnaker`, virtual board) runs the script
//! `hipponav export pynn` writes, notifies our host side, and the `eieio` crate must
//! read its database exactly as the reference DatabaseReader does
//! (tests/python/spinnaker_toolchain.py). Slow (sPyNNaker mapping, and a pip install
//! of spynnaker the first time), so opt-in:
//! `cargo test -p system-tests --test spinnaker_toolchain -- --ignored`.
use std::path::PathBuf;
use std::process::Command;

fn bin(name: &str) -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| system_tests::repo_root().join("target"));
    target.join("debug").join(name)
}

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
    if Command::new("python3").arg("--version").output().is_err() {
        eprintln!("SKIP: python3 not available");
        return;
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
    let test = system_tests::repo_root().join("tests/python/spinnaker_toolchain.py");
    let out = Command::new("python3")
        .arg(&test)
        .arg(&script)
        .arg(&codec)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains(" passed, 0 failed") || stdout.contains("SKIP"),
        "{stdout}"
    );
}
