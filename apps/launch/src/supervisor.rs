//! The launcher's process supervisor: starts the processes of a run, restarts the ones that
//! may be restarted when they die (at most [`RESTART_LIMIT`] times in any [`RESTART_WINDOW`]),
//! stops everything when one that may not dies before its work is done, and records what
//! happened (events.csv) and what each process used (resources.csv, sampled every second).
//! Both files are written as things happen, so a long run can be watched.
//!
//! A process's work is done once the files it writes at the end are in the run folder (the
//! launcher removed those of any earlier run before it started): a death after that is not a
//! failure, and nothing is restarted once the run's work is done. A process that could not
//! write those files exits with [`EXIT_FINAL_WRITE`] and is never restarted ([`after_death`]).
//!
//! A role that another program took (`--world external`, `--planner external`) is watched too:
//! once the node that took it is no longer alive before the run's shutdown was announced, the
//! run stops ([`Stop::ExternalGone`]).

use crate::options::Role;
use fimrh_ipc::{live_nodes_named, signals, Control, Node, ServiceNames, UniqueNodeId};
use fimrh_run::dir::{self, DirError, EventRow, LiveTable, ResourceRow};
use fimrh_run::{say, EXIT_FINAL_WRITE};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use std::collections::VecDeque;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

/// Most restarts of one process within [`RESTART_WINDOW`]. A worker that dies more often is
/// dropped from the pool (the run goes on without it); the estimator's run ends.
pub const RESTART_LIMIT: usize = 5;
/// See [`RESTART_LIMIT`].
pub const RESTART_WINDOW: Duration = Duration::from_secs(60);
/// How long the processes still running get to leave once the run's work is done.
const GRACE: Duration = Duration::from_secs(5);
/// How often resources are sampled.
const SAMPLE_EVERY: Duration = Duration::from_secs(1);
/// How often the processes' states (running or stopped) and the run's files are looked at.
const LOOK_EVERY: Duration = Duration::from_millis(100);
/// How long a process must have been stopped before the launcher says so.
const STOPPED_NOTICE: Duration = Duration::from_secs(1);

/// Whether a process is restarted when it dies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Restart {
    /// Its death ends the run (a worker's: the run goes on without it).
    Never,
    /// Restarted, at most [`RESTART_LIMIT`] times in any [`RESTART_WINDOW`].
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

/// What the supervisor does with a process that died before its work was done.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AfterDeath {
    /// Start it again.
    Restart,
    /// Not restarted: its restarts are off ([`Restart::Never`]).
    Off,
    /// Not restarted: it exited with [`EXIT_FINAL_WRITE`], it could not write its final files
    /// (a full disk), and a restart would redo its work to fail the same way.
    FinalWrite,
    /// Not restarted: it was restarted [`RESTART_LIMIT`] times within [`RESTART_WINDOW`]
    /// already.
    TooOften,
    /// Not restarted: no other process whose work the run needs is running any more.
    RunOver,
}

/// The restarts of one process within the last [`RESTART_WINDOW`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RestartWindow {
    /// When it was restarted, oldest first.
    times: VecDeque<Instant>,
}

impl RestartWindow {
    /// The restarts within [`RESTART_WINDOW`] before `now` (older ones are forgotten).
    pub fn recent(&mut self, now: Instant) -> usize {
        while self
            .times
            .front()
            .is_some_and(|t| now.saturating_duration_since(*t) > RESTART_WINDOW)
        {
            self.times.pop_front();
        }
        self.times.len()
    }

    /// A restart at `now`.
    pub fn record(&mut self, now: Instant) {
        self.times.push_back(now);
    }
}

/// What to do with a process that may be restarted as `restart` says, that ended with `status`
/// before its work was done, after `recent` restarts within the last [`RESTART_WINDOW`], while
/// another essential process still runs (`run_goes_on`).
pub fn after_death(
    restart: Restart,
    status: ExitStatus,
    recent: usize,
    run_goes_on: bool,
) -> AfterDeath {
    if restart == Restart::Never {
        AfterDeath::Off
    } else if status.code() == Some(i32::from(EXIT_FINAL_WRITE)) {
        AfterDeath::FinalWrite
    } else if recent >= RESTART_LIMIT {
        AfterDeath::TooOften
    } else if !run_goes_on {
        AfterDeath::RunOver
    } else {
        AfterDeath::Restart
    }
}

