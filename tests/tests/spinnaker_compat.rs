//! Byte compatibility of the `eieio` crate with sPyNNaker's reference
//! implementation (spinnman from PyPI): runs tests/python/spinnaker_eieio_compat.py
//! against the `eieio-codec` fixture binary (built by `cargo build --workspace --bins`).
use system_tests::{bin, run_peer_check};

#[test]
fn eieio_sdp_scp_bytes_match_spinnman() {
    let codec = bin("eieio-codec");
    assert!(
        codec.exists(),
        "{} missing: run `cargo build -p hipponav-eieio --bins` first",
        codec.display()
    );
    run_peer_check(
        "spinnaker_eieio_compat.py",
        [&codec],
        r#"pip install "spinnman==1!7.4.1" "spinnfrontendcommon==1!7.4.1""#,
    );
}
