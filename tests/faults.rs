//! Faults: processes of a run killed while it goes on. Each test compares the run's
//! trajectory.csv and estimates.csv with the unfaulted in-process `fimrh sim` of the same
//! config, which is the reference (the determinism contract: they must be byte-identical).

use crate::common::{
    agent, fimrh, quick, quick_config, read, root, runtime_lock, scratch, sim_ok, stderr,
    write_config,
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
    sim_ok(&cfg, &sim);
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
    // A folder that held `fimrh sim`'s output has its measurements.csv until the run's claim
    // removes it: only the log of a run counts.
    std::fs::read_to_string(out.join("measurements.csv"))
        .ok()
        .filter(|t| !t.starts_with("# fimrh measurement log, run sim\n"))
        .map_or(0, |t| t.lines().skip(2).count())
}

fn wait_for_steps(out: &Path, n: usize) {
    let start = Instant::now();
    while logged_steps(out) < n {
        assert!(start.elapsed() < PATIENCE, "the run never reached step {n}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The rows of the launcher's events.csv so far, read as the run folder's typed table (so an
/// event with a comma in it is one field): its complete lines, as the launcher may be writing
/// the next one.
fn events(out: &Path) -> Vec<fimrh_run::dir::EventRow> {
    let text = read(&out.join("events.csv"));
    let whole = &text[..text.rfind('\n').map_or(0, |i| i + 1)];
    fimrh_run::dir::parse("events.csv", whole).unwrap_or_else(|e| panic!("{e}:\n{text}"))
}

/// Whether an event is a start or a restart.
fn is_start(e: &fimrh_run::dir::EventRow) -> bool {
    e.event.contains("started") || e.event.contains("restarted")
}

/// The pid of the running `role` process, from the launcher's events.csv.
fn pid_of(out: &Path, role: &str) -> Pid {
    let pid = events(out)
        .iter()
        .rev()
        .filter(|e| e.role == role && is_start(e))
        .find_map(|e| i32::try_from(e.pid).ok())
        .unwrap_or_else(|| {
            panic!(
                "no {role} in events.csv:\n{}",
                read(&out.join("events.csv"))
            )
        });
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
    sim_ok(&cfg, &sim);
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

/// A worker waits as long as its coordinator lives: a run that deals it no job for longer than
/// `runtime.timeout_s` (greedy plans in the coordinator) keeps its workers; they used to give up
/// after the timeout and be restarted, over and over.
#[test]
fn idle_workers_wait_for_a_living_coordinator() {
    let _lock = runtime_lock();
    let dir = scratch("fault-idle-workers");
    let cfg = quick_config(&dir, |c| {
        c.steps = 8_000;
        c.realizations = 1;
        c.planner.method = fimrh_core::plan::Method::Greedy;
        c.runtime.timeout_s = 2.0;
    });
    let out = dir.join("out");
    let start = std::time::Instant::now();
    let o = fimrh(&[
        "run",
        cfg.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
        "--workers",
        "2",
    ]);
    let took = start.elapsed();
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        took.as_secs_f64() > 4.0,
        "the premise: the run outlasts the timeout twice ({took:?})"
    );
    assert!(!err.contains("died"), "{err}");
    let starts = events(&out)
        .iter()
        .filter(|e| e.event.contains("restarted"))
        .count();
    assert_eq!(starts, 0, "no worker restarted: {err}");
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

/// A process that cannot open its services says which and why (exit 1); `fimrh run` with a run
/// id whose services a running process holds is refused at once, naming the id (exit 2).
#[test]
fn a_service_that_cannot_be_opened_is_named_and_a_run_id_in_use_is_refused() {
    let _lock = runtime_lock();
    let dir = scratch("fault-open");
    let (cfg, _) = reference(&dir, 5, 3);
    let run_id = format!("test-open-{}", std::process::id());
    let names = fimrh_ipc::ServiceNames::new(&run_id);
    // Squat the measurement service with another payload type.
    let node = fimrh_ipc::open_node("fimrh-test-squatter").expect("node");
    let _squat = fimrh_ipc::Sender::<fimrh_ipc::Move>::open(&node, &names.measurements())
        .expect("squat the service");
    let o = fimrh(&[
        "service",
        "world",
        cfg.to_str().expect("utf-8"),
        "--out",
        dir.join("by-hand").to_str().expect("utf-8"),
        "--run-id",
        &run_id,
        "--timeout-s",
        "20",
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!("cannot open service `{}`", names.measurements())),
        "the process names the service: {err}"
    );
    assert!(
        err.starts_with("world: "),
        "the line names the process: {err}"
    );
    let child = start_run(
        &cfg,
        &dir.join("run"),
        &["--workers", "1", "--run-id", &run_id, "--timeout-s", "20"],
        false,
    );
    let (o, err) = finish(child);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains(&format!("--run-id {run_id}")), "{err}");
    assert!(
        err.contains(&names.measurements()),
        "names what holds it: {err}"
    );
    assert!(
        !dir.join("run").join("events.csv").exists(),
        "nothing was started"
    );
}

/// A config of a run that goes on until it is stopped (100,000 steps), in `dir`.
fn long_config(dir: &Path) -> PathBuf {
    quick_config(dir, |c| {
        c.steps = 100_000;
        c.planner.horizon = 4;
    })
}

/// True if process `pid` exists and is not a zombie.
fn alive(pid: Pid) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| s.rsplit_once(')').map(|(_, r)| r.trim_start().to_string()))
        .is_some_and(|r| !r.starts_with('Z'))
}

/// Every process the launcher started (and restarted), from events.csv.
fn processes(out: &Path) -> Vec<(String, Pid)> {
    events(out)
        .into_iter()
        .filter(is_start)
        .filter_map(|e| Some((e.role, Pid::from_raw(i32::try_from(e.pid).ok()?))))
        .collect()
}

/// Wait (for at most `PATIENCE`) until none of the run's processes is alive; the ones still
/// alive then.
fn wait_until_gone(out: &Path) -> Vec<String> {
    let start = Instant::now();
    loop {
        let left: Vec<String> = processes(out)
            .into_iter()
            .filter(|(_, pid)| alive(*pid))
            .map(|(role, pid)| format!("{role} ({pid})"))
            .collect();
        if left.is_empty() || start.elapsed() > PATIENCE {
            return left;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// SIGCONT to the launcher alone, the launcher stopped (SIGSTOP) for a while and continued,
/// and the whole group stopped with SIGTSTP (Ctrl-Z) and continued: each run finishes with exit
/// 0 and the output of an unfaulted run.
#[test]
fn job_control_is_harmless() {
    let _lock = runtime_lock();
    let dir = scratch("fault-job-control");
    let (cfg, sim) = reference(&dir, 120, 3);
    let cases: [(&str, bool); 3] = [("cont", false), ("stop", false), ("tstp", true)];
    for (case, group) in cases {
        let out = dir.join(case);
        let child = start_run(&cfg, &out, &["--workers", "2"], group);
        let launcher = Pid::from_raw(i32::try_from(child.id()).expect("pid"));
        wait_for_steps(&out, 3);
        match case {
            "cont" => {
                let _ = kill(launcher, Signal::SIGCONT);
            }
            "stop" => {
                let _ = kill(launcher, Signal::SIGSTOP);
                let _resume = Resume(launcher);
                std::thread::sleep(Duration::from_secs(2));
            }
            _ => {
                let _ = killpg(launcher, Signal::SIGTSTP);
                std::thread::sleep(Duration::from_secs(2));
                let _ = killpg(launcher, Signal::SIGCONT);
            }
        }
        let (o, err) = finish(child);
        assert!(o.status.success(), "{case}: {err}");
        assert_same_as_sim(&sim, &out, case);
        assert!(out.join("summary.json").exists(), "{case}");
    }
}

/// SIGHUP to the launcher alone, and SIGQUIT to the whole group: the run stops cleanly, as with
/// Ctrl-C. Nothing is left running, none of the run's services is left, every exit is in
/// events.csv, and the coordinator does not search on for workers that were told to leave.
#[test]
fn hangup_and_quit_stop_the_run_cleanly() {
    let _lock = runtime_lock();
    let dir = scratch("fault-hangup");
    let cfg = long_config(&dir);
    for (signal, group) in [(Signal::SIGHUP, false), (Signal::SIGQUIT, true)] {
        let out = dir.join(signal.as_str());
        let run_id = format!("test-{}-{}", signal.as_str(), std::process::id());
        let child = start_run(&cfg, &out, &["--workers", "2", "--run-id", &run_id], group);
        let launcher = Pid::from_raw(i32::try_from(child.id()).expect("pid"));
        wait_for_steps(&out, 3);
        if group {
            killpg(launcher, signal).expect("signal the group");
        } else {
            kill(launcher, signal).expect("signal the launcher");
        }
        let (o, err) = finish(child);
        assert_eq!(o.status.code(), Some(1), "{signal}: {err}");
        assert!(err.contains(&format!("stopped by {signal}")), "{err}");
        assert!(!err.contains("no worker alive"), "{err}");
        assert!(!err.contains("panicked"), "{err}");
        assert_eq!(wait_until_gone(&out), Vec::<String>::new(), "{signal}");
        assert_eq!(
            fimrh_ipc::services_of_run(&run_id),
            Vec::<String>::new(),
            "{signal}: services left behind"
        );
        let events = read(&out.join("events.csv"));
        for (role, pid) in processes(&out) {
            assert!(
                events
                    .lines()
                    .any(|l| l.contains(&format!(",{role},{pid},")) && l.contains("exited")),
                "{signal}: the exit of {role} is logged: {events}"
            );
        }
    }
}

/// A launcher killed with SIGKILL takes its processes with it: each notices, leaves, and
/// removes its resources, so none of the run's services is left; the run id is free again.
#[test]
fn a_killed_launcher_takes_its_processes_with_it() {
    let _lock = runtime_lock();
    let dir = scratch("fault-launcher");
    let cfg = long_config(&dir);
    let out = dir.join("run");
    let run_id = format!("test-launcher-{}", std::process::id());
    let mut child = start_run(&cfg, &out, &["--workers", "2", "--run-id", &run_id], false);
    wait_for_steps(&out, 3);
    child.kill().expect("SIGKILL the launcher");
    let _ = child.wait();
    assert_eq!(wait_until_gone(&out), Vec::<String>::new(), "orphans");
    assert_eq!(
        fimrh_ipc::services_of_run(&run_id),
        Vec::<String>::new(),
        "services left behind"
    );
}

/// The coordinator, the world or the estimator stopped with SIGSTOP: the launcher says at once
/// which process is stopped, and when a peer gives up waiting, the failure names the stopped
/// process, not the one that gave up.
#[test]
fn a_stopped_pipeline_process_is_found_and_named() {
    let _lock = runtime_lock();
    let dir = scratch("fault-silent");
    let cfg = quick_config(&dir, |c| {
        c.steps = 100_000;
        c.planner.horizon = 3;
        c.runtime.timeout_s = 4.0;
    });
    for role in ["coordinator", "world", "estimator"] {
        let out = dir.join(role);
        let (o, err) = run_signalling(
            &cfg,
            &out,
            &["--workers", "1", "--restart-estimator", "false"],
            3,
            role,
            Signal::SIGSTOP,
        );
        assert_eq!(o.status.code(), Some(1), "{role}: {err}");
        assert!(
            err.contains(&format!("the {role} process (pid"))
                && err.contains("is stopped (SIGSTOP or Ctrl-Z)"),
            "{role}: found: {err}"
        );
        assert!(
            err.contains(&format!("the {role} process has been stopped")),
            "{role}: named in the failure: {err}"
        );
    }
}

/// A worker killed again and again is restarted up to the limit, then dropped from the pool:
/// the run goes on without it and gives the output of an unfaulted run.
#[test]
fn a_worker_that_keeps_dying_is_dropped_and_the_run_goes_on() {
    let _lock = runtime_lock();
    let dir = scratch("fault-worker-dies");
    let (cfg, sim) = reference(&dir, 300, 4);
    let out = dir.join("run");
    let mut child = start_run(&cfg, &out, &["--workers", "2"], false);
    wait_for_steps(&out, 2);
    let mut killed = Vec::new();
    for _ in 0..=fimrh_launch::RESTART_LIMIT {
        let start = Instant::now();
        let pid = loop {
            let pid = pid_of(&out, "worker-1");
            if !killed.contains(&pid) {
                break pid;
            }
            assert!(
                child.try_wait().expect("launcher").is_none(),
                "the run ended before worker-1 was killed {} times",
                fimrh_launch::RESTART_LIMIT + 1
            );
            assert!(start.elapsed() < PATIENCE, "worker-1 was not restarted");
            std::thread::sleep(Duration::from_millis(5));
        };
        kill(pid, Signal::SIGKILL).expect("kill worker-1");
        killed.push(pid);
    }
    let (o, err) = finish(child);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("dropped from the pool"), "{err}");
    let events = read(&out.join("events.csv"));
    assert!(events.contains("dropped from the pool"), "{events}");
    assert_same_as_sim(&sim, &out, "worker dropped");
}

/// The estimator killed as the run ends (its files are written; the coordinator may or may not
/// have its last estimate yet): whether it is restarted or not, the run finishes with exit 0
/// and the output of an unfaulted run, without waiting out a timeout.
#[test]
fn an_estimator_killed_as_the_run_ends_is_not_a_failure() {
    let _lock = runtime_lock();
    let dir = scratch("fault-estimator-end");
    let (cfg, sim) = reference(&dir, 40, 4);
    let out = dir.join("run");
    let child = start_run(&cfg, &out, &["--workers", "2", "--timeout-s", "30"], false);
    let start = Instant::now();
    while !out.join("estimates.csv").exists() {
        assert!(start.elapsed() < PATIENCE, "estimates.csv never came");
        std::thread::sleep(Duration::from_millis(1));
    }
    let _ = kill(pid_of(&out, "estimator"), Signal::SIGKILL);
    let (o, err) = finish(child);
    assert!(o.status.success(), "{err}");
    assert!(!err.contains("nothing arrived"), "{err}");
    assert_same_as_sim(&sim, &out, "estimator killed at the end");
}

/// A second run with the id of a running one, or into its folder, is refused at once (exit 2),
/// naming the id or the folder; the first goes on.
#[test]
fn a_busy_run_id_or_folder_is_refused_at_once() {
    let _lock = runtime_lock();
    let dir = scratch("fault-busy");
    let cfg = long_config(&dir);
    let first = dir.join("first");
    let run_id = format!("test-busy-{}", std::process::id());
    let child = start_run(
        &cfg,
        &first,
        &["--workers", "1", "--run-id", &run_id],
        false,
    );
    wait_for_steps(&first, 2);
    let c = cfg.to_str().expect("utf-8");
    let other = dir.join("other");
    let o = fimrh(&[
        "run",
        c,
        "--out",
        other.to_str().expect("utf-8"),
        "--run-id",
        &run_id,
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(&format!("--run-id {run_id}")),
        "{}",
        stderr(&o)
    );
    let f = first.to_str().expect("utf-8");
    for args in [
        vec!["run", c, "--out", f, "--workers", "1"],
        vec!["sim", c, "--out", f],
    ] {
        let o = fimrh(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(
            stderr(&o).contains("another fimrh process is writing into this folder"),
            "{args:?}: {}",
            stderr(&o)
        );
    }
    let pid = Pid::from_raw(i32::try_from(child.id()).expect("pid"));
    kill(pid, Signal::SIGINT).expect("stop the first run");
    let (o, err) = finish(child);
    assert_eq!(
        o.status.code(),
        Some(1),
        "the first run was stopped, not broken: {err}"
    );
    assert!(err.contains("stopped by SIGINT"), "{err}");
    assert!(logged_steps(&first) >= 2, "the first run's log is its own");
}

/// A new run into a folder of an earlier one removes the earlier one's files first: a run that
/// then fails leaves no summary.json (or other final file) that looks like its own. An --out
/// that is a file, or cannot be written, is refused (exit 2) before anything runs.
#[test]
fn a_run_never_leaves_an_earlier_runs_files_and_refuses_an_unusable_folder() {
    let _lock = runtime_lock();
    let dir = scratch("fault-old-files");
    let (cfg, sim) = reference(&dir, 400, 4);
    // The sim's folder: every final file of a run is there.
    let (o, err) = run_killing(&cfg, &sim, &["--workers", "1"], 2, "world");
    assert_eq!(o.status.code(), Some(1), "{err}");
    for f in [
        "summary.json",
        "trajectory.csv",
        "estimates.csv",
        "truth.csv",
    ] {
        assert!(
            !sim.join(f).exists(),
            "{f} of the earlier run is still there"
        );
    }
    let file = dir.join("a-file");
    std::fs::write(&file, "x").expect("write");
    let c = cfg.to_str().expect("utf-8");
    let under = file.join("sub");
    for out in [
        &file,
        &under,
        &PathBuf::from("/proc/fimrh-cannot-write-here"),
    ] {
        let o = out.to_str().expect("utf-8");
        for args in [
            vec!["run", c, "--out", o],
            vec!["sim", c, "--out", o],
            vec!["experiment", c, "--out", o, "--realizations", "1"],
        ] {
            let r = fimrh(&args);
            let err = stderr(&r);
            assert_eq!(r.status.code(), Some(2), "{args:?}: {err}");
            assert!(err.contains(&format!("--out {o}")), "{args:?}: {err}");
        }
    }
}

/// A closed stderr (a reader that left) does not end a run: it completes with exit 0 and its
/// files; a closed stdout makes `plan` fail with exit 1, not a panic.
#[test]
fn closed_output_does_not_panic_or_fail_a_run() {
    let _lock = runtime_lock();
    let dir = scratch("fault-closed-stderr");
    let (cfg, sim) = reference(&dir, 20, 3);
    let out = dir.join("run");
    // A pipe whose reader is gone before the process starts: every write fails (EPIPE).
    let closed = || {
        let (reader, writer) = nix::unistd::pipe().expect("pipe");
        drop(reader);
        Stdio::from(writer)
    };
    let status = Command::new(env!("CARGO_BIN_EXE_fimrh"))
        .arg("run")
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .args(["--workers", "2"])
        .current_dir(root())
        .stdout(closed())
        .stderr(closed())
        .status()
        .expect("runs");
    assert_eq!(status.code(), Some(0));
    assert_same_as_sim(&sim, &out, "closed stderr");
    let o = Command::new(env!("CARGO_BIN_EXE_fimrh"))
        .args(["plan", "--problem", "tests/fixtures/problem-dp-t3.json"])
        .current_dir(root())
        .stdout(closed())
        .output()
        .expect("runs");
    assert!(
        stderr(&o).contains("cannot write the answer"),
        "{}",
        stderr(&o)
    );
}

/// What a process killed while it creates its iceoryx2 resources leaves, and iceoryx2 never
/// removes: a dead node whose folder holds an unfinished (0600) service tag, a zero-length shared
/// memory segment still in its creation mode (0200), and an unfinished (0600) service config.
/// The next `fimrh run` removes them and runs cleanly. Everything here lives under a private
/// iceoryx2 root and prefix (iceoryx2 reads `config/iceoryx2.toml` from the working directory
/// first), so the host's own iceoryx2 files are never touched.
#[test]
fn leftovers_of_killed_iceoryx2_processes_are_removed_at_start() {
    use std::os::unix::fs::PermissionsExt;
    let _lock = runtime_lock();
    let dir = scratch("fault-leftovers");
    let (cfg, sim) = reference(&dir, 6, 3);
    let here = dir.join("cwd");
    let iox = dir.join("iceoryx2");
    let prefix = format!("fimrhtest{}_", std::process::id());
    std::fs::create_dir_all(here.join("config")).expect("cwd");
    std::fs::write(
        here.join("config/iceoryx2.toml"),
        format!(
            "[global]\nroot-path = \"{}/\"\nprefix = \"{prefix}\"\n",
            iox.display()
        ),
    )
    .expect("iceoryx2 config");
    let fimrh_in = |args: &[&str]| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_fimrh"));
        c.args(args).current_dir(&here);
        c
    };
    // A dead node: a world started by hand, killed once its node holds services.
    let c = cfg.to_str().expect("utf-8");
    let w = dir.join("world");
    let mut world = fimrh_in(&[
        "service",
        "world",
        c,
        "--out",
        w.to_str().expect("utf-8"),
        "--run-id",
        "leftover",
    ])
    .stderr(Stdio::null())
    .spawn()
    .expect("world starts");
    let nodes = iox.join("nodes");
    let start = Instant::now();
    let node_dir = loop {
        let found = std::fs::read_dir(&nodes).ok().and_then(|rd| {
            rd.flatten().map(|e| e.path()).find(|p| {
                p.is_dir()
                    && std::fs::read_dir(p).is_ok_and(|mut f| {
                        f.any(|e| {
                            e.is_ok_and(|e| e.path().to_string_lossy().ends_with(".service_tag"))
                        })
                    })
            })
        });
        if let Some(d) = found {
            break d;
        }
        assert!(
            start.elapsed() < PATIENCE,
            "the world never opened its services"
        );
        std::thread::sleep(Duration::from_millis(5));
    };
    std::thread::sleep(Duration::from_millis(200));
    world.kill().expect("SIGKILL the world");
    let _ = world.wait();
    let plant = |path: &Path, mode: u32| {
        std::fs::write(path, "").expect("plant");
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode)).expect("mode");
    };
    let tag = node_dir.join(format!("{prefix}00ff00ff.service_tag"));
    plant(&tag, 0o600);
    let segment = PathBuf::from(format!("/dev/shm/{prefix}0123abcd.dynamic"));
    plant(&segment, 0o200);
    std::fs::create_dir_all(iox.join("services")).expect("services");
    let service = iox
        .join("services")
        .join(format!("{prefix}feedbeef.service"));
    plant(&service, 0o600);
    // The repair removes a file still in its creation mode only once its creator must be gone.
    std::thread::sleep(fimrh_ipc::repair::AGE + Duration::from_millis(500));

    let out = dir.join("run");
    let mut run = fimrh_in(&[
        "run",
        c,
        "--out",
        out.to_str().expect("utf-8"),
        "--workers",
        "1",
    ])
    .stderr(Stdio::piped())
    .spawn()
    .expect("run starts");
    let start = Instant::now();
    while run.try_wait().expect("run").is_none() {
        if start.elapsed() > 2 * PATIENCE {
            let _ = run.kill();
            panic!("the run did not finish: a leftover made it wait");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let (o, err) = finish(run);
    // iceoryx2 keeps its node counter segment for good: remove what this test's prefix made.
    if let Ok(shm) = std::fs::read_dir("/dev/shm") {
        for e in shm.flatten() {
            if e.file_name().to_string_lossy().starts_with(&prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    assert!(o.status.success(), "{err}");
    assert!(!err.contains("could not be removed"), "{err}");
    assert!(err.contains("removed"), "says what it removed: {err}");
    for p in [&tag, &segment, &service, &node_dir] {
        assert!(!p.exists(), "{} is still there: {err}", p.display());
    }
    assert_same_as_sim(&sim, &out, "after the repair");
}

/// A process started by hand that takes a role of a run (`fimrh service ROLE … --run-id ID`,
/// with no launcher), SIGKILLed on drop: the external program of `--world external` and
/// `--planner external`.
struct Taker(Child);

impl Taker {
    fn start(role: &str, cfg: &Path, out: &Path, run_id: &str, extra: &[&str]) -> Self {
        let child = Command::new(env!("CARGO_BIN_EXE_fimrh"))
            .args(["service", role])
            .arg(cfg)
            .arg("--out")
            .arg(out)
            .args(["--run-id", run_id])
            .args(extra)
            .current_dir(root())
            .stderr(Stdio::null())
            .spawn()
            .expect("the external role's process starts");
        Taker(child)
    }

    fn kill(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Drop for Taker {
    fn drop(&mut self) {
        self.kill();
    }
}

/// The steps of an estimates.csv (lines after the header, one per sensor and step).
fn estimate_steps(text: &str, sensors: usize) -> usize {
    text.lines().skip(1).count() / sensors
}

/// A program that took an external role (the world, then the planner) gets SIGKILL mid-run:
/// the launcher sees its node die, stops the run at once (exit 1) naming the external role, not
/// the processes that waited for it, and the estimator keeps estimates.csv for the steps done,
/// which are those of `fimrh sim` so far. The timeout (60 s) is not what ends the run: its
/// message never appears.
#[test]
fn a_dead_external_role_stops_the_run_and_keeps_the_steps_done() {
    let _lock = runtime_lock();
    let dir = scratch("fault-external");
    let (cfg, sim) = reference(&dir, 400, 3);
    let sensors = quick().world.sensors;
    let reference = read(&sim.join("estimates.csv"));
    for (flag, role, node, extra) in [
        ("--world", "world", "fimrh-world", vec![]),
        (
            "--planner",
            "coordinator",
            "fimrh-coordinator",
            vec!["--workers", "0"],
        ),
    ] {
        let out = dir.join(format!("run-{role}"));
        let own = dir.join(format!("taker-{role}"));
        let run_id = format!("test-external-{role}-{}", std::process::id());
        let child = start_run(
            &cfg,
            &out,
            &[flag, "external", "--run-id", &run_id, "--workers", "1"],
            false,
        );
        let mut taker = Taker::start(role, &cfg, &own, &run_id, &extra);
        // The world's measurement log: in its own folder for an external world, in the run's
        // for a run's world.
        let log = if role == "world" { &own } else { &out };
        wait_for_steps(log, 4);
        taker.kill();
        let (o, err) = finish(child);
        assert_eq!(o.status.code(), Some(1), "{role}: {err}");
        assert!(
            err.contains(&format!("the external {role} is gone")),
            "{role}: names the role: {err}"
        );
        assert!(err.contains(node), "{role}: names the node: {err}");
        assert!(
            !err.contains("nothing arrived"),
            "{role}: not a timeout: {err}"
        );
        let kept = read(&out.join("estimates.csv"));
        let steps = estimate_steps(&kept, sensors);
        assert!(steps >= 3, "{role}: {steps} step(s) kept:\n{kept}");
        assert!(
            reference.starts_with(&kept),
            "{role}: the steps kept are not those of `fimrh sim`:\n{kept}"
        );
        assert!(
            err.contains("step(s) done"),
            "{role}: says what is kept: {err}"
        );
        assert_eq!(
            fimrh_ipc::services_held_of_run(&run_id),
            Vec::<String>::new(),
            "{role}: services left behind"
        );
    }
}

/// With a limit on open files too low for the run (`ulimit -n 64`), `fimrh run` refuses to
/// start (exit 2), naming the limit and what the run needs, instead of failing with iceoryx2's
/// `InternalFailure`.
#[test]
fn too_low_a_limit_on_open_files_is_refused_at_start() {
    let dir = scratch("fault-nofile");
    let out = dir.join("run");
    let o = Command::new("sh")
        .args(["-c", "ulimit -n 64 && exec \"$@\"", "_"])
        .arg(env!("CARGO_BIN_EXE_fimrh"))
        .args(["run", "config/quick.toml", "--out"])
        .arg(&out)
        .current_dir(root())
        .output()
        .expect("sh runs");
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("ulimit -n"), "{err}");
    assert!(err.contains("is 64"), "names the limit: {err}");
    assert!(!err.contains("InternalFailure"), "{err}");
    assert!(!out.join("events.csv").exists(), "nothing was started");
}

/// True if this process may make a mount namespace and mount a tmpfs in it (root).
fn can_unshare() -> bool {
    Command::new("unshare")
        .args(["-m", "--propagation", "private", "sh", "-c"])
        .arg("mount -t tmpfs -o size=64k fimrh-probe /dev/shm")
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// `sh -c script _ args…` in a private mount namespace (the mounts it makes vanish with it).
fn in_namespace(script: &str, args: &[&str]) -> Output {
    Command::new("unshare")
        .args(["-m", "--propagation", "private", "sh", "-c", script, "_"])
        .args(args)
        .current_dir(root())
        .output()
        .expect("unshare runs")
}

/// /dev/shm too small for the run's services (a private 512 KiB tmpfs on it, in a mount
/// namespace of its own): the run is refused at start with exit 2, naming /dev/shm, its free
/// space and the need, instead of its processes dying of SIGBUS. A /dev/shm of just the
/// launcher's estimate is enough: the run finishes with the output of `fimrh sim`. Needs root
/// (skipped otherwise).
#[test]
fn a_small_dev_shm_is_refused_at_start_and_the_estimate_is_enough() {
    if !can_unshare() {
        eprintln!("skipped: needs root and `unshare -m`");
        return;
    }
    let dir = scratch("fault-shm");
    let (cfg, sim) = reference(&dir, 30, 3);
    const SCRIPT: &str = "mount -t tmpfs -o size=$1 fimrh-shm /dev/shm && mkdir -p /tmp/iceoryx2 \
                          && mount -t tmpfs fimrh-iox /tmp/iceoryx2 && shift && exec \"$@\"";
    let bin = env!("CARGO_BIN_EXE_fimrh");
    let c = cfg.to_str().expect("utf-8");
    let out = dir.join("small");
    let o = in_namespace(
        SCRIPT,
        &["512k", bin, "run", c, "--out", out.to_str().expect("utf-8")],
    );
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("/dev/shm has 512 KiB free"), "{err}");
    assert!(err.contains("need about"), "{err}");
    assert!(!err.contains("SIGBUS"), "{err}");
    for workers in [2, 8] {
        let mut config = quick();
        config.steps = 30;
        config.planner.horizon = 3;
        config.runtime.workers = workers;
        let need = fimrh_launch::preflight::shm_need(&config)
            .bytes
            .div_ceil(1024);
        let out = dir.join(format!("fits-{workers}"));
        let w = workers.to_string();
        let size = format!("{need}k");
        let o = in_namespace(
            SCRIPT,
            &[
                &size,
                bin,
                "run",
                c,
                "--out",
                out.to_str().expect("utf-8"),
                "--workers",
                &w,
                "--wait",
                "spin",
            ],
        );
        assert!(
            o.status.success(),
            "{workers} workers in {size}: {}",
            stderr(&o)
        );
        assert_same_as_sim(
            &sim,
            &out,
            &format!("{workers} workers in {size} of /dev/shm"),
        );
    }
}

/// The estimator's final write fails for want of room (the run folder a small tmpfs, in a mount
/// namespace of its own, with room for everything written before but not for estimates.csv):
/// the estimator exits with 3, is not restarted (no restart would find more room, and each would
/// replay the whole run), and the run ends at once with exit 1, naming the file and the cause.
/// Needs root (skipped otherwise).
#[test]
fn a_failed_final_write_is_not_restarted() {
    if !can_unshare() {
        eprintln!("skipped: needs root and `unshare -m`");
        return;
    }
    let _lock = runtime_lock();
    let dir = scratch("fault-enospc");
    // estimates.csv (5 numbers per sensor and step) is about twice the measurement log: 24
    // sensors and 120 steps make it about 216 KiB, and all the run writes before it about
    // 150 KiB; 256 KiB hold the one, not both.
    let cfg = quick_config(&dir, |c| {
        c.steps = 120;
        c.world.sensors = 24;
        c.planner.horizon = 1;
    });
    let out = dir.join("run");
    let saved = dir.join("saved");
    std::fs::create_dir_all(&out).expect("out");
    std::fs::create_dir_all(&saved).expect("saved");
    const SCRIPT: &str = "mount -t tmpfs -o size=256k fimrh-out \"$1\" && \"$2\" run \"$3\" \
                          --out \"$1\" --workers 1; rc=$?; cp \"$1\"/events.csv \"$4\"/; exit $rc";
    let o = in_namespace(
        SCRIPT,
        &[
            out.to_str().expect("utf-8"),
            env!("CARGO_BIN_EXE_fimrh"),
            cfg.to_str().expect("utf-8"),
            saved.to_str().expect("utf-8"),
        ],
    );
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("estimates.csv"), "names the file: {err}");
    assert!(err.contains("No space left on device"), "says why: {err}");
    assert!(err.contains("could not write its final files"), "{err}");
    assert!(!err.contains("restarting it"), "{err}");
    let events = read(&saved.join("events.csv"));
    let estimator: Vec<&str> = events
        .lines()
        .filter(|l| l.split(',').nth(1) == Some("estimator"))
        .collect();
    assert!(
        estimator.iter().any(|l| l.contains("exit status: 3")),
        "{events}"
    );
    assert!(
        !estimator.iter().any(|l| l.contains("restarted (")),
        "restarted: {events}"
    );
}
