//! `fimrh run` (the launcher) and `fimrh service <role>` (one process of the runtime).
//!
//! The launcher starts the world, the estimator, the planner coordinator and N planner workers
//! as copies of this binary, watches them, stops them all when one fails or on Ctrl-C, and
//! writes the same files as `fimrh sim`.

use crate::cli::{load_config, user, CliError, RunOptions};
use crate::output::{summary_json, write_file};
use crate::supervisor::{Restart, Supervisor};
use anyhow::{anyhow, Context, Result};
use clap::{Args, Subcommand};
use fimrh_core::config::Config;
use fimrh_core::estimate::Estimator;
use fimrh_core::fisher;
use fimrh_core::model::{NodeParams, Sensor};
use fimrh_core::nalgebra::Vector3;
use fimrh_core::plan::SearchStats;
use fimrh_core::sim::{self, SimResult, TrajectoryPoint};
use fimrh_ipc::{
    cleanup_dead_nodes, node, open_node, NoWorkers, RunContext, WaitMode, MAX_WORKERS,
};
use std::path::Path;
use std::time::{Duration, Instant};

/// Options of every process of a run.
#[derive(Debug, Args)]
pub struct ProcessOptions {
    #[command(flatten)]
    pub run: RunOptions,
    /// Which realization of the seed to run (0-based).
    #[arg(long, default_value_t = 0)]
    pub realization: usize,
    /// How receivers wait: `spin` (poll briefly, then yield, then block) or `event` (block).
    #[arg(long, default_value = "spin")]
    pub wait: WaitMode,
    /// Seconds of silence from a peer after which a process gives up.
    #[arg(long, default_value_t = 60.0)]
    pub timeout_s: f64,
    /// What the planner coordinator does when no worker is alive in the middle of a search:
    /// `search` the rest itself (same result) or `stop` the run.
    #[arg(long, default_value = "search")]
    pub on_no_workers: NoWorkers,
    /// The CPU for the main threads of the world, the estimator and the coordinator, which take
    /// turns: a number, `none`, or `auto` (the first CPU this process may use with
    /// `--wait event`, none with `--wait spin`). Workers and planner threads are never pinned.
    #[arg(long, default_value = "auto", value_name = "CPU|auto|none")]
    pub pipeline_cpu: String,
    /// Run thread k of the estimator's and the coordinator's thread pools on the k-th CPU this
    /// process may use. Unpinned, the estimator's fits were slower with either wait mode
    /// (measured: with `spin` now and then 1.5 times as long, as the kernel put both threads on
    /// one core beside the always-runnable spinners; with `event` 25% longer at the median).
    #[arg(long, default_value_t = true, num_args = 0..=1, default_missing_value = "true",
          action = clap::ArgAction::Set, value_name = "BOOL")]
    pub pin_pool: bool,
}

/// `fimrh run` options.
#[derive(Debug, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub process: ProcessOptions,
    /// Planner worker processes (0: the coordinator plans in place).
    #[arg(long, default_value_t = 2)]
    pub workers: usize,
    /// Threads inside each worker.
    #[arg(long, default_value_t = 1)]
    pub worker_threads: usize,
    /// Run id (service names start with `fimrh/<run id>/`); a fresh one by default.
    #[arg(long)]
    pub run_id: Option<String>,
    /// Restart a planner worker that dies (its unanswered jobs are dealt to the others
    /// meanwhile).
    #[arg(long, default_value_t = true, num_args = 0..=1, default_missing_value = "true",
          action = clap::ArgAction::Set, value_name = "BOOL")]
    pub restart_workers: bool,
    /// With `--wait spin`, run worker k on the k-th CPU this process may use (modulo their
    /// number). Spinning receivers are always runnable, so the kernel counts them as load and
    /// could otherwise put two workers on one core while the spinners hold the other (measured:
    /// now and then a 2-worker step as slow as a 1-worker one). Never with `--wait event`.
    #[arg(long, default_value_t = true, num_args = 0..=1, default_missing_value = "true",
          action = clap::ArgAction::Set, value_name = "BOOL")]
    pub pin_workers: bool,
    /// Restart the estimator if it dies (it recovers from the run's measurement log).
    #[arg(long, default_value_t = true, num_args = 0..=1, default_missing_value = "true",
          action = clap::ArgAction::Set, value_name = "BOOL")]
    pub restart_estimator: bool,
}

