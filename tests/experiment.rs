//! `fimrh experiment` on config/quick.toml: every file, and the paper's headline claim that the
//! receding-horizon methods localise better than random motion.

use crate::common::{fimrh, read, scratch, stderr};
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
