//! The launcher's process supervisor: starts the processes of a run, restarts the ones that
//! may be restarted when they die, stops everything when one that may not dies, and records
//! what happened (events.csv) and what each process used (resources.csv, sampled every second).
//! Both files are written as things happen, so a long run can be watched.

use anyhow::{Context, Result};
use fimrh_ipc::Node;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use std::fs::File;
use std::io::{BufWriter, Write as _};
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

/// One child process.
pub struct Proc {
    /// Its role (`world`, `estimator`, `coordinator`, `worker-<k>`).
    pub role: String,
    args: Vec<String>,
    restart: Restart,
    /// The run is over when every essential process has exited successfully.
    essential: bool,
    child: Child,
    /// Its exit status once it has exited for good.
    pub status: Option<ExitStatus>,
    restarts: usize,
}

/// The launcher's children.
pub struct Supervisor {
    /// Every process, in start order.
    pub procs: Vec<Proc>,
    /// When the first process started.
    pub started: Instant,
    exe: PathBuf,
    events: Log,
    resources: Log,
    last_sample: Option<Instant>,
    ticks_per_second: f64,
}

impl Supervisor {
    /// A supervisor that starts copies of `exe` and writes its logs into `out`.
    pub fn new(out: &Path, exe: PathBuf) -> Result<Self> {
        let ticks = nix::unistd::sysconf(nix::unistd::SysconfVar::CLK_TCK)
            .ok()
            .flatten()
            .filter(|&t| t > 0)
            .unwrap_or(100);
        Ok(Self {
            procs: Vec::new(),
            started: Instant::now(),
            exe,
            events: Log::create(out, "events.csv", "seconds,role,pid,event")?,
            resources: Log::create(out, "resources.csv", "seconds,role,pid,rss_kib,cpu_seconds")?,
            last_sample: None,
            ticks_per_second: ticks as f64,
        })
    }

    fn event(&mut self, role: &str, pid: u32, what: &str) {
        let t = self.started.elapsed().as_secs_f64();
        self.events.line(&format!("{t:.3},{role},{pid},{what}"));
    }

    /// A copy of the binary with `args`.
    fn start(&self, args: &[String]) -> std::io::Result<Child> {
        Command::new(&self.exe).args(args).spawn()
    }

    /// Start `role` as `exe args…`. Workers are not essential: the run ends without them.
    pub fn spawn(&mut self, role: String, args: Vec<String>, restart: Restart) -> Result<()> {
        let child = self
            .start(&args)
            .with_context(|| format!("cannot start {}", self.exe.display()))?;
        self.event(&role, child.id(), "started");
        let essential = !role.starts_with("worker");
        self.procs.push(Proc {
            role,
            args,
            restart,
            essential,
            child,
            status: None,
            restarts: 0,
        });
        Ok(())
    }

    /// Watch until the run is over (`None`) or must end (`Some(reason)`): a process that may
    /// not be restarted failed, one ran out of restarts, or a termination signal arrived.
    pub fn supervise(&mut self, node: &Node) -> Option<String> {
        let mut over_since: Option<Instant> = None;
        loop {
            if let Some(reason) = self.reap() {
                return Some(reason);
            }
            let essential_done = self
                .procs
                .iter()
                .filter(|p| p.essential)
                .all(|p| p.status.is_some_and(|s| s.success()));
            if self.procs.iter().all(|p| p.status.is_some()) {
                return None;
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
                    return None;
                }
            }
            if self.last_sample.is_none_or(|t| t.elapsed() >= SAMPLE_EVERY) {
                self.sample();
                self.last_sample = Some(Instant::now());
            }
            if node.wait(Duration::from_millis(10)).is_err() {
                return Some("stopped by a termination signal".into());
            }
        }
    }

    /// Collect exits; restart what may be restarted.
    fn reap(&mut self) -> Option<String> {
        for i in 0..self.procs.len() {
            if self.procs[i].status.is_some() {
                continue;
            }
            let status = match self.procs[i].child.try_wait() {
                Ok(Some(s)) => s,
                Ok(None) => continue,
                Err(e) => {
                    return Some(format!(
                        "cannot watch the {} process: {e}",
                        self.procs[i].role
                    ))
                }
            };
            let (role, pid) = (self.procs[i].role.clone(), self.procs[i].child.id());
            self.event(&role, pid, &format!("exited ({status})"));
            if status.success() {
                self.procs[i].status = Some(status);
                continue;
            }
            // Restart only while the run goes on: some other essential process still runs.
            let run_goes_on = self
                .procs
                .iter()
                .enumerate()
                .any(|(j, p)| j != i && p.essential && p.status.is_none());
            let p = &self.procs[i];
            if p.restart == Restart::Allowed && p.restarts < MAX_RESTARTS && run_goes_on {
                eprintln!("fimrh run: the {role} process died ({status}); restarting it");
                match self.start(&p.args) {
                    Ok(child) => {
                        let n = p.restarts + 1;
                        self.event(
                            &role,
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
                        return Some(format!(
                            "the {role} process died ({status}) and cannot be restarted: {e}"
                        ));
                    }
                }
            }
            let p = &mut self.procs[i];
            p.status = Some(status);
            if !p.essential && (p.restart == Restart::Never || !run_goes_on) {
                // A lost worker: the coordinator deals its jobs to the others (or searches
                // them itself).
                if run_goes_on {
                    eprintln!("fimrh run: the {role} process died ({status}); going on without it");
                }
                continue;
            }
            let why = if p.restarts >= MAX_RESTARTS {
                format!(" after {MAX_RESTARTS} restarts")
            } else {
                String::new()
            };
            return Some(format!("the {role} process failed ({status}){why}"));
        }
        None
    }

    /// Record every running process's resident memory and CPU time.
    fn sample(&mut self) {
        let t = self.started.elapsed().as_secs_f64();
        for p in self.procs.iter().filter(|p| p.status.is_none()) {
            let pid = p.child.id();
            if let Some((rss, cpu)) = usage(pid, self.ticks_per_second) {
                self.resources
                    .line(&format!("{t:.3},{},{pid},{rss},{cpu:.2}", p.role));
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

/// An append-only csv file, flushed per line so it can be watched while the run goes on.
struct Log {
    name: &'static str,
    file: Option<BufWriter<File>>,
}

impl Log {
    fn create(dir: &Path, name: &'static str, header: &str) -> Result<Self> {
        let path = dir.join(name);
        let mut file = BufWriter::new(
            File::create(&path).with_context(|| format!("cannot create {}", path.display()))?,
        );
        writeln!(file, "{header}").with_context(|| format!("cannot write {}", path.display()))?;
        Ok(Self {
            name,
            file: Some(file),
        })
    }

    /// Append a line (best effort: the run's result does not depend on this file; a failure
    /// is reported once and the file is given up).
    fn line(&mut self, text: &str) {
        if let Some(f) = &mut self.file {
            if let Err(e) = writeln!(f, "{text}").and_then(|_| f.flush()) {
                eprintln!("fimrh run: cannot write {}: {e}; giving it up", self.name);
                self.file = None;
            }
        }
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