/// `status` as a message says it, with what a SIGBUS most likely means.
pub fn death(status: ExitStatus) -> String {
    if status.signal() == Some(Signal::SIGBUS as i32) {
        format!(
            "{status}: a SIGBUS in a process of a run is most likely /dev/shm being full \
             (iceoryx2's shared memory; see `df -h /dev/shm`)"
        )
    } else {
        status.to_string()
    }
}

/// Why supervision ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Stop {
    /// The run's work is done.
    Done,
    /// A process whose death ends the run died before its work was done.
    Failed {
        /// The process.
        role: Role,
        /// How it ended.
        status: ExitStatus,
        /// Why it was not restarted.
        why: AfterDeath,
    },
    /// The program that took an external role is gone (its process died, or it closed its
    /// node) before the run's shutdown was announced.
    ExternalGone {
        /// The role.
        role: Role,
        /// The node name that took it.
        node: String,
    },
    /// A process stayed stopped (SIGSTOP, Ctrl-Z) and another gave up waiting for it.
    Stalled {
        /// The stopped process.
        stopped: Role,
        /// For how long it had been stopped.
        seconds: f64,
        /// The process that gave up.
        gave_up: Role,
        /// How that one ended.
        status: ExitStatus,
    },
    /// A process could not be watched or restarted.
    Unwatchable {
        /// The process.
        role: Role,
        /// Why.
        why: String,
    },
    /// A termination signal arrived (SIGINT, SIGTERM, SIGHUP or SIGQUIT).
    Terminated {
        /// The signal.
        signal: Signal,
    },
}

impl std::fmt::Display for Stop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Stop::Done => f.write_str("the run is over"),
            Stop::Failed { role, status, why } => match why {
                AfterDeath::FinalWrite => write!(
                    f,
                    "the {role} process could not write its final files ({status}; its message \
                     above names the file and why), and was not restarted: a restart would redo \
                     the run's work and fail the same way"
                ),
                AfterDeath::TooOften => write!(
                    f,
                    "the {role} process failed ({}) after {RESTART_LIMIT} restarts within {} s",
                    death(*status),
                    RESTART_WINDOW.as_secs()
                ),
                _ => write!(f, "the {role} process failed ({})", death(*status)),
            },
            Stop::ExternalGone { role, node } => write!(
                f,
                "the external {role} is gone: the program whose iceoryx2 node `{node}` took the \
                 role died, or closed its node, before the run was over"
            ),
            Stop::Stalled {
                stopped,
                seconds,
                gave_up,
                status,
            } => write!(
                f,
                "the {stopped} process has been stopped (SIGSTOP or Ctrl-Z) for {seconds:.1} s, \
                 and the run cannot go on without it: the {gave_up} process gave up waiting \
                 ({status})"
            ),
            Stop::Unwatchable { role, why } => write!(f, "the {role} process: {why}"),
            Stop::Terminated { signal } => write!(f, "stopped by {signal}"),
        }
    }
}

/// How a process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ended {
    /// Its exit status.
    pub status: ExitStatus,
    /// True if it had done its work (exited with success, or died after its files were
    /// written).
    pub finished: bool,
}

impl std::fmt::Display for Ended {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.status)?;
        if self.finished && !self.status.success() {
            f.write_str(" after its work was done")?;
        }
        Ok(())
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
    /// How it ended, once it has ended for good.
    pub ended: Option<Ended>,
    /// Its restarts within the last [`RESTART_WINDOW`].
    recent: RestartWindow,
    /// Restarts over the run.
    restarts: usize,
    /// Since when it has been seen stopped, and whether that was said.
    stopped: Option<(Instant, bool)>,
}

impl Proc {
    fn pid(&self) -> u32 {
        self.child.id()
    }
}

/// A role another program took, and the nodes that were alive with its name when it was taken.
#[derive(Debug)]
struct Taker {
    role: Role,
    nodes: Vec<UniqueNodeId>,
}

/// The launcher's children.
#[derive(Debug)]
pub struct Supervisor {
    /// Every process, in start order.
    pub procs: Vec<Proc>,
    /// The roles other programs took.
    takers: Vec<Taker>,
    /// The run's control event, while roles are taken by other programs: a taker may leave once
    /// the shutdown is announced on it.
    control: Option<Control>,
    /// True once the shutdown was announced.
    shutdown_heard: bool,
    /// When the first process started.
    pub started: Instant,
    exe: PathBuf,
    out: PathBuf,
    names: ServiceNames,
    events: LiveTable<EventRow>,
    resources: LiveTable<ResourceRow>,
    last_sample: Option<Instant>,
    ticks_per_second: f64,
}

