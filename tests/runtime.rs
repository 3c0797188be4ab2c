//! The multi-process runtime: the determinism contract of design.md §2 (`fimrh run` with 1, 2
//! or 4 workers writes byte-identical trajectory.csv and estimates.csv to `fimrh sim`), and a
//! clean stop.

use crate::common::{fimrh, quick_config, read, scratch, stderr};

fn run_ok(args: &[&str]) {
    let o = fimrh(args);
    assert_eq!(o.status.code(), Some(0), "{args:?}: {}", stderr(&o));
}

#[test]
fn run_matches_sim_byte_for_byte_with_any_pool_size() {
    let dir = scratch("determinism");
    // T = 5 makes the pool split the tree two moves deep (576 jobs per step).
    for (method, horizon, steps) in [
        ("dp", 3, 12),
        ("dp_s", 3, 8),
        ("dp", 5, 3),
        ("prune", 3, 6),
        ("random", 3, 6),
    ] {
        let cfg = quick_config(&dir, |t| {
            t.replace("steps = 30", &format!("steps = {steps}"))
                .replace("horizon = 3", &format!("horizon = {horizon}"))
        });
        let cfg = cfg.to_str().expect("utf-8");
        let sim = dir.join(format!("sim-{method}-{horizon}"));
        run_ok(&[
            "sim",
            cfg,
            "--out",
            sim.to_str().expect("utf-8"),
            "--method",
            method,
            "--realization",
            "1",
        ]);
        for (workers, wait) in [("1", "spin"), ("2", "event"), ("4", "spin"), ("0", "event")] {
            let out = dir.join(format!("run-{method}-{horizon}-{workers}"));
            let o = out.to_str().expect("utf-8");
            run_ok(&[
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
fn run_rejects_bad_options_with_code_2() {
    let dir = scratch("run-bad");
    let o = dir.to_str().expect("utf-8");
    for args in [
        vec!["run", "--out", o, "--wait", "sometimes"],
        vec!["run", "--out", o, "--run-id", "a/b"],
        vec!["run", "--out", o, "--timeout-s", "-1"],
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
}
