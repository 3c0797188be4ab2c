//! What every service of a run shares: the run's identity, config and waiting policy.

use crate::{IpcError, ServiceNames, WaitMode};
use fimrh_core::config::Config;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The context a service runs in.
#[derive(Debug, Clone)]
pub struct RunContext {
    /// The run id (service names start with `fimrh/<run id>/`).
    pub run_id: String,
    /// The validated run configuration (overrides applied).
    pub config: Config,
    /// Which realization of the seed.
    pub realization: usize,
    /// The run directory.
    pub out: PathBuf,
    /// How receivers wait.
    pub wait: WaitMode,
    /// Longest silence from a peer before a service gives up.
    pub timeout: Duration,
    /// What the planner coordinator does when no worker is alive in the middle of a search.
    pub on_no_workers: NoWorkers,
    /// The CPU the main threads of the world, the estimator and the coordinator run on (the
    /// closed loop's critical path), if any; see [`pin_main_thread`].
    pub pipeline_cpu: Option<usize>,
    /// Run thread k of the global thread pool on the k-th allowed CPU ([`RunContext::start_pool`]).
    pub pin_pool: bool,
}

/// What the planner coordinator does when no worker is alive in the middle of a search.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NoWorkers {
    /// Search the remaining subtrees itself (the result is the same).
    #[default]
    Search,
    /// Stop the run with a message naming the step.
    Stop,
}

impl NoWorkers {
    /// The name on the command line (`search`, `stop`).
    pub fn name(self) -> &'static str {
        match self {
            NoWorkers::Search => "search",
            NoWorkers::Stop => "stop",
        }
    }
}

impl std::str::FromStr for NoWorkers {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [NoWorkers::Search, NoWorkers::Stop]
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| format!("unknown policy `{s}`, expected `search` or `stop`"))
    }
}

impl RunContext {
    /// The run's service names.
    pub fn names(&self) -> ServiceNames {
        ServiceNames::new(&self.run_id)
    }

    /// Start the global thread pool of a service that computes with it (the estimator's fits,
    /// the coordinator's searches in place), before [`RunContext::pin_pipeline`]. With
    /// [`RunContext::pin_pool`], thread k runs on the k-th CPU this process may use. A pool
    /// started already (by a program that embeds the service) is kept as it is.
    pub fn start_pool(&self) {
        let _ = pool_builder(self.pin_pool).build_global();
    }

    /// Pin the calling thread to [`RunContext::pipeline_cpu`], if one is set (call it from the
    /// main thread of a pipeline service, after any thread pool of its own is started).
    ///
    /// The global rayon pool (the estimator's fits, the planner's searches) is started first
    /// ([`RunContext::start_pool`], if the service has not), so that its threads keep every CPU:
    /// started later by the pinned thread, they would inherit its pin and share its one CPU
    /// (the estimator's step took 3.6 ms instead of 2.4).
    pub fn pin_pipeline(&self) -> Result<(), ServiceError> {
        match self.pipeline_cpu {
            Some(cpu) => {
                self.start_pool();
                pin_main_thread(cpu)
            }
            None => Ok(()),
        }
    }
}

/// The CPUs this process may run on.
pub fn allowed_cpus() -> Vec<usize> {
    use nix::sched::{sched_getaffinity, CpuSet};
    use nix::unistd::Pid;
    match sched_getaffinity(Pid::from_raw(0)) {
        Ok(set) => (0..CpuSet::count())
            .filter(|&c| set.is_set(c).unwrap_or(false))
            .collect(),
        Err(_) => Vec::new(),
    }
}

/// A thread pool builder: with `pin`, thread k runs on the k-th CPU this process may use (a
/// thread that cannot be pinned runs unpinned). The number of threads is rayon's default.
fn pool_builder(pin: bool) -> rayon::ThreadPoolBuilder {
    let builder = rayon::ThreadPoolBuilder::new();
    let cpus = allowed_cpus();
    if !pin || cpus.is_empty() {
        return builder;
    }
    builder.start_handler(move |k| {
        let _ = pin_main_thread(cpus[k % cpus.len()]);
    })
}

