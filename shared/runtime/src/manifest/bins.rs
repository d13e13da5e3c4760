//! Where the binaries of a plan are found.
use super::*;

/// Where binaries are looked up: `dirs` first (e.g. the directory of the running
/// `hipponav`, i.e. the same cargo target dir), then `PATH`.
#[derive(Debug, Clone, Default)]
pub struct BinSearch {
    pub dirs: Vec<PathBuf>,
    /// Skip the existence check (for `--dry-run` listings and tests).
    pub allow_missing: bool,
}

impl BinSearch {
    /// The directory of the current executable, then `HIPPONAV_BIN_DIR` if set.
    pub fn next_to_current_exe() -> Self {
        let mut dirs = Vec::new();
        if let Ok(d) = std::env::var("HIPPONAV_BIN_DIR") {
            dirs.push(PathBuf::from(d));
        }
        if let Some(d) = std::env::current_exe()
            .ok()
            .and_then(|p| p.parent().map(Path::to_path_buf))
        {
            dirs.push(d);
        }
        BinSearch {
            dirs,
            allow_missing: false,
        }
    }

    /// Resolve `binary`: a name with a `/` is a path (relative to the current
    /// directory); a bare name is searched in `dirs`, then in `PATH`.
    pub fn find(&self, binary: &str) -> Result<PathBuf, String> {
        if binary.contains('/') {
            let p = PathBuf::from(binary);
            return if is_executable(&p) || self.allow_missing {
                Ok(p)
            } else {
                Err(format!(
                    "binary {binary:?} does not exist or is not executable"
                ))
            };
        }
        let path_dirs: Vec<PathBuf> = std::env::var_os("PATH")
            .map(|p| std::env::split_paths(&p).collect())
            .unwrap_or_default();
        for d in self.dirs.iter().chain(path_dirs.iter()) {
            let p = d.join(binary);
            if is_executable(&p) {
                return Ok(p);
            }
        }
        if self.allow_missing {
            return Ok(PathBuf::from(binary));
        }
        let searched: Vec<String> = self.dirs.iter().map(|d| d.display().to_string()).collect();
        Err(format!(
            "binary {binary:?} not found in {} or PATH (build it: `cargo build --bin {binary}`)",
            if searched.is_empty() {
                "(no directories)".to_string()
            } else {
                searched.join(", ")
            }
        ))
    }
}

fn is_executable(p: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    std::fs::metadata(p)
        .map(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
        .unwrap_or(false)
}
