//! What every service of a run shares: the run's identity, its config (with the runtime
//! settings), and how its processes fail.

use crate::affinity::{allowed_cpus, pin_main_thread, pool_builder};
use crate::dir::DirError;
use fimrh_core::config::{Config, NoWorkers};
use fimrh_ipc::{IpcError, ServiceNames, WaitMode};
use std::path::PathBuf;
use std::time::Duration;

/// The context a service runs in: the same for every process of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunContext {
    /// The run id (service names start with `fimrh/<run id>/`).
    pub run_id: String,
    /// The validated config, overrides applied; `config.runtime` says how the processes run.
    pub config: Config,
    /// Which realization of the seed.
    pub realization: usize,
    /// The run folder.
    pub out: PathBuf,
}

impl RunContext {
    /// The run's service names.
    pub fn names(&self) -> ServiceNames {
        ServiceNames::new(&self.run_id)
    }

    /// How receivers wait: `spin` or `event`. `fimrh run` resolves `auto` before it starts the
    /// processes (the run folder's config.toml holds its choice); a process started by hand
    /// with `auto` waits as with `event`.
    pub fn wait(&self) -> WaitMode {
        self.config.runtime.wait.concrete()
    }

    /// Longest silence from a peer before a service gives up.
    pub fn timeout(&self) -> Duration {
        self.config.runtime.timeout()
    }

    /// What the coordinator does when no worker is alive in the middle of a search.
    pub fn on_no_workers(&self) -> NoWorkers {
        self.config.runtime.on_no_workers
    }

    /// The CPU the main threads of the world, the estimator and the coordinator run on (the
    /// closed loop's critical path), if any.
    pub fn pipeline_cpu(&self) -> Option<usize> {
        let r = &self.config.runtime;
        r.pipeline_cpu.resolve(r.wait, &allowed_cpus())
    }

    /// Start the global thread pool of a service that computes with it (the estimator's fits,
    /// the coordinator's searches in place), before [`RunContext::pin_pipeline`]. With
    /// `runtime.pin_pool`, thread k runs on the k-th CPU this process may use. A pool started
    /// already (by a program that embeds the service) is kept as it is.
    pub fn start_pool(&self) {
        let _ = pool_builder(self.config.runtime.pin_pool).build_global();
    }

    /// Pin the calling thread to the pipeline CPU, if one is set (call it from the main thread
    /// of a pipeline service).
    ///
    /// The global rayon pool is started first ([`RunContext::start_pool`], if the service has
    /// not), so that its threads keep every CPU: started later by the pinned thread, they would
    /// inherit its pin and share its one CPU.
    pub fn pin_pipeline(&self) -> Result<(), ServiceError> {
        match self.pipeline_cpu() {
            Some(cpu) => {
                self.start_pool();
                pin_main_thread(cpu)
            }
            None => Ok(()),
        }
    }
}

/// Failures of a service.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ServiceError {
    /// IPC failed (including a termination signal).
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// A file of the run folder could not be written or read.
    #[error(transparent)]
    Dir(#[from] DirError),
    /// A peer broke the protocol (a message out of order, one that never came, a refused move).
    #[error("{0}")]
    Protocol(String),
    /// A thread of the service panicked; the text names the thread.
    #[error("{0} panicked")]
    Panicked(&'static str),
    /// A message could not be sent to a remote worker.
    #[error("cannot send to remote worker: {cause}")]
    RemoteSend {
        /// The transport's error.
        cause: fimrh_ipc::Cause,
    },
    /// No planner worker is left to search, and the run's policy (`--on-no-workers stop`) is
    /// to stop rather than search the rest in the coordinator.
    #[error(
        "no planner worker is alive and answering (of {workers}) with {pending} of {jobs} \
         subtrees of step {step} unsearched, and --on-no-workers is stop"
    )]
    NoWorkers {
        /// Worker slots of the pool.
        workers: usize,
        /// Subtrees still unsearched.
        pending: usize,
        /// Subtrees of the step.
        jobs: usize,
        /// The planning step.
        step: usize,
    },
    /// The planner rejected its problem.
    #[error(transparent)]
    Plan(#[from] fimrh_core::plan::PlanError),
    /// A thread could not be pinned to its CPU.
    #[error("cannot run on CPU {cpu}: {cause}")]
    Affinity {
        /// The CPU.
        cpu: usize,
        /// Why.
        cause: nix::Error,
    },
    /// A thread pool could not be started.
    #[error("cannot start a thread pool: {0}")]
    ThreadPool(String),
    /// The launcher that started this process is gone.
    #[error("the launcher (pid {pid}) that started this process has ended; leaving")]
    LauncherGone {
        /// The launcher's pid.
        pid: u32,
    },
    /// A file the process writes once, at the end of its work, could not be written (a full
    /// disk, a folder made read-only). A restart would redo the work and fail the same way, so
    /// the process exits with [`EXIT_FINAL_WRITE`], which the launcher reads as "do not
    /// restart" ([`ServiceError::exit_code`]).
    #[error("cannot write its final files: {0}")]
    FinalWrite(DirError),
}

/// The exit code of a service process that could not write its final files
/// ([`ServiceError::FinalWrite`]): the launcher never restarts a process that exits with it, and
/// ends the run at once. (1 is any other failure, 2 the user's input.)
pub const EXIT_FINAL_WRITE: u8 = 3;

impl ServiceError {
    /// The exit code of a service process that failed with this error: [`EXIT_FINAL_WRITE`]
    /// for [`ServiceError::FinalWrite`], 1 for every other failure.
    pub fn exit_code(&self) -> u8 {
        match self {
            ServiceError::FinalWrite(_) => EXIT_FINAL_WRITE,
            _ => 1,
        }
    }
}

/// Leave when the launcher `launcher` (this process's parent) ends: the kernel sends this
/// process SIGTERM when its parent dies (a termination signal, so it leaves cleanly, removing
/// its iceoryx2 resources). The parent may have died before this was set: then it leaves at
/// once.
pub fn follow_launcher(launcher: u32) -> Result<(), ServiceError> {
    let _ = nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGTERM);
    let parent = nix::unistd::getppid();
    if u32::try_from(parent.as_raw()).ok() != Some(launcher) {
        return Err(ServiceError::LauncherGone { pid: launcher });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use fimrh_core::config::{PipelineCpu, Wait};

    /// Pinning a pipeline thread leaves the global thread pool on every CPU the process may use,
    /// even when the pool is first used after the pin.
    #[test]
    fn pinning_the_pipeline_leaves_the_thread_pool_on_every_cpu() {
        let all = allowed_cpus();
        let mut config = Config::paper();
        config.runtime.wait = Wait::Event;
        config.runtime.pin_pool = false;
        config.runtime.pipeline_cpu = PipelineCpu::Auto;
        let ctx = RunContext {
            run_id: "pin-test".into(),
            config,
            realization: 0,
            out: PathBuf::from("unused"),
        };
        assert_eq!(ctx.pipeline_cpu(), all.first().copied());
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
}