/// `fimrh service` roles.
#[derive(Debug, Subcommand)]
pub enum Role {
    /// The world simulator.
    World(ServiceArgs),
    /// The estimator.
    Estimator(ServiceArgs),
    /// The planner coordinator.
    Coordinator {
        #[command(flatten)]
        args: ServiceArgs,
        /// Worker processes it deals jobs to.
        #[arg(long, default_value_t = 2)]
        workers: usize,
    },
    /// One planner worker.
    Worker {
        #[command(flatten)]
        args: ServiceArgs,
        /// This worker's index (0-based).
        #[arg(long)]
        index: usize,
        /// Threads inside this worker.
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Run this worker's main thread on this CPU only.
        #[arg(long)]
        cpu: Option<usize>,
    },
    /// The echo peer of `fimrh bench ipc`.
    #[command(hide = true)]
    Echo(crate::bench::EchoArgs),
}

/// Options of one service process.
#[derive(Debug, Args)]
pub struct ServiceArgs {
    #[command(flatten)]
    pub process: ProcessOptions,
    /// The run id shared by every process of the run.
    #[arg(long)]
    pub run_id: String,
}

fn context(p: &ProcessOptions, run_id: &str) -> Result<RunContext, CliError> {
    let config = load_config(p.run.config.as_deref(), p.run.seed, p.run.method.as_deref())?;
    if p.realization >= config.realizations {
        return Err(user(anyhow!(
            "--realization {} is out of range: the config has realizations = {}",
            p.realization,
            config.realizations
        )));
    }
    if !(p.timeout_s.is_finite() && p.timeout_s > 0.0) {
        return Err(user(anyhow!(
            "--timeout-s must be a positive number of seconds, got {}",
            p.timeout_s
        )));
    }
    if run_id.is_empty()
        || !run_id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        return Err(user(anyhow!(
            "--run-id must be letters, digits, '-' or '_', got `{run_id}`"
        )));
    }
    let pipeline_cpu = pipeline_cpu(&p.pipeline_cpu, p.wait)?;
    Ok(RunContext {
        run_id: run_id.to_string(),
        config,
        realization: p.realization,
        out: p.run.out.clone(),
        wait: p.wait,
        timeout: Duration::from_secs_f64(p.timeout_s),
        on_no_workers: p.on_no_workers,
        pipeline_cpu,
        pin_pool: p.pin_pool,
    })
}

/// Resolve `--pipeline-cpu`.
fn pipeline_cpu(choice: &str, wait: WaitMode) -> Result<Option<usize>, CliError> {
    match choice {
        "none" => Ok(None),
        "auto" => Ok(match wait {
            WaitMode::Event => fimrh_ipc::allowed_cpus().first().copied(),
            WaitMode::Spin => None,
        }),
        n => match n.parse::<usize>() {
            Ok(cpu) => allowed_cpu("--pipeline-cpu", cpu).map(Some),
            Err(_) => Err(user(anyhow!(
                "--pipeline-cpu must be a CPU number, `auto` or `none`, got `{n}`"
            ))),
        },
    }
}

/// `cpu` if this process may run on it; a user error naming `flag` otherwise.
fn allowed_cpu(flag: &str, cpu: usize) -> Result<usize, CliError> {
    let allowed = fimrh_ipc::allowed_cpus();
    if allowed.contains(&cpu) {
        Ok(cpu)
    } else {
        Err(user(anyhow!(
            "{flag} {cpu}: this process may run on CPUs {allowed:?} only"
        )))
    }
}

