//! Argument parsing and dispatch. User errors (bad arguments, configs, problem files) exit with
//! code 2 and a message naming what is wrong; failures while running exit with code 1.

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use fimrh_core::config::{Config, PAPER_TOML};
use fimrh_core::plan::Method;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Fisher-information receding-horizon estimation of signal-strength models.
#[derive(Debug, Parser)]
#[command(name = "fimrh", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// One realization in process; writes trajectory.csv, estimates.csv, truth.csv, summary.json.
    Sim(SimArgs),
    /// Every method over every realization; writes runs.csv, costs.csv, timing.csv, figures
    /// and report.md. A config with [team_experiment] sweeps team sizes, coordination schemes
    /// and budgets instead.
    Experiment(ExperimentArgs),
    /// One planning step from a JSON problem file; prints {"cost": …, "moves": […]}.
    Plan(PlanArgs),
    /// The multi-process runtime: world, estimator, planner coordinator and N workers over
    /// iceoryx2; writes the same files as `sim`.
    Run(crate::runtime::RunArgs),
    /// One process of the runtime (started by `run`, or by hand in its own terminal).
    Service {
        #[command(subcommand)]
        role: crate::runtime::Role,
    },
    /// Measure the runtime: `ipc` latency, `runtime` step overhead and pool speedup.
    Bench {
        #[command(subcommand)]
        bench: crate::bench::Bench,
    },
    /// Print the embedded default configuration (config/paper.toml).
    Config,
}

/// Options shared by every command that runs a configuration.
#[derive(Debug, Args)]
pub struct RunOptions {
    /// Configuration file (TOML); the embedded config/paper.toml when omitted.
    pub config: Option<PathBuf>,
    /// Output (run) directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Override planner.method.
    #[arg(long)]
    pub method: Option<String>,
    /// Override the seed.
    #[arg(long)]
    pub seed: Option<u64>,
}

#[derive(Debug, Args)]
struct SimArgs {
    #[command(flatten)]
    run: RunOptions,
    /// Which realization of the seed to run (0-based).
    #[arg(long, default_value_t = 0)]
    realization: usize,
}

#[derive(Debug, Args)]
struct ExperimentArgs {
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
}

#[derive(Debug, Args)]
struct PlanArgs {
    /// The problem file (JSON).
    #[arg(long)]
    problem: PathBuf,
    /// Threads for the exhaustive search (default: one per core).
    #[arg(long)]
    threads: Option<usize>,
    /// Print search statistics (leaves, time, leaves per second) to stderr.
    #[arg(long)]
    stats: bool,
}

/// An error with its exit code.
#[derive(Debug)]
pub enum CliError {
    /// The user's input is wrong: exit code 2.
    User(anyhow::Error),
    /// Running failed: exit code 1.
    Failed(anyhow::Error),
}

impl From<anyhow::Error> for CliError {
    fn from(e: anyhow::Error) -> Self {
        CliError::Failed(e)
    }
}

/// Wrap an error as the user's.
pub fn user(e: impl Into<anyhow::Error>) -> CliError {
    CliError::User(e.into())
}

pub fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .init();
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            // clap prints help/version to stdout (exit 0) and usage errors to stderr (exit 2).
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() { 2 } else { 0 });
        }
    };
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(CliError::User(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
        Err(CliError::Failed(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn run(cli: Cli) -> Result<(), CliError> {
    match cli.command {
        Command::Sim(a) => {
            let config = load_config(a.run.config.as_deref(), a.run.seed, a.run.method.as_deref())?;
            crate::output::sim(&config, a.realization, &a.run.out)
        }
        Command::Experiment(a) => {
            let mut config = load_config(a.config.as_deref(), a.seed, None)?;
            if let Some(r) = a.realizations {
                if r == 0 {
                    return Err(user(anyhow::anyhow!("--realizations must be at least 1")));
                }
                config.realizations = r;
            }
            if a.jobs == Some(0) {
                return Err(user(anyhow::anyhow!("--jobs must be at least 1")));
            }
            crate::experiment::run(&config, &a.out, a.jobs)
        }
        Command::Plan(a) => {
            if a.threads == Some(0) {
                return Err(user(anyhow::anyhow!("--threads must be at least 1")));
            }
            crate::problem::run(&a.problem, a.threads, a.stats)
        }
        Command::Run(a) => crate::runtime::run(a),
        Command::Service { role } => crate::runtime::service(role),
        Command::Bench { bench } => crate::bench::run(bench),
        Command::Config => {
            print!("{PAPER_TOML}");
            Ok(())
        }
    }
}

/// Read, parse and validate a config (or the embedded default), then apply overrides.
pub fn load_config(
    path: Option<&Path>,
    seed: Option<u64>,
    method: Option<&str>,
) -> Result<Config, CliError> {
    let mut config = match path {
        None => Config::from_toml(PAPER_TOML)
            .map_err(|e| CliError::Failed(anyhow::anyhow!("embedded config: {e}")))?,
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read config {}", p.display()))
                .map_err(CliError::User)?;
            Config::from_toml(&text)
                .with_context(|| format!("invalid config {}", p.display()))
                .map_err(CliError::User)?
        }
    };
    if let Some(s) = seed {
        config.seed = s;
    }
    if let Some(m) = method {
        config.planner.method = Method::from_name(m).ok_or_else(|| {
            let names: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
            user(anyhow::anyhow!(
                "--method: unknown method `{m}`, expected one of {}",
                names.join(", ")
            ))
        })?;
        config.validate().map_err(user)?;
    }
    Ok(config)
}
