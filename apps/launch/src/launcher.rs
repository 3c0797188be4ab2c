//! `fimrh run`: start every process of a run as a copy of this binary, supervise them, stop them
//! all when one fails or on a termination signal, and write the run's summary from the files they
//! wrote.

use crate::external::{self, Taken};
use crate::options::{child_args, Role};
use crate::preflight::{self, Cpus, ShmNeed};
use crate::supervisor::{AfterDeath, Restart, Stop, Supervisor};
use fimrh_core::config::Wait;
use fimrh_ipc::{node, open_node, repair_leftovers, services_held_of_run, Control, IpcError};
use fimrh_run::dir::{self, DirError, OutError, Summary};
use fimrh_run::{allowed_cpus, say, RunContext};
use std::os::unix::net::UnixListener;
use std::path::{Path, PathBuf};

/// Where iceoryx2 keeps its shared memory.
const SHM: &str = "/dev/shm";

/// `bytes` for a person: KiB below 10 MiB, MiB with a decimal above.
fn size(bytes: u64) -> String {
    const MIB: u64 = 1 << 20;
    if bytes < 10 * MIB {
        format!("{} KiB", bytes.div_ceil(1024))
    } else {
        format!("{:.1} MiB", bytes as f64 / MIB as f64)
    }
}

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
    #[error("cannot start the {role} process ({}): {cause}", exe.display())]
    Spawn {
        /// The process.
        role: Role,
        /// The binary.
        exe: PathBuf,
        /// The cause.
        cause: std::io::Error,
    },
    /// /dev/shm has no room for the run's services (the host's to fix: exit code 2). Without
    /// this check the processes die of SIGBUS when they touch a page tmpfs cannot give.
    #[error(
        "{SHM} has {} free, and this run's services need about {} there ({} services, {} \
         publishers, {} connections for {workers} worker(s); docs/reliability.md says how it is \
         estimated): make {SHM} larger (a container: `--shm-size`), remove what fills it, or \
         run fewer workers",
        size(*free), size(need.bytes), need.services, need.publishers, need.connections
    )]
    ShmFull {
        /// Free bytes.
        free: u64,
        /// What the run needs.
        need: ShmNeed,
        /// Workers (local and remote).
        workers: usize,
    },
    /// The limit on open files is below what the run's busiest process may need (the user's to
    /// fix: exit code 2). Without this check iceoryx2 fails with `InternalFailure`.
    #[error(
        "the limit on open files (`ulimit -n`, RLIMIT_NOFILE) is {limit} (hard limit {hard}), \
         and the coordinator of a run with {workers} worker(s) may need about {need}: raise it \
         (`ulimit -n {need}`) or run fewer workers"
    )]
    OpenFiles {
        /// The soft limit.
        limit: u64,
        /// The hard limit (the most the soft limit can be raised to without privileges).
        hard: u64,
        /// Open files the run may need.
        need: u64,
        /// Workers (local and remote).
        workers: usize,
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
    #[error("{stop}; processes: {states}{notes}")]
    Failed {
        /// What ended it.
        stop: Stop,
        /// Every process and how it ended.
        states: String,
        /// What the run folder says of it (empty, or `; …`): the final files a process could
        /// not write and the room left, what it keeps of the steps done.
        notes: String,
    },
}

impl LaunchError {
    /// True if the user's input (or the host's setup) is at fault: a busy run id or folder, an
    /// unusable folder, too little /dev/shm, too low a limit on open files.
    pub fn is_usage(&self) -> bool {
        matches!(
            self,
            LaunchError::RunIdInUse { .. }
                | LaunchError::Out(_)
                | LaunchError::ShmFull { .. }
                | LaunchError::OpenFiles { .. }
        )
    }
}

/// The workers of a run of `ctx` (local and remote).
fn workers(ctx: &RunContext) -> usize {
    ctx.config.runtime.workers + ctx.config.pool.remote
}

/// Refuse a run /dev/shm has no room for (a free space that cannot be read is not checked).
fn check_shm(ctx: &RunContext) -> Result<(), LaunchError> {
    let need = preflight::shm_need(&ctx.config);
    match preflight::free_bytes(Path::new(SHM)) {
        Some(free) if free < need.bytes => Err(LaunchError::ShmFull {
            free,
            need,
            workers: workers(ctx),
        }),
        _ => Ok(()),
    }
}

