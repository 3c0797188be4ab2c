//! `fimrh estimate`: the fit of a recorded flight. Noise-free measurements along a `fimrh sim`
//! trajectory give back the truth; a run's own measurement log gives that run's estimates bit
//! for bit; bad files are refused with exit 2, naming the line.

use crate::common::{fimrh, quick_config, read, runtime_lock, scratch, stderr};

fn ok(args: &[&str]) -> String {
    let o = fimrh(args);
    assert_eq!(o.status.code(), Some(0), "{args:?}: {}", stderr(&o));
    String::from_utf8(o.stdout).expect("utf-8")
}

/// Rows of a CSV file after its header, split at commas.
fn rows(text: &str) -> Vec<Vec<f64>> {
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().expect("number")).collect())
        .collect()
}

#[test]
fn noise_free_measurements_along_a_sim_trajectory_give_back_the_truth() {
    let dir = scratch("estimate-truth");
    let cfg = quick_config(&dir, |_| {});
    let cfg = cfg.to_str().expect("utf-8");
    let sim = dir.join("sim");
    ok(&["sim", cfg, "--out", sim.to_str().expect("utf-8")]);
    let truth = rows(&read(&sim.join("truth.csv")));
    let mut csv = String::from("time,agent,x,y,z,sensor,rss,noise_var\n");
    for p in rows(&read(&sim.join("trajectory.csv"))) {
        for t in &truth {
            // The model, written out independently: μ = K − γ log10 ‖x − s‖.
            let d = ((p[2] - t[3]).powi(2) + (p[3] - t[4]).powi(2) + (p[4] - t[5]).powi(2)).sqrt();
            let rss = t[2] - t[1] * d.log10();
            csv.push_str(&format!(
                "{},{},{},{},{},{},{rss},{}\n",
                p[0] * 0.5,
                p[1],
                p[2],
                p[3],
                p[4],
                t[0],
                t[6]
            ));
        }
    }
    let flight = dir.join("flight.csv");
    std::fs::write(&flight, csv).expect("write");
    let out = dir.join("fit");
    let printed = ok(&[
        "estimate",
        cfg,
        "--measurements",
        flight.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert!(
        printed.starts_with("sensor,gamma,k,x,y,z,sd_gamma"),
        "{printed}"
    );
    let fit = rows(&read(&out.join("final.csv")));
    assert_eq!(fit.len(), truth.len());
    for (f, t) in fit.iter().zip(&truth) {
        let loc = ((f[3] - t[3]).powi(2) + (f[4] - t[4]).powi(2) + (f[5] - t[5]).powi(2)).sqrt();
        assert!(loc < 0.05, "sensor {}: {loc} m from the truth", t[0]);
        assert!((f[1] - t[1]).abs() < 1e-3, "γ {} vs {}", f[1], t[1]);
        assert!((f[2] - t[2]).abs() < 1e-2, "K {} vs {}", f[2], t[2]);
        assert!(f[6..].iter().all(|sd| sd.is_finite() && *sd > 0.0), "{f:?}");
    }
    assert_eq!(rows(&read(&out.join("estimates.csv"))).len(), 30 * 5);
    for stem in ["estimate", "cost"] {
        assert!(out.join(format!("{stem}.png")).exists());
        assert!(out.join(format!("{stem}.svg")).exists());
    }
}

#[test]
fn a_runs_measurement_log_gives_the_runs_estimates_bit_for_bit() {
    let _lock = runtime_lock();
    let dir = scratch("estimate-log");
    let cfg = quick_config(&dir, |c| c.steps = 12);
    let cfg = cfg.to_str().expect("utf-8");
    let run = dir.join("run");
    ok(&[
        "run",
        cfg,
        "--out",
        run.to_str().expect("utf-8"),
        "--workers",
        "0",
    ]);
    // measurements.csv: a line naming the run, then step,agent,x,y,z,rss_0..4,noise_var_0..4.
    let log = read(&run.join("measurements.csv"));
    let mut csv = String::from("time,agent,x,y,z,sensor,rss,noise_var\n");
    for line in log.lines().skip(2) {
        let v: Vec<&str> = line.split(',').collect();
        for j in 0..5 {
            csv.push_str(&format!(
                "{},{j},{},{}\n",
                v[..5].join(","),
                v[5 + j],
                v[10 + j]
            ));
        }
    }
    let flight = dir.join("flight.csv");
    std::fs::write(&flight, csv).expect("write");
    let out = dir.join("fit");
    ok(&[
        "estimate",
        cfg,
        "--measurements",
        flight.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert_eq!(
        read(&out.join("estimates.csv")),
        read(&run.join("estimates.csv"))
    );
    assert_eq!(
        read(&out.join("trajectory.csv")),
        read(&run.join("trajectory.csv"))
    );
}

#[test]
fn bad_flight_files_are_refused_with_exit_2_naming_the_line() {
    let dir = scratch("estimate-bad");
    let head = "time,agent,x,y,z,sensor,rss,noise_var\n";
    let good = "0,0,1,2,30,0,-40,2\n0,0,1,2,30,1,-41,2\n0,0,1,2,30,2,-42,2\n0,0,1,2,30,3,-43,2\n\
                0,0,1,2,30,4,-44,2\n";
    let no_noise = format!(
        "time,agent,x,y,z,sensor,rss\n{}",
        good.lines()
            .map(|l| format!("{}\n", l.rsplit_once(',').map_or(l, |(a, _)| a)))
            .collect::<String>()
    );
    let cases = [
        (
            "missing-column",
            "time,agent,x,y,sensor,rss\n0,0,1,2,0,-40\n".to_string(),
            "line 1",
            "no `z` column",
        ),
        (
            "nan",
            format!("{head}{good}1,0,1,2,30,0,NaN,2\n"),
            "line 7",
            "not a finite number",
        ),
        (
            "unknown-sensor",
            format!("{head}{good}1,0,1,2,30,5,-40,2\n"),
            "line 7",
            "unknown sensor 5",
        ),
        (
            "order",
            format!("{head}1,0,1,2,30,0,-40,2\n{good}"),
            "line 3",
            "out of order",
        ),
        ("no-noise", no_noise.clone(), "", "--noise-var"),
    ];
    for (name, text, line, what) in cases {
        let f = dir.join(format!("{name}.csv"));
        std::fs::write(&f, text).expect("write");
        let o = fimrh(&[
            "estimate",
            "config/quick.toml",
            "--measurements",
            f.to_str().expect("utf-8"),
            "--out",
            dir.join("out").to_str().expect("utf-8"),
        ]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{name}: {err}");
        assert!(err.contains(line) && err.contains(what), "{name}: {err}");
    }
    // The same file with the variance given on the command line is accepted.
    let f = dir.join("no-noise.csv");
    let out = dir.join("given");
    ok(&[
        "estimate",
        "config/quick.toml",
        "--measurements",
        f.to_str().expect("utf-8"),
        "--noise-var",
        "2",
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert_eq!(rows(&read(&out.join("final.csv"))).len(), 5);
    let o = fimrh(&[
        "estimate",
        "config/quick.toml",
        "--measurements",
        dir.join("absent.csv").to_str().expect("utf-8"),
        "--out",
        "x",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}
