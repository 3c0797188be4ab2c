//! `fimrh estimate`: the model fitted to a recorded flight (a CSV of measurements), no planner.

use super::args::load_config;
use super::error::{user, CliError};
use clap::Args;
use fimrh_core::config::limits;
use fimrh_lab::flight::{self, EstimateError, FlightError};
use fimrh_run::dir;
use std::path::{Path, PathBuf};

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
    /// Output folder: estimates.csv, final.csv, trajectory.csv and the figures. It is locked
    /// while the fit runs, and the files of an earlier run or fit in it are removed first.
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
        let given = self
            .noise_var
            .map(|v| limits::NOISE_VAR.check(v))
            .transpose()
            .map_err(|e| user(format!("--noise-var: {e}")))?;
        // Every flight error is the file's (unreadable, malformed): the user's input. Every
        // line is checked before anything is written; the fit then reads the file again, one
        // step at a time.
        let flight_error = |e: FlightError| CliError::User(e.into());
        let checked = flight::check(&self.measurements, sensors).map_err(flight_error)?;
        let noise_var = match (given, checked.noise_var) {
            (Some(_), Some(_)) => {
                return Err(user(format!(
                    "{} has a noise_var column; --noise-var would contradict it: give one",
                    self.measurements.display()
                )))
            }
            (Some(v), None) => vec![v; sensors],
            (None, Some(v)) => v,
            (None, None) => {
                return Err(user(format!(
                    "{} has no noise_var column: give each sensor's noise variance with \
                     --noise-var (dB²)",
                    self.measurements.display()
                )))
            }
        };
        // As sim, run and experiment do: checked, locked and emptied of an earlier run's files
        // before the fit, never removing this fit's own inputs.
        let _claim = self.claim()?;
        let mut reader =
            flight::FlightReader::open(&self.measurements, sensors).map_err(flight_error)?;
        let fit = flight::estimate(&config, &mut reader, checked.steps, noise_var, &self.out)
            .map_err(|e| match e {
                EstimateError::Flight(e) => flight_error(e),
                EstimateError::Write(e) => e.into(),
            })?;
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
            fit.steps,
            fit.samples,
            fit.final_trace,
            self.out.display()
        );
        Ok(())
    }

    /// Claim `--out` for the files of the fit and of any run ([`dir::RUN_FILES`], so the folder
    /// holds no run's files beside the fit's). An input file in the folder is not removed, and
    /// an input that the fit would overwrite is refused.
    fn claim(&self) -> Result<dir::Claim, CliError> {
        let inputs: Vec<(&str, &Path)> = [
            ("--measurements", Some(self.measurements.as_path())),
            ("the config", self.config.as_deref()),
        ]
        .into_iter()
        .filter_map(|(what, p)| p.map(|p| (what, p)))
        .collect();
        let input = |name: &str| {
            let here = self.out.join(name);
            inputs
                .iter()
                .find(|(_, p)| same_file(p, &here))
                .map(|(what, p)| (*what, *p))
        };
        for name in flight::FILES {
            if let Some((what, p)) = input(name) {
                return Err(user(format!(
                    "{what} {} is {}, a file the fit writes: choose another --out",
                    p.display(),
                    self.out.join(name).display()
                )));
            }
        }
        let finals: Vec<&str> = flight::FILES
            .into_iter()
            .chain(dir::RUN_FILES)
            .filter(|name| input(name).is_none())
            .collect();
        Ok(dir::claim(&self.out, &finals)?)
    }
}

/// True if `a` and `b` are the same existing file (the same device and inode, whatever the
/// path's spelling or links).
fn same_file(a: &Path, b: &Path) -> bool {
    use std::os::unix::fs::MetadataExt as _;
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}
