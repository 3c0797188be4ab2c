//! `fimrh sim`: the files it writes and their determinism.

use crate::common::{fimrh, quick_config, read, scratch, stderr};

#[test]
fn sim_writes_its_files_deterministically() {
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
    for f in [
        "trajectory.csv",
        "estimates.csv",
        "truth.csv",
        "measurements.csv",
    ] {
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

/// summary.json's tr F⁻¹ at the truth is with the prior, and `trace_crlb_at_truth_without_prior`
/// is the measurements' Cramér–Rao bound alone: both equal a computation by hand from
/// truth.csv and trajectory.csv (g gᵀ/σ² per measurement, the prior diag(12/(b−a)²)).
#[test]
fn the_crlb_at_the_truth_is_given_with_and_without_the_prior() {
    use fimrh_core::nalgebra::{Matrix5, Vector3, Vector5};
    let dir = scratch("sim-crlb");
    let config = crate::common::quick();
    let cfg = quick_config(&dir, |c| c.steps = 12);
    let out = dir.join("out");
    let o = fimrh(&[
        "sim",
        cfg.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stderr(&o).contains("with the prior"), "{}", stderr(&o));
    let numbers = |line: &str| -> Vec<f64> {
        line.split(',')
            .map(|v| v.parse().expect("number"))
            .collect()
    };
    let positions: Vec<Vector3<f64>> = read(&out.join("trajectory.csv"))
        .lines()
        .skip(1)
        .map(|l| {
            let v = numbers(l);
            Vector3::new(v[2], v[3], v[4])
        })
        .collect();
    assert_eq!(positions.len(), 12);
    let ranges = config.ranges();
    let (mut with, mut without) = (0.0, 0.0);
    for l in read(&out.join("truth.csv")).lines().skip(1) {
        let v = numbers(l);
        let (gamma, s, noise_var) = (v[1], Vector3::new(v[3], v[4], v[5]), v[6]);
        let mut f = Matrix5::<f64>::zeros();
        for x in &positions {
            let u = x - s;
            let d2 = u.norm_squared();
            let c = gamma / (d2 * std::f64::consts::LN_10);
            let g = Vector5::new(-d2.sqrt().log10(), 1.0, c * u.x, c * u.y, c * u.z);
            f += g * g.transpose() / noise_var;
        }
        without += f
            .try_inverse()
            .expect("12 measurements of 5 parameters")
            .trace();
        for (i, (a, b)) in ranges.iter().enumerate() {
            f[(i, i)] += 12.0 / ((b - a) * (b - a));
        }
        with += f.try_inverse().expect("invertible").trace();
    }
    let summary: serde_json::Value =
        serde_json::from_str(&read(&out.join("summary.json"))).expect("json");
    let close = |key: &str, want: f64| {
        let got = summary[key].as_f64().expect(key);
        assert!(
            (got - want).abs() <= 1e-8 * want,
            "{key}: {got} against {want}"
        );
    };
    close("trace_crlb_at_truth", with);
    close("trace_crlb_at_truth_without_prior", without);
    assert!(
        with < without,
        "the prior adds information: {with} against {without}"
    );
}
