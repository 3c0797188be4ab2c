//! What the launcher checks and decides before it starts anything: whether /dev/shm has room for
//! the run's services ([`ShmNeed`]), whether the limit on open files lets its busiest process
//! open them ([`FilesNeed`]), and how the receivers wait when the config says `auto`
//! ([`choose_wait`]). Each is a pure function of the config and of what was read from the host,
//! so that it can be tested without the host.
//!
//! # How much of /dev/shm a run needs
//!
//! iceoryx2 maps every segment at its full size, but tmpfs gives a page only when it is first
//! touched, and a process that touches a page tmpfs has no room for dies of SIGBUS. What the
//! estimate counts is what iceoryx2 0.10 touches, from the protocol's one description
//! ([`fimrh_ipc::protocol::describe`]: each service, who publishes and who subscribes, its
//! subscriber buffer, and its payload's size) and the run's number of workers:
//!
//! - every service (each pub-sub service and the event service beside it, and `control`):
//!   its dynamic config, [`SERVICE_PAGES`] pages;
//! - every publisher: its data segment's free list, [`INDEX_BYTES`] per sample it can hand out
//!   (`max_subscribers × (buffer + borrowed) + history + loaned`), and the samples in flight
//!   (those it loans ahead, and one per agent and two borrowed for each participant that
//!   subscribes), each the payload's size;
//! - every publisher–subscriber pair: its connection, [`USED_BYTES`] per sample of the
//!   publisher and two queues of [`QUEUE_BYTES`] per place in the subscriber's buffer;
//! - every listener (one per receiver, and one per process on `control`), every node: a page.
//!
//! Each part is rounded up to whole pages, with a page of header, and the sum is given a
//! quarter more ([`MARGIN`]) for what the estimate leaves out (a restarted process's segments
//! before iceoryx2 removes the dead one's). Observers (a Python monitor, `iox2`) are not
//! counted: each needs room of its own. docs/reliability.md compares the estimate with what runs
//! used.

use fimrh_core::config::{Config, RoleHost, Wait};
use fimrh_ipc::protocol::{describe, BacklogName};
use std::path::Path;

/// A page of tmpfs.
pub const PAGE: u64 = 4096;
/// Pages of a service's dynamic config with the runtime's port limits (80 publishers,
/// subscribers and nodes).
pub const SERVICE_PAGES: u64 = 4;
/// Bytes of a data segment's free list per sample.
pub const INDEX_BYTES: u64 = 4;
/// Bytes of a connection's used-sample list per sample of its publisher.
pub const USED_BYTES: u64 = 1;
/// Bytes of one place of a connection's submission or completion queue.
pub const QUEUE_BYTES: u64 = 8;
/// Samples a subscriber may hold at once (iceoryx2's default `subscriber_max_borrowed_samples`).
pub const BORROWED: u64 = 2;
/// Samples a sender may loan at once (fimrh-ipc's senders loan one per agent ahead, and one to
/// send).
pub const LOANED: u64 = fimrh_ipc::MAX_AGENTS as u64 + 1;
/// The estimate over the sum of its parts, as a fraction: a quarter more.
pub const MARGIN: (u64, u64) = (5, 4);

/// How much of /dev/shm a run needs, and of what.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShmNeed {
    /// Bytes in all, [`MARGIN`] included.
    pub bytes: u64,
    /// Services (pub-sub and event).
    pub services: u64,
    /// Publishers.
    pub publishers: u64,
    /// Publisher–subscriber connections.
    pub connections: u64,
}

/// `n` bytes rounded up to whole pages, in bytes.
fn pages(n: u64) -> u64 {
    n.div_ceil(PAGE) * PAGE
}

/// The planner workers on this host's services: local workers and remote slots (each slot is
/// served on this host by the gateway, with a worker's channels). None with an external
/// planner: its program opens what it opens.
fn pool_size(config: &Config) -> u64 {
    match config.runtime.planner {
        RoleHost::Process => (config.runtime.workers + config.pool.remote) as u64,
        RoleHost::External => 0,
    }
}

