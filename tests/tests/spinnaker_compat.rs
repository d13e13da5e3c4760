//! Byte compatibility of the `eieio` crate with sPyNNaker's reference
//! implementation (spinnman from PyPI): runs tests/python/spinnaker_eieio_compat.py
//! against the `eieio-codec` fixture binary (built by `cargo build --workspace --bins`).
use std::path::PathBuf;
use std::process::Command;

fn bin(name: &str) -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| system_tests::repo_root().join("target"));
    target.join("debug").join(name)
}

#[test]
fn eieio_sdp_scp_bytes_match_spinnman() {
    let codec = bin("eieio-codec");
    assert!(
        codec.exists(),
        "{} missing: run `cargo build -p eieio --bins` first",
        codec.display()
    );
    if Command::new("python3").arg("--version").output().is_err() {
        eprintln!("SKIP: python3 not available");
        return;
    }
    let script = system_tests::repo_root().join("tests/python/spinnaker_eieio_compat.py");
    let out = Command::new("python3")
        .arg(&script)
        .arg(&codec)
        .output()
        .expect("running python3");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!("{stdout}");
    assert!(
        out.status.success(),
        "compat script failed:\n{stdout}\n{stderr}"
    );
    assert!(
        stdout.contains(" passed, 0 failed") || stdout.contains("SKIP"),
        "{stdout}"
    );
}
