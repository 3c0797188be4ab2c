//! The multi-process runtime: the determinism contract (docs/architecture.md) (`fimrh run` with 1, 2
//! or 4 workers writes byte-identical trajectory.csv and estimates.csv to `fimrh sim`), and a
//! clean stop.

use crate::common::{
    agent, fimrh, fimrh_ok, quick_config, read, runtime_lock, scratch, sim_ok, stderr,
};
use fimrh_core::team::Coordination;

#[test]
fn run_matches_sim_byte_for_byte_with_any_pool_size() {
    let _lock = runtime_lock();
    let dir = scratch("determinism");
    // T = 6 makes the pool split the tree two moves deep (576 jobs per step).
    for (method, horizon, steps) in [
        ("dp", 3, 12),
        ("dp_s", 3, 8),
        ("dp", 5, 3),
        ("dp", 6, 2),
        ("prune", 3, 6),
        ("random", 3, 6),
    ] {
        let cfg = quick_config(&dir, |c| {
            c.steps = steps;
            c.planner.horizon = horizon;
        });
        let cfg = cfg.to_str().expect("utf-8");
        let sim = dir.join(format!("sim-{method}-{horizon}"));
        fimrh_ok(&[
            "sim",
            cfg,
            "--out",
            sim.to_str().expect("utf-8"),
            "--method",
            method,
            "--realization",
            "1",
        ]);
        for (workers, wait) in [("1", "spin"), ("2", "event"), ("4", "spin"), ("0", "auto")] {
            let out = dir.join(format!("run-{method}-{horizon}-{workers}"));
            let o = out.to_str().expect("utf-8");
            fimrh_ok(&[
                "run",
                cfg,
                "--out",
                o,
                "--method",
                method,
                "--realization",
                "1",
                "--workers",
                workers,
                "--wait",
                wait,
            ]);
            for f in ["trajectory.csv", "estimates.csv"] {
                assert_eq!(
                    read(&sim.join(f)),
                    read(&out.join(f)),
                    "{method} T={horizon}: {f} of `run --workers {workers} --wait {wait}` differs from `sim`"
                );
            }
            let summary: serde_json::Value =
                serde_json::from_str(&read(&out.join("summary.json"))).expect("json");
            assert_eq!(summary["loc_error"].as_array().expect("loc").len(), 5);
        }
    }
}

#[test]
fn several_agents_run_matches_sim() {
    let _lock = runtime_lock();
    let dir = scratch("determinism-agents");
    for coordination in Coordination::ALL {
        let cfg = quick_config(&dir, |c| {
            c.steps = 6;
            c.planner.horizon = if coordination == Coordination::Joint {
                2
            } else {
                3
            };
            c.agents = vec![agent([100.0, -100.0, 50.0]), agent([-100.0, 100.0, 40.0])];
            c.planner.coordination = coordination;
        });
        let cfg = cfg.to_str().expect("utf-8");
        let sim = dir.join(format!("sim-{coordination}"));
        fimrh_ok(&["sim", cfg, "--out", sim.to_str().expect("utf-8")]);
        assert_eq!(read(&sim.join("trajectory.csv")).lines().count(), 1 + 6 * 2);
        let pools: &[&str] = if coordination == Coordination::Joint {
            // The joint search over the pool: 24 subtrees of the 2 agents × T = 2 tree.
            &["0", "1", "2", "4"]
        } else {
            &["0", "2"]
        };
        for &workers in pools {
            let out = dir.join(format!("run-{coordination}-{workers}"));
            fimrh_ok(&[
                "run",
                cfg,
                "--out",
                out.to_str().expect("utf-8"),
                "--workers",
                workers,
            ]);
            for f in ["trajectory.csv", "estimates.csv"] {
                assert_eq!(
                    read(&sim.join(f)),
                    read(&out.join(f)),
                    "{coordination}, {workers} workers: {f}"
                );
            }
        }
    }
}

