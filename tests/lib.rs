//! Helpers for the system tests in `tests/tests/`: locating the workspace,
//! the reference kit, and the built binaries.
use std::path::PathBuf;

/// Root of the repository (the workspace).
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

/// The read-only reference kit beside the repo (`../shared`).
pub fn kit() -> PathBuf {
    repo_root().parent().unwrap().join("shared")
}