/// Refuse a run whose busiest process the limit on open files would stop; a soft limit below
/// the need is raised (up to the hard limit) for the launcher and the processes it starts.
fn check_open_files(ctx: &RunContext) -> Result<(), LaunchError> {
    use nix::sys::resource::{getrlimit, setrlimit, Resource};
    let need = preflight::files_need(&ctx.config).files;
    let Ok((soft, hard)) = getrlimit(Resource::RLIMIT_NOFILE) else {
        return Ok(());
    };
    if soft >= need {
        return Ok(());
    }
    if hard >= need && setrlimit(Resource::RLIMIT_NOFILE, need, hard).is_ok() {
        return Ok(());
    }
    Err(LaunchError::OpenFiles {
        limit: soft,
        hard,
        need,
        workers: workers(ctx),
    })
}

/// `ctx` with `runtime.wait = "auto"` resolved to `spin` or `event` ([`preflight::choose_wait`]),
/// and the choice; any other setting as it is.
fn resolve_wait(ctx: &RunContext) -> (RunContext, Option<preflight::WaitChoice>) {
    let mut ctx = ctx.clone();
    let mut choice = None;
    if ctx.config.runtime.wait == Wait::Auto {
        let c = preflight::choose_wait(preflight::spinners(&ctx.config), Cpus::now());
        ctx.config.runtime.wait = c.wait;
        choice = Some(c);
    }
    (ctx, choice)
}

/// What the run folder says of a run that ended with `stop`: the final files of a process that
/// could not write them, and the room left where they go; the estimator's files of the steps
/// done (it writes them when a run with an external role stops early).
fn notes(stop: &Stop, sup: &Supervisor, out: &Path) -> String {
    let mut notes = String::new();
    if let Stop::Failed {
        role,
        why: AfterDeath::FinalWrite,
        ..
    } = stop
    {
        let missing = sup.final_files_missing(*role);
        if !missing.is_empty() {
            notes.push_str(&format!("; not written: {}", missing.join(", ")));
        }
        if let Some(free) = preflight::free_bytes(out) {
            notes.push_str(&format!(
                "; the file system of {} has {} free",
                out.display(),
                size(free)
            ));
        }
    } else if out.join(dir::ESTIMATES).is_file() {
        if let Ok(rows) = dir::read::<dir::EstimateRow>(out, dir::ESTIMATES) {
            let steps = rows.iter().map(|r| r.step + 1).max().unwrap_or(0);
            notes.push_str(&format!(
                "; {} and {} hold the {steps} step(s) done",
                dir::ESTIMATES,
                dir::ESTIMATOR_LOG
            ));
        }
    }
    notes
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
    // Every process reads the choice from config.toml, so they all wait the same way.
    let (ctx, choice) = resolve_wait(ctx);
    let ctx = &ctx;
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
    // The host's room for the run, after the leftovers went and before the folder is claimed.
    check_shm(ctx)?;
    check_open_files(ctx)?;
    if let Some(choice) = choice {
        say!("{choice}");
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
        cause: source,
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
            return Err(LaunchError::Spawn {
                role,
                exe,
                cause: source,
            });
        }
    }
    // The coordinator's node stands for the whole planner.
    let external: Vec<Role> = external
        .into_iter()
        .filter(|r| !matches!(r, Role::Worker(_)))
        .collect();
    if !external.is_empty() {
        // Opened before any program takes a role, so that the shutdown it may announce before
        // it leaves is heard.
        match Control::open(&node, &ctx.names().control()) {
            Ok(control) => sup.listen(control),
            Err(e) => {
                sup.stop_all();
                return Err(e.into());
            }
        }
        external::announce(&ctx.run_id, &external, ctx.timeout());
        match external::wait_for(&node, &external, ctx.timeout()) {
            Taken::All => {
                for &role in &external {
                    sup.watch_external(role);
                }
            }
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
                    notes: String::new(),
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
        let notes = notes(&stop, &sup, out);
        return Err(LaunchError::Failed {
            stop,
            states: states.join(", "),
            notes,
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