/// The fixed-lag mode (`estimator.window`) folds the same measurements at the same estimates in
/// `run` as in `sim`: the same trajectory, estimates and final tr F⁻¹ (computed from every
/// measurement, whatever the estimator kept).
#[test]
fn a_fixed_lag_run_matches_sim() {
    let _lock = runtime_lock();
    let dir = scratch("determinism-window");
    let cfg = quick_config(&dir, |c| {
        c.steps = 60;
        c.planner.method = fimrh_core::plan::Method::Greedy;
        c.estimator.window = Some(10);
    });
    let sim = dir.join("sim");
    sim_ok(&cfg, &sim);
    let out = dir.join("run");
    fimrh_ok(&[
        "run",
        cfg.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
        "--workers",
        "2",
    ]);
    for f in ["trajectory.csv", "estimates.csv"] {
        assert_eq!(read(&sim.join(f)), read(&out.join(f)), "{f}");
    }
    let summary = |d: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&read(&d.join("summary.json"))).expect("json")
    };
    let (a, b) = (summary(&sim), summary(&out));
    for key in [
        "loc_error",
        "trace_crlb_at_truth",
        "trace_crlb_at_estimate",
        "trace_crlb_at_truth_without_prior",
    ] {
        assert_eq!(a[key], b[key], "summary.json's {key}");
        assert!(!a[key].is_null(), "summary.json has no {key}");
    }
}

/// The most workers a run may have (fimrh_ipc::MAX_WORKERS, over iceoryx2's default of 20
/// nodes per service) still give `fimrh sim`'s output; one more is refused up front.
#[test]
fn a_run_with_the_most_workers_matches_sim() {
    let _lock = runtime_lock();
    let dir = scratch("most-workers");
    let cfg = quick_config(&dir, |c| c.steps = 12);
    let cfg = cfg.to_str().expect("utf-8");
    let sim = dir.join("sim");
    fimrh_ok(&["sim", cfg, "--out", sim.to_str().expect("utf-8")]);
    let most = fimrh_ipc::MAX_WORKERS.to_string();
    let out = dir.join("run");
    let o = out.to_str().expect("utf-8");
    fimrh_ok(&["run", cfg, "--out", o, "--workers", &most]);
    for f in ["trajectory.csv", "estimates.csv"] {
        assert_eq!(
            read(&sim.join(f)),
            read(&out.join(f)),
            "{f} of `run --workers {most}` differs from `sim`"
        );
    }
    let more = (fimrh_ipc::MAX_WORKERS + 1).to_string();
    for args in [
        vec!["run", cfg, "--out", o, "--workers", &more],
        vec![
            "service",
            "coordinator",
            cfg,
            "--out",
            o,
            "--run-id",
            "x",
            "--workers",
            &more,
        ],
    ] {
        let r = fimrh(&args);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {}", stderr(&r));
        assert!(
            stderr(&r).contains(&format!("--workers must be at most {most}")),
            "{args:?}: {}",
            stderr(&r)
        );
    }
    let r = fimrh(&[
        "service", "worker", cfg, "--out", o, "--run-id", "x", "--index", &most,
    ]);
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    assert!(
        stderr(&r).contains("--index must be below"),
        "{}",
        stderr(&r)
    );
}

