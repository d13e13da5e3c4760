//! Byte compatibility of the `eieio` crate with sPyNNaker's reference
//! implementation (spinnman from PyPI): runs tests/python/spinnaker_eieio_compat.py
//! against the `eieio-codec` fixture binary (built by `cargo build --workspace --bins`).
use system_tests::{bin, run_python};

#[test]
fn eieio_sdp_scp_bytes_match_spinnman() {
    let codec = bin("eieio-codec");
    assert!(
        codec.exists(),
        "{} missing: run `cargo build -p eieio --bins` first",
        codec.display()
    );
    let Some((out, stdout, stderr)) = run_python("spinnaker_eieio_compat.py", [&codec]) else {
        return;
    };
    assert!(
        out.status.success(),
        "compat script failed:\n{stdout}\n{stderr}"
    );
    assert!(
        stdout.contains(" passed, 0 failed") || stdout.contains("SKIP"),
        "{stdout}"
    );
}
