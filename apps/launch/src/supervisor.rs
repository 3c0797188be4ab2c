//! The launcher's process supervisor: starts the processes of a run, restarts the ones that
//! may be restarted when they die, stops everything when one that may not dies, and records
//! what happened (events.csv) and what each process used (resources.csv, sampled every second).
//! Both files are written as things happen, so a long run can be watched.

use crate::options::Role;
use fimrh_ipc::Node;
use fimrh_run::dir::{self, DirError, EventRow, LiveTable, ResourceRow};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

/// Restarts one process may use over a run; past that a death ends the run.
pub const MAX_RESTARTS: usize = 5;
/// How long non-essential processes (workers) get to leave once the run is over.
const GRACE: Duration = Duration::from_secs(5);
/// How often resources are sampled.
const SAMPLE_EVERY: Duration = Duration::from_secs(1);

/// Whether a process is restarted when it dies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Restart {
    /// Its death ends the run.
    Never,
    /// Restarted up to [`MAX_RESTARTS`] times.
    Allowed,
}

impl Restart {
    /// `Allowed` if `on`.
    pub fn when(on: bool) -> Self {
        if on {
            Restart::Allowed
        } else {
            Restart::Never
        }
    }
}

/// Why supervision ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Stop {
    /// Every essential process finished its work.
    Done,
    /// A process whose death ends the run died.
    Failed {
        /// The process.
        role: Role,
        /// How it ended.
        status: ExitStatus,
        /// Restarts it had used (it ran out if this is [`MAX_RESTARTS`]).
        restarts: usize,
    },
    /// A process could not be watched or restarted.
    Unwatchable {
        /// The process.
        role: Role,
        /// Why.
        why: String,
    },
    /// A termination signal arrived.
    Terminated,
}

impl std::fmt::Display for Stop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Stop::Done => f.write_str("the run is over"),
            Stop::Failed {
                role,
                status,
                restarts,
            } => {
                write!(f, "the {role} process failed ({status})")?;
                if *restarts >= MAX_RESTARTS {
                    write!(f, " after {MAX_RESTARTS} restarts")?;
                }
                Ok(())
            }
            Stop::Unwatchable { role, why } => write!(f, "the {role} process: {why}"),
            Stop::Terminated => f.write_str("stopped by a termination signal"),
        }
    }
}

/// One child process.
#[derive(Debug)]
pub struct Proc {
    /// Its role.
    pub role: Role,
    args: Vec<String>,
    restart: Restart,
    child: Child,
    /// Its exit status once it has exited for good.
    pub status: Option<ExitStatus>,
    restarts: usize,
}

/// The launcher's children.
#[derive(Debug)]
pub struct Supervisor {
    /// Every process, in start order.
    pub procs: Vec<Proc>,
    /// When the first process started.
    pub started: Instant,
    exe: PathBuf,
    events: LiveTable<EventRow>,
    resources: LiveTable<ResourceRow>,
    last_sample: Option<Instant>,
    ticks_per_second: f64,
}

impl Supervisor {
    /// A supervisor that starts copies of `exe` and writes its logs into `out`.
    pub fn new(out: &Path, exe: PathBuf) -> Result<Self, DirError> {
        let ticks = nix::unistd::sysconf(nix::unistd::SysconfVar::CLK_TCK)
            .ok()
            .flatten()
            .filter(|&t| t > 0)
            .unwrap_or(100);
        Ok(Self {
            procs: Vec::new(),
            started: Instant::now(),
            exe,
            events: LiveTable::create(out, dir::EVENTS)?,
            resources: LiveTable::create(out, dir::RESOURCES)?,
            last_sample: None,
            ticks_per_second: ticks as f64,
        })
    }

    fn event(&mut self, role: Role, pid: u32, what: &str) {
        let row = EventRow {
            seconds: self.started.elapsed().as_secs_f64(),
            role: role.to_string(),
            pid,
            event: what.to_string(),
        };
        if let Err(e) = self.events.push(&row) {
            eprintln!("fimrh run: {e}");
        }
    }

    /// A copy of the binary with `args`.
    fn start(&self, args: &[String]) -> std::io::Result<Child> {
        Command::new(&self.exe).args(args).spawn()
    }

    /// Start `role` as `exe args…`.
    pub fn spawn(
        &mut self,
        role: Role,
        args: Vec<String>,
        restart: Restart,
    ) -> std::io::Result<()> {
        let child = self.start(&args)?;
        self.event(role, child.id(), "started");
        self.procs.push(Proc {
            role,
            args,
            restart,
            child,
            status: None,
            restarts: 0,
        });
        Ok(())
    }