/// What a run of `config` needs of /dev/shm (see the module's documentation).
pub fn shm_need(config: &Config) -> ShmNeed {
    let layout = describe();
    let max_subscribers = layout.settings.max_subscribers as u64;
    let history = layout.settings.history_size as u64;
    let agents = config.agents.len() as u64;
    let workers = pool_size(config);
    // How many processes of `role` take part (the launcher and its own control listener aside).
    let count = |role: &str| match role {
        "worker" => workers,
        _ => 1,
    };
    let size_of = |type_name: &str| {
        layout
            .messages
            .iter()
            .find(|m| m.type_name == type_name)
            .map_or(0, |m| m.size as u64)
    };
    let (mut bytes, mut services, mut publishers, mut connections) = (0, 0, 0, 0);
    let mut listeners = 0;
    for s in &layout.services {
        let Some(payload) = &s.payload else {
            // The control event: one listener per process, the launcher's included.
            services += 1;
            listeners += 3 + workers + 1;
            continue;
        };
        // `{k}` names one service per worker, each with one publisher and one subscriber.
        let (copies, from, to) = if s.name.contains("{k}") {
            (workers, 1, 1)
        } else {
            (1, count(s.from), s.to.iter().map(|r| count(r)).sum::<u64>())
        };
        if copies == 0 || from == 0 || to == 0 {
            continue;
        }
        let buffer = s.buffer.unwrap_or(1) as u64;
        let samples = max_subscribers * (buffer + BORROWED) + history + LOANED;
        let in_flight = LOANED + to * (agents + BORROWED);
        let segment = PAGE + pages(INDEX_BYTES * samples) + pages(in_flight * size_of(payload));
        let queues = match s.backlog {
            Some(BacklogName::Newest) | None => 2 * QUEUE_BYTES * (1 + BORROWED + 1),
            Some(BacklogName::Every) => 2 * QUEUE_BYTES * (buffer + BORROWED + 1),
        };
        let connection = PAGE + pages(USED_BYTES * samples + queues);
        services += 2 * copies;
        publishers += copies * from;
        connections += copies * from * to;
        listeners += copies * to;
        bytes += copies * from * (segment + to * connection);
    }
    let nodes = 3 + workers + 1;
    bytes += (services * SERVICE_PAGES + listeners + nodes) * PAGE;
    ShmNeed {
        bytes: bytes * MARGIN.0 / MARGIN.1,
        services,
        publishers,
        connections,
    }
}

/// Room in a file system: what an unprivileged process may still write, in bytes (None if it
/// cannot be read).
// The counts' types are the platform's (u64 on 64-bit Linux, u32 elsewhere).
#[allow(clippy::useless_conversion)]
pub fn free_bytes(path: &Path) -> Option<u64> {
    let s = nix::sys::statvfs::statvfs(path).ok()?;
    Some(u64::from(s.blocks_available()).saturating_mul(u64::from(s.fragment_size())))
}

/// Open files the busiest process of a run (the coordinator) may hold, as an upper bound: its
/// own files, node, services and threads, and each worker's channels (its job channel, its
/// connections to the problems and the results, their event services).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FilesNeed {
    /// Open files.
    pub files: u64,
}

/// Open files of a process of the run, beside the workers' channels.
pub const FILES_BASE: u64 = 96;
/// Open files of the coordinator (or the gateway) per worker it serves.
pub const FILES_PER_WORKER: u64 = 24;

/// What a run of `config` needs of the limit on open files (`ulimit -n`, RLIMIT_NOFILE), which
/// each process inherits from the launcher.
pub fn files_need(config: &Config) -> FilesNeed {
    FilesNeed {
        files: FILES_BASE + FILES_PER_WORKER * pool_size(config),
    }
}