/// `fimrh service <role>`: run one process of the runtime.
pub fn service(role: Role) -> Result<(), CliError> {
    let fail = |e: fimrh_ipc::ServiceError| CliError::Failed(anyhow::Error::new(e));
    match role {
        Role::World(a) => {
            let ctx = context(&a.process, &a.run_id)?;
            let r = fimrh_world::run(&ctx).map_err(fail)?;
            if r.rejected_moves > 0 {
                eprintln!("world: rejected {} move message(s)", r.rejected_moves);
            }
        }
        Role::Estimator(a) => {
            let ctx = context(&a.process, &a.run_id)?;
            let r = fimrh_estimator::run(&ctx).map_err(fail)?;
            if r.rejected > 0 {
                eprintln!("estimator: rejected {} measurement(s)", r.rejected);
            }
            if r.restarted {
                eprintln!(
                    "estimator: recovered {} step(s) from the measurement log in {:.3} s",
                    r.replayed_steps, r.replay_seconds
                );
            }
        }
        Role::Coordinator { args, workers } => {
            at_most_workers("--workers", workers)?;
            let ctx = context(&args.process, &args.run_id)?;
            let r = fimrh_planner::run_coordinator(&ctx, workers).map_err(fail)?;
            if r.rejected > 0 {
                eprintln!("coordinator: rejected {} message(s)", r.rejected);
            }
            if r.worker_losses > 0 || r.searched_in_place > 0 {
                eprintln!(
                    "coordinator: lost a worker {} time(s), dealt {} job(s) again, searched {} \
                     subtree(s) itself",
                    r.worker_losses, r.reassigned, r.searched_in_place
                );
            }
            if r.slow_workers > 0 {
                eprintln!(
                    "coordinator: found a worker not answering {} time(s), dealt {} of its \
                     job(s) again",
                    r.slow_workers, r.redealt
                );
            }
            let (wait, step) = r.longest_estimate_wait;
            if wait > 1.0 {
                eprintln!("coordinator: waited {wait:.2} s for the estimate of step {step}");
            }
        }
        Role::Echo(a) => crate::bench::echo(a)?,
        Role::Worker {
            args,
            index,
            threads,
            cpu,
        } => {
            if threads == 0 {
                return Err(user(anyhow!("--threads must be at least 1")));
            }
            if index >= MAX_WORKERS {
                return Err(user(anyhow!(
                    "--index must be below {MAX_WORKERS} (the most workers a run can have), \
                     got {index}"
                )));
            }
            if let Some(c) = cpu {
                allowed_cpu("--cpu", c)?;
            }
            let ctx = context(&args.process, &args.run_id)?;
            fimrh_planner::run_worker(&ctx, index, threads, cpu).map_err(fail)?;
        }
    }
    Ok(())
}

/// `flag` (a number of workers) is at most [`MAX_WORKERS`], which the services are sized for.
fn at_most_workers(flag: &str, workers: usize) -> Result<(), CliError> {
    if workers > MAX_WORKERS {
        return Err(user(anyhow!(
            "{flag} must be at most {MAX_WORKERS} (the services of a run are sized for that \
             many workers), got {workers}"
        )));
    }
    Ok(())
}