    /// Watch until the run is over ([`Stop::Done`]) or must end: a process that may not be
    /// restarted failed, one ran out of restarts, or a termination signal arrived.
    pub fn supervise(&mut self, node: &Node) -> Stop {
        let mut over_since: Option<Instant> = None;
        loop {
            if let Some(stop) = self.reap() {
                return stop;
            }
            let essential_done = self
                .procs
                .iter()
                .filter(|p| p.role.essential())
                .all(|p| p.status.is_some_and(|s| s.success()));
            if self.procs.iter().all(|p| p.status.is_some()) {
                return Stop::Done;
            }
            if essential_done {
                if over_since.is_none() {
                    // A stopped worker (SIGSTOP) would sit out the grace: let it hear the end.
                    self.signal_running(Signal::SIGCONT);
                }
                // Workers that were restarted after the coordinator's shutdown never hear it.
                let since = *over_since.get_or_insert_with(Instant::now);
                if since.elapsed() > GRACE {
                    self.stop_all();
                    return Stop::Done;
                }
            }
            if self.last_sample.is_none_or(|t| t.elapsed() >= SAMPLE_EVERY) {
                self.sample();
                self.last_sample = Some(Instant::now());
            }
            if node.wait(Duration::from_millis(10)).is_err() {
                return Stop::Terminated;
            }
        }
    }

    /// Collect exits; restart what may be restarted.
    fn reap(&mut self) -> Option<Stop> {
        for i in 0..self.procs.len() {
            if self.procs[i].status.is_some() {
                continue;
            }
            let status = match self.procs[i].child.try_wait() {
                Ok(Some(s)) => s,
                Ok(None) => continue,
                Err(e) => {
                    return Some(Stop::Unwatchable {
                        role: self.procs[i].role,
                        why: format!("cannot watch it: {e}"),
                    })
                }
            };
            let (role, pid) = (self.procs[i].role, self.procs[i].child.id());
            self.event(role, pid, &format!("exited ({status})"));
            if status.success() {
                self.procs[i].status = Some(status);
                continue;
            }
            // Restart only while the run goes on: some other essential process still runs.
            let run_goes_on = self
                .procs
                .iter()
                .enumerate()
                .any(|(j, p)| j != i && p.role.essential() && p.status.is_none());
            let p = &self.procs[i];
            if p.restart == Restart::Allowed && p.restarts < MAX_RESTARTS && run_goes_on {
                eprintln!("fimrh run: the {role} process died ({status}); restarting it");
                match self.start(&p.args) {
                    Ok(child) => {
                        let n = p.restarts + 1;
                        self.event(
                            role,
                            child.id(),
                            &format!("restarted ({n} of {MAX_RESTARTS})"),
                        );
                        let p = &mut self.procs[i];
                        p.child = child;
                        p.restarts = n;
                        continue;
                    }
                    Err(e) => {
                        self.procs[i].status = Some(status);
                        return Some(Stop::Unwatchable {
                            role,
                            why: format!("it died ({status}) and cannot be restarted: {e}"),
                        });
                    }
                }
            }
            let p = &mut self.procs[i];
            p.status = Some(status);
            if !p.role.essential() && (p.restart == Restart::Never || !run_goes_on) {
                // A lost worker: the coordinator deals its jobs to the others (or searches
                // them itself).
                if run_goes_on {
                    eprintln!("fimrh run: the {role} process died ({status}); going on without it");
                }
                continue;
            }
            return Some(Stop::Failed {
                role,
                status,
                restarts: p.restarts,
            });
        }
        None
    }

    /// Record every running process's resident memory and CPU time.
    fn sample(&mut self) {
        let t = self.started.elapsed().as_secs_f64();
        for p in self.procs.iter().filter(|p| p.status.is_none()) {
            let pid = p.child.id();
            if let Some((rss_kib, cpu_seconds)) = usage(pid, self.ticks_per_second) {
                let row = ResourceRow {
                    seconds: t,
                    role: p.role.to_string(),
                    pid,
                    rss_kib,
                    cpu_seconds,
                };
                if let Err(e) = self.resources.push(&row) {
                    eprintln!("fimrh run: {e}");
                }
            }
        }
    }

    /// Send `signal` to every process of the run that is still running.
    fn signal_running(&self, signal: Signal) {
        for p in self.procs.iter().filter(|p| p.status.is_none()) {
            if let Ok(pid) = i32::try_from(p.child.id()) {
                let _ = kill(Pid::from_raw(pid), signal);
            }
        }
    }

    /// SIGTERM every running process (and SIGCONT, so that a stopped one sees it), give them
    /// a moment, then SIGKILL what is left.
    pub fn stop_all(&mut self) {
        self.signal_running(Signal::SIGTERM);
        self.signal_running(Signal::SIGCONT);
        let deadline = Instant::now() + Duration::from_secs(5);
        while Instant::now() < deadline && self.procs.iter().any(|p| p.status.is_none()) {
            for p in self.procs.iter_mut().filter(|p| p.status.is_none()) {
                if let Ok(Some(s)) = p.child.try_wait() {
                    p.status = Some(s);
                }
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        for p in self.procs.iter_mut().filter(|p| p.status.is_none()) {
            let _ = p.child.kill();
            p.status = p.child.wait().ok();
        }
    }

    /// A last resource sample.
    pub fn finish(&mut self) {
        self.sample();
    }
}

/// Resident memory (KiB) and CPU seconds (user + system) of process `pid`, from /proc.
fn usage(pid: u32, ticks_per_second: f64) -> Option<(u64, f64)> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let rss = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))?
        .split_whitespace()
        .next()?
        .parse()
        .ok()?;
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name (which may hold spaces): state is field 3, utime 14.
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((rss, (utime + stime) / ticks_per_second))
}
