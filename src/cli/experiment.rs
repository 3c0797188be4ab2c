//! `fimrh experiment`: the method sweep, or the team sweep of a `[team_experiment]` section.

use super::args::{load_config, thread_count, warn_effort};
use super::error::{user, CliError};
use clap::Args;
use fimrh_core::plan::Method;
use std::path::PathBuf;

/// `fimrh experiment` arguments.
#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// Configuration file (TOML); the embedded config/paper.toml when omitted.
    config: Option<PathBuf>,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Override the seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Override the number of realizations.
    #[arg(long)]
    realizations: Option<usize>,
    /// Runs in parallel (default: one per core). Use 1 for undisturbed one-step timings.
    #[arg(long)]
    jobs: Option<usize>,
    /// Run shard K of N (1 ≤ K ≤ N, so 1/4 … 4/4): every N-th cell of the sweep, into a
    /// partial folder that `fimrh merge` joins with the other shards' (no figures or report).
    #[arg(long, value_name = "K/N", allow_hyphen_values = true)]
    shard: Option<fimrh_lab::shard::Shard>,
}

impl ExperimentArgs {
    /// Run the sweep and write its tables, figures and report.
    pub fn execute(self) -> Result<(), CliError> {
        let mut config = load_config(self.config.as_deref(), self.seed, None)?;
        if let Some(r) = self.realizations {
            if r == 0 {
                return Err(user("--realizations must be at least 1"));
            }
            config.realizations = r;
        }
        if let Some(j) = self.jobs {
            thread_count("--jobs", j)?;
        }
        if config.team_experiment.is_none() && config.planner.methods.contains(&Method::DpS) {
            config.check_penalty()?;
        }
        // The folder is checked (and an earlier experiment's files removed) before minutes of
        // computing.
        let mut files = fimrh_lab::output_files(&config);
        if self.shard.is_some() {
            files.extend(fimrh_lab::shard::FILES.map(String::from));
        }
        let names: Vec<&str> = files.iter().map(String::as_str).collect();
        let _claim = fimrh_run::dir::claim(&self.out, &names)?;
        let runs = match &config.team_experiment {
            Some(_) => 1.0,
            None => config.planner.methods.len() as f64,
        } * config.realizations as f64;
        let method = config
            .planner
            .methods
            .iter()
            .copied()
            .find(|m| matches!(m, Method::Dp | Method::DpS))
            .unwrap_or(config.planner.method);
        warn_effort(&config, method, runs);
        let done = match self.shard {
            None => fimrh_lab::experiment(&config, &self.out, self.jobs)?,
            Some(shard) => fimrh_lab::experiment_shard(&config, &self.out, self.jobs, shard)?,
        };
        fimrh_run::say!("{done}");
        Ok(())
    }
}