/// `fimrh run`: start every process, wait, stop them, write the run's files.
pub fn run(a: RunArgs) -> Result<(), CliError> {
    let run_id = a.run_id.clone().unwrap_or_else(|| {
        format!(
            "{}-{}",
            std::process::id(),
            Instant::now().elapsed().as_nanos() ^ nanos_now()
        )
    });
    if a.worker_threads == 0 {
        return Err(user(anyhow!("--worker-threads must be at least 1")));
    }
    at_most_workers("--workers", a.workers)?;
    let ctx = context(&a.process, &run_id)?;
    let out = &a.process.run.out;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let config_path = out.join("config.toml");
    let text = toml::to_string(&ctx.config).context("cannot encode the config")?;
    write_file(out, "config.toml", &text)?;

    let exe = std::env::current_exe().context("cannot find the fimrh binary")?;
    let common = |role: &str| -> Vec<String> {
        let mut v = vec![
            "service".to_string(),
            role.to_string(),
            config_path.display().to_string(),
            "--run-id".into(),
            run_id.clone(),
            "--out".into(),
            out.display().to_string(),
            "--realization".into(),
            ctx.realization.to_string(),
            "--wait".into(),
            ctx.wait.name().into(),
            "--timeout-s".into(),
            ctx.timeout.as_secs_f64().to_string(),
            "--on-no-workers".into(),
            ctx.on_no_workers.name().into(),
            "--pipeline-cpu".into(),
            ctx.pipeline_cpu.map_or("none".into(), |c| c.to_string()),
            "--pin-pool".into(),
            ctx.pin_pool.to_string(),
        ];
        v.shrink_to_fit();
        v
    };
    let mut plan: Vec<(String, Vec<String>, Restart)> = vec![
        ("world".into(), common("world"), Restart::Never),
        (
            "estimator".into(),
            common("estimator"),
            Restart::when(a.restart_estimator),
        ),
    ];
    let mut coord = common("coordinator");
    coord.extend(["--workers".into(), a.workers.to_string()]);
    plan.push(("coordinator".into(), coord, Restart::Never));
    let cpus = fimrh_ipc::allowed_cpus();
    for k in 0..a.workers {
        let mut w = common("worker");
        w.extend([
            "--index".into(),
            k.to_string(),
            "--threads".into(),
            a.worker_threads.to_string(),
        ]);
        if a.pin_workers && ctx.wait == WaitMode::Spin && !cpus.is_empty() {
            w.extend(["--cpu".into(), cpus[k % cpus.len()].to_string()]);
        }
        plan.push((format!("worker-{k}"), w, Restart::when(a.restart_workers)));
    }
    // A measurement log left by an earlier run with this id must not be replayed.
    match std::fs::remove_file(out.join(fimrh_ipc::measurement_log::LOG_FILE)) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            return Err(CliError::Failed(anyhow!(
                "cannot remove the old measurement log in {}: {e}",
                out.display()
            )))
        }
        _ => {}
    }
    // Dead-node cleanup at start: what a killed earlier run left in shared memory goes now
    // (iceoryx2 removes it when a node is created; the sweep after makes sure).
    let dead = fimrh_ipc::dead_nodes();
    // The launcher's own node: it makes Ctrl-C (SIGINT/SIGTERM) observable here.
    let node = open_node(node::LAUNCHER).map_err(|e| CliError::Failed(e.into()))?;
    cleanup_dead_nodes(&node);
    let left = fimrh_ipc::dead_nodes();
    if dead > left {
        eprintln!(
            "removed the resources of {} dead node(s) left by an earlier run",
            dead - left
        );
    }
    if left > 0 {
        eprintln!(
            "{left} dead node(s) of earlier runs could not be removed (iceoryx2 cannot clean a \
             node whose process was killed while it was being created or torn down); they do \
             not affect this run"
        );
    }
    let mut sup = Supervisor::new(out, exe)?;
    for (role, args, restart) in plan {
        if let Err(e) = sup.spawn(role.clone(), args, restart) {
            sup.stop_all();
            return Err(CliError::Failed(anyhow!(
                "cannot start the {role} process: {e}"
            )));
        }
    }
    let failure = sup.supervise(&node);
    if let Some(msg) = failure {
        sup.stop_all();
        let states: Vec<String> = sup
            .procs
            .iter()
            .map(|p| {
                format!(
                    "{} {}",
                    p.role,
                    p.status.map_or("still running".into(), |s| s.to_string())
                )
            })
            .collect();
        sup.finish();
        return Err(CliError::Failed(anyhow!(
            "{msg}; processes: {}",
            states.join(", ")
        )));
    }
    sup.finish();
    let wall = sup.started.elapsed().as_secs_f64();
    let result = collect(&ctx.config, out).context("cannot read the run's files")?;
    write_file(
        out,
        "summary.json",
        &summary_json(&ctx.config, ctx.realization, &result)?,
    )?;
    eprintln!(
        "{}: {} steps with {} worker(s) in {wall:.2} s; wrote {}",
        ctx.config.planner.method,
        ctx.config.steps,
        a.workers,
        out.display()
    );
    Ok(())
}