/// What the launcher read of the host's CPUs when it started.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cpus {
    /// CPUs the launcher may run on (its affinity mask; its children inherit it).
    pub allowed: usize,
    /// CPUs of the machine that are online.
    pub online: usize,
    /// The load average over the last minute (/proc/loadavg).
    pub load: f64,
    /// Threads runnable at that moment, over the machine, this one included (/proc/loadavg).
    pub runnable: usize,
}

impl Cpus {
    /// Read them now (None where /proc/loadavg cannot be read).
    pub fn now() -> Option<Cpus> {
        let text = std::fs::read_to_string("/proc/loadavg").ok()?;
        let (load, runnable) = parse_loadavg(&text)?;
        let allowed = fimrh_run::allowed_cpus().len();
        let parallel = std::thread::available_parallelism().map_or(1, usize::from);
        let allowed = if allowed == 0 { parallel } else { allowed };
        let online = nix::unistd::sysconf(nix::unistd::SysconfVar::_NPROCESSORS_ONLN)
            .ok()
            .flatten()
            .and_then(|n| usize::try_from(n).ok())
            .filter(|&n| n > 0)
            .unwrap_or(allowed);
        Some(Cpus {
            allowed,
            online: online.max(allowed),
            load,
            runnable,
        })
    }

    /// CPUs of the allowed ones that other work does not use, as a number that may have a
    /// fraction: the allowed CPUs less their share of the machine's load. The load is the
    /// larger of the last minute's average (slow to see work that just began) and the threads
    /// runnable now other than this one (which sees it at once).
    pub fn free(&self) -> f64 {
        let busy = self.load.max(self.runnable.saturating_sub(1) as f64);
        let share = self.allowed as f64 / self.online.max(1) as f64;
        (self.allowed as f64 - busy * share).max(0.0)
    }
}

/// The 1-minute load average and the runnable threads of /proc/loadavg's text
/// (`0.52 0.58 0.59 3/467 12345`).
pub fn parse_loadavg(text: &str) -> Option<(f64, usize)> {
    let mut fields = text.split_whitespace();
    let load: f64 = fields.next()?.parse().ok()?;
    let runnable = fields.nth(2)?.split_once('/')?.0.parse().ok()?;
    load.is_finite().then_some((load.max(0.0), runnable))
}

/// How a run waits, and why.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WaitChoice {
    /// `spin` or `event`.
    pub wait: Wait,
    /// The processes that would spin.
    pub spinners: usize,
    /// What was read of the CPUs (None: nothing could be read).
    pub cpus: Option<Cpus>,
}

impl std::fmt::Display for WaitChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "--wait auto: `{}`", self.wait.name())?;
        match self.cpus {
            Some(c) => write!(
                f,
                " ({} process(es) would spin; {:.1} of the {} CPU(s) this run may use are free, \
                 at a load of {:.2} over the machine's {})",
                self.spinners,
                c.free(),
                c.allowed,
                c.load,
                c.online
            ),
            None => f.write_str(" (the load of this host cannot be read)"),
        }
    }
}

/// The processes of a run of `config` that poll while they wait with `spin`: the world, the
/// estimator and the coordinator where the run starts them, each local worker, and the gateway.
pub fn spinners(config: &Config) -> usize {
    let r = &config.runtime;
    let mut n = 1; // the estimator
    if r.world == RoleHost::Process {
        n += 1;
    }
    if r.planner == RoleHost::Process {
        n += 1 + r.workers + usize::from(config.pool.remote > 0);
    }
    n
}

/// How the receivers of a run with `spinners` spinning processes wait, given the host's `cpus`:
/// `spin` only when each of them has a free CPU of its own (a spinning receiver is always
/// runnable, so with fewer free CPUs it takes turns with the work it waits for), `event`
/// otherwise, and when the CPUs could not be read. Spinning changes only how fast a message is
/// seen, never what is computed.
pub fn choose_wait(spinners: usize, cpus: Option<Cpus>) -> WaitChoice {
    let wait = match cpus {
        Some(c) if c.free() >= spinners as f64 => Wait::Spin,
        _ => Wait::Event,
    };
    WaitChoice {
        wait,
        spinners,
        cpus,
    }
}
