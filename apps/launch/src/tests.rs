//! Unit tests of the launcher's decisions: whether a dead process is restarted, what a failed
//! final write reports, how `wait = "auto"` is resolved, and what a run needs of /dev/shm and of
//! the limit on open files. Each is checked against cases worked out by hand.

use crate::options::Role;
use crate::preflight::{
    choose_wait, files_need, parse_loadavg, shm_need, spinners, Cpus, FILES_BASE, FILES_PER_WORKER,
};
use crate::supervisor::{
    after_death, death, AfterDeath, Restart, RestartWindow, Stop, RESTART_LIMIT, RESTART_WINDOW,
};
use fimrh_core::config::{Config, RoleHost, Wait};
use fimrh_run::dir::DirError;
use fimrh_run::{ServiceError, EXIT_FINAL_WRITE};
use std::os::unix::process::ExitStatusExt;
use std::process::ExitStatus;

/// The status of a process that exited with `code`.
fn exited(code: i32) -> ExitStatus {
    ExitStatus::from_raw(code << 8)
}

/// The status of a process killed by signal `signal`.
fn killed(signal: i32) -> ExitStatus {
    ExitStatus::from_raw(signal)
}

/// A disk-full failure of the estimator's final write.
fn disk_full() -> ServiceError {
    ServiceError::FinalWrite(DirError::Io {
        path: "run/estimates.csv".into(),
        cause: std::io::Error::from_raw_os_error(nix::libc::ENOSPC),
    })
}

/// A dead process is restarted only when its restarts are on, it did not fail its final write,
/// it has not used up its restarts of the window, and the run goes on.
#[test]
fn a_process_is_restarted_unless_a_restart_cannot_help() {
    use AfterDeath as A;
    let sigkill = killed(9);
    let cases = [
        // (restart, status, restarts within the window, run goes on, expected)
        (Restart::Allowed, sigkill, 0, true, A::Restart),
        (Restart::Allowed, exited(1), 0, true, A::Restart),
        (
            Restart::Allowed,
            sigkill,
            RESTART_LIMIT - 1,
            true,
            A::Restart,
        ),
        (Restart::Allowed, sigkill, RESTART_LIMIT, true, A::TooOften),
        (Restart::Allowed, sigkill, 0, false, A::RunOver),
        // A failed final write is never restarted, even on its first death.
        (Restart::Allowed, exited(3), 0, true, A::FinalWrite),
        (
            Restart::Allowed,
            exited(3),
            RESTART_LIMIT,
            true,
            A::FinalWrite,
        ),
        (Restart::Never, sigkill, 0, true, A::Off),
        (Restart::Never, exited(3), 0, true, A::Off),
    ];
    for (restart, status, recent, goes_on, expected) in cases {
        assert_eq!(
            after_death(restart, status, recent, goes_on),
            expected,
            "{restart:?}, {status}, {recent} restart(s), run goes on: {goes_on}"
        );
    }
}

/// A service that cannot write its final files exits with 3 (any other failure with 1), its
/// error names the file and the cause, and the run's failure says that it was not restarted and
/// why.
#[test]
fn a_failed_final_write_has_its_own_exit_code_and_message() {
    assert_eq!(EXIT_FINAL_WRITE, 3);
    let e = disk_full();
    assert_eq!(e.exit_code(), 3);
    let text = e.to_string();
    assert!(text.contains("run/estimates.csv"), "{text}");
    assert!(text.contains("No space left on device"), "{text}");
    let other = ServiceError::Protocol("a broken peer".into());
    assert_eq!(other.exit_code(), 1);
    let stop = Stop::Failed {
        role: Role::Estimator,
        status: exited(3),
        why: AfterDeath::FinalWrite,
    };
    let text = stop.to_string();
    assert!(text.contains("estimator"), "{text}");
    assert!(text.contains("could not write its final files"), "{text}");
    assert!(text.contains("not restarted"), "{text}");
}

/// A process killed by SIGBUS (signal 7) is said to have most likely found /dev/shm full; other
/// deaths are said as they are.
#[test]
fn a_sigbus_points_at_dev_shm() {
    let text = death(killed(7));
    assert!(text.contains("SIGBUS"), "{text}");
    assert!(text.contains("/dev/shm"), "{text}");
    let text = death(killed(9));
    assert!(!text.contains("/dev/shm"), "{text}");
    let stop = Stop::Failed {
        role: Role::World,
        status: killed(7),
        why: AfterDeath::Off,
    };
    assert!(stop.to_string().contains("/dev/shm being full"), "{stop}");
}