fn nanos_now() -> u128 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos())
}

fn read(dir: &Path, name: &str) -> Result<Vec<Vec<String>>> {
    let path = dir.join(name);
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    Ok(text
        .lines()
        .skip(1)
        .filter(|l| !l.is_empty())
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect())
}

fn num<T: std::str::FromStr>(row: &[String], i: usize) -> Result<T> {
    row.get(i)
        .and_then(|v| v.parse().ok())
        .ok_or_else(|| anyhow!("bad field {i} in row {row:?}"))
}

/// Rebuild the run's result from the files its processes wrote.
fn collect(config: &Config, out: &Path) -> Result<SimResult> {
    let truth: Vec<Sensor> = read(out, "truth.csv")?
        .iter()
        .map(|r| {
            Ok(Sensor {
                params: NodeParams {
                    gamma: num(r, 1)?,
                    k: num(r, 2)?,
                    position: Vector3::new(num(r, 3)?, num(r, 4)?, num(r, 5)?),
                },
                noise_var: num(r, 6)?,
            })
        })
        .collect::<Result<_>>()?;
    let trajectory: Vec<TrajectoryPoint> = read(out, "trajectory.csv")?
        .iter()
        .map(|r| {
            Ok(TrajectoryPoint {
                step: num(r, 0)?,
                agent: num(r, 1)?,
                position: Vector3::new(num(r, 2)?, num(r, 3)?, num(r, 4)?),
            })
        })
        .collect::<Result<_>>()?;
    let mut estimates: Vec<Vec<NodeParams>> = vec![Vec::new(); config.steps];
    for r in read(out, "estimates.csv")? {
        let step: usize = num(&r, 0)?;
        let e = NodeParams {
            gamma: num(&r, 2)?,
            k: num(&r, 3)?,
            position: Vector3::new(num(&r, 4)?, num(&r, 5)?, num(&r, 6)?),
        };
        estimates
            .get_mut(step)
            .ok_or_else(|| anyhow!("estimates.csv has step {step} beyond the run"))?
            .push(e);
    }
    let est_log = read(out, "estimator.csv")?;
    let costs = est_log
        .iter()
        .map(|r| num(r, 1))
        .collect::<Result<Vec<f64>>>()?;
    let estimate_seconds = est_log
        .iter()
        .map(|r| num(r, 2))
        .collect::<Result<Vec<f64>>>()?;
    let mut plan_seconds = vec![0.0; config.steps.saturating_sub(1)];
    let mut search = SearchStats::default();
    for r in read(out, "planner.csv")? {
        let step: usize = num(&r, 0)?;
        if let Some(s) = plan_seconds.get_mut(step) {
            *s += num::<f64>(&r, 2)?;
        }
        search.merge(&SearchStats {
            leaves: num(&r, 4)?,
            leaves_skipped: num(&r, 5)?,
            subtrees_pruned: num(&r, 6)?,
        });
    }
    let mut estimator = Estimator::new(
        sim::estimator_settings(config),
        truth.iter().map(|s| s.noise_var).collect(),
        config.estimator.prior,
    );
    let zeros = vec![0.0; truth.len()];
    for p in &trajectory {
        estimator.add(p.position, &zeros);
    }
    let truth_params: Vec<NodeParams> = truth.iter().map(|s| s.params).collect();
    let last = estimates.last().cloned().unwrap_or_default();
    Ok(SimResult {
        method: config.planner.method,
        trace_crlb_at_estimate: fisher::a_optimal(&estimator.information_at(&last)),
        trace_crlb_at_truth: fisher::a_optimal(&estimator.information_at(&truth_params)),
        truth,
        trajectory,
        estimates,
        costs,
        plan_seconds,
        estimate_seconds,
        search,
    })
}
