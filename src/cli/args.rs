//! Arguments several verbs share: the config and its overrides, and the runtime settings of a
//! run's processes (flags that override the config's `[runtime]` section).

use super::error::{user, CliError};
use anyhow::Context;
use clap::Args;
use fimrh_core::config::{Config, NoWorkers, PipelineCpu, Wait, PAPER_TOML};
use fimrh_core::plan::Method;
use fimrh_run::RunContext;
use std::path::{Path, PathBuf};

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

impl RunOptions {
    /// The config these options name, with their overrides, validated, and `realization` of its
    /// seed checked.
    pub fn load(&self, realization: usize) -> Result<Config, CliError> {
        let config = load_config(self.config.as_deref(), self.seed, self.method.as_deref())?;
        check_realization(&config, realization)?;
        Ok(config)
    }
}

/// Options of every process of a run; each overrides its key of the config's `[runtime]`.
#[derive(Debug, Args)]
pub struct ProcessOptions {
    #[command(flatten)]
    pub run: RunOptions,
    /// Which realization of the seed to run (0-based).
    #[arg(long, default_value_t = 0)]
    pub realization: usize,
    /// How receivers wait: `spin` (poll briefly, then yield, then block), `event` (block), or
    /// `auto` (`run` picks `spin` when each process that would spin has a free CPU, `event`
    /// otherwise) [default: runtime.wait, auto].
    #[arg(long)]
    pub wait: Option<Wait>,
    /// Seconds of silence from a peer after which a process gives up [default:
    /// runtime.timeout_s, 60].
    #[arg(long)]
    pub timeout_s: Option<f64>,
    /// What the planner coordinator does when no worker is alive in the middle of a search:
    /// `search` the rest itself (same result) or `stop` the run [default: runtime.on_no_workers,
    /// search].
    #[arg(long)]
    pub on_no_workers: Option<NoWorkers>,
    /// The CPU for the main threads of the world, the estimator and the coordinator, which take
    /// turns: a number, `none`, or `auto` (the first CPU this process may use with
    /// `--wait event`, none with `--wait spin`). Workers and planner threads are never pinned
    /// [default: runtime.pipeline_cpu, auto].
    #[arg(long, value_name = "CPU|auto|none")]
    pub pipeline_cpu: Option<String>,
    /// Run thread k of the estimator's and the coordinator's thread pools on the k-th CPU this
    /// process may use; unpinned, the kernel may put two compute threads on one core beside
    /// spinning receivers [default: runtime.pin_pool, true].
    #[arg(long, num_args = 0..=1, default_missing_value = "true",
          action = clap::ArgAction::Set, value_name = "BOOL")]
    pub pin_pool: Option<bool>,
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
            user(format!(
                "--method: unknown method `{m}`, expected one of {}",
                names.join(", ")
            ))
        })?;
        config.validate()?;
    }
    Ok(config)
}

/// `realization` is one of the config's.
pub fn check_realization(config: &Config, realization: usize) -> Result<(), CliError> {
    if realization >= config.realizations {
        return Err(user(format!(
            "--realization {realization} is out of range: the config has realizations = {}",
            config.realizations
        )));
    }
    Ok(())
}

/// `cpu` if this process may run on it; a user error naming `what` otherwise.
pub fn allowed_cpu(what: &str, cpu: usize) -> Result<usize, CliError> {
    let allowed = fimrh_run::allowed_cpus();
    if allowed.contains(&cpu) {
        Ok(cpu)
    } else {
        Err(user(format!(
            "{what} {cpu}: this process may run on CPUs {allowed:?} only"
        )))
    }
}

/// Most threads a command may be given (`plan --threads`, `experiment --jobs`,
/// `--worker-threads`): more than this many can only wait for the cores.
pub const MAX_THREADS: usize = fimrh_core::config::MAX_WORKER_THREADS;

/// A thread count `n` given as `flag`: at least 1, at most [`MAX_THREADS`].
pub fn thread_count(flag: &str, n: usize) -> Result<usize, CliError> {
    if n == 0 {
        return Err(user(format!("{flag} must be at least 1")));
    }
    if n > MAX_THREADS {
        return Err(user(format!(
            "{flag} must be at most {MAX_THREADS} (this machine has {} CPU(s); more threads \
             can only wait for them), got {n}",
            std::thread::available_parallelism().map_or(1, usize::from)
        )));
    }
    Ok(n)
}

/// Say, before a run starts, what in `config` may not finish in reasonable time or memory
/// (`runs`: realizations × methods run).
pub fn warn_effort(config: &Config, method: Method, runs: f64) {
    for w in fimrh_core::config::Effort::of(config, method).warnings(config, runs) {
        fimrh_run::say!("warning: {w}");
    }
}

/// `--workers` (a number of workers) is at most what the services are sized for.
pub fn at_most_workers(flag: &str, workers: usize) -> Result<(), CliError> {
    let most = fimrh_core::config::MAX_WORKERS;
    if workers > most {
        return Err(user(format!(
            "{flag} must be at most {most} (the services of a run are sized for that many \
             workers), got {workers}"
        )));
    }
    Ok(())
}

impl ProcessOptions {
    /// The context of a process of run `run_id`: the config with these flags applied to its
    /// `[runtime]`, validated.
    pub fn context(&self, run_id: &str) -> Result<RunContext, CliError> {
        let mut config = self.run.load(self.realization)?;
        fimrh_ipc::ServiceNames::check_run_id(run_id).map_err(|e| user(format!("--run-id {e}")))?;
        let r = &mut config.runtime;
        if let Some(w) = self.wait {
            r.wait = w;
        }
        if let Some(t) = self.timeout_s {
            if !(t.is_finite() && t > 0.0) {
                return Err(user(format!(
                    "--timeout-s must be a positive number of seconds, got {t}"
                )));
            }
            if t > fimrh_core::config::MAX_TIMEOUT_S {
                return Err(user(format!(
                    "--timeout-s must be at most {} seconds (a year), got {t}",
                    fimrh_core::config::MAX_TIMEOUT_S
                )));
            }
            r.timeout_s = t;
        }
        if let Some(p) = self.on_no_workers {
            r.on_no_workers = p;
        }
        if let Some(c) = &self.pipeline_cpu {
            r.pipeline_cpu = c
                .parse()
                .map_err(|e: String| user(format!("--pipeline-cpu {e}")))?;
            if let PipelineCpu::Cpu(cpu) = r.pipeline_cpu {
                allowed_cpu("--pipeline-cpu", cpu)?;
            }
        } else if let PipelineCpu::Cpu(cpu) = r.pipeline_cpu {
            allowed_cpu("runtime.pipeline_cpu", cpu)?;
        }
        if let Some(p) = self.pin_pool {
            r.pin_pool = p;
        }
        config.validate()?;
        Ok(RunContext {
            run_id: run_id.to_string(),
            config,
            realization: self.realization,
            out: self.run.out.clone(),
        })
    }
}
