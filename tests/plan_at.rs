//! `planner.plan_at` and `planner.truncate_at_end` in the multi-process runtime: the same
//! trajectory, estimates and measurements as `fimrh sim`, byte for byte, for 0, 1 and 2
//! workers, planner.csv's costs at the estimate and at the truth, and the settings a config
//! cannot hold together refused with exit 2.

use crate::common::{fimrh, fimrh_ok, quick_config, read, runtime_lock, scratch, stderr};
use fimrh_core::config::{Belief, PlanAt};
use fimrh_run::dir::{self, PlannerRow};

#[test]
fn planning_at_the_truth_and_a_truncated_horizon_run_as_in_sim() {
    let _lock = runtime_lock();
    let dir = scratch("plan-at");
    for (method, plan_at, truncate, belief) in [
        ("dp", PlanAt::Truth, false, Belief::Point),
        ("dp", PlanAt::Truth, true, Belief::Point),
        ("prune", PlanAt::Estimate, true, Belief::Point),
        ("greedy", PlanAt::Truth, false, Belief::Point),
        ("dp", PlanAt::Estimate, false, Belief::Samples),
        ("prune", PlanAt::Estimate, false, Belief::Samples),
        ("dp_s", PlanAt::Truth, true, Belief::Samples),
        ("greedy", PlanAt::Estimate, false, Belief::Samples),
    ] {
        let cfg = quick_config(&dir, |c| {
            c.steps = 8;
            c.planner.horizon = 3;
            c.planner.plan_at = plan_at;
            c.planner.truncate_at_end = truncate;
            c.planner.belief = belief;
            c.planner.belief_samples = 3;
        });
        let cfg = cfg.to_str().expect("utf-8");
        let what = format!(
            "{method} plan_at={} truncate={truncate} belief={}",
            plan_at.as_str(),
            belief.as_str()
        );
        let sim = dir.join("sim");
        let sim_s = sim.to_str().expect("utf-8");
        fimrh_ok(&["sim", cfg, "--out", sim_s, "--method", method]);
        let summary: serde_json::Value =
            serde_json::from_str(&read(&sim.join("summary.json"))).expect("json");
        assert_eq!(summary["plan_at"], plan_at.as_str(), "{what}");
        for workers in ["0", "1", "2"] {
            let out = dir.join(format!("run-{workers}"));
            let o = out.to_str().expect("utf-8");
            fimrh_ok(&[
                "run",
                cfg,
                "--out",
                o,
                "--method",
                method,
                "--workers",
                workers,
            ]);
            for f in ["trajectory.csv", "estimates.csv"] {
                assert_eq!(
                    read(&sim.join(f)),
                    read(&out.join(f)),
                    "{what}: {f} of `run --workers {workers}` differs from `sim`"
                );
            }
            // measurements.csv: the same after the line that names the run.
            let tail = |p: &std::path::Path| {
                let text = read(&p.join("measurements.csv"));
                text.split_once('\n').map(|(_, rest)| rest.to_string())
            };
            assert_eq!(tail(&sim), tail(&out), "{what}: measurements.csv");
            check_plan_costs(&out, method, plan_at, belief, &what);
        }
    }
}

/// planner.csv holds, on every step's row, the chosen plan's cost at the estimate and at the
/// truth; for one agent and an exact search, the one the planner planned on is the plan's own
/// cost (two computations: the search's and `team::joint_cost`'s).
fn check_plan_costs(
    out: &std::path::Path,
    method: &str,
    plan_at: PlanAt,
    belief: Belief,
    what: &str,
) {
    let rows: Vec<PlannerRow> = dir::read(out, dir::PLANNER_LOG).expect("planner.csv");
    assert!(!rows.is_empty(), "{what}");
    for r in &rows {
        let (Some(at_estimate), Some(at_truth)) = (r.cost_at_estimate, r.cost_at_truth) else {
            panic!("{what}: step {} lacks a cost: {r:?}", r.step);
        };
        assert!(
            at_estimate.is_finite() && at_truth.is_finite(),
            "{what}: {r:?}"
        );
        let planned_on = match plan_at {
            PlanAt::Estimate => at_estimate,
            PlanAt::Truth => at_truth,
        };
        // The belief planner's own cost is over the draws, not at the point.
        if method == "dp" && belief == Belief::Point {
            assert!(
                (r.cost - planned_on).abs() <= 1e-9 * r.cost.abs(),
                "{what}: step {}: the plan's cost {} against its evaluation {planned_on}",
                r.step,
                r.cost
            );
        }
    }
}

#[test]
fn planning_at_the_truth_needs_fimrhs_world_and_planner() {
    let dir = scratch("plan-at-external");
    let cfg = quick_config(&dir, |c| c.planner.plan_at = PlanAt::Truth);
    let out = dir.join("out");
    let o = fimrh(&[
        "run",
        cfg.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
        "--world",
        "external",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("planner.plan_at"), "{}", stderr(&o));
    assert!(!out.join("summary.json").exists(), "refused before the run");
    let o = fimrh(&[
        "run",
        cfg.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
        "--planner",
        "external",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("external planner"), "{}", stderr(&o));
    // Draws need an invertible information and fit a problem's nodes.
    for (edit, key) in [
        (
            "belief = \"samples\"\nbelief_samples = 13\n",
            "planner.belief_samples",
        ),
        (
            "belief = \"samples\"\nbelief_samples = 0\n",
            "planner.belief_samples",
        ),
    ] {
        let text = read(&cfg).replace("[planner]\n", &format!("[planner]\n{edit}"));
        let path = dir.join("belief.toml");
        std::fs::write(&path, text).expect("config");
        let o = fimrh(&[
            "sim",
            path.to_str().expect("utf-8"),
            "--out",
            out.to_str().expect("utf-8"),
        ]);
        assert_eq!(o.status.code(), Some(2), "{edit}: {}", stderr(&o));
        assert!(stderr(&o).contains(key), "{edit}: {}", stderr(&o));
    }
    let bad = dir.join("bad.toml");
    let text = read(&cfg).replace("plan_at = \"truth\"", "plan_at = \"oracle\"");
    std::fs::write(&bad, text).expect("config");
    let o = fimrh(&[
        "sim",
        bad.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("plan_at"), "{}", stderr(&o));
}
