//! `fimrh experiment`: the method sweep, or the team sweep of a `[team_experiment]` section.

use super::args::load_config;
use super::error::{user, CliError};
use clap::Args;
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
        if self.jobs == Some(0) {
            return Err(user("--jobs must be at least 1"));
        }
        let done = match self.shard {
            None => fimrh_lab::experiment(&config, &self.out, self.jobs)?,
            Some(shard) => fimrh_lab::experiment_shard(&config, &self.out, self.jobs, shard)?,
        };
        eprintln!("{done}");
        Ok(())
    }
}
