//! `fimrh estimate`: the fit of a recorded flight. Noise-free measurements along a `fimrh sim`
//! trajectory give back the truth; a run's own measurement log gives that run's estimates bit
//! for bit; bad files are refused with exit 2, naming the line.

use crate::common::{fimrh, fimrh_ok, quick_config, read, runtime_lock, scratch, stderr};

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
    fimrh_ok(&["sim", cfg, "--out", sim.to_str().expect("utf-8")]);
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
    let printed = fimrh_ok(&[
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
    fimrh_ok(&[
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
    fimrh_ok(&[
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
    fimrh_ok(&[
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

/// A flight of 5 sensors, one agent, two steps, with a noise_var column; `edit` changes the
/// text of row `row` (0-based, after the header) before it is written.
fn flight_with(row: usize, edit: impl Fn(&str) -> String) -> String {
    let mut csv = String::from("time,agent,x,y,z,sensor,rss,noise_var\n");
    for (i, t) in (0..2).flat_map(|t| (0..5).map(move |j| (t, j))).enumerate() {
        let line = format!("{},0,{},2,30,{},{},2", t.0, 10 * t.0, t.1, -40 - t.1);
        csv.push_str(&if i == row { edit(&line) } else { line });
        csv.push('\n');
    }
    csv
}

/// `line` with field `i` (0-based) replaced by `value`.
fn set_field(line: &str, i: usize, value: &str) -> String {
    let mut v: Vec<&str> = line.split(',').collect();
    v[i] = value;
    v.join(",")
}

#[test]
fn values_beyond_the_limits_a_bom_and_a_huge_field_are_handled_naming_the_line() {
    let dir = scratch("estimate-limits");
    // Row 6 is line 8 (the header is line 1, row 0 line 2).
    let huge = format!("line 8: z `{}…` is not a number", "q".repeat(80));
    let cases: Vec<(&str, String, &str)> = vec![
        (
            "rss",
            flight_with(6, |l| set_field(l, 6, "1e305")),
            "line 8: rss: an RSS (dB) must be in [-1e6, 1e6], got 1e305",
        ),
        (
            "rss-negative",
            flight_with(6, |l| set_field(l, 6, "-1e306")),
            "line 8: rss: an RSS (dB) must be in [-1e6, 1e6], got -1e306",
        ),
        (
            "position",
            flight_with(0, |l| set_field(l, 2, "1e300")),
            "line 2: x: a measurement position's coordinate (m) must be in [",
        ),
        (
            "noise-var",
            flight_with(6, |l| set_field(l, 7, "1e-310")),
            "line 8: noise_var: σ² (dB²) must be in [1e-6, 1e6], got 1e-310",
        ),
        (
            "huge-field",
            flight_with(6, |l| set_field(l, 4, &"q".repeat(50_000_000))),
            &huge,
        ),
        (
            "huge-header",
            format!("{},time\n0\n", "c".repeat(50_000_000)),
            "line 1: the header has no `agent` column",
        ),
    ];
    for (name, text, what) in cases {
        let f = dir.join(format!("{name}.csv"));
        std::fs::write(&f, text).expect("write");
        let out = dir.join(format!("out-{name}"));
        let o = fimrh(&[
            "estimate",
            "config/quick.toml",
            "--measurements",
            f.to_str().expect("utf-8"),
            "--out",
            out.to_str().expect("utf-8"),
        ]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{name}: {err:.300}");
        assert!(err.contains(what), "{name}: {err:.300}");
        // The message is short: the path, the line, the field and the limit.
        assert!(err.len() < 400, "{name}: {} bytes", err.len());
        assert!(!out.exists(), "{name}: refused before --out is made");
    }
    // --noise-var has the same limit.
    let f = dir.join("no-noise.csv");
    let rows: String = (0..5).map(|j| format!("0,0,1,2,30,{j},-40\n")).collect();
    std::fs::write(&f, format!("time,agent,x,y,z,sensor,rss\n{rows}")).expect("write");
    let o = fimrh(&[
        "estimate",
        "config/quick.toml",
        "--measurements",
        f.to_str().expect("utf-8"),
        "--noise-var",
        "1e-310",
        "--out",
        dir.join("out").to_str().expect("utf-8"),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--noise-var: σ² (dB²) must be in [1e-6, 1e6], got 1e-310"),
        "{err}"
    );
    // A UTF-8 byte order mark before the header is skipped: the fit is that of the file
    // without it.
    let plain = flight_with(usize::MAX, str::to_string);
    let mut finals = Vec::new();
    for (name, text) in [
        ("plain", plain.clone()),
        ("bom", format!("\u{feff}{plain}")),
    ] {
        let f = dir.join(format!("{name}.csv"));
        std::fs::write(&f, text).expect("write");
        let out = dir.join(format!("out-{name}"));
        fimrh_ok(&[
            "estimate",
            "config/quick.toml",
            "--measurements",
            f.to_str().expect("utf-8"),
            "--out",
            out.to_str().expect("utf-8"),
        ]);
        finals.push(read(&out.join("final.csv")));
    }
    assert_eq!(finals[0], finals[1]);
}

#[test]
fn an_unusable_or_busy_out_is_refused_before_the_fit_and_left_as_it_was() {
    let dir = scratch("estimate-out");
    let flight = dir.join("flight.csv");
    std::fs::write(&flight, flight_with(usize::MAX, str::to_string)).expect("write");
    let estimate = |out: &std::path::Path| {
        fimrh(&[
            "estimate",
            "config/quick.toml",
            "--measurements",
            flight.to_str().expect("utf-8"),
            "--out",
            out.to_str().expect("utf-8"),
        ])
    };
    let file = dir.join("a-file");
    std::fs::write(&file, "mine").expect("write");
    for (out, what) in [
        (file.clone(), "not a folder"),
        (file.join("under"), "not a folder"),
        (file.join("under/deeper"), "not a folder"),
    ] {
        let o = estimate(&out);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{}: {err}", out.display());
        assert!(
            err.contains(&format!("--out {}: {what}", out.display())),
            "{err}"
        );
        assert!(o.stdout.is_empty(), "no fit printed");
    }
    assert_eq!(read(&file), "mine");
    // A folder another process holds (as a live run does): refused, its files untouched.
    let busy = dir.join("busy");
    let claim = fimrh_run::dir::claim(&busy, &[]).expect("this process claims it");
    let theirs = [("estimates.csv", "their estimates\n"), ("truth.csv", "t\n")];
    for (name, text) in theirs {
        std::fs::write(busy.join(name), text).expect("write");
    }
    let o = estimate(&busy);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("another fimrh process is writing into this folder"),
        "{err}"
    );
    assert!(o.stdout.is_empty(), "no fit printed");
    for (name, text) in theirs {
        assert_eq!(read(&busy.join(name)), text, "{name}");
    }
    let mut names: Vec<String> = std::fs::read_dir(&busy)
        .expect("list")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, [".fimrh.lock", "estimates.csv", "truth.csv"]);
    // Released, the folder is the fit's: the earlier run's files are removed, and it holds the
    // fit's files only.
    drop(claim);
    let o = estimate(&busy);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let mut names: Vec<String> = std::fs::read_dir(&busy)
        .expect("list")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            ".fimrh.lock",
            "cost.png",
            "cost.svg",
            "estimate.png",
            "estimate.svg",
            "estimates.csv",
            "final.csv",
            "trajectory.csv"
        ]
    );
    assert_ne!(read(&busy.join("estimates.csv")), "their estimates\n");
}

#[test]
fn inputs_inside_out_are_kept_and_never_overwritten() {
    let dir = scratch("estimate-inputs");
    let out = dir.join("run");
    std::fs::create_dir_all(&out).expect("mkdir");
    let text = flight_with(usize::MAX, str::to_string);
    // A run's folder: its measurement log (here the flight) and its config are the inputs.
    let flight = out.join("measurements.csv");
    std::fs::write(&flight, &text).expect("write");
    let cfg = out.join("config.toml");
    std::fs::write(&cfg, read(&crate::common::root().join("config/quick.toml"))).expect("write");
    std::fs::write(out.join("summary.json"), "{}").expect("write");
    let o = fimrh(&[
        "estimate",
        cfg.to_str().expect("utf-8"),
        "--measurements",
        flight.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(read(&flight), text, "the flight is kept");
    assert!(cfg.exists(), "the config is kept");
    assert!(
        !out.join("summary.json").exists(),
        "the earlier run's summary is removed"
    );
    assert!(out.join("final.csv").exists());
    // A flight named as a file the fit writes is refused, and stays.
    let named = out.join("trajectory.csv");
    std::fs::write(&named, &text).expect("write");
    let o = fimrh(&[
        "estimate",
        "config/quick.toml",
        "--measurements",
        named.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("a file the fit writes"), "{err}");
    assert_eq!(read(&named), text);
}