/// Run the calling thread on CPU `cpu` only. Threads it starts afterwards inherit that; threads
/// started before keep theirs.
///
/// The world, the estimator and the coordinator take turns: each waits while another computes.
/// With all three on one CPU, each hand-off is a switch on that CPU instead of waking an idle
/// one, which on a virtual machine costs tens of microseconds (`fimrh bench runtime`).
pub fn pin_main_thread(cpu: usize) -> Result<(), ServiceError> {
    use nix::sched::{sched_setaffinity, CpuSet};
    use nix::unistd::Pid;
    let mut set = CpuSet::new();
    set.set(cpu)
        .and_then(|()| sched_setaffinity(Pid::from_raw(0), &set))
        .map_err(|e| ServiceError::Protocol(format!("cannot run on CPU {cpu}: {e}")))
}

/// Failures of a service.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ServiceError {
    /// IPC failed (including a termination signal).
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// Writing an output file failed.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A peer broke the protocol.
    #[error("{0}")]
    Protocol(String),
    /// The planner rejected its problem.
    #[error(transparent)]
    Plan(#[from] fimrh_core::plan::PlanError),
}

/// An optional number as a CSV field (empty if none).
pub fn csv_opt(v: Option<f64>) -> String {
    v.map_or_else(String::new, |v| v.to_string())
}

/// Write `contents` to `dir/name`, creating `dir`.
pub fn write_out(dir: &Path, name: &str, contents: &str) -> Result<(), ServiceError> {
    let path = dir.join(name);
    std::fs::create_dir_all(dir)
        .and_then(|_| std::fs::write(&path, contents))
        .map_err(|source| ServiceError::Io { path, source })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pinning a pipeline thread leaves the global thread pool on every CPU the process may use,
    /// even when the pool is first used after the pin.
    #[test]
    fn pinning_the_pipeline_leaves_the_thread_pool_on_every_cpu() {
        let all = allowed_cpus();
        let ctx = RunContext {
            run_id: "pin-test".into(),
            config: Config::paper(),
            realization: 0,
            out: PathBuf::from("unused"),
            wait: WaitMode::Event,
            timeout: Duration::from_secs(1),
            on_no_workers: NoWorkers::Search,
            pipeline_cpu: all.first().copied(),
            pin_pool: false,
        };
        let pinned = std::thread::spawn(move || {
            ctx.pin_pipeline().expect("pin");
            let mine = allowed_cpus();
            let pool: Vec<Vec<usize>> = rayon::broadcast(|_| allowed_cpus());
            (mine, pool)
        })
        .join()
        .expect("the pinned thread");
        assert_eq!(pinned.0, all[..1], "the pinned thread");
        assert!(!pinned.1.is_empty());
        for cpus in pinned.1 {
            assert_eq!(cpus, all, "a thread of the pool");
        }
    }

    /// A pinned pool runs thread k on the k-th allowed CPU only; an unpinned one leaves every
    /// thread on every CPU.
    #[test]
    fn a_pinned_pool_runs_one_thread_per_cpu() {
        let all = allowed_cpus();
        let pool = pool_builder(true)
            .num_threads(2 * all.len())
            .build()
            .expect("pool");
        let cpus = pool.broadcast(|c| (c.index(), allowed_cpus()));
        assert_eq!(cpus.len(), 2 * all.len());
        for (k, cpus) in cpus {
            assert_eq!(cpus, [all[k % all.len()]], "thread {k}");
        }
        let pool = pool_builder(false).num_threads(2).build().expect("pool");
        for cpus in pool.broadcast(|_| allowed_cpus()) {
            assert_eq!(cpus, all);
        }
    }
}
