//! `fimrh experiment` on config/quick.toml: every file, and the paper's headline claim that the
//! receding-horizon methods localise better than random motion; and the `[team_experiment]`
//! sweep, checked against facts that do not come from its code (the rounding rule of equal
//! measurements, the optimality of the joint search, the ½ guarantee of sequential planning
//! under −log det).

use crate::common::{agent, fimrh, quick_config, read, scratch, stderr};
use fimrh_core::config::{Budget, TeamExperimentConfig};
use fimrh_core::fisher::Criterion;
use fimrh_core::team::Coordination;
use std::collections::HashMap;

#[test]
fn quick_experiment_writes_everything_and_rh_beats_random() {
    let out = scratch("experiment");
    let o = fimrh(&[
        "experiment",
        "config/quick.toml",
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    for f in [
        "runs.csv",
        "costs.csv",
        "timing.csv",
        "report.md",
        "trajectories.svg",
        "trajectories.png",
        "costs.svg",
        "costs.png",
        "location_error.svg",
        "location_error.png",
        "gamma_error.svg",
        "gamma_error.png",
        "k_error.svg",
        "k_error.png",
    ] {
        let len = std::fs::metadata(out.join(f)).map(|m| m.len()).unwrap_or(0);
        assert!(len > 0, "{f} missing or empty");
    }
    let runs = read(&out.join("runs.csv"));
    let mut lines = runs.lines();
    assert_eq!(
        lines.next(),
        Some("realization,method,sensor,loc_error,gamma_error,k_error")
    );
    let mut loc: HashMap<String, Vec<f64>> = HashMap::new();
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        loc.entry(f[1].to_string())
            .or_default()
            .push(f[3].parse().expect("number"));
    }
    let median = |v: &Vec<f64>| {
        let mut v = v.clone();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    assert_eq!(loc.len(), 5);
    let random = median(&loc["random"]);
    for m in ["prune", "dp", "dp_s"] {
        assert!(
            median(&loc[m]) < random,
            "{m}: median {} vs random {random}",
            median(&loc[m])
        );
    }
    let report = read(&out.join("report.md"));
    assert!(report.contains("| dp |") && report.contains("relative to dp"));
}

/// A config/quick.toml with three agents, T = 1, `steps` steps, 2 realizations and a
/// `[team_experiment]` section over every team size, scheme, budget and two criteria. T = 1
/// keeps the joint searches of 3 agents (24³ team plans) short.
fn team_config(dir: &std::path::Path, steps: usize) -> std::path::PathBuf {
    quick_config(dir, |c| {
        c.steps = steps;
        c.realizations = 2;
        c.planner.horizon = 1;
        c.agents = vec![
            agent([100.0, -100.0, 50.0]),
            agent([-100.0, 100.0, 50.0]),
            agent([-100.0, -100.0, 50.0]),
        ];
        c.team_experiment = Some(TeamExperimentConfig {
            agents: vec![3, 1, 2],
            coordination: Coordination::ALL.to_vec(),
            budget: vec![Budget::Steps, Budget::Measurements],
            criterion: vec![Criterion::AOptimal, Criterion::DOptimal],
        });
    })
}

/// Parse a csv into rows of (header → value).
fn csv_rows(text: &str) -> Vec<HashMap<String, String>> {
    let mut lines = text.lines();
    let head: Vec<String> = lines
        .next()
        .expect("header")
        .split(',')
        .map(str::to_string)
        .collect();
    lines
        .map(|l| {
            head.iter()
                .cloned()
                .zip(l.split(',').map(str::to_string))
                .collect()
        })
        .collect()
}

#[test]
fn team_experiment_sweeps_teams_schemes_and_budgets() {
    let dir = scratch("team-experiment");
    let steps = 6;
    let cfg = team_config(&dir, steps);
    let out = dir.join("out");
    let o = fimrh(&[
        "experiment",
        cfg.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let mut files = vec![
        "runs.csv".to_string(),
        "costs.csv".to_string(),
        "cost_per_step.csv".to_string(),
        "report.md".to_string(),
    ];
    for what in ["location_error", "gamma_error", "costs"] {
        for budget in ["steps", "measurements"] {
            for criterion in ["a_optimal", "d_optimal"] {
                for ext in ["svg", "png"] {
                    files.push(format!("{what}_{budget}_{criterion}.{ext}"));
                }
            }
        }
    }
    for f in &files {
        let len = std::fs::metadata(out.join(f)).map(|m| m.len()).unwrap_or(0);
        assert!(len > 0, "{f} missing or empty");
    }

    // The runs: one agent once (both budgets give it 6 steps); 2 agents every scheme at 6
    // steps and at round(6 / 2) = 3; 3 agents every scheme at 6 and round(6 / 3) = 2 steps.
    let mut expected: Vec<(String, String, String)> =
        vec![("1".into(), "single".into(), "6".into())];
    for (n, short) in [("2", "3"), ("3", "2")] {
        for scheme in ["independent", "sequential", "rounds", "joint"] {
            for s in ["6", short] {
                expected.push((n.into(), scheme.into(), s.into()));
            }
        }
    }
    expected.sort();
    let runs = csv_rows(&read(&out.join("runs.csv")));
    for criterion in ["a_optimal", "d_optimal"] {
        let mut got: Vec<(String, String, String)> = runs
            .iter()
            .filter(|r| r["criterion"] == criterion)
            .map(|r| {
                (
                    r["agents"].clone(),
                    r["coordination"].clone(),
                    r["steps"].clone(),
                )
            })
            .collect();
        // 2 realizations × 5 sensors per run.
        assert_eq!(got.len(), expected.len() * 10, "{criterion}");
        got.sort();
        got.dedup();
        assert_eq!(got, expected, "{criterion}");
    }
    for r in &runs {
        let n: usize = r["agents"].parse().expect("agents");
        let s: usize = r["steps"].parse().expect("steps");
        assert_eq!(r["measurements"], (n * s).to_string());
    }

    // Costs: one row per step; the joint optimum, measured for the team schemes other than
    // `joint` at every planning step (all but the last step), is never beaten; under −log det,
    // planning in turn keeps at least half of the joint information gain.
    let costs = csv_rows(&read(&out.join("costs.csv")));
    let num = |r: &HashMap<String, String>, k: &str| -> f64 { r[k].parse().expect(k) };
    let mut measured = 0;
    let mut first_step_joint: HashMap<(usize, String, String, String), f64> = HashMap::new();
    let mut first_step_planned: HashMap<(usize, String, String, String, String), f64> =
        HashMap::new();
    for r in &costs {
        let n: usize = r["agents"].parse().expect("agents");
        let s: usize = r["steps"].parse().expect("steps");
        let step: usize = r["step"].parse().expect("step");
        assert!(step < s);
        assert_eq!(r["measurements"], (n * (step + 1)).to_string());
        let last = step + 1 == s;
        assert_eq!(r["planned_cost"].is_empty(), last, "{r:?}");
        let scheme = r["coordination"].as_str();
        let gap_expected = n >= 2 && scheme != "joint" && !last;
        assert_eq!(!r["joint_cost"].is_empty(), gap_expected, "{r:?}");
        let key = (
            n,
            r["realization"].clone(),
            r["criterion"].clone(),
            r["steps"].clone(),
        );
        if n >= 2 && step == 0 {
            first_step_planned.insert(
                (
                    n,
                    key.1.clone(),
                    key.2.clone(),
                    key.3.clone(),
                    scheme.to_string(),
                ),
                num(r, "planned_cost"),
            );
        }
        if !gap_expected {
            continue;
        }
        measured += 1;
        let (base, planned, joint) = (
            num(r, "base_cost"),
            num(r, "planned_cost"),
            num(r, "joint_cost"),
        );
        assert!(
            planned >= joint - 1e-9 * joint.abs(),
            "{scheme} beat the joint optimum: {planned} < {joint}"
        );
        assert!(joint < base, "the joint plan adds information");
        if r["criterion"] == "d_optimal" && scheme != "independent" {
            assert!(
                base - planned >= 0.5 * (base - joint) - 1e-9,
                "{scheme}: gain {} below half of {}",
                base - planned,
                base - joint
            );
        }
        if step == 0 {
            first_step_joint.insert(key, joint);
        }
    }
    // 2 realizations × 2 criteria × 3 schemes × (2 agents: 5 + 2, 3 agents: 5 + 1 planning
    // steps).
    assert_eq!(measured, 2 * 2 * 3 * (7 + 6));
    // At the first planning step every run of one team size is in the same state (same starts,
    // same first measurements), so the `joint` runs' own plan costs what the joint search found
    // in the others' runs, and no scheme's plan costs less.
    for ((n, real, criterion, s, scheme), planned) in &first_step_planned {
        let joint = first_step_joint[&(*n, real.clone(), criterion.clone(), s.clone())];
        if scheme == "joint" {
            assert!(
                (planned - joint).abs() <= 1e-9 * joint.abs(),
                "{planned} vs {joint}"
            );
        } else {
            assert!(*planned >= joint - 1e-9 * joint.abs());
        }
    }

    // The report: no joint search was skipped, and every gap in its tables is ≥ 0 within 1e-9
    // (the min gap column is printed in full).
    let report = read(&out.join("report.md"));
    assert!(!report.contains("`joint` was skipped"), "{report}");
    let mut gap_rows = 0;
    let mut in_gap_table = false;
    for line in report.lines() {
        if line.starts_with('#') {
            in_gap_table = line.starts_with("### Gap to the joint optimum");
        }
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        // | budget | agents | scheme | planning steps | at optimum | mean | median | max | min gap | … |
        if in_gap_table && cells.len() == 13 && cells[4].parse::<usize>().is_ok() {
            assert!(cells[2] == "2" || cells[2] == "3", "{line}");
            let min_gap: f64 = cells[9].parse().expect("min gap");
            assert!(min_gap >= -1e-9, "{line}");
            gap_rows += 1;
        }
    }
    assert_eq!(gap_rows, 2 * 2 * 3 * 2, "gap rows:\n{report}");
    assert!(report.contains("The ½ guarantee holds"), "{report}");

    // Deterministic per seed: one thread gives the same results as the default pool.
    let again = dir.join("again");
    let o = fimrh(&[
        "experiment",
        cfg.to_str().expect("utf-8"),
        "--out",
        again.to_str().expect("utf-8"),
        "--jobs",
        "1",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    for f in ["runs.csv", "cost_per_step.csv"] {
        assert_eq!(read(&out.join(f)), read(&again.join(f)), "{f}");
    }
}
