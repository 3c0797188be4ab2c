//! Faults: processes of a run killed while it goes on. Each test compares the run's
//! trajectory.csv and estimates.csv with the unfaulted in-process `fimrh sim` of the same
//! config, which is the reference (the determinism contract: they must be byte-identical).

use crate::common::{
    agent, fimrh, quick, quick_config, read, root, runtime_lock, scratch, stderr, write_config,
};
use fimrh_core::team::Coordination;
use nix::sys::signal::{kill, killpg, Signal};
use nix::unistd::Pid;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

const PATIENCE: Duration = Duration::from_secs(60);

/// A config from quick.toml with `steps` and `horizon`, and its `fimrh sim` output.
fn reference(dir: &Path, steps: usize, horizon: usize) -> (PathBuf, PathBuf) {
    let cfg = quick_config(dir, |c| {
        c.steps = steps;
        c.planner.horizon = horizon;
    });
    let sim = dir.join("sim");
    let o = fimrh(&[
        "sim",
        cfg.to_str().expect("utf-8"),
        "--out",
        sim.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    (cfg, sim)
}

fn start_run(cfg: &Path, out: &Path, extra: &[&str], own_group: bool) -> Child {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_fimrh"));
    cmd.arg("run")
        .arg(cfg)
        .arg("--out")
        .arg(out)
        .args(extra)
        .current_dir(root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    if own_group {
        use std::os::unix::process::CommandExt;
        cmd.process_group(0);
    }
    cmd.spawn().expect("fimrh run starts")
}

/// Steps the world has logged so far (complete lines of the measurement log, one agent).
fn logged_steps(out: &Path) -> usize {
    std::fs::read_to_string(out.join("measurements.csv"))
        .map(|t| t.lines().skip(2).count())
        .unwrap_or(0)
}

fn wait_for_steps(out: &Path, n: usize) {
    let start = Instant::now();
    while logged_steps(out) < n {
        assert!(start.elapsed() < PATIENCE, "the run never reached step {n}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The pid of the running `role` process, from the launcher's events.csv.
fn pid_of(out: &Path, role: &str) -> Pid {
    let events = read(&out.join("events.csv"));
    let pid = events
        .lines()
        .rev()
        .filter(|l| l.split(',').nth(1) == Some(role))
        .filter(|l| l.contains("started") || l.contains("restarted"))
        .find_map(|l| l.split(',').nth(2)?.parse::<i32>().ok())
        .unwrap_or_else(|| panic!("no {role} in events.csv:\n{events}"));
    Pid::from_raw(pid)
}

fn assert_same_as_sim(sim: &Path, out: &Path, what: &str) {
    for f in ["trajectory.csv", "estimates.csv"] {
        assert_eq!(
            read(&sim.join(f)),
            read(&out.join(f)),
            "{what}: {f} differs from the unfaulted `fimrh sim`"
        );
    }
}

fn finish(child: Child) -> (Output, String) {
    let o = child.wait_with_output().expect("fimrh run exits");
    let err = stderr(&o);
    (o, err)
}

/// `fimrh run cfg --out out extra…`, SIGKILL to its `role` process once the world has logged
/// `at_step` steps, and the run's exit.
fn run_killing(
    cfg: &Path,
    out: &Path,
    extra: &[&str],
    at_step: usize,
    role: &str,
) -> (Output, String) {
    run_signalling(cfg, out, extra, at_step, role, Signal::SIGKILL)
}

/// Sends SIGCONT to a process on drop, so that a failing test leaves nothing stopped.
struct Resume(Pid);

impl Drop for Resume {
    fn drop(&mut self) {
        let _ = kill(self.0, Signal::SIGCONT);
    }
}

/// `fimrh run cfg --out out extra…`, `signal` to its `role` process once the world has logged
/// `at_step` steps, and the run's exit. A process stopped with SIGSTOP is sent SIGCONT when
/// this returns, even by a panic.
fn run_signalling(
    cfg: &Path,
    out: &Path,
    extra: &[&str],
    at_step: usize,
    role: &str,
    signal: Signal,
) -> (Output, String) {
    let child = start_run(cfg, out, extra, false);
    wait_for_steps(out, at_step);
    let pid = pid_of(out, role);
    kill(pid, signal).unwrap_or_else(|e| panic!("{signal} to {role}: {e}"));
    let _resume = (signal == Signal::SIGSTOP).then_some(Resume(pid));
    finish(child)
}

/// A worker killed with SIGKILL while the pool searches T = 5 trees: its jobs are dealt to the
/// other worker, the launcher restarts it, and the run's output is that of an unfaulted run.
#[test]
fn killed_worker_is_replaced_and_the_output_is_unchanged() {
    let _lock = runtime_lock();
    let dir = scratch("fault-worker");
    let (cfg, sim) = reference(&dir, 40, 5);
    let out = dir.join("run");
    let (o, err) = run_killing(&cfg, &out, &["--workers", "2"], 2, "worker-1");
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("planner worker 1 died"),
        "the coordinator saw it: {err}"
    );
    let events = read(&out.join("events.csv"));
    assert!(events.contains("worker-1"), "events.csv: {events}");
    assert!(
        events.contains("restarted (1 of"),
        "the launcher restarted it: {events}"
    );
    assert_same_as_sim(&sim, &out, "worker killed");
}

/// A worker killed with SIGKILL while the pool searches a joint team tree (3 agents × T = 2, 576
/// subtrees of depth 4): its jobs are dealt again, it is restarted, and the run's output is that
/// of an unfaulted `fimrh sim`.
#[test]
fn killed_worker_during_a_joint_search_leaves_the_output_unchanged() {
    let _lock = runtime_lock();
    let dir = scratch("fault-joint-worker");
    let cfg = quick_config(&dir, |c| {
        c.steps = 5;
        c.planner.horizon = 2;
        c.planner.coordination = Coordination::Joint;
        c.agents = vec![
            agent([100.0, -100.0, 50.0]),
            agent([-100.0, 100.0, 50.0]),
            agent([-100.0, -100.0, 50.0]),
        ];
    });
    let sim = dir.join("sim");
    let o = fimrh(&[
        "sim",
        cfg.to_str().expect("utf-8"),
        "--out",
        sim.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = dir.join("run");
    // The measurement log has one line per agent and step: kill once 2 steps are logged, while
    // the pool searches the second step's joint tree.
    let (o, err) = run_killing(&cfg, &out, &["--workers", "2"], 2 * 3, "worker-0");
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("planner worker 0 died"),
        "the coordinator saw it: {err}"
    );
    assert_same_as_sim(&sim, &out, "worker killed in a joint search");
}

/// A worker stopped with SIGSTOP (alive but silent) while the pool searches T = 5 trees: its
/// jobs are dealt again to the other worker, it gets no new ones, and the run's output is that
/// of an unfaulted run. The launcher ends the stopped worker after the run.
#[test]
fn stopped_worker_is_worked_around_and_the_output_is_unchanged() {
    let _lock = runtime_lock();
    let dir = scratch("fault-stopped-worker");
    let (cfg, sim) = reference(&dir, 40, 5);
    let out = dir.join("run");
    let (o, err) = run_signalling(
        &cfg,
        &out,
        &["--workers", "2"],
        2,
        "worker-1",
        Signal::SIGSTOP,
    );
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("planner worker 1 has not answered"),
        "the coordinator saw it: {err}"
    );
    assert!(
        err.contains("found a worker not answering 1 time(s)"),
        "{err}"
    );
    assert_same_as_sim(&sim, &out, "worker stopped");
    // The launcher lets the stopped worker go on once the run is over, and it leaves cleanly;
    // the other worker is not mistaken for one stopped by a signal.
    assert!(!err.contains("termination signal"), "{err}");
    let events = read(&out.join("events.csv"));
    for w in ["worker-0", "worker-1"] {
        assert!(
            events
                .lines()
                .any(|l| l.contains(w) && l.contains("exited (exit status: 0)")),
            "{w} left cleanly: {events}"
        );
    }
}

/// With no worker left (and no restarts), the coordinator searches the rest itself; with
/// `--on-no-workers stop` it stops the run and says why.
#[test]
fn without_workers_the_coordinator_searches_itself_or_stops() {
    let _lock = runtime_lock();
    let dir = scratch("fault-no-workers");
    let (cfg, sim) = reference(&dir, 30, 5);
    let out = dir.join("search");
    let (o, err) = run_killing(
        &cfg,
        &out,
        &["--workers", "1", "--restart-workers", "false"],
        2,
        "worker-0",
    );
    assert!(o.status.success(), "{err}");
    assert!(err.contains("going on without it"), "{err}");
    let searched = err
        .split("searched ")
        .nth(1)
        .and_then(|t| t.split(' ').next())
        .and_then(|n| n.parse::<usize>().ok())
        .unwrap_or(0);
    assert!(searched > 0, "the coordinator searched subtrees: {err}");
    assert_same_as_sim(&sim, &out, "no worker left");

    let out = dir.join("stop");
    let (o, err) = run_killing(
        &cfg,
        &out,
        &[
            "--workers",
            "1",
            "--restart-workers=false",
            "--on-no-workers",
            "stop",
        ],
        2,
        "worker-0",
    );
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("no planner worker is alive"), "{err}");
    assert!(
        err.contains("coordinator"),
        "names the failed process: {err}"
    );
}

/// The estimator killed mid-run is restarted, rebuilds its state from the measurement log,
/// and the run ends with the estimates of an unfaulted run.
#[test]
fn killed_estimator_recovers_from_the_measurement_log() {
    let _lock = runtime_lock();
    let dir = scratch("fault-estimator");
    let (cfg, sim) = reference(&dir, 120, 4);
    let out = dir.join("run");
    let (o, err) = run_killing(&cfg, &out, &["--workers", "2"], 6, "estimator");
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("the estimator process died"),
        "the launcher saw it: {err}"
    );
    assert!(err.contains("from the measurement log"), "{err}");
    assert_same_as_sim(&sim, &out, "estimator killed");
}

/// A process whose death cannot be recovered from (here the world) ends the run: the launcher
/// stops the rest, names the dead process and exits non-zero, and nothing of the run is left in
/// shared memory.
#[test]
fn killed_world_stops_the_run_and_cleans_up() {
    let _lock = runtime_lock();
    let dir = scratch("fault-world");
    let (cfg, _) = reference(&dir, 400, 4);
    let out = dir.join("run");
    let run_id = format!("test-world-{}", std::process::id());
    let (o, err) = run_killing(
        &cfg,
        &out,
        &["--workers", "2", "--run-id", &run_id],
        3,
        "world",
    );
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("the world process failed"), "{err}");
    assert!(err.contains("SIGKILL"), "says why: {err}");
    assert_eq!(
        fimrh_ipc::services_of_run(&run_id),
        Vec::<String>::new(),
        "services left behind"
    );
}

/// SIGKILL to the whole process group (launcher included) leaves the run's shared memory
/// behind; the next run with the same id removes it, runs cleanly and leaves nothing.
#[test]
fn a_run_starts_cleanly_after_the_whole_group_was_killed() {
    let _lock = runtime_lock();
    let dir = scratch("fault-group");
    let (cfg, sim) = reference(&dir, 6, 3);
    let mut long = quick();
    long.steps = 100_000;
    long.planner.horizon = 4;
    let long_cfg = write_config(&dir, "long.toml", &long);
    let run_id = format!("test-group-{}", std::process::id());
    let first = dir.join("first");
    let mut child = start_run(
        &long_cfg,
        &first,
        &["--workers", "2", "--run-id", &run_id],
        true,
    );
    wait_for_steps(&first, 2);
    let group = Pid::from_raw(i32::try_from(child.id()).expect("pid"));
    killpg(group, Signal::SIGKILL).expect("kill the group");
    let _ = child.wait();
    // Give the orphaned children a moment to be gone.
    let start = Instant::now();
    while fimrh_ipc::dead_nodes() < 6 && start.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        !fimrh_ipc::services_of_run(&run_id).is_empty(),
        "a killed group leaves its services behind"
    );

    let second = dir.join("second");
    let o = fimrh(&[
        "run",
        cfg.to_str().expect("utf-8"),
        "--out",
        second.to_str().expect("utf-8"),
        "--run-id",
        &run_id,
        "--workers",
        "2",
    ]);
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("dead node(s) left by an earlier run"), "{err}");
    assert_same_as_sim(&sim, &second, "after a killed group");
    assert_eq!(
        fimrh_ipc::services_of_run(&run_id),
        Vec::<String>::new(),
        "services left behind"
    );
}

/// A process that cannot open its services says which and why; the launcher stops the others
/// and exits 1 naming it.
#[test]
fn a_service_that_cannot_be_opened_fails_the_run_with_its_name() {
    let _lock = runtime_lock();
    let dir = scratch("fault-open");
    let (cfg, _) = reference(&dir, 5, 3);
    let run_id = format!("test-open-{}", std::process::id());
    let names = fimrh_ipc::ServiceNames::new(&run_id);
    // Squat the measurement service with another payload type.
    let node = fimrh_ipc::open_node("fimrh-test-squatter").expect("node");
    let _squat = fimrh_ipc::Sender::<fimrh_ipc::Move>::open(&node, &names.measurements())
        .expect("squat the service");
    let child = start_run(
        &cfg,
        &dir.join("run"),
        &["--workers", "1", "--run-id", &run_id, "--timeout-s", "20"],
        false,
    );
    let (o, err) = finish(child);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!("cannot open service `{}`", names.measurements())),
        "the process names the service: {err}"
    );
    assert!(
        err.contains("process failed"),
        "the launcher names the process: {err}"
    );
}
