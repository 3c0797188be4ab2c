//! What every service of a run shares: the run's identity, config and waiting policy.

use crate::{IpcError, ServiceNames, WaitMode};
use fimrh_core::config::Config;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The context a service runs in.
#[derive(Debug, Clone)]
pub struct RunContext {
    /// The run id (service names start with `fimrh/<run id>/`).
    pub run_id: String,
    /// The validated run configuration (overrides applied).
    pub config: Config,
    /// Which realization of the seed.
    pub realization: usize,
    /// The run directory.
    pub out: PathBuf,
    /// How receivers wait.
    pub wait: WaitMode,
    /// Longest silence from a peer before a service gives up.
    pub timeout: Duration,
    /// What the planner coordinator does when no worker is alive in the middle of a search.
    pub on_no_workers: NoWorkers,
}

/// What the planner coordinator does when no worker is alive in the middle of a search.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NoWorkers {
    /// Search the remaining subtrees itself (the result is the same).
    #[default]
    Search,
    /// Stop the run with a message naming the step.
    Stop,
}

impl NoWorkers {
    /// The name on the command line (`search`, `stop`).
    pub fn name(self) -> &'static str {
        match self {
            NoWorkers::Search => "search",
            NoWorkers::Stop => "stop",
        }
    }
}

impl std::str::FromStr for NoWorkers {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [NoWorkers::Search, NoWorkers::Stop]
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| format!("unknown policy `{s}`, expected `search` or `stop`"))
    }
}

impl RunContext {
    /// The run's service names.
    pub fn names(&self) -> ServiceNames {
        ServiceNames::new(&self.run_id)
    }
}

/// Failures of a service.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ServiceError {
    /// IPC failed (including a termination signal).
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// Writing an output file failed.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A peer broke the protocol.
    #[error("{0}")]
    Protocol(String),
    /// The planner rejected its problem.
    #[error(transparent)]
    Plan(#[from] fimrh_core::plan::PlanError),
}

/// Write `contents` to `dir/name`, creating `dir`.
pub fn write_out(dir: &Path, name: &str, contents: &str) -> Result<(), ServiceError> {
    let path = dir.join(name);
    std::fs::create_dir_all(dir)
        .and_then(|_| std::fs::write(&path, contents))
        .map_err(|source| ServiceError::Io { path, source })
}
