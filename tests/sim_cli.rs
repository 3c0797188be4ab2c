//! `fimrh sim`: the files it writes and their determinism.

use crate::common::{fimrh, quick_config, read, scratch, stderr};

#[test]
fn sim_writes_its_four_files_deterministically() {
    let dir = scratch("sim");
    let cfg = quick_config(&dir, |c| c.steps = 10);
    let cfg = cfg.to_str().expect("utf-8");
    let mut outputs = Vec::new();
    for run in ["a", "b"] {
        let out = dir.join(run);
        let o = fimrh(&[
            "sim",
            cfg,
            "--out",
            out.to_str().expect("utf-8"),
            "--method",
            "prune",
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        outputs.push(out);
    }
    for f in ["trajectory.csv", "estimates.csv", "truth.csv"] {
        assert_eq!(
            read(&outputs[0].join(f)),
            read(&outputs[1].join(f)),
            "{f} differs between runs"
        );
    }
    let traj = read(&outputs[0].join("trajectory.csv"));
    let mut lines = traj.lines();
    assert_eq!(lines.next(), Some("step,agent,x,y,z"));
    assert_eq!(lines.next(), Some("0,0,100,-100,50"));
    assert_eq!(traj.lines().count(), 11);
    let est = read(&outputs[0].join("estimates.csv"));
    assert!(est.starts_with("step,sensor,gamma,k,x,y,z\n"));
    assert_eq!(est.lines().count(), 1 + 10 * 5);
    let truth = read(&outputs[0].join("truth.csv"));
    assert!(truth.starts_with("sensor,gamma,k,x,y,z,noise_var\n"));
    let summary: serde_json::Value =
        serde_json::from_str(&read(&outputs[0].join("summary.json"))).expect("json");
    for key in ["loc_error", "gamma_error", "k_error"] {
        assert_eq!(summary[key].as_array().expect(key).len(), 5, "{key}");
    }
    for key in ["trace_crlb_at_estimate", "trace_crlb_at_truth"] {
        assert!(summary[key].as_f64().expect(key) > 0.0, "{key}");
    }
    assert!(
        summary["timings"]["plan_seconds_total"]
            .as_f64()
            .expect("timing")
            >= 0.0
    );
}

#[test]
fn seed_changes_the_world() {
    let dir = scratch("seed");
    let cfg = quick_config(&dir, |c| c.steps = 2);
    let cfg = cfg.to_str().expect("utf-8");
    let (a, b) = (dir.join("a"), dir.join("b"));
    for (out, seed) in [(&a, "1"), (&b, "2")] {
        let o = fimrh(&[
            "sim",
            cfg,
            "--out",
            out.to_str().expect("utf-8"),
            "--seed",
            seed,
            "--method",
            "greedy",
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    }
    assert_ne!(read(&a.join("truth.csv")), read(&b.join("truth.csv")));
}

#[test]
fn efficiency_writes_its_table_and_report() {
    let dir = scratch("efficiency");
    let cfg = quick_config(&dir, |c| c.steps = 8);
    let cfg = cfg.to_str().expect("utf-8");
    let out = dir.join("out");
    let o = out.to_str().expect("utf-8");
    let r = fimrh(&[
        "efficiency",
        cfg,
        "--out",
        o,
        "--draws",
        "20",
        "--method",
        "greedy",
    ]);
    assert_eq!(r.status.code(), Some(0), "{}", stderr(&r));
    let table = read(&out.join("efficiency.csv"));
    assert!(table.starts_with(
        "sensor,parameter,truth,mean,rmse,sqrt_crlb,ratio,on_bound,mean_error,median_error\n"
    ));
    assert_eq!(table.lines().count(), 1 + 5 * 6);
    assert!(read(&out.join("report.md")).contains("RMSE"));
    let r = fimrh(&["efficiency", cfg, "--out", o, "--draws", "1"]);
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    assert!(stderr(&r).contains("--draws"), "{}", stderr(&r));
}
