//! `fimrh sim`: one realization in process.

use super::args::{warn_effort, RunOptions};
use super::error::CliError;
use clap::Args;
use fimrh_core::closed_loop;
use fimrh_core::config::Config;
use fimrh_core::stats::median;
use fimrh_run::say;

/// `fimrh sim` arguments.
#[derive(Debug, Args)]
pub struct SimArgs {
    #[command(flatten)]
    run: RunOptions,
    /// Which realization of the seed to run (0-based).
    #[arg(long, default_value_t = 0)]
    realization: usize,
}

impl SimArgs {
    /// Run one realization with the config's method and write its files.
    pub fn execute(self) -> Result<(), CliError> {
        let config = self.run.load(self.realization)?;
        let out = &self.run.out;
        // Checked, locked and emptied of an earlier run's files before any computing.
        let _claim = fimrh_run::dir::claim(out, &fimrh_run::dir::RUN_FILES)?;
        warn_effort(&config, config.planner.method, 1.0);
        let result = closed_loop::simulate(&config, config.planner.method, self.realization)
            .map_err(|e| CliError::User(anyhow::Error::new(e).context("cannot plan")))?;
        let summary = fimrh_run::dir::write_sim(out, &config, self.realization, &result)?;
        for what in summary.non_finite() {
            say!("summary.json: {what} (written as a string: JSON has no such number)");
        }
        let loc: Vec<f64> = result.errors().iter().map(|e| e.0).collect();
        say!(
            "{}: {} steps, median location error {:.2} m, tr(F⁻¹) at the truth {:.3} (with the \
             prior); wrote {}",
            result.method,
            config.steps,
            median(&loc),
            result.trace_crlb_at_truth,
            out.display()
        );
        warn_if_capped(
            result.fits_capped(),
            &config,
            "summary.json's `fits_capped`",
        );
        Ok(())
    }
}

/// A warning on stderr if any fit of the run stopped at the estimator's iteration cap before
/// its convergence test passed; `where_` says where the count is.
pub fn warn_if_capped(capped: usize, config: &Config, where_: &str) {
    if capped > 0 {
        fimrh_run::say!(
            "warning: {capped} of {} fits (sensors × steps) stopped at the estimator's cap of {} \
             iterations before converging; their estimates may be off the optimum ({where_})",
            config.world.sensors * config.steps,
            fimrh_core::estimate::MAX_ITERATIONS,
        );
    }
}