#[test]
fn run_rejects_bad_options_with_code_2() {
    let dir = scratch("run-bad");
    let o = dir.to_str().expect("utf-8");
    for args in [
        vec!["run", "--out", o, "--wait", "sometimes"],
        vec!["run", "--out", o, "--run-id", "a/b"],
        vec!["run", "--out", o, "--timeout-s", "-1"],
        vec!["run", "--out", o, "--pipeline-cpu", "100000"],
        vec!["run", "--out", o, "--pipeline-cpu", "first"],
        vec![
            "run",
            "config/quick.toml",
            "--out",
            o,
            "--realization",
            "100",
        ],
    ] {
        let r = fimrh(&args);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {}", stderr(&r));
    }
    // Each names the flag: a run id too long for iceoryx2's service names, and thread counts
    // far beyond any machine's CPUs.
    let long_id = "r".repeat(300);
    for (args, flag) in [
        (vec!["run", "--out", o, "--run-id", &long_id], "--run-id"),
        (
            vec!["run", "--out", o, "--worker-threads", "100000"],
            "--worker-threads",
        ),
        (
            vec![
                "experiment",
                "config/quick.toml",
                "--out",
                o,
                "--jobs",
                "100000",
            ],
            "--jobs",
        ),
        (
            vec![
                "plan",
                "--problem",
                "tests/fixtures/problem-dp-t3.json",
                "--threads",
                "2000",
            ],
            "--threads",
        ),
    ] {
        let r = fimrh(&args);
        let err = stderr(&r);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(flag), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

/// A legal config that cannot finish in reasonable time says so before it starts (here T = 8
/// `dp`, whose one step of one run is never planned: the run has one step).
#[test]
fn a_search_that_may_run_for_hours_is_announced() {
    let dir = scratch("effort");
    let cfg = quick_config(&dir, |c| {
        c.steps = 1;
        c.planner.horizon = 8;
    });
    let o = fimrh(&[
        "sim",
        cfg.to_str().expect("utf-8"),
        "--out",
        dir.join("out").to_str().expect("utf-8"),
    ]);
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("warning: planner.horizon = 8") && err.contains("deadline_ms"),
        "{err}"
    );
}

/// The estimator, started by hand, rejects a non-finite measurement, one from a step that is
/// not the current one and a duplicate, counts them, and estimates from the rest.
#[test]
fn estimator_rejects_bad_measurements() {
    let _lock = runtime_lock();
    use fimrh_ipc::{
        open_node, Control, Estimate, Measurement, Receiver, Sender, ServiceNames, WaitMode,
        MAX_SENSORS,
    };
    use std::time::Duration;
    let dir = scratch("estimator-bad");
    let cfg = quick_config(&dir, |c| c.steps = 2);
    let run_id = format!("test-bad-{}", std::process::id());
    let names = ServiceNames::new(&run_id);
    let node = open_node("fimrh-test-feeder").expect("node");
    let tx = Sender::<Measurement>::open(&node, &names.measurements()).expect("measurements");
    let rx = Receiver::<Estimate>::open(&node, &names.estimates()).expect("estimates");
    let control = Control::open(&node, &names.control()).expect("control");
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_fimrh"))
        .args([
            "service",
            "estimator",
            cfg.to_str().expect("utf-8"),
            "--run-id",
            &run_id,
            "--out",
        ])
        .arg(&dir)
        .args(["--wait", "event", "--timeout-s", "20"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("estimator starts");
    fimrh_ipc::wait_until(&node, "estimator", Duration::from_secs(20), || {
        tx.subscribers() >= 1
    })
    .expect("connects");
    let good = |step: u64, x: f64| Measurement {
        step,
        agent: 0,
        sensors: 5,
        position: [x, -50.0, 40.0],
        rss: [-45.0; MAX_SENSORS],
        noise_var: [3.0; MAX_SENSORS],
        sent_ns: 0,
    };
    let mut nan = good(0, 0.0);
    nan.rss[2] = f64::NAN;
    for m in [
        nan,
        good(5, 0.0),
        good(0, 10.0),
        good(0, 20.0),
        good(1, 30.0),
    ] {
        tx.send(&m).expect("send");
    }
    let e0 = rx
        .recv(&node, WaitMode::Event, Duration::from_secs(20))
        .expect("estimate 0");
    let e1 = rx
        .recv(&node, WaitMode::Event, Duration::from_secs(20))
        .expect("estimate 1");
    assert_eq!((e0.step, e1.step), (0, 1));
    assert_eq!(
        e0.positions[0],
        [10.0, -50.0, 40.0],
        "the valid step-0 measurement was used"
    );
    assert!(e1.trace.is_finite() && e1.params[..5].iter().flatten().all(|v| v.is_finite()));
    control.shutdown().expect("shutdown");
    let out = child.wait_with_output().expect("estimator exits");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    // NaN, step 5 while at step 0, and the second step-0 measurement (arrives while at step 1).
    assert!(err.contains("rejected 3 measurement(s)"), "{err}");
}

/// SIGINT to the launcher stops every process and leaves none of the run's iceoryx2 services
/// behind.
#[test]
fn interrupt_stops_everything_and_cleans_up() {
    let _lock = runtime_lock();
    let dir = scratch("interrupt");
    let cfg = quick_config(&dir, |c| {
        c.steps = 100_000;
        c.planner.horizon = 4;
    });
    let run_id = format!("test-interrupt-{}", std::process::id());
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_fimrh"))
        .args([
            "run",
            cfg.to_str().expect("utf-8"),
            "--workers",
            "2",
            "--wait",
            "event",
            "--run-id",
            &run_id,
            "--out",
        ])
        .arg(dir.join("out"))
        .spawn()
        .expect("run starts");
    let start = std::time::Instant::now();
    while fimrh_ipc::services_of_run(&run_id).len() < 8
        && start.elapsed() < std::time::Duration::from_secs(20)
    {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let running = fimrh_ipc::services_of_run(&run_id);
    assert!(
        running.iter().any(|s| s.ends_with("/measurements")),
        "services while running: {running:?}"
    );
    assert!(
        running.iter().any(|s| s.ends_with("/planner/jobs/1")),
        "services while running: {running:?}"
    );
    std::thread::sleep(std::time::Duration::from_millis(500));
    let pid = nix::unistd::Pid::from_raw(i32::try_from(child.id()).expect("pid"));
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGINT).expect("signal");
    let status = child.wait().expect("launcher exits");
    assert!(!status.success(), "an interrupted run reports failure");
    assert_eq!(
        fimrh_ipc::services_of_run(&run_id),
        Vec::<String>::new(),
        "services left behind"
    );
}

/// What a catch-up test does after the estimator has sent its first estimate: feed it and
/// collect the estimates.
type Feed<'a> = dyn Fn(
        &std::path::Path,
        &fimrh_ipc::Sender<fimrh_ipc::Measurement>,
        &fimrh_ipc::Receiver<fimrh_ipc::Estimate>,
    ) -> Vec<fimrh_ipc::Estimate>
    + 'a;

/// Start the estimator by hand for `run_id` in `dir`, waiting with `event`.
fn start_estimator(
    cfg: &std::path::Path,
    run_id: &str,
    dir: &std::path::Path,
) -> std::process::Child {
    std::process::Command::new(env!("CARGO_BIN_EXE_fimrh"))
        .args([
            "service",
            "estimator",
            cfg.to_str().expect("utf-8"),
            "--run-id",
            run_id,
            "--out",
        ])
        .arg(dir)
        .args(["--wait", "event", "--timeout-s", "20"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("estimator starts")
}

/// The world sends a step, then logs it. An estimator that starts in between must take that
/// step from the log even though it never arrives over IPC; and when the first measurement it
/// hears is ahead of the log it read, it must replay the steps before it. Either way its
/// estimates are bit for bit those of an estimator fed every step over IPC.
#[test]
fn estimator_catches_up_with_a_log_that_lags_the_sends() {
    let _lock = runtime_lock();
    use fimrh_ipc::{
        open_node, Control, Estimate, Measurement, Receiver, Sender, ServiceNames, WaitMode,
        MAX_SENSORS,
    };
    use fimrh_run::dir::measurements::MeasurementLog;
    use std::time::Duration;
    let wait = Duration::from_secs(20);
    let m = |step: u64| {
        let mut v = Measurement {
            step,
            agent: 0,
            sensors: 5,
            position: [10.0 * step as f64, -50.0 + step as f64, 40.0],
            rss: [0.0; MAX_SENSORS],
            noise_var: [3.0; MAX_SENSORS],
            sent_ns: 0,
        };
        for (j, r) in v.rss.iter_mut().take(5).enumerate() {
            *r = -40.0 - 3.0 * j as f64 - 0.7 * step as f64;
        }
        v
    };
    let node = open_node("fimrh-test-feeder").expect("node");
    let run = |name: &str, feed: &Feed<'_>| {
        let dir = scratch(name);
        let cfg = quick_config(&dir, |c| c.steps = 4);
        let run_id = format!("test-{name}-{}", std::process::id());
        let names = ServiceNames::new(&run_id);
        let tx = Sender::<Measurement>::open(&node, &names.measurements()).expect("measurements");
        let rx = Receiver::<Estimate>::open(&node, &names.estimates()).expect("estimates");
        let control = Control::open(&node, &names.control()).expect("control");
        // Step 0 was sent and logged before this estimator started (a restart).
        let mut log = MeasurementLog::create(&dir, &run_id, 5).expect("log");
        log.append_step(&[m(0)]).expect("append");
        let child = start_estimator(&cfg, &run_id, &dir);
        let first = rx.recv(&node, WaitMode::Event, wait).expect("estimate 0");
        let mut got = vec![first];
        got.extend(feed(&dir, &tx, &rx));
        control.shutdown().expect("shutdown");
        let out = child.wait_with_output().expect("estimator exits");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        drop(log);
        got
    };
    let reference = run("catch-up-ref", &|_, tx, rx| {
        (1..4)
            .map(|s| {
                tx.send(&m(s)).expect("send");
                rx.recv(&node, WaitMode::Event, wait).expect("estimate")
            })
            .collect()
    });
    let lagging = run("catch-up-lag", &|dir, tx, rx| {
        let mut log = std::fs::OpenOptions::new()
            .append(true)
            .open(dir.join(fimrh_run::dir::measurements::LOG_FILE))
            .expect("log");
        let line = |s: u64| {
            let v = m(s);
            let mut l = format!(
                "{s},0,{},{},{}",
                v.position[0], v.position[1], v.position[2]
            );
            for x in v.rss[..5].iter().chain(&v.noise_var[..5]) {
                l.push_str(&format!(",{x}"));
            }
            l.push('\n');
            l
        };
        use std::io::Write as _;
        // Step 1 was sent before the estimator subscribed: it shows up in the log only.
        log.write_all(line(1).as_bytes()).expect("log step 1");
        let e1 = rx.recv(&node, WaitMode::Event, wait).expect("estimate 1");
        // Step 2 is logged, and step 3 sent over IPC right away.
        log.write_all(line(2).as_bytes()).expect("log step 2");
        tx.send(&m(3)).expect("send");
        let e2 = rx.recv(&node, WaitMode::Event, wait).expect("estimate 2");
        let e3 = rx.recv(&node, WaitMode::Event, wait).expect("estimate 3");
        vec![e1, e2, e3]
    });
    assert_eq!(lagging.len(), 4);
    for (a, b) in lagging.iter().zip(&reference) {
        assert_eq!(a.step, b.step);
        let bits = |e: &Estimate| {
            e.params[..5]
                .iter()
                .flatten()
                .chain(e.information[..5].iter().flatten())
                .chain([&e.trace])
                .map(|v| v.to_bits())
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(a), bits(b), "step {}", a.step);
    }
    assert_eq!(
        lagging.iter().map(|e| e.step).collect::<Vec<_>>(),
        [0, 1, 2, 3]
    );
}

/// A joint search with a deadline over the pool (2 agents × T = 3, stopped after 20 ms) plans a
/// team whose cost is no better than the exact joint optimum, with a gap that reaches down to
/// it; the optimum is recomputed in process from the run's own state.
#[test]
fn a_joint_search_with_a_deadline_over_the_pool_certifies_its_gap() {
    use fimrh_core::closed_loop::PlannerRole;
    use fimrh_core::nalgebra::Vector3;
    use fimrh_core::{fisher, team};
    use fimrh_run::dir::{self, EstimateRow, PlannerRow, TruthRow};
    let _lock = runtime_lock();
    let dir = scratch("deadline-joint");
    let mut config = crate::common::quick();
    config.steps = 2;
    config.planner.horizon = 3;
    config.planner.coordination = Coordination::Joint;
    config.planner.deadline_ms = Some(20);
    config.agents = vec![agent([100.0, -100.0, 50.0]), agent([-100.0, 100.0, 40.0])];
    let cfg = crate::common::write_config(&dir, "config.toml", &config);
    let out = dir.join("run");
    fimrh_ok(&[
        "run",
        cfg.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
        "--workers",
        "2",
    ]);
    let rows: Vec<PlannerRow> = dir::read(&out, dir::PLANNER_LOG).expect("planner.csv");
    assert_eq!(rows.len(), 2, "one planning step, two agents");
    let (cost, gap) = (
        rows[0].cost,
        rows[0].gap.expect("the deadline stopped the search"),
    );
    assert!(gap >= 0.0);
    // The state the coordinator planned from: step 0's estimate and measurements.
    let truth: Vec<TruthRow> = dir::read(&out, dir::TRUTH).expect("truth");
    let noise: Vec<f64> = truth.iter().map(|t| t.truth.noise_var).collect();
    let params: Vec<_> = dir::read::<EstimateRow>(&out, dir::ESTIMATES)
        .expect("estimates")
        .into_iter()
        .filter(|r| r.step == 0)
        .map(|r| r.params)
        .collect();
    let positions: Vec<Vector3<f64>> = config.agents.iter().map(|a| a.start.into()).collect();
    let prior = Some(fisher::uniform_prior(&config.ranges()));
    let info = fisher::accumulated_information(
        prior,
        &fimrh_core::estimate::Positions::from(positions.as_slice()),
        &params,
        &noise,
    );
    let mut exact_config = config.clone();
    exact_config.planner.deadline_ms = None;
    let mut planner = PlannerRole::new(&exact_config, exact_config.planner.method, 0);
    let problems = planner.problems(1, &positions, &params, &noise, &info);
    let exact = team::joint_cost(&problems, &team::joint_search(&problems).expect("exact"));
    let tol = 1e-9 * exact.abs();
    assert!(cost >= exact - tol, "{cost} below the optimum {exact}");
    assert!(
        cost - gap <= exact + tol,
        "the gap {gap} does not reach the optimum: {cost} − {gap} > {exact}"
    );
}
