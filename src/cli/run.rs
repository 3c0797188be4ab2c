//! `fimrh run`: the multi-process runtime (the launcher is the fimrh-launch crate).

use super::args::{at_most_workers, thread_count, warn_effort, ProcessOptions};
use super::error::CliError;
use clap::Args;
use fimrh_core::config::RoleHost;

/// `fimrh run` arguments: the process options, and what only the launcher uses. Each flag
/// overrides its key of the config's `[runtime]`.
#[derive(Debug, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub process: ProcessOptions,
    /// Planner worker processes (0: the coordinator plans in place) [default: runtime.workers,
    /// 2].
    #[arg(long)]
    pub workers: Option<usize>,
    /// Threads inside each worker [default: runtime.worker_threads, 1].
    #[arg(long)]
    pub worker_threads: Option<usize>,
    /// Run id (service names start with `fimrh/<run id>/`); a fresh one by default.
    #[arg(long)]
    pub run_id: Option<String>,
    /// Restart a planner worker that dies (its unanswered jobs are dealt to the others
    /// meanwhile) [default: runtime.restart_workers, true].
    #[arg(long, num_args = 0..=1, default_missing_value = "true",
          action = clap::ArgAction::Set, value_name = "BOOL")]
    pub restart_workers: Option<bool>,
    /// With `--wait spin`, run worker k on the k-th CPU this process may use (modulo their
    /// number): spinning receivers are always runnable, so the kernel counts them as load and
    /// could otherwise put two workers on one core. Never with `--wait event` [default:
    /// runtime.pin_workers, true].
    #[arg(long, num_args = 0..=1, default_missing_value = "true",
          action = clap::ArgAction::Set, value_name = "BOOL")]
    pub pin_workers: Option<bool>,
    /// Restart the estimator if it dies (it recovers from the run's measurement log)
    /// [default: runtime.restart_estimator, true].
    #[arg(long, num_args = 0..=1, default_missing_value = "true",
          action = clap::ArgAction::Set, value_name = "BOOL")]
    pub restart_estimator: Option<bool>,
    /// Most remote planner workers at once (`fimrh worker --join` on other hosts), in slots
    /// beside the local workers; needs the `remote` feature [default: pool.remote, 0].
    #[arg(long)]
    pub remote: Option<usize>,
    /// The endpoint remote workers join, `tcp/<ip address>:<port>` [default: pool.listen,
    /// tcp/127.0.0.1:7447].
    #[arg(long, value_name = "tcp/ADDR:PORT")]
    pub listen: Option<String>,
    /// Wait before the first step until every remote slot is taken [default: pool.wait, false].
    #[arg(long, num_args = 0..=1, default_missing_value = "true",
          action = clap::ArgAction::Set, value_name = "BOOL")]
    pub wait_remote: Option<bool>,
    /// A file whose first line is the secret remote workers must present [default:
    /// pool.secret_file; without it the run writes a fresh one to `pool-secret` in --out].
    #[arg(long)]
    pub secret_file: Option<std::path::PathBuf>,
    /// Who takes the world's role: `process` (started here) or `external` (start everything
    /// else and wait, up to --timeout-s, for a program whose iceoryx2 node is `fimrh-world`;
    /// docs/protocol.md) [default: runtime.world, process].
    #[arg(long, value_name = "process|external")]
    pub world: Option<RoleHost>,
    /// Who takes the planner's role (the coordinator and its workers): `process` or
    /// `external` (wait for a program whose node is `fimrh-coordinator`) [default:
    /// runtime.planner, process].
    #[arg(long, value_name = "process|external")]
    pub planner: Option<RoleHost>,
}

impl RunArgs {
    /// Start every process, wait, stop them, write the run's files.
    pub fn execute(self) -> Result<(), CliError> {
        let run_id = self.run_id.clone().unwrap_or_else(fresh_run_id);
        if let Some(t) = self.worker_threads {
            thread_count("--worker-threads", t)?;
        }
        if let Some(w) = self.workers {
            at_most_workers("--workers", w)?;
        }
        let mut ctx = self.process.context(&run_id)?;
        let r = &mut ctx.config.runtime;
        r.workers = self.workers.unwrap_or(r.workers);
        r.worker_threads = self.worker_threads.unwrap_or(r.worker_threads);
        r.restart_workers = self.restart_workers.unwrap_or(r.restart_workers);
        r.restart_estimator = self.restart_estimator.unwrap_or(r.restart_estimator);
        r.pin_workers = self.pin_workers.unwrap_or(r.pin_workers);
        let p = &mut ctx.config.pool;
        p.remote = self.remote.unwrap_or(p.remote);
        p.listen = self.listen.clone().unwrap_or(p.listen.clone());
        p.wait = self.wait_remote.unwrap_or(p.wait);
        if let Some(f) = &self.secret_file {
            // The processes of the run read it from wherever they run.
            p.secret_file = Some(std::path::absolute(f).unwrap_or(f.clone()));
        }
        r.world = self.world.unwrap_or(r.world);
        r.planner = self.planner.unwrap_or(r.planner);
        ctx.config.validate()?;
        super::worker::check_pool(&ctx)?;
        warn_effort(&ctx.config, ctx.config.planner.method, 1.0);
        let done = fimrh_launch::launch(&ctx)?;
        let s = &done.summary;
        let workers = match ctx.config.runtime.planner {
            RoleHost::Process if ctx.config.pool.remote > 0 => format!(
                "{} local worker(s) and up to {} remote one(s)",
                ctx.config.runtime.workers, ctx.config.pool.remote
            ),
            RoleHost::Process => format!("{} worker(s)", ctx.config.runtime.workers),
            RoleHost::External => "an external planner".to_string(),
        };
        fimrh_run::say!(
            "{}: {} steps with {workers} in {:.2} s; wrote {}",
            s.method,
            ctx.config.steps,
            done.wall,
            ctx.out.display()
        );
        super::sim::warn_if_capped(
            done.summary.fits_capped,
            &ctx.config,
            "estimator.csv's `capped`, summary.json's `fits_capped`",
        );
        if let Some(note) = &s.note {
            fimrh_run::say!(
                "final tr(F⁻¹) at the estimate {:.4}; {note}",
                s.trace_crlb_at_estimate
            );
        }
        Ok(())
    }
}

/// A run id no other run on this host has: this process's id and the clock.
fn fresh_run_id() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    format!("{}-{nanos}", std::process::id())
}
