//! `fimrh run` (the launcher) and `fimrh service <role>` (one process of the runtime).
//!
//! The launcher starts the world, the estimator, the planner coordinator and N planner workers
//! as copies of this binary, watches them, stops them all when one fails or on Ctrl-C, and
//! writes the same files as `fimrh sim`.

use crate::cli::{load_config, user, CliError, RunOptions};
use crate::output::{summary_json, write_file};
use anyhow::{anyhow, Context, Result};
use clap::{Args, Subcommand};
use fimrh_core::config::Config;
use fimrh_core::estimate::Estimator;
use fimrh_core::fisher;
use fimrh_core::model::{NodeParams, Sensor};
use fimrh_core::nalgebra::Vector3;
use fimrh_core::plan::SearchStats;
use fimrh_core::sim::{self, SimResult, TrajectoryPoint};
use fimrh_ipc::{node, open_node, RunContext, WaitMode};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use std::path::Path;
use std::process::{Child, Command, ExitStatus};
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
    Ok(RunContext {
        run_id: run_id.to_string(),
        config,
        realization: p.realization,
        out: p.run.out.clone(),
        wait: p.wait,
        timeout: Duration::from_secs_f64(p.timeout_s),
    })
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
        }
        Role::Coordinator { args, workers } => {
            let ctx = context(&args.process, &args.run_id)?;
            let r = fimrh_planner::run_coordinator(&ctx, workers).map_err(fail)?;
            if r.rejected > 0 {
                eprintln!("coordinator: rejected {} message(s)", r.rejected);
            }
        }
        Role::Echo(a) => crate::bench::echo(a)?,
        Role::Worker {
            args,
            index,
            threads,
        } => {
            if threads == 0 {
                return Err(user(anyhow!("--threads must be at least 1")));
            }
            let ctx = context(&args.process, &args.run_id)?;
            fimrh_planner::run_worker(&ctx, index, threads).map_err(fail)?;
        }
    }
    Ok(())
}

/// One child process of the launcher.
struct Proc {
    role: String,
    child: Child,
    status: Option<ExitStatus>,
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
            match ctx.wait {
                WaitMode::Spin => "spin".into(),
                WaitMode::Event => "event".into(),
            },
            "--timeout-s".into(),
            ctx.timeout.as_secs_f64().to_string(),
        ];
        v.shrink_to_fit();
        v
    };
    let mut plan: Vec<(String, Vec<String>)> = vec![
        ("world".into(), common("world")),
        ("estimator".into(), common("estimator")),
    ];
    let mut coord = common("coordinator");
    coord.extend(["--workers".into(), a.workers.to_string()]);
    plan.push(("coordinator".into(), coord));
    for k in 0..a.workers {
        let mut w = common("worker");
        w.extend([
            "--index".into(),
            k.to_string(),
            "--threads".into(),
            a.worker_threads.to_string(),
        ]);
        plan.push((format!("worker-{k}"), w));
    }
    // The launcher's own node: it makes Ctrl-C (SIGINT/SIGTERM) observable here.
    let node = open_node(node::LAUNCHER).map_err(|e| CliError::Failed(e.into()))?;
    let t0 = Instant::now();
    let mut procs: Vec<Proc> = Vec::new();
    for (role, args) in plan {
        match Command::new(&exe).args(&args).spawn() {
            Ok(child) => procs.push(Proc {
                role,
                child,
                status: None,
            }),
            Err(e) => {
                stop_all(&mut procs);
                return Err(CliError::Failed(anyhow!(
                    "cannot start the {role} process: {e}"
                )));
            }
        }
    }
    let failure = supervise(&node, &mut procs);
    if let Some(msg) = failure {
        stop_all(&mut procs);
        let states: Vec<String> = procs
            .iter()
            .map(|p| {
                format!(
                    "{} {}",
                    p.role,
                    p.status.map_or("still running".into(), |s| s.to_string())
                )
            })
            .collect();
        return Err(CliError::Failed(anyhow!(
            "{msg}; processes: {}",
            states.join(", ")
        )));
    }
    let wall = t0.elapsed().as_secs_f64();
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

/// Wait until every process has exited; `Some(reason)` as soon as one fails or a termination
/// signal arrives.
fn supervise(node: &fimrh_ipc::Node, procs: &mut [Proc]) -> Option<String> {
    loop {
        for p in procs.iter_mut().filter(|p| p.status.is_none()) {
            match p.child.try_wait() {
                Ok(Some(s)) => {
                    p.status = Some(s);
                    if !s.success() {
                        return Some(format!("the {} process failed ({s})", p.role));
                    }
                }
                Ok(None) => {}
                Err(e) => return Some(format!("cannot watch the {} process: {e}", p.role)),
            }
        }
        if procs.iter().all(|p| p.status.is_some()) {
            return None;
        }
        if node.wait(Duration::from_millis(10)).is_err() {
            return Some("stopped by a termination signal".into());
        }
    }
}

/// SIGTERM every running process, give them a moment, then SIGKILL what is left.
fn stop_all(procs: &mut [Proc]) {
    for p in procs.iter().filter(|p| p.status.is_none()) {
        if let Ok(pid) = i32::try_from(p.child.id()) {
            let _ = kill(Pid::from_raw(pid), Signal::SIGTERM);
        }
    }
    let deadline = Instant::now() + Duration::from_secs(5);
    while Instant::now() < deadline && procs.iter().any(|p| p.status.is_none()) {
        for p in procs.iter_mut().filter(|p| p.status.is_none()) {
            if let Ok(Some(s)) = p.child.try_wait() {
                p.status = Some(s);
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    for p in procs.iter_mut().filter(|p| p.status.is_none()) {
        let _ = p.child.kill();
        p.status = p.child.wait().ok();
    }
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
