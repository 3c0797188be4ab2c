//! `fimrh run`: start every process of a run as a copy of this binary, supervise them, stop them
//! all when one fails or on a termination signal, and write the run's summary from the files they
//! wrote.

use crate::external::{self, Taken};
use crate::options::{child_args, Role};
use crate::supervisor::{Restart, Stop, Supervisor};
use fimrh_core::config::Wait;
use fimrh_ipc::{cleanup_dead_nodes, dead_nodes, node, open_node, IpcError};
use fimrh_run::dir::{self, DirError, Summary};
use fimrh_run::{allowed_cpus, RunContext};
use std::path::PathBuf;

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LaunchError {
    /// A file of the run folder could not be written or read.
    #[error(transparent)]
    Dir(#[from] DirError),
    /// The launcher's own node could not be created.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The config could not be encoded for the processes.
    #[error("cannot encode the config: {0}")]
    Encode(String),
    /// The binary to start cannot be found or started.
    #[error("cannot start the {role} process ({}): {source}", exe.display())]
    Spawn {
        /// The process.
        role: Role,
        /// The binary.
        exe: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// No program took an external role in time.
    #[error(
        "no program took the {role} role within {timeout_s} s (an iceoryx2 node named `{node}` \
         on run `{run_id}`); the other processes were stopped"
    )]
    NoTaker {
        /// The role.
        role: Role,
        /// The node name the launcher waited for.
        node: String,
        /// The run id.
        run_id: String,
        /// Seconds waited.
        timeout_s: f64,
    },
    /// The run ended before its work was done.
    #[error("{stop}; processes: {states}")]
    Failed {
        /// What ended it.
        stop: Stop,
        /// Every process and how it ended.
        states: String,
    },
}

/// What a finished run reports.
#[derive(Debug, Clone)]
pub struct Launched {
    /// Wall-clock seconds from the first process's start to the last one's end.
    pub wall: f64,
    /// The run's summary (also in `summary.json`).
    pub summary: Summary,
}

/// Run `ctx` as processes: the world, the estimator, the coordinator and
/// `ctx.config.runtime.workers` workers, each a copy of this binary.
pub fn launch(ctx: &RunContext) -> Result<Launched, LaunchError> {
    let out = &ctx.out;
    let runtime = &ctx.config.runtime;
    let text = toml::to_string(&ctx.config).map_err(|e| LaunchError::Encode(e.to_string()))?;
    dir::write_atomic(out, dir::CONFIG, &text)?;
    // A measurement log left by an earlier run in this folder must not be replayed.
    let log = out.join(dir::measurements::LOG_FILE);
    match std::fs::remove_file(&log) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            return Err(DirError::Io {
                path: log,
                source: e,
            }
            .into())
        }
        _ => {}
    }
    // Dead-node cleanup at start: what a killed earlier run left in shared memory goes now
    // (iceoryx2 removes it when a node is created; the sweep after makes sure).
    let dead = dead_nodes();
    // The launcher's own node: it makes Ctrl-C (SIGINT/SIGTERM) observable here.
    let node = open_node(node::LAUNCHER)?;
    cleanup_dead_nodes(&node);
    let left = dead_nodes();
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
    let exe = std::env::current_exe().map_err(|source| LaunchError::Spawn {
        role: Role::World,
        exe: PathBuf::from("fimrh"),
        source,
    })?;
    let mut sup = Supervisor::new(out, exe.clone())?;
    let cpus = allowed_cpus();
    let (external, started): (Vec<Role>, Vec<Role>) = Role::all(runtime.workers)
        .into_iter()
        .partition(|r| r.external(runtime));
    // An external world writes no measurement log, so a restarted estimator would have
    // nothing to recover from.
    let restart_estimator = runtime.restart_estimator && !Role::World.external(runtime);
    for role in started {
        let (restart, cpu) = match role {
            Role::World | Role::Coordinator => (Restart::Never, None),
            Role::Estimator => (Restart::when(restart_estimator), None),
            Role::Worker(k) => {
                let pin = runtime.pin_workers && runtime.wait == Wait::Spin && !cpus.is_empty();
                (
                    Restart::when(runtime.restart_workers),
                    pin.then(|| cpus[k % cpus.len()]),
                )
            }
        };
        if let Err(source) = sup.spawn(role, child_args(role, ctx, cpu), restart) {
            sup.stop_all();
            return Err(LaunchError::Spawn { role, exe, source });
        }
    }
    // The coordinator's node stands for the whole planner.
    let external: Vec<Role> = external
        .into_iter()
        .filter(|r| !matches!(r, Role::Worker(_)))
        .collect();
    if !external.is_empty() {
        external::announce(&ctx.run_id, &external, ctx.timeout());
        match external::wait_for(&node, &external, ctx.timeout()) {
            Taken::All => {}
            Taken::Missing(role) => {
                sup.stop_all();
                sup.finish();
                return Err(LaunchError::NoTaker {
                    role,
                    node: role.node_name(),
                    run_id: ctx.run_id.clone(),
                    timeout_s: ctx.timeout().as_secs_f64(),
                });
            }
            Taken::Terminated => {
                sup.stop_all();
                sup.finish();
                return Err(LaunchError::Failed {
                    stop: Stop::Terminated,
                    states: "stopped while waiting for an external role".into(),
                });
            }
        }
    }
    let stop = sup.supervise(&node);
    if stop != Stop::Done {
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
        return Err(LaunchError::Failed {
            stop,
            states: states.join(", "),
        });
    }
    sup.finish();
    let wall = sup.started.elapsed().as_secs_f64();
    let result = dir::load(&ctx.config, out)?;
    let summary = Summary::of(&ctx.config, ctx.realization, &result);
    summary.write(out)?;
    Ok(Launched { wall, summary })
}