/// /proc/loadavg's fields: the 1-minute load and the runnable threads before the slash.
#[test]
fn the_load_is_read_from_proc_loadavg() {
    assert_eq!(
        parse_loadavg("0.52 0.58 0.59 3/467 12345\n"),
        Some((0.52, 3))
    );
    assert_eq!(parse_loadavg("12.00 8.00 4.00 17/900 1"), Some((12.0, 17)));
    assert_eq!(parse_loadavg(""), None);
    assert_eq!(parse_loadavg("0.5 0.5 0.5"), None);
    assert_eq!(parse_loadavg("nan 0 0 1/2 3"), None);
}

/// The processes that would spin: the estimator, the world and the coordinator where the run
/// starts them, each local worker, and the gateway of remote workers.
#[test]
fn the_spinning_processes_are_counted_from_the_config() {
    let mut c = Config::paper();
    c.runtime.workers = 2;
    assert_eq!(spinners(&c), 5);
    c.runtime.workers = 0;
    assert_eq!(spinners(&c), 3);
    c.runtime.workers = 4;
    c.pool.remote = 3;
    assert_eq!(spinners(&c), 3 + 4 + 1);
    c.pool.remote = 0;
    c.runtime.world = RoleHost::External;
    assert_eq!(spinners(&c), 2 + 4);
    c.runtime.planner = RoleHost::External;
    assert_eq!(spinners(&c), 1);
}

/// `auto` spins only when every process that would spin has a free CPU of its own.
#[test]
fn auto_spins_only_with_a_free_cpu_per_spinning_process() {
    let cpus = |allowed, online, load, runnable| {
        Some(Cpus {
            allowed,
            online,
            load,
            runnable,
        })
    };
    let cases = [
        // A quiet 16-CPU machine: 16 free for 5.
        (5, cpus(16, 16, 0.1, 1), Wait::Spin),
        // A quiet 2-CPU machine: 2 free for 5.
        (5, cpus(2, 2, 0.0, 1), Wait::Event),
        // 8 CPUs with a load of 4: 4 free for 5.
        (5, cpus(8, 8, 4.0, 1), Wait::Event),
        // ... and for 4: exactly one each.
        (4, cpus(8, 8, 4.0, 1), Wait::Spin),
        // The minute's average has not seen it yet, but 7 threads other than this one run now.
        (5, cpus(8, 8, 0.2, 8), Wait::Event),
        (5, cpus(16, 16, 0.2, 8), Wait::Spin),
        // 4 of 16 CPUs allowed, a load of 8 over the machine: 2 of the allowed ones are busy.
        (2, cpus(4, 16, 8.0, 1), Wait::Spin),
        (3, cpus(4, 16, 8.0, 1), Wait::Event),
        // Nothing could be read: never spin.
        (1, None, Wait::Event),
    ];
    for (spinning, cpus, expected) in cases {
        let choice = choose_wait(spinning, cpus);
        assert_eq!(choice.wait, expected, "{spinning} spinning, {cpus:?}");
        assert!(choice.to_string().contains(expected.name()), "{choice}");
    }
}

/// `wait = "auto"` is the default, and each wait mode keeps its name in configs.
#[test]
fn auto_is_the_default_and_every_mode_parses() {
    assert_eq!(Config::paper().runtime.wait, Wait::Auto);
    for w in [Wait::Auto, Wait::Spin, Wait::Event] {
        assert_eq!(w.name().parse::<Wait>(), Ok(w));
    }
    assert_eq!(Wait::Auto.concrete(), Wait::Event);
    assert!("sometimes".parse::<Wait>().is_err());
}

