//! `fimrh estimate`: the model fitted to a recorded flight (a CSV of measurements), no planner.

use super::args::load_config;
use super::error::{user, CliError};
use clap::Args;
use fimrh_lab::flight::{self, FlightError};
use std::path::PathBuf;

/// `fimrh estimate` arguments.
#[derive(Debug, Args)]
pub struct EstimateArgs {
    /// Configuration file (TOML): the sensors, the parameter box and the estimator settings;
    /// the embedded config/paper.toml when omitted.
    pub config: Option<PathBuf>,
    /// The recorded flight: a CSV with the columns time,agent,x,y,z,sensor,rss and optionally
    /// noise_var (docs/usage.md#estimate).
    #[arg(long)]
    pub measurements: PathBuf,
    /// Output folder: estimates.csv, final.csv, trajectory.csv and the figures.
    #[arg(long)]
    pub out: PathBuf,
    /// The noise variance of every sensor (dB²), for a file without a noise_var column.
    #[arg(long)]
    pub noise_var: Option<f64>,
}

impl EstimateArgs {
    /// Read, fit, write.
    pub fn execute(self) -> Result<(), CliError> {
        let config = load_config(self.config.as_deref(), None, None)?;
        let sensors = config.world.sensors;
        // Every flight error is the file's (unreadable, malformed): the user's input.
        let f = flight::read_flight(&self.measurements, sensors)
            .map_err(|e: FlightError| CliError::User(e.into()))?;
        let noise_var = match (self.noise_var, &f.noise_var) {
            (Some(v), _) if !(v.is_finite() && v > 0.0) => {
                return Err(user(format!(
                    "--noise-var must be a positive number (dB²), got {v}"
                )))
            }
            (Some(_), Some(_)) => {
                return Err(user(format!(
                    "{} has a noise_var column; --noise-var would contradict it: give one",
                    self.measurements.display()
                )))
            }
            (Some(v), None) => vec![v; sensors],
            (None, Some(v)) => v.clone(),
            (None, None) => {
                return Err(user(format!(
                    "{} has no noise_var column: give each sensor's noise variance with \
                     --noise-var (dB²)",
                    self.measurements.display()
                )))
            }
        };
        let fit = flight::fit(&config, &f, noise_var);
        flight::write(&config, &f, &fit, &self.out)?;
        let mut table = String::from("sensor,gamma,k,x,y,z,sd_gamma,sd_k,sd_x,sd_y,sd_z\n");
        for r in &fit.last {
            let p = &r.params;
            let sd: Vec<String> = r.sd.iter().map(|v| format!("{v:.4}")).collect();
            table.push_str(&format!(
                "{},{:.4},{:.4},{:.4},{:.4},{:.4},{}\n",
                r.sensor,
                p.gamma,
                p.k,
                p.position.x,
                p.position.y,
                p.position.z,
                sd.join(",")
            ));
        }
        fimrh_run::say::stdout(&table)
            .map_err(|e| CliError::Failed(anyhow::anyhow!("cannot write the estimate: {e}")))?;
        fimrh_run::say!(
            "{} steps, {} measurements; final tr(F⁻¹) at the estimate {:.4}; wrote {}",
            f.steps.len(),
            f.steps.iter().map(Vec::len).sum::<usize>(),
            flight::final_trace(&fit),
            self.out.display()
        );
        Ok(())
    }
}
