//! fimrh-lab: the experiments of `fimrh experiment`.
//!
//! - [`paper`]: every planner method over every realization of a scenario, the paper's §V
//!   figures and a report;
//! - [`team`]: with a `[team_experiment]` section, team sizes × coordination schemes × budgets
//!   (× criteria), with the gap of every scheme's plan to the exact joint optimum;
//! - [`sweep`]: runs the setups of either in parallel, with a progress bar;
//! - [`figures`]: the figures, as SVG and PNG;
//! - `compare`: the paired tests between methods or schemes that both reports give.

pub(crate) mod compare;
pub mod figures;
pub mod flight;
pub mod paper;
pub mod sweep;
pub mod team;

use fimrh_core::config::Config;
use std::path::{Path, PathBuf};

/// Why an experiment could not be run or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LabError {
    /// The output folder cannot be made or written.
    #[error("cannot write into {}: {source}", path.display())]
    Output {
        /// The folder or file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A result file could not be written.
    #[error(transparent)]
    Dir(#[from] fimrh_run::dir::DirError),
    /// A figure could not be drawn or written.
    #[error("figure {stem}: {source}")]
    Figure {
        /// The figure's file stem.
        stem: String,
        /// The cause.
        source: figures::FigureError,
    },
    /// A run of the sweep failed.
    #[error("{run}: {source}")]
    Run {
        /// Which run.
        run: String,
        /// The planner's error.
        source: fimrh_core::plan::PlanError,
    },
    /// The sweep's thread pool could not be started.
    #[error("cannot start the thread pool: {0}")]
    ThreadPool(String),
}

/// Run `fimrh experiment` on `config` into `out`: the team sweep if the config has a
/// `[team_experiment]` section, the method sweep otherwise. `jobs`: runs in parallel (one per
/// core by default). Returns the summary line printed at the end.
pub fn experiment(config: &Config, out: &Path, jobs: Option<usize>) -> Result<String, LabError> {
    match &config.team_experiment {
        Some(t) => team::run(config, t, out, jobs),
        None => paper::run(config, out, jobs),
    }
}
