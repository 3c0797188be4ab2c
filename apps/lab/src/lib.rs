//! fimrh-lab: the experiments of `fimrh experiment`.
//!
//! - [`paper`]: every planner method over every realization of a scenario, the paper's §V
//!   figures and a report;
//! - [`team`]: with a `[team_experiment]` section, team sizes × coordination schemes × budgets
//!   (× criteria), with the gap of every scheme's plan to the exact joint optimum;
//! - [`efficiency`]: `fimrh efficiency`, the estimator's RMSE against the Cramér–Rao bound over
//!   noise redrawn along one fixed trajectory;
//! - [`sweep`]: runs the setups of either in parallel, with a progress bar;
//! - [`shard`]: a sweep split across machines (`--shard K/N`), and the checks of [`merge`];
//! - [`figures`]: the figures, as SVG and PNG;
//! - `compare`: the paired tests between methods or schemes that both reports give.
//!
//! Both sweeps write their report and figures from the runs as their result files hold them,
//! so a merge of partial folders writes what one host writes.

pub(crate) mod compare;
pub mod efficiency;
pub mod figures;
pub mod flight;
pub mod paper;
pub mod shard;
pub mod stats;
pub mod sweep;
pub mod team;

use fimrh_core::config::Config;
use shard::{MergeError, Shard};
use std::path::{Path, PathBuf};

/// Why an experiment could not be run or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LabError {
    /// The output folder cannot be made or written.
    #[error("cannot write into {}: {cause}", path.display())]
    Output {
        /// The folder or file.
        path: PathBuf,
        /// The cause.
        cause: std::io::Error,
    },
    /// A result file could not be written.
    #[error(transparent)]
    Dir(#[from] fimrh_run::dir::DirError),
    /// A figure could not be drawn or written.
    #[error("figure {stem}: {cause}")]
    Figure {
        /// The figure's file stem.
        stem: String,
        /// The cause.
        cause: figures::FigureError,
    },
    /// A run of the sweep failed.
    #[error("{run}: {cause}")]
    Run {
        /// Which run.
        run: String,
        /// The planner's error.
        cause: fimrh_core::plan::PlanError,
    },
    /// The sweep's thread pool could not be started.
    #[error("cannot start the thread pool: {0}")]
    ThreadPool(String),
    /// Partial folders that cannot be merged (the input's fault).
    #[error(transparent)]
    Merge(#[from] MergeError),
    /// The output folder cannot be used (the input's fault).
    #[error(transparent)]
    Out(#[from] fimrh_run::dir::OutError),
    /// A point of the config's `[sweep]` is not a valid config (the input's fault).
    #[error(transparent)]
    Config(#[from] fimrh_core::config::ConfigError),
}

/// The files `fimrh experiment` writes for `config` (what a new experiment removes from its
/// folder first, so that no file of an earlier one stays beside the new ones).
pub fn output_files(config: &Config) -> Vec<String> {
    let mut v: Vec<String> = [
        "runs.csv",
        "costs.csv",
        "timing.csv",
        "cost_per_step.csv",
        "crlb.csv",
        "report.md",
    ]
    .map(String::from)
    .to_vec();
    if config.team_experiment.is_none() {
        v.push("trajectories.csv".into());
    }
    let stems: Vec<String> = match &config.team_experiment {
        None if config.sweep.is_some() => paper::grid_figures(&config.planner.methods),
        None => [
            "trajectories",
            "costs",
            "location_error",
            "gamma_error",
            "k_error",
        ]
        .map(String::from)
        .to_vec(),
        Some(t) => {
            let mut stems = Vec::new();
            for criterion in config.team_criteria() {
                for &layout in &t.layouts {
                    for &budget in &t.budget {
                        for what in ["location_error", "gamma_error", "costs"] {
                            stems.push(team::figure_stem(what, layout, budget, criterion));
                        }
                    }
                }
            }
            stems
        }
    };
    for s in stems {
        v.push(format!("{s}.svg"));
        v.push(format!("{s}.png"));
    }
    v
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

/// [`experiment`]'s shard `shard`: every N-th cell of the sweep, in its order, into the partial
/// folder `out` (the result rows of those cells, `config.toml` and `manifest.json`, no figures
/// or report); [`merge`] joins the partial folders of all N shards.
pub fn experiment_shard(
    config: &Config,
    out: &Path,
    jobs: Option<usize>,
    shard: Shard,
) -> Result<String, LabError> {
    match &config.team_experiment {
        Some(t) => team::run_shard(config, t, out, jobs, shard),
        None => paper::run_shard(config, out, jobs, shard),
    }
}

/// Merge the partial folders `dirs` of every shard of one sweep into `out`: the same result
/// files, figures and report as [`experiment`] writes on one host (timings apart). Refused
/// with [`LabError::Merge`] unless they are all N shards, each once, of one config and seed
/// written by this version.
pub fn merge(out: &Path, dirs: &[PathBuf]) -> Result<String, LabError> {
    let target = std::fs::canonicalize(out).ok();
    if let Some(dir) = dirs
        .iter()
        .find(|d| target.is_some() && std::fs::canonicalize(d).ok() == target)
    {
        return Err(MergeError::Set(format!(
            "the output folder {} is one of the partial folders; merge into another folder",
            dir.display()
        ))
        .into());
    }
    let set = shard::read_set(dirs)?;
    // The folder is claimed (and an earlier result's files removed) only once the shards are
    // known to be one sweep.
    let files = output_files(&set.config);
    let names: Vec<&str> = files.iter().map(String::as_str).collect();
    let _claim = fimrh_run::dir::claim(out, &names)?;
    let done = match &set.config.team_experiment {
        Some(t) => team::merge(&set, t, out)?,
        None => paper::merge(&set, out)?,
    };
    Ok(format!("merged {} shards: {done}", set.parts.len()))
}