impl Supervisor {
    /// A supervisor of run `names` that starts copies of `exe` and writes its logs into `out`.
    pub fn new(out: &Path, exe: PathBuf, names: ServiceNames) -> Result<Self, DirError> {
        let ticks = nix::unistd::sysconf(nix::unistd::SysconfVar::CLK_TCK)
            .ok()
            .flatten()
            .filter(|&t| t > 0)
            .unwrap_or(100);
        Ok(Self {
            procs: Vec::new(),
            takers: Vec::new(),
            control: None,
            shutdown_heard: false,
            started: Instant::now(),
            exe,
            out: out.to_path_buf(),
            names,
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
            say!("{e}");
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
            ended: None,
            recent: RestartWindow::default(),
            restarts: 0,
            stopped: None,
        });
        Ok(())
    }

    /// Listen on the run's control event (opened by the caller before any program took an
    /// external role, so that no shutdown goes unheard), for [`Supervisor::watch_external`].
    pub fn listen(&mut self, control: Control) {
        self.control = Some(control);
    }

    /// Watch `role`, taken by another program: the run stops when none of the nodes that bear
    /// its name now is alive before the run's shutdown was announced.
    pub fn watch_external(&mut self, role: Role) {
        let nodes = live_nodes_named(&role.node_name());
        self.event(role, 0, "taken by an external program");
        self.takers.push(Taker { role, nodes });
    }

    /// The external role whose program is gone before the run's shutdown was announced.
    fn external_gone(&mut self) -> Option<Stop> {
        if self.takers.is_empty() || self.shutdown_heard {
            return None;
        }
        let heard = |c: &Option<Control>| c.as_ref().is_some_and(Control::shutdown_requested);
        if heard(&self.control) {
            self.shutdown_heard = true;
            return None;
        }
        let gone = self.takers.iter().find(|t| {
            let live = live_nodes_named(&t.role.node_name());
            !t.nodes.iter().any(|id| live.contains(id))
        })?;
        let (role, node) = (gone.role, gone.role.node_name());
        // The program announces the shutdown (a planner) before it leaves: it may have done so
        // since the look above.
        if heard(&self.control) {
            self.shutdown_heard = true;
            return None;
        }
        if self.run_work_done() {
            return None;
        }
        self.event(role, 0, "its external program is gone");
        Some(Stop::ExternalGone { role, node })
    }

    /// True if the files `role` writes at the end of its work are all in the run folder. The
    /// estimator's work is done once the coordinator has its last estimate too (the coordinator
    /// writes planner.csv after it).
    fn work_done(&self, role: Role) -> bool {
        let there = |files: &[&str]| files.iter().all(|f| self.out.join(f).is_file());
        match role {
            Role::World => there(&[dir::TRAJECTORY, dir::TRUTH, dir::WORLD_LOG]),
            Role::Estimator => there(&[dir::ESTIMATES, dir::ESTIMATOR_LOG, dir::PLANNER_LOG]),
            Role::Coordinator => there(&[dir::PLANNER_LOG]),
            Role::Worker(_) | Role::Gateway => false,
        }
    }

