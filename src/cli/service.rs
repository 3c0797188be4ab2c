//! `fimrh service <role>`: one process of the runtime.

use super::args::{allowed_cpu, at_most_workers, thread_count, ProcessOptions};
use super::error::{user, CliError};
use clap::{Args, Subcommand};
use fimrh_core::config::MAX_WORKERS;
use fimrh_ipc::WaitMode;
use fimrh_run::say;

/// `fimrh service` roles.
#[derive(Debug, Subcommand)]
pub enum ServiceCommand {
    /// The world simulator.
    World(ServiceArgs),
    /// The estimator.
    Estimator(ServiceArgs),
    /// The planner coordinator.
    Coordinator {
        #[command(flatten)]
        args: ServiceArgs,
        /// Worker processes it deals jobs to [default: runtime.workers, 2].
        #[arg(long)]
        workers: Option<usize>,
    },
    /// One planner worker.
    Worker {
        #[command(flatten)]
        args: ServiceArgs,
        /// This worker's index (0-based).
        #[arg(long)]
        index: usize,
        /// Threads inside this worker [default: runtime.worker_threads, 1].
        #[arg(long)]
        threads: Option<usize>,
        /// Run this worker's main thread on this CPU only.
        #[arg(long)]
        cpu: Option<usize>,
    },
    /// The gateway of the remote planner workers (`[pool]`; started by `run` when
    /// `pool.remote` > 0).
    Gateway(ServiceArgs),
    /// The echo peer of `fimrh bench ipc`.
    #[command(hide = true)]
    Echo {
        /// Run id of the benchmark.
        #[arg(long)]
        run_id: String,
        /// `measurement` or `estimate`.
        #[arg(long)]
        payload: fimrh_bench::ipc::Payload,
        /// `spin` or `event`.
        #[arg(long)]
        wait: WaitMode,
        /// Messages to echo before exiting.
        #[arg(long)]
        count: usize,
    },
}

/// Options of one service process.
#[derive(Debug, Args)]
pub struct ServiceArgs {
    #[command(flatten)]
    pub process: ProcessOptions,
    /// The run id shared by every process of the run.
    #[arg(long)]
    pub run_id: String,
    /// The pid of the launcher that started this process: the process leaves when it ends.
    #[arg(long, hide = true)]
    pub launcher: Option<u32>,
}

impl ServiceCommand {
    /// The process's name in messages: its role, and a worker's index.
    pub fn name(&self) -> String {
        match self {
            ServiceCommand::World(_) => "world".into(),
            ServiceCommand::Estimator(_) => "estimator".into(),
            ServiceCommand::Coordinator { .. } => "coordinator".into(),
            ServiceCommand::Worker { index, .. } => format!("worker-{index}"),
            ServiceCommand::Gateway(_) => "gateway".into(),
            ServiceCommand::Echo { .. } => "echo".into(),
        }
    }

    /// The launcher this process was started by, if any.
    fn launcher(&self) -> Option<u32> {
        match self {
            ServiceCommand::World(a)
            | ServiceCommand::Estimator(a)
            | ServiceCommand::Gateway(a) => a.launcher,
            ServiceCommand::Coordinator { args, .. } | ServiceCommand::Worker { args, .. } => {
                args.launcher
            }
            ServiceCommand::Echo { .. } => None,
        }
    }

    /// Run this process of the runtime.
    pub fn execute(self) -> Result<(), CliError> {
        if let Some(pid) = self.launcher() {
            fimrh_run::follow_launcher(pid)?;
        }
        match self {
            ServiceCommand::World(a) => {
                let ctx = a.process.context(&a.run_id)?;
                let r = fimrh_world::run(&ctx)?;
                if r.rejected_moves > 0 {
                    say!("rejected {} move message(s)", r.rejected_moves);
                }
            }
            ServiceCommand::Estimator(a) => {
                let ctx = a.process.context(&a.run_id)?;
                let r = fimrh_estimator::run(&ctx)?;
                if r.rejected > 0 {
                    say!("rejected {} measurement(s)", r.rejected);
                }
                if r.restarted {
                    say!(
                        "recovered {} step(s) from the measurement log in {:.3} s",
                        r.replayed_steps,
                        r.replay_seconds
                    );
                }
            }
            ServiceCommand::Coordinator { args, workers } => {
                if let Some(w) = workers {
                    at_most_workers("--workers", w)?;
                }
                let mut ctx = args.process.context(&args.run_id)?;
                if let Some(w) = workers {
                    ctx.config.runtime.workers = w;
                }
                let r = fimrh_planner::run_coordinator(&ctx)?;
                if r.rejected > 0 {
                    say!("rejected {} message(s)", r.rejected);
                }
                if r.worker_losses > 0 || r.searched_in_place > 0 {
                    say!(
                        "lost a worker {} time(s), dealt {} job(s) again, searched {} \
                         subtree(s) itself",
                        r.worker_losses,
                        r.reassigned,
                        r.searched_in_place
                    );
                }
                if r.slow_workers > 0 {
                    say!(
                        "found a worker not answering {} time(s), dealt {} of its job(s) again",
                        r.slow_workers,
                        r.redealt
                    );
                }
                let (wait, step) = r.longest_estimate_wait;
                if wait > 1.0 {
                    say!("waited {wait:.2} s for the estimate of step {step}");
                }
            }
            ServiceCommand::Worker {
                args,
                index,
                threads,
                cpu,
            } => {
                if let Some(t) = threads {
                    thread_count("--threads", t)?;
                }
                if index >= MAX_WORKERS {
                    return Err(user(format!(
                        "--index must be below {MAX_WORKERS} (the most workers a run can have), \
                         got {index}"
                    )));
                }
                if let Some(c) = cpu {
                    allowed_cpu("--cpu", c)?;
                }
                let mut ctx = args.process.context(&args.run_id)?;
                if let Some(t) = threads {
                    ctx.config.runtime.worker_threads = t;
                }
                fimrh_planner::run_worker(&ctx, index, cpu)?;
            }
            ServiceCommand::Gateway(a) => super::worker::gateway(&a.process.context(&a.run_id)?)?,
            ServiceCommand::Echo {
                run_id,
                payload,
                wait,
                count,
            } => fimrh_bench::ipc::echo(&run_id, payload, wait, count)?,
        }
        Ok(())
    }
}