/// The /dev/shm estimate of a run with one agent and no workers, worked out by hand from the
/// documented parts (fimrh_launch::preflight): three pub-sub services (measurements of 1072
/// bytes, estimates of 16104, moves of 56), each with one publisher and one subscriber.
#[test]
fn the_shm_estimate_of_a_run_without_workers_is_its_parts() {
    let mut c = Config::paper();
    c.agents.truncate(1);
    c.runtime.workers = 0;
    c.pool.remote = 0;
    let page = 4096u64;
    // Samples per publisher: 80 subscribers × (1024 + 2 borrowed) + 0 history + 9 loaned.
    let samples = 80 * 1026 + 9;
    assert_eq!(samples, 82_089);
    // Its free list: 4 bytes each, 328,356 bytes: 81 pages.
    let index = 81 * page;
    // In flight: 9 loaned, and 1 agent + 2 borrowed for the one subscriber.
    let in_flight = 12;
    let measurements = page + index + (in_flight * 1072u64).div_ceil(page) * page;
    let estimates = page + index + (in_flight * 16104u64).div_ceil(page) * page;
    let moves = page + index + page;
    assert_eq!(
        (measurements, estimates, moves),
        (352_256, 532_480, 339_968)
    );
    // A connection: 1 byte per sample and two queues of 8 bytes × (1024 + 2 + 1) places,
    // 98,521 bytes: 25 pages, and a page of header.
    let connection = page + 25 * page;
    // 7 services (3 pairs and control) of 4 pages, 3 + 4 listeners, 4 nodes: a page each.
    let small = (7 * 4 + 7 + 4) * page;
    let sum = measurements + estimates + moves + 3 * connection + small;
    let need = shm_need(&c);
    assert_eq!(need.bytes, sum * 5 / 4);
    assert_eq!(
        (need.services, need.publishers, need.connections),
        (7, 3, 3)
    );
}

/// Each worker adds its job channel (a publisher and a connection), its results publisher and
/// connection, a connection to the problems, and its share of the problems' samples in flight;
/// 32 workers, the most a run may have, still fit a container's default /dev/shm of 64 MiB.
#[test]
fn each_worker_adds_its_channels_and_the_most_workers_fit_64_mib() {
    let mut base = Config::paper();
    base.agents.truncate(1);
    let with = |workers: usize| {
        let mut c = base.clone();
        c.runtime.workers = workers;
        shm_need(&c)
    };
    let (one, two) = (with(1), with(2));
    assert_eq!(
        (one.services, one.publishers, one.connections),
        (7 + 2 * 3, 6, 6)
    );
    assert_eq!(
        (
            two.services - one.services,
            two.publishers - one.publishers,
            two.connections - one.connections
        ),
        (2, 2, 3)
    );
    // A job or result publisher with its connection is 83 + 26 pages; two of them and a
    // problems connection (2 pages) make 220 pages a worker, before the margin.
    let step = two.bytes - one.bytes;
    assert!(step >= 220 * 4096 * 5 / 4, "{step}");
    assert!(with(32).bytes < 64 << 20, "{:?}", with(32));
    // A remote slot is served on this host like a worker; an external planner's are its own.
    let mut c = base.clone();
    c.pool.remote = 2;
    assert_eq!(shm_need(&c).bytes, with(4).bytes);
    c.runtime.planner = RoleHost::External;
    c.pool.remote = 0;
    assert_eq!(shm_need(&c).bytes, with(0).bytes);
}

/// The open files a run needs grow with its workers, local and remote.
#[test]
fn the_open_files_need_counts_every_worker() {
    let mut c = Config::paper();
    c.runtime.workers = 2;
    assert_eq!(files_need(&c).files, FILES_BASE + 2 * FILES_PER_WORKER);
    c.pool.remote = 3;
    assert_eq!(files_need(&c).files, FILES_BASE + 5 * FILES_PER_WORKER);
    // With the most workers it stays below the usual default soft limit of 1024.
    c.runtime.workers = 32;
    c.pool.remote = 0;
    assert!(files_need(&c).files <= 1024, "{:?}", files_need(&c));
}

/// The restart window forgets a restart once it is older than RESTART_WINDOW, and only then:
/// RESTART_LIMIT restarts spread just inside one window stop the next one; one more second and
/// the oldest no longer counts.
#[test]
fn the_restart_window_counts_the_restarts_of_the_last_minute() {
    let t0 = std::time::Instant::now();
    let s = std::time::Duration::from_secs;
    let mut w = RestartWindow::default();
    assert_eq!(w.recent(t0), 0);
    let step = RESTART_WINDOW / RESTART_LIMIT as u32;
    for k in 0..RESTART_LIMIT {
        let now = t0 + step * k as u32;
        assert_eq!(w.recent(now), k);
        w.record(now);
    }
    // Just inside the window of the first restart: all count, and the next death is not
    // restarted.
    let last = t0 + RESTART_WINDOW;
    assert_eq!(w.recent(last), RESTART_LIMIT);
    assert_eq!(
        after_death(Restart::when(true), exited(1), w.recent(last), true),
        AfterDeath::TooOften
    );
    // A second later the first has left the window.
    assert_eq!(w.recent(last + s(1)), RESTART_LIMIT - 1);
    assert_eq!(w.recent(last + RESTART_WINDOW + s(1)), 0);
}
