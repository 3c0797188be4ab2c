//! fimrh-bench: what `fimrh bench` measures.
//!
//! - [`ipc`]: the one-way latency of a Measurement and of an Estimate between two processes
//!   (this one and an echo peer it starts as `fimrh service echo`), with spin and with event
//!   waiting: half the round trip.
//! - [`runtime`]: the closed-loop step of `fimrh run` against `fimrh sim` for `prune` and `dp`,
//!   with spin and event waiting. The multi-process overhead of a step is the world's step time
//!   minus the estimator's and the planner's compute; beside it, the median latency of each hop
//!   (from the send to the receiver having the message, on the host's monotonic clock). Then the
//!   planner step of `dp` at T = 5 with 1 and 2 worker processes.
//!
//! Each benchmark returns its table as Markdown; `runtime` also keeps every run's folder.

pub mod ipc;
pub mod runtime;

use std::path::PathBuf;

/// Why a benchmark could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BenchError {
    /// A bad argument (exit code 2).
    #[error("{0}")]
    Usage(String),
    /// IPC failed.
    #[error(transparent)]
    Ipc(#[from] fimrh_ipc::IpcError),
    /// A run folder file could not be read or written.
    #[error(transparent)]
    Dir(#[from] fimrh_run::dir::DirError),
    /// A run of `fimrh` failed.
    #[error("fimrh {args}: {why}")]
    Run {
        /// Its arguments.
        args: String,
        /// What it said.
        why: String,
    },
    /// A file could not be written.
    #[error("cannot write {}: {cause}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        cause: std::io::Error,
    },
}

/// This binary, to start copies of.
fn exe() -> Result<PathBuf, BenchError> {
    std::env::current_exe().map_err(|e| BenchError::Run {
        args: String::new(),
        why: format!("cannot find the fimrh binary: {e}"),
    })
}

fn us(v: f64) -> String {
    format!("{:.1}", v * 1e6)
}
