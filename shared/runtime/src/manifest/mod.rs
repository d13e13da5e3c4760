//! Launch manifests (`launch/*.toml`): which processes make up a run, how they are
//! started, in what order, and how they are supervised. The format is documented
//! in `launch/README.md`.
//!
//! Loading is two steps: [`Manifest::load`] parses the file (and [`Manifest::set`]
//! applies `--set KEY=VALUE` overrides), then [`Manifest::resolve`] checks it as a
//! whole and produces a [`Plan`]: the active processes in start order, every `{var}`
//! substituted, every binary resolved to a path. Every error names the file, the
//! key and what was expected.
//!
//! By concern: `schema` (the file as written), `extends` (files built on
//! others), `set` (`--set`), `vars` (`{var}` substitution), `resolve` (the
//! checks and the plan, step by step), `plan` (what the supervisor runs),
//! `bins` (finding binaries).
use serde::Deserialize;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::Duration;

mod bins;
mod extends;
mod plan;
mod resolve;
mod schema;
mod set;
#[cfg(test)]
mod tests;
mod vars;

pub use bins::BinSearch;
use extends::{load_value, syntax_error};
pub use plan::{Input, Plan, ProcSpec, Readiness, Restart, RestartPolicy, Stream};
pub use schema::{
    Clock, Manifest, ProcessDef, ReadyDef, RestartDef, Ros2, StreamDef, Zenoh, ZenohTls,
};
pub use vars::substitute;

/// A manifest error: which file, which key, what is wrong / expected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{file}: {key}: {message}")]
pub struct ManifestError {
    pub file: String,
    pub key: String,
    pub message: String,
}

impl Manifest {
    /// Read and parse a manifest file, with the manifests it `extends`.
    pub fn load(path: &Path) -> Result<Manifest, ManifestError> {
        let merged = load_value(path, &mut Vec::new())?;
        let mut m: Manifest = merged
            .try_into()
            .map_err(|e: toml::de::Error| ManifestError {
                file: path.display().to_string(),
                key: "(merged with extends)".into(),
                message: e.message().to_string(),
            })?;
        m.path = path.to_path_buf();
        Ok(m)
    }

    /// Parse manifest text; `path` is used for errors and `{manifest_dir}`.
    /// `extends` is not followed here (use [`Manifest::load`]).
    pub fn parse(text: &str, path: &Path) -> Result<Manifest, ManifestError> {
        let mut m: Manifest = toml::from_str(text).map_err(|e| syntax_error(text, path, &e))?;
        m.path = path.to_path_buf();
        Ok(m)
    }

    fn err(&self, key: impl Into<String>, message: impl Into<String>) -> ManifestError {
        ManifestError {
            file: self.path.display().to_string(),
            key: key.into(),
            message: message.into(),
        }
    }
}
