//! `fimrh efficiency`: the estimator's RMSE against the Cramér–Rao bound along one trajectory.

use super::args::RunOptions;
use super::error::{user, CliError};
use clap::Args;
use fimrh_lab::efficiency::{self, EfficiencyOptions};

/// `fimrh efficiency` arguments.
#[derive(Debug, Args)]
pub struct EfficiencyArgs {
    #[command(flatten)]
    run: RunOptions,
    /// Which realization of the seed: its sensors and its trajectory (0-based).
    #[arg(long, default_value_t = 0)]
    realization: usize,
    /// Noise draws along the trajectory, each fitted from scratch.
    #[arg(long, default_value_t = 200)]
    draws: usize,
}

impl EfficiencyArgs {
    /// Fix the trajectory of `sim`, redraw its noise, refit, and write efficiency.csv and
    /// report.md.
    pub fn execute(self) -> Result<(), CliError> {
        let config = self.run.load(self.realization)?;
        if self.draws < 2 {
            return Err(user(format!(
                "--draws must be at least 2, got {}",
                self.draws
            )));
        }
        let options = EfficiencyOptions {
            draws: self.draws,
            method: config.planner.method,
            realization: self.realization,
        };
        let done = efficiency::run(&config, &self.run.out, &options)?;
        fimrh_run::say!("{done}");
        Ok(())
    }
}