    /// The files `role` writes at the end of its work that are not in the run folder.
    pub fn final_files_missing(&self, role: Role) -> Vec<&'static str> {
        let files: &[&'static str] = match role {
            Role::World => &[dir::TRAJECTORY, dir::TRUTH, dir::WORLD_LOG],
            Role::Estimator => &[dir::ESTIMATES, dir::ESTIMATOR_LOG],
            Role::Coordinator => &[dir::PLANNER_LOG],
            Role::Worker(_) | Role::Gateway => &[],
        };
        files
            .iter()
            .copied()
            .filter(|f| !self.out.join(f).is_file())
            .collect()
    }

    /// True once every essential process has done its work.
    fn run_work_done(&self) -> bool {
        [Role::World, Role::Estimator, Role::Coordinator]
            .into_iter()
            .all(|r| self.work_done(r))
    }

    /// Watch until the run is over ([`Stop::Done`]) or must end: a process that may not be
    /// restarted failed, one died too often, or a termination signal arrived.
    pub fn supervise(&mut self, node: &Node) -> Stop {
        let mut over_since: Option<Instant> = None;
        let mut last_look: Option<Instant> = None;
        loop {
            if let Some(signal) = signals::termination() {
                return Stop::Terminated { signal };
            }
            let look = last_look.is_none_or(|t| t.elapsed() >= LOOK_EVERY);
            if look {
                last_look = Some(Instant::now());
                self.look_for_stopped();
                if let Some(stop) = self.external_gone() {
                    return stop;
                }
            }
            if over_since.is_none() && look && self.run_work_done() {
                over_since = Some(Instant::now());
                // Everyone may leave now: those that missed the coordinator's shutdown (a
                // process restarted after it, or a coordinator that died right after its last
                // file) hear it again, and a stopped one is continued to hear it.
                if let Ok(control) = Control::open(node, &self.names.control()) {
                    let _ = control.shutdown();
                }
                self.signal_running(Signal::SIGCONT);
            }
            if let Some(stop) = self.reap(over_since.is_some()) {
                return stop;
            }
            if self.procs.iter().all(|p| p.ended.is_some()) {
                return match over_since {
                    Some(_) => Stop::Done,
                    None => self.outcome(),
                };
            }
            if over_since.is_some_and(|t| t.elapsed() > GRACE) {
                self.stop_all();
                return Stop::Done;
            }
            if self.last_sample.is_none_or(|t| t.elapsed() >= SAMPLE_EVERY) {
                self.sample();
                self.last_sample = Some(Instant::now());
            }
            // Interrupted by a signal or not: the loop looks at the signals itself.
            let _ = node.wait(Duration::from_millis(10));
        }
    }

    /// Every process has ended: done if each essential one finished its work.
    fn outcome(&self) -> Stop {
        for p in self.procs.iter().filter(|p| p.role.essential()) {
            if let Some(e) = p.ended.filter(|e| !e.finished) {
                return Stop::Failed {
                    role: p.role,
                    status: e.status,
                    why: AfterDeath::RunOver,
                };
            }
        }
        Stop::Done
    }

    /// Note the processes that are stopped (SIGSTOP, Ctrl-Z) or continued, and say so once a
    /// process has been stopped for [`STOPPED_NOTICE`].
    fn look_for_stopped(&mut self) {
        let mut notes = Vec::new();
        for p in self.procs.iter_mut().filter(|p| p.ended.is_none()) {
            let stopped = is_stopped(p.pid());
            match (&mut p.stopped, stopped) {
                (None, true) => p.stopped = Some((Instant::now(), false)),
                (Some((since, said)), true) if !*said && since.elapsed() >= STOPPED_NOTICE => {
                    *said = true;
                    notes.push((p.role, p.pid(), true));
                }
                (Some((_, said)), false) => {
                    if *said {
                        notes.push((p.role, p.pid(), false));
                    }
                    p.stopped = None;
                }
                _ => {}
            }
        }
        for (role, pid, stopped) in notes {
            if stopped {
                let what = if role.essential() {
                    "the run waits for it (send it SIGCONT to go on)"
                } else {
                    "the other workers take its jobs"
                };
                say!("the {role} process (pid {pid}) is stopped (SIGSTOP or Ctrl-Z); {what}");
                self.event(role, pid, "stopped");
            } else {
                say!("the {role} process (pid {pid}) continues");
                self.event(role, pid, "continued");
            }
        }
    }

    /// The essential process that is stopped right now (other than `but`), and for how long.
    fn stopped_essential(&self, but: usize) -> Option<(Role, f64)> {
        self.procs
            .iter()
            .enumerate()
            .filter(|(j, p)| *j != but && p.role.essential() && p.ended.is_none())
            .find_map(|(_, p)| {
                let since = p.stopped.map(|s| s.0);
                (since.is_some() || is_stopped(p.pid()))
                    .then(|| (p.role, since.map_or(0.0, |t| t.elapsed().as_secs_f64())))
            })
    }

    /// Collect exits; restart what may be restarted.
    fn reap(&mut self, over: bool) -> Option<Stop> {
        for i in 0..self.procs.len() {
            if self.procs[i].ended.is_some() {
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
            let (role, pid) = (self.procs[i].role, self.procs[i].pid());
            let done = status.success() || self.work_done(role);
            let ended = Ended {
                status,
                finished: done,
            };
            self.event(role, pid, &format!("exited ({ended})"));
            if done || over {
                self.procs[i].ended = Some(ended);
                continue;
            }
            // Restart only while the run goes on: some other essential process still runs.
            let run_goes_on = self
                .procs
                .iter()
                .enumerate()
                .any(|(j, p)| j != i && p.role.essential() && p.ended.is_none());
            let now = Instant::now();
            let p = &mut self.procs[i];
            let recent = p.recent.recent(now);
            let decision = after_death(p.restart, status, recent, run_goes_on);
            if decision == AfterDeath::Restart {
                say!("the {role} process died ({}); restarting it", death(status));
                match self.start(&self.procs[i].args) {
                    Ok(child) => {
                        let p = &mut self.procs[i];
                        p.recent.record(now);
                        p.restarts += 1;
                        let what = format!(
                            "restarted ({} of {RESTART_LIMIT} in {} s; {} in all)",
                            recent + 1,
                            RESTART_WINDOW.as_secs(),
                            p.restarts
                        );
                        p.child = child;
                        let pid = p.pid();
                        self.event(role, pid, &what);
                        continue;
                    }
                    Err(e) => {
                        self.procs[i].ended = Some(ended);
                        return Some(Stop::Unwatchable {
                            role,
                            why: format!("it died ({status}) and cannot be restarted: {e}"),
                        });
                    }
                }
            }
            self.procs[i].ended = Some(ended);
            if decision == AfterDeath::FinalWrite {
                self.event(
                    role,
                    pid,
                    "not restarted: it could not write its final files",
                );
            }
            if !role.essential() {
                // A lost worker: the coordinator deals its jobs to the others (or searches
                // them itself).
                if run_goes_on {
                    if decision == AfterDeath::TooOften {
                        say!(
                            "the {role} process died ({}) {} times within {} s; dropped from \
                             the pool, the run goes on without it",
                            death(status),
                            RESTART_LIMIT + 1,
                            RESTART_WINDOW.as_secs()
                        );
                        self.event(role, pid, "dropped from the pool");
                    } else {
                        say!(
                            "the {role} process died ({}); going on without it",
                            death(status)
                        );
                    }
                }
                continue;
            }
            if let Some((stopped, seconds)) = self.stopped_essential(i) {
                return Some(Stop::Stalled {
                    stopped,
                    seconds,
                    gave_up: role,
                    status,
                });
            }
            return Some(Stop::Failed {
                role,
                status,
                why: decision,
            });
        }
        None
    }

    /// Record every running process's resident memory and CPU time.
    fn sample(&mut self) {
        let t = self.started.elapsed().as_secs_f64();
        for p in self.procs.iter().filter(|p| p.ended.is_none()) {
            let pid = p.pid();
            if let Some((rss_kib, cpu_seconds)) = usage(pid, self.ticks_per_second) {
                let row = ResourceRow {
                    seconds: t,
                    role: p.role.to_string(),
                    pid,
                    rss_kib,
                    cpu_seconds,
                };
                if let Err(e) = self.resources.push(&row) {
                    say!("{e}");
                }
            }
        }
    }

    /// Send `signal` to every process of the run that is still running.
    fn signal_running(&self, signal: Signal) {
        for p in self.procs.iter().filter(|p| p.ended.is_none()) {
            if let Ok(pid) = i32::try_from(p.pid()) {
                let _ = kill(Pid::from_raw(pid), signal);
            }
        }
    }

    /// SIGTERM every running process (and SIGCONT, so that a stopped one sees it), give them
    /// a moment, then SIGKILL what is left; every exit goes into events.csv.
    pub fn stop_all(&mut self) {
        self.signal_running(Signal::SIGTERM);
        self.signal_running(Signal::SIGCONT);
        let deadline = Instant::now() + Duration::from_secs(5);
        let mut ended = Vec::new();
        while Instant::now() < deadline && self.procs.iter().any(|p| p.ended.is_none()) {
            for (i, p) in self.procs.iter_mut().enumerate() {
                if p.ended.is_none() {
                    if let Ok(Some(status)) = p.child.try_wait() {
                        p.ended = Some(Ended {
                            status,
                            finished: status.success(),
                        });
                        ended.push((i, "exited"));
                    }
                }
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        for (i, p) in self.procs.iter_mut().enumerate() {
            if p.ended.is_none() {
                let _ = p.child.kill();
                if let Ok(status) = p.child.wait() {
                    p.ended = Some(Ended {
                        status,
                        finished: false,
                    });
                    ended.push((i, "killed, as it did not leave when told"));
                }
            }
        }
        for (i, what) in ended {
            let p = &self.procs[i];
            let (role, pid) = (p.role, p.pid());
            let text = match p.ended {
                Some(e) => format!("{what} ({})", e.status),
                None => what.to_string(),
            };
            self.event(role, pid, &text);
        }
    }

    /// A last resource sample.
    pub fn finish(&mut self) {
        self.sample();
    }
}

/// True if process `pid` is stopped (state T, or t when traced), from /proc.
fn is_stopped(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|stat| {
            let rest = stat.rsplit_once(')')?.1;
            rest.split_whitespace().next().map(|s| s == "T" || s == "t")
        })
        .unwrap_or(false)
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
