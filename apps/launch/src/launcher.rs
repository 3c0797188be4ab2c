//! `fimrh run`: start every process of a run as a copy of this binary, supervise them, stop them
//! all when one fails or on a termination signal, and write the run's summary from the files they
//! wrote.

use crate::external::{self, Taken};
use crate::options::{child_args, Role};
use crate::supervisor::{Restart, Stop, Supervisor};
use fimrh_core::config::Wait;
use fimrh_ipc::{node, open_node, repair_leftovers, services_held_of_run, IpcError};
use fimrh_run::dir::{self, DirError, OutError, Summary};
use fimrh_run::{allowed_cpus, say, RunContext};
use std::os::unix::net::UnixListener;
use std::path::PathBuf;

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LaunchError {
    /// The run id is taken by a run that is still going (the user's to fix: exit code 2).
    #[error("--run-id {run_id}: {why}; choose another id, or leave --run-id out for a fresh one")]
    RunIdInUse {
        /// The id.
        run_id: String,
        /// What holds it.
        why: String,
    },
    /// The output folder cannot be used (the user's to fix: exit code 2).
    #[error(transparent)]
    Out(#[from] OutError),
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
        #[source]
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

impl LaunchError {
    /// True if the user's input is at fault (a busy run id or folder, an unusable folder).
    pub fn is_usage(&self) -> bool {
        matches!(self, LaunchError::RunIdInUse { .. } | LaunchError::Out(_))
    }
}

/// What a finished run reports.
#[derive(Debug, Clone)]
pub struct Launched {
    /// Wall-clock seconds from the first process's start to the last one's end.
    pub wall: f64,
    /// The run's summary (also in `summary.json`).
    pub summary: Summary,
}

/// A run id held by this launcher for as long as it lives: an abstract unix socket named after
/// the id, which the kernel releases when the process ends, however it ends.
#[derive(Debug)]
struct RunIdLock {
    _socket: Option<UnixListener>,
}

impl RunIdLock {
    fn acquire(run_id: &str) -> Result<Self, LaunchError> {
        use std::os::linux::net::SocketAddrExt;
        // Abstract names hold at most 107 bytes: long ids go by their hash.
        let name = if run_id.len() <= 90 {
            format!("fimrh-run/{run_id}")
        } else {
            format!("fimrh-run/#{:016x}", fnv1a(run_id.as_bytes()))
        };
        let Ok(addr) = std::os::unix::net::SocketAddr::from_abstract_name(name.as_bytes()) else {
            return Ok(Self { _socket: None });
        };
        match UnixListener::bind_addr(&addr) {
            Ok(socket) => Ok(Self {
                _socket: Some(socket),
            }),
            Err(e) if e.kind() == std::io::ErrorKind::AddrInUse => Err(LaunchError::RunIdInUse {
                run_id: run_id.to_string(),
                why: "another `fimrh run` with this id is running on this host".into(),
            }),
            // No lock to be had (no unix sockets here): the check of the run's services
            // remains.
            Err(_) => Ok(Self { _socket: None }),
        }
    }
}

/// 64-bit FNV-1a.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Remove what killed iceoryx2 processes left behind, and say what was done and what a user
/// must remove by hand.
fn repair() {
    let r = repair_leftovers();
    if !r.removed.is_empty() {
        let names: Vec<String> = r.removed.iter().map(|p| p.display().to_string()).collect();
        say!(
            "removed {} unfinished file(s) of iceoryx2 processes that were killed while they \
             created them: {}",
            r.removed.len(),
            names.join(", ")
        );
    }
    if r.cleaned > 0 {
        say!(
            "removed the resources of {} dead node(s) left by an earlier run",
            r.cleaned
        );
    }
    if !r.stuck.is_empty() {
        let paths: Vec<String> = r.stuck.iter().map(|p| p.display().to_string()).collect();
        say!(
            "{} dead node(s) of earlier runs could not be removed; they do not affect this run. \
             To remove them, stop every iceoryx2 program of their user, then delete: {}",
            r.stuck.len() / 2,
            paths.join(" ")
        );
    }
}

/// Run `ctx` as processes: the world, the estimator, the coordinator and
/// `ctx.config.runtime.workers` workers, each a copy of this binary.
pub fn launch(ctx: &RunContext) -> Result<Launched, LaunchError> {
    let out = &ctx.out;
    let runtime = &ctx.config.runtime;
    let text = toml::to_string(&ctx.config).map_err(|e| LaunchError::Encode(e.to_string()))?;
    // A run id is one run's: refused while another launcher holds it, or while live processes
    // hold its services (started by hand, or a killed launcher's children).
    let _id = RunIdLock::acquire(&ctx.run_id)?;
    // Cleanup at start: what killed runs left in shared memory goes now, before this
    // process creates its node (a half-made segment would make the creation wait for ever).
    repair();
    let live = services_held_of_run(&ctx.run_id);
    if !live.is_empty() {
        return Err(LaunchError::RunIdInUse {
            run_id: ctx.run_id.clone(),
            why: format!("running processes hold its services ({})", live.join(", ")),
        });
    }
    // The folder is this run's alone from here on: locked, and emptied of an earlier run's
    // files (its measurement log must not be replayed, its summary must not stay).
    let _claim = dir::claim(out, &dir::RUN_FILES)?;
    dir::write_atomic(out, dir::CONFIG, &text)?;
    // The launcher's own node: it installs the signal handlers (SIGINT, SIGTERM, SIGHUP and
    // SIGQUIT end the run cleanly).
    let node = open_node(node::LAUNCHER)?;
    let exe = std::env::current_exe().map_err(|source| LaunchError::Spawn {
        role: Role::World,
        exe: PathBuf::from("fimrh"),
        source,
    })?;
    let mut sup = Supervisor::new(out, exe.clone(), ctx.names())?;
    let cpus = allowed_cpus();
    let (external, started): (Vec<Role>, Vec<Role>) = Role::of_run(ctx)
        .into_iter()
        .partition(|r| r.external(runtime));
    // An external world writes no measurement log, so a restarted estimator would have
    // nothing to recover from.
    let restart_estimator = runtime.restart_estimator && !Role::World.external(runtime);
    for role in started {
        let (restart, cpu) = match role {
            Role::World | Role::Coordinator => (Restart::Never, None),
            Role::Estimator => (Restart::when(restart_estimator), None),
            // Restarted like a worker. A restarted gateway serves only workers that join it
            // anew: those joined to the one that died stay idle (docs/remote.md).
            Role::Gateway => (Restart::when(runtime.restart_workers), None),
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
            Taken::Terminated(signal) => {
                sup.stop_all();
                sup.finish();
                return Err(LaunchError::Failed {
                    stop: Stop::Terminated { signal },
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
                    p.ended.map_or("still running".into(), |e| e.to_string())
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
    for what in summary.non_finite() {
        say!("summary.json: {what} (written as a string: JSON has no such number)");
    }
    summary.write(out)?;
    Ok(Launched { wall, summary })
}
