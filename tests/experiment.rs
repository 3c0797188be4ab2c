//! `fimrh experiment` on config/quick.toml: every file, and the paper's headline claim that the
//! receding-horizon methods localise better than random motion; and the `[team_experiment]`
//! sweep, checked against facts that do not come from its code (the rounding rule of equal
//! measurements, the optimality of the joint search, the ½ guarantee of sequential planning
//! under −log det, `fimrh sim` of the same team placed by hand). Both sweeps run again as 3
//! shards and merged give the single-host files, timings apart.

use crate::common::{agent, fimrh, quick_config, read, scratch, stderr};
use fimrh_core::config::{Budget, Layout, TeamExperimentConfig};
use fimrh_core::fisher::Criterion;
use fimrh_core::plan::Method;
use fimrh_core::team::Coordination;
use std::collections::HashMap;
use std::path::Path;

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
        "crlb.csv",
        "trajectories.csv",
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
    assert!(
        report.contains("| final tr(F⁻¹) at the truth (with the prior) | final tr(F⁻¹) at the estimate (with the prior) | Cramér–Rao bound at the truth (without the prior) |"),
        "{report}"
    );
    assert!(!report.contains("lower than `random` ("), "{report}");
    paired_tests_section(&report, &runs);
    let dir = scratch("experiment-shards");
    shards_merge_to_the_whole(&dir, "config/quick.toml", &out);
}

/// A `[sweep]` of `planner.horizon` × `planner.plan_at` over `greedy` and `dp`: every point is
/// run, `greedy` once over the horizons (it has none), every table leads with the keys' columns,
/// each point's runs are those of the config with its values written in by hand (no sweep),
/// the report names the points, and 3 shards merge to the whole. A bad value is refused before
/// anything runs, naming the point and the key.
#[test]
fn a_sweep_runs_every_point_once_per_method_and_shards_merge_to_the_whole() {
    let dir = scratch("experiment-sweep");
    let base = |c: &mut fimrh_core::config::Config| {
        c.realizations = 3;
        c.steps = 12;
        c.planner.methods = vec![Method::Greedy, Method::Dp];
    };
    let config = quick_config(&dir, |c| {
        base(c);
        let mut t = toml::Table::new();
        t.insert(
            "planner.horizon".into(),
            toml::Value::Array(vec![2.into(), 3.into()]),
        );
        t.insert(
            "planner.plan_at".into(),
            toml::Value::Array(vec!["estimate".into(), "truth".into()]),
        );
        c.sweep = Some(t);
    });
    let out = dir.join("whole");
    let o = fimrh(&[
        "experiment",
        config.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    for f in [
        "location_error_greedy.png",
        "location_error_dp.svg",
        "trace_crlb_at_truth_dp.png",
        "trajectories.csv",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    assert!(!out.join("trajectories.png").exists());
    let crlb = read(&out.join("crlb.csv"));
    let mut lines = crlb.lines();
    assert_eq!(
        lines.next(),
        Some("planner.horizon,planner.plan_at,realization,method,trace_crlb_at_truth,trace_crlb_at_estimate,trace_crlb_at_truth_without_prior")
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    // 3 realizations × (greedy at 2 plan_at values + dp at 4 points).
    assert_eq!(rows.len(), 3 * (2 + 4), "{crlb}");
    assert!(rows.iter().all(|r| (r[3] == "greedy") == r[0].is_empty()));
    // Each point's runs are the runs of its config written by hand, without a sweep.
    for (horizon, plan_at) in [(3, "truth"), (2, "estimate")] {
        let here = dir.join(format!("by-hand-{horizon}-{plan_at}"));
        std::fs::create_dir_all(&here).expect("dir");
        let single = quick_config(&here, |c| {
            base(c);
            c.planner.horizon = horizon;
            c.planner.plan_at = if plan_at == "truth" {
                fimrh_core::config::PlanAt::Truth
            } else {
                fimrh_core::config::PlanAt::Estimate
            };
        });
        let o = fimrh(&[
            "experiment",
            single.to_str().expect("utf-8"),
            "--out",
            here.join("out").to_str().expect("utf-8"),
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        let by_hand = read(&here.join("out").join("crlb.csv"));
        let want: Vec<&str> = by_hand.lines().skip(1).collect();
        let got: Vec<String> = rows
            .iter()
            .filter(|r| r[1] == plan_at && (r[0] == horizon.to_string() || r[3] == "greedy"))
            .map(|r| r[2..].join(","))
            .collect();
        assert_eq!(got, want, "horizon {horizon}, plan_at {plan_at}");
    }
    let report = read(&out.join("report.md"));
    assert!(
        report.starts_with("# fimrh experiment: a sweep of 4 points"),
        "{report}"
    );
    assert!(report.contains("| p4 | 3 | truth |"), "{report}");
    assert!(
        report.contains(
            "| dp, planner.plan_at = truth | planner.horizon = 3 | planner.horizon = 2 |"
        ),
        "{report}"
    );
    shards_merge_to_the_whole(&dir.join("shards"), config.to_str().expect("utf-8"), &out);

    // A value that no config may have is refused at the start, naming the point and the key.
    let bad = dir.join("bad.toml");
    std::fs::write(
        &bad,
        format!(
            "{}\n[sweep]\n\"planner.horizon\" = [3, 99]\n",
            read(Path::new("config/quick.toml"))
        ),
    )
    .expect("write");
    let o = fimrh(&[
        "experiment",
        bad.to_str().expect("utf-8"),
        "--out",
        dir.join("bad").to_str().expect("utf-8"),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("point 2 of 2 (planner.horizon = 99)") && err.contains("planner.horizon:"),
        "{err}"
    );
    assert!(!dir.join("bad").join("runs.csv").exists());
}

/// Run `config` as 3 shards (one thread each) into `dir`, merge them (named in another order),
/// and check the merged folder against the single-host folder `whole`: the same files, byte for
/// byte, but for the `*_seconds` columns, the wall-time line and the report's timings.
fn shards_merge_to_the_whole(dir: &Path, config: &str, whole: &Path) {
    let parts: Vec<std::path::PathBuf> = (1..=3).map(|k| dir.join(format!("shard-{k}"))).collect();
    let mut cells: Vec<u64> = Vec::new();
    let mut total = 0;
    for (k, part) in (1..=3).zip(&parts) {
        let o = fimrh(&[
            "experiment",
            config,
            "--out",
            part.to_str().expect("utf-8"),
            "--shard",
            &format!("{k}/3"),
            "--jobs",
            "1",
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        let m: serde_json::Value =
            serde_json::from_str(&read(&part.join("manifest.json"))).expect("manifest.json");
        assert_eq!(
            (m["shard"].as_u64(), m["shards"].as_u64()),
            (Some(k), Some(3))
        );
        assert_eq!(m["fimrh_version"], env!("CARGO_PKG_VERSION"));
        total = m["total_cells"].as_u64().expect("total_cells");
        let mine: Vec<u64> = m["cells"]
            .as_array()
            .expect("cells")
            .iter()
            .map(|c| c.as_u64().expect("cell"))
            .collect();
        // Every third cell of the sweep's order, from the k-th.
        assert!(mine.iter().all(|c| c % 3 == k - 1), "shard {k}: {mine:?}");
        cells.extend(mine);
        assert!(!part.join("report.md").exists(), "a shard writes no report");
    }
    cells.sort_unstable();
    assert_eq!(
        cells,
        (0..total).collect::<Vec<_>>(),
        "disjoint, and all of them"
    );
    let merged = dir.join("merged");
    let o = fimrh(&[
        "merge",
        "--out",
        merged.to_str().expect("utf-8"),
        parts[2].to_str().expect("utf-8"),
        parts[0].to_str().expect("utf-8"),
        parts[1].to_str().expect("utf-8"),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let names = |d: &Path| -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .expect("folder")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    };
    assert_eq!(names(&merged), names(whole));
    for name in names(whole) {
        let (a, b) = (whole.join(&name), merged.join(&name));
        if name.ends_with(".csv") {
            assert_eq!(mask_seconds(&read(&a)), mask_seconds(&read(&b)), "{name}");
        } else if name == "report.md" {
            let (a, b) = (mask_report(&read(&a)), mask_report(&read(&b)));
            assert_eq!(a, b, "report.md");
            assert!(a.contains("Wall time …"), "{a}");
        } else {
            let same = std::fs::read(&a).expect("file") == std::fs::read(&b).expect("file");
            assert!(same, "{name} differs");
        }
    }
    assert!(read(&merged.join("report.md")).contains("on 3 shards (merged by `fimrh merge`)"));
}

/// A csv with every field of its `*_seconds` columns replaced by `#`.
fn mask_seconds(csv: &str) -> String {
    let mut lines = csv.lines();
    let head = lines.next().unwrap_or("");
    let timed: Vec<bool> = head.split(',').map(|c| c.ends_with("_seconds")).collect();
    let mut out = format!("{head}\n");
    for l in lines {
        let fields: Vec<&str> = l
            .split(',')
            .zip(timed.iter().chain(std::iter::repeat(&false)))
            .map(|(f, &t)| if t { "#" } else { f })
            .collect();
        out.push_str(&fields.join(","));
        out.push('\n');
    }
    out
}

/// A report with its timings masked: the wall-time line, every number of the method report's
/// planning-time section, and the team report's planning-time column.
fn mask_report(report: &str) -> String {
    let mut out = String::new();
    let (mut timing_section, mut timing_column) = (false, false);
    for line in report.lines() {
        if line.starts_with("## ") {
            timing_section = line.starts_with("## One-step planning time");
        }
        timing_column = line.starts_with('|')
            && (timing_column
                || line.contains("| planning per step (ms, mean) |")
                || line.contains("| mean planning step (ms) |"));
        let masked = if line.starts_with("Wall time") {
            "Wall time …".to_string()
        } else if timing_section {
            let mut m = String::new();
            for c in line.chars() {
                if !c.is_ascii_digit() {
                    m.push(c);
                } else if !m.ends_with('#') {
                    m.push('#');
                }
            }
            m
        } else if timing_column && !line.starts_with("|---") {
            let mut cells: Vec<&str> = line.split('|').collect();
            let last = cells.len().saturating_sub(2);
            cells[last] = " # ";
            cells.join("|")
        } else {
            line.to_string()
        };
        out.push_str(&masked);
        out.push('\n');
    }
    out
}

/// `fimrh merge` refuses, with exit code 2 and a message that says why, folders that are not
/// every shard of one sweep once: different seeds, different configs, a shard missing or given
/// twice, a folder that is no shard; and `--shard` must be K/N with 1 ≤ K ≤ N.
#[test]
fn merge_refuses_folders_that_are_not_one_sweep() {
    let dir = scratch("merge-refusals");
    let part = |name: &str, args: &[&str]| -> String {
        let out = dir.join(name);
        let out = out.to_str().expect("utf-8").to_string();
        let mut all = vec![
            "experiment",
            "config/quick.toml",
            "--out",
            &out,
            "--jobs",
            "1",
        ];
        all.extend_from_slice(args);
        let o = fimrh(&all);
        assert_eq!(o.status.code(), Some(0), "{name}: {}", stderr(&o));
        out
    };
    // One realization: 5 cells, one method each; shards 1/5 and 2/5 are `random` and `greedy`.
    let a = part("a", &["--realizations", "1", "--shard", "1/5"]);
    let seed_8 = part(
        "seed-8",
        &["--realizations", "1", "--shard", "2/5", "--seed", "8"],
    );
    let two = part(
        "two-realizations",
        &["--realizations", "2", "--shard", "2/5"],
    );
    let four = part("split-in-4", &["--realizations", "1", "--shard", "2/4"]);
    // A shard whose config.toml was edited after its run.
    let tampered = dir.join("tampered");
    std::fs::create_dir_all(&tampered).expect("tampered dir");
    for f in std::fs::read_dir(&a).expect("shard a") {
        let f = f.expect("entry").path();
        let name = f.file_name().expect("name");
        std::fs::copy(&f, tampered.join(name)).expect("copy");
    }
    let text = read(&tampered.join("config.toml"));
    std::fs::write(
        tampered.join("config.toml"),
        text.replacen("seed = ", "seed = 1", 1),
    )
    .expect("edit config.toml");
    let tampered = tampered.to_str().expect("utf-8");
    let merged = dir.join("merged");
    let m = merged.to_str().expect("utf-8");
    let not_a_shard = dir.join("empty");
    std::fs::create_dir_all(&not_a_shard).expect("empty dir");
    let empty = not_a_shard.to_str().expect("utf-8");
    for (dirs, why) in [
        (vec![&a[..], &seed_8[..]], "the shards ran different seeds"),
        (vec![&a[..], &two[..]], "the shards ran different configs"),
        (vec![&a[..]], "shard(s) 2/5, 3/5, 4/5, 5/5 missing"),
        (vec![&a[..], &a[..]], "shard 1/5 is given twice"),
        (vec![&a[..], empty], "is not a partial result folder"),
        (
            vec![&a[..], &four[..]],
            "the shards split the sweep differently",
        ),
        (vec![tampered], "the file was changed after the run"),
    ] {
        let mut args = vec!["merge", "--out", m];
        args.extend(dirs);
        let o = fimrh(&args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(why), "{args:?}: {err}");
        assert!(
            !merged.join("report.md").exists(),
            "{args:?} wrote a report"
        );
    }
    // The output folder must not be one of the partial folders.
    let o = fimrh(&["merge", "--out", &a, &a]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("is one of the partial folders"), "{err}");
    assert!(!Path::new(&a).join("report.md").exists(), "{err}");
    for bad in ["0/3", "4/3", "1/0", "3", "three", "-1/3", "2/"] {
        let o = fimrh(&[
            "experiment",
            "config/quick.toml",
            "--out",
            m,
            "--shard",
            bad,
        ]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "--shard {bad}: {err}");
        assert!(
            err.contains("--shard") && err.contains("must be K/N"),
            "{err}"
        );
    }
}

/// `fimrh merge` refuses, with exit code 2 and a message naming the part and the file, a part
/// whose result tables or manifest are not as its shard wrote them: runs.csv cut 7 bytes short,
/// trajectories.csv without its last row, timing.csv without one row, a manifest edited by
/// hand. The same parts, intact, merge.
#[test]
fn merge_refuses_parts_that_are_not_as_written() {
    let dir = scratch("merge-integrity");
    let parts: Vec<std::path::PathBuf> = (1..=2).map(|k| dir.join(format!("shard-{k}"))).collect();
    for (k, part) in (1..=2).zip(&parts) {
        let o = fimrh(&[
            "experiment",
            "config/quick.toml",
            "--out",
            part.to_str().expect("utf-8"),
            "--realizations",
            "1",
            "--shard",
            &format!("{k}/2"),
            "--jobs",
            "1",
        ]);
        assert_eq!(o.status.code(), Some(0), "shard {k}: {}", stderr(&o));
    }
    let merge = |first: &Path, out: &Path| {
        fimrh(&[
            "merge",
            "--out",
            out.to_str().expect("utf-8"),
            first.to_str().expect("utf-8"),
            parts[1].to_str().expect("utf-8"),
        ])
    };
    let o = merge(&parts[0], &dir.join("merged"));
    assert_eq!(o.status.code(), Some(0), "intact parts: {}", stderr(&o));
    // Lines of a file but the `skip`-th data line (counted from 1; 0: the last).
    let without_row = |text: &str, skip: usize| -> String {
        let mut lines: Vec<&str> = text.lines().collect();
        let i = if skip == 0 { lines.len() - 1 } else { skip };
        lines.remove(i);
        lines.iter().map(|l| format!("{l}\n")).collect()
    };
    type Edit = Box<dyn Fn(&str) -> String>;
    let cases: Vec<(&str, &str, Edit, &str)> = vec![
        (
            "runs-cut",
            "runs.csv",
            Box::new(|t: &str| t[..t.len() - 7].to_string()),
            "the file was cut short or changed after the shard was written",
        ),
        (
            "trajectory-row-lost",
            "trajectories.csv",
            Box::new(move |t: &str| without_row(t, 0)),
            "the file was cut short or changed after the shard was written",
        ),
        (
            "timing-row-lost",
            "timing.csv",
            Box::new(move |t: &str| without_row(t, 2)),
            "the file was cut short or changed after the shard was written",
        ),
        (
            "manifest-tampered",
            "manifest.json",
            Box::new(|t: &str| {
                assert!(t.contains("\"threads\": 1"), "{t}");
                t.replacen("\"threads\": 1", "\"threads\": 2", 1)
            }),
            "the manifest was changed after the shard was written",
        ),
    ];
    for (name, file, edit, why) in cases {
        let bad = dir.join(name);
        std::fs::create_dir_all(&bad).expect("folder");
        for f in std::fs::read_dir(&parts[0]).expect("shard 1") {
            let f = f.expect("entry").path();
            std::fs::copy(&f, bad.join(f.file_name().expect("name"))).expect("copy");
        }
        let text = read(&bad.join(file));
        let edited = edit(&text);
        assert_ne!(edited, text, "{name}");
        std::fs::write(bad.join(file), edited).expect("edit");
        let out = dir.join(format!("merged-{name}"));
        let o = merge(&bad, &out);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{name}: {err}");
        let named = format!("{}: ", bad.join(file).display());
        assert!(err.contains(&named) && err.contains(why), "{name}: {err}");
        assert!(err.len() < 600, "{name}: a short message: {err}");
        assert!(!out.join("report.md").exists(), "{name} wrote a report");
    }
}

/// `--shard K/N` with N beyond the bound (10,000), however large, is refused at once with exit
/// code 2 and a short message naming `--shard`, and writes no partial folder.
#[test]
fn shard_counts_beyond_the_bound_are_refused() {
    let dir = scratch("shard-bound");
    for n in ["18446744073709551615", "10000000", "1000000000"] {
        let out = dir.join(format!("n-{n}"));
        let o = fimrh(&[
            "experiment",
            "config/quick.toml",
            "--out",
            out.to_str().expect("utf-8"),
            "--shard",
            &format!("1/{n}"),
        ]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "1/{n}: {err}");
        assert!(
            err.contains("--shard") && err.contains("at most 10000"),
            "1/{n}: {err}"
        );
        assert!(err.len() < 600, "1/{n}: a short message: {err}");
        assert!(!out.join("manifest.json").exists(), "1/{n}");
    }
}

/// `sim` and `experiment` into a full filesystem stop at the start, before computing, with exit
/// code 2 and a message naming the folder and "no space left". Each runs in a private mount
/// namespace (util-linux `unshare`) on a tmpfs of 256 KiB filled up, that only it sees.
#[test]
fn a_full_disk_is_refused_at_the_start() {
    let dir = scratch("full-disk");
    let script = "mount -t tmpfs -o size=256k fimrh-full \"$1\" && \
                  { cat /dev/zero > \"$1/filler\" 2>/dev/null; shift; exec \"$@\"; }";
    let out = dir.join("out");
    for command in ["sim", "experiment"] {
        let o = std::process::Command::new("unshare")
            .args(["-rm", "sh", "-c", script, "_"])
            .arg(&dir)
            .arg(env!("CARGO_BIN_EXE_fimrh"))
            .args([command, "config/quick.toml", "--out"])
            .arg(&out)
            .current_dir(crate::common::root())
            .output()
            .expect("unshare runs (the test needs util-linux's unshare)");
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{command}: {err}");
        assert!(
            err.contains(&format!("--out {}: no space left", out.display())),
            "{command}: {err}"
        );
    }
    assert!(!out.exists(), "the tmpfs was the namespace's only");
}

/// The method sweep's paired tests on config/quick.toml (5 methods, 6 realizations): every pair
/// of methods on four measures, with median differences that runs.csv reproduces, p-values
/// the exact distribution of 6 pairs can take, Holm's adjustment over all 40, and, since 6
/// pairs cannot reach 0.05 / 40, no significant difference; beside each, the Hodges–Lehmann
/// effect, which for location error is recomputed here from runs.csv by enumerating the Walsh
/// averages of the nonzero differences (at most 6: the exact 95 % interval is then their range,
/// at confidence 1 − 2/2ⁿ where n ≤ 5).
fn paired_tests_section(report: &str, runs_csv: &str) {
    let section = report
        .split("## Paired tests between methods\n")
        .nth(1)
        .and_then(|s| s.split("\n## ").next())
        .unwrap_or_else(|| panic!("no paired-test section:\n{report}"));
    for words in [
        "Wilcoxon signed-rank test",
        "Holm–Bonferroni",
        "all 40 comparisons",
        "median over its sensors",
        "final tr F⁻¹ at the truth",
    ] {
        assert!(section.contains(words), "{words}:\n{section}");
    }
    // Per realization and method, the median over the 5 sensors of the location error.
    let mut by: HashMap<(String, String), Vec<f64>> = HashMap::new();
    for l in runs_csv.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        by.entry((f[1].to_string(), f[0].to_string()))
            .or_default()
            .push(f[3].parse().expect("number"));
    }
    let location = |m: &str, r: usize| -> f64 {
        let mut v = by[&(m.to_string(), r.to_string())].clone();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let methods = ["random", "greedy", "prune", "dp", "dp_s"];
    let mut rows = 0;
    let mut seen: Vec<(String, String)> = Vec::new();
    let mut p_adj: Vec<(f64, f64)> = Vec::new();
    for line in section.lines() {
        let c: Vec<&str> = line.split('|').map(str::trim).collect();
        // | A | B | measure | pairs | equal | median of A − B | A − B or A / B [95 % CI] |
        // Wilcoxon p | Holm-adjusted p |
        if c.len() != 11 || c[4].parse::<usize>().is_err() {
            continue;
        }
        rows += 1;
        let (a, b) = (c[1], c[2]);
        let ia = methods.iter().position(|m| *m == a).expect("method");
        let ib = methods.iter().position(|m| *m == b).expect("method");
        assert!(ia > ib, "{line}");
        assert_eq!(c[4], "6", "{line}");
        let (p, adj): (f64, f64) = (c[8].parse().expect("p"), c[9].parse().expect("adjusted"));
        assert!(p > 0.0 && p <= adj && adj <= 1.0, "{line}");
        p_adj.push((p, adj));
        if c[3] == "final tr F⁻¹ at the truth" {
            assert!(c[7].starts_with("ratio ") || c[7] == "all equal", "{line}");
        }
        if !seen.contains(&(a.to_string(), b.to_string())) {
            seen.push((a.to_string(), b.to_string()));
        }
        if c[3] != "location error (m)" {
            continue;
        }
        let mut d: Vec<f64> = (0..6).map(|r| location(a, r) - location(b, r)).collect();
        d.sort_by(f64::total_cmp);
        let median = (d[2] + d[3]) / 2.0;
        let shown: f64 = c[6].parse().expect("median difference");
        assert!(
            (shown - median).abs() <= 5e-4 + 1e-12 * median.abs(),
            "{line}: {median}"
        );
        let zeros = d.iter().filter(|x| **x == 0.0).count();
        assert_eq!(c[5], zeros.to_string(), "{line}");
        let mut abs: Vec<f64> = d.iter().map(|x| x.abs()).collect();
        abs.sort_by(f64::total_cmp);
        abs.dedup();
        if zeros == 0 && abs.len() == 6 {
            // The exact two-sided p of 6 untied pairs is a multiple of 2/64, and 2/64 when
            // every difference has the same sign.
            assert!((p * 32.0 - (p * 32.0).round()).abs() < 0.02, "{line}");
            if d.iter().all(|x| *x < 0.0) || d.iter().all(|x| *x > 0.0) {
                assert_eq!(c[8], "0.031", "{line}");
            }
        }
        if zeros == 6 {
            assert_eq!(c[8], "1.000", "{line}");
            assert_eq!(c[7], "all equal", "{line}");
        } else {
            check_effect(c[7], &d, line);
        }
    }
    assert_eq!(rows, 40, "{section}");
    assert_eq!(seen.len(), 10, "{seen:?}");
    // Holm's adjusted p never falls as the raw p rises.
    p_adj.sort_by(|x, y| x.0.total_cmp(&y.0));
    assert!(p_adj.windows(2).all(|w| w[0].1 <= w[1].1), "{p_adj:?}");
    assert!(section.contains("Significant at α = 0.05 after the Holm correction:\n\n- none."));
    for (a, b) in &seen {
        let sentence = section
            .lines()
            .find(|l| {
                l.starts_with(&format!(
                    "- no significant difference between `{a}` and `{b}` on location error ("
                ))
            })
            .unwrap_or_else(|| panic!("{a}, {b}:\n{section}"));
        for measure in ["γ error (", "K error (", "or final tr F⁻¹ at the truth ("] {
            assert!(sentence.contains(measure), "{measure}: {sentence}");
        }
        assert!(
            sentence.contains(&format!("(`{a}` / `{b}` = "))
                || sentence.contains("at the truth (equal in every realization)"),
            "{sentence}"
        );
    }
    assert!(
        section.contains("2/2^6 = 0.0312, above α/m = 0.05/40 = 0.00125"),
        "{section}"
    );
}

/// A config/quick.toml with three agents, T = 1, `steps` steps, 2 realizations and a
/// `[team_experiment]` section over every team size, scheme, budget, two criteria and both
/// layouts. T = 1 keeps the joint searches of 3 agents (24³ team plans) short.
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
            layouts: vec![Layout::Together, Layout::Listed],
        });
    })
}

/// Parse a csv into rows of (header → value).
/// The effect cell "e [lo, hi]" (or "… at c %") of a difference against the paired
/// differences `d` of the runs: the median of the Walsh averages (dᵢ + dⱼ)/2, i ≤ j, of the
/// nonzero d, and, for n ≤ 6 of them, the interval their range (the exact 95 % ranks are 1 and
/// n(n+1)/2 there), written "at" 1 − 2/2ⁿ where that is below 95 %. The numbers are written to
/// three significant digits of the largest, so each is within 0.5 % of it.
fn check_effect(cell: &str, d: &[f64], line: &str) {
    let nonzero: Vec<f64> = d.iter().copied().filter(|x| *x != 0.0).collect();
    let n = nonzero.len();
    assert!((1..=6).contains(&n), "{line}");
    let mut walsh = Vec::new();
    for i in 0..n {
        for j in i..n {
            walsh.push((nonzero[i] + nonzero[j]) / 2.0);
        }
    }
    walsh.sort_by(f64::total_cmp);
    let m = walsh.len();
    let estimate = if m % 2 == 1 {
        walsh[m / 2]
    } else {
        (walsh[m / 2 - 1] + walsh[m / 2]) / 2.0
    };
    let (lo, hi) = (walsh[0], walsh[m - 1]);
    let (numbers, level) = match cell.split_once(" at ") {
        Some((numbers, level)) => (numbers, Some(level)),
        None => (cell, None),
    };
    let want_level = 1.0 - 2.0 / f64::from(1u32 << n);
    match level {
        Some(l) => assert_eq!(l, format!("{:.1} %", 100.0 * want_level), "{line}"),
        None => assert!(want_level >= 0.95, "{line}"),
    }
    let (e, rest) = numbers.split_once(" [").expect("estimate [low, high]");
    let (l, h) = rest
        .trim_end_matches(']')
        .split_once(", ")
        .expect("low, high");
    let top = estimate.abs().max(lo.abs()).max(hi.abs());
    for (shown, want) in [(e, estimate), (l, lo), (h, hi)] {
        let shown: f64 = shown.parse().expect("number");
        assert!(
            (shown - want).abs() <= 0.005 * top + 1e-12,
            "{line}: {want} ({estimate}, [{lo}, {hi}])"
        );
    }
}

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
        "crlb.csv".to_string(),
        "report.md".to_string(),
    ];
    // The `listed` figures keep the names from before layouts.
    for what in ["location_error", "gamma_error", "costs"] {
        for layout in ["", "together_"] {
            for budget in ["steps", "measurements"] {
                for criterion in ["a_optimal", "d_optimal"] {
                    for ext in ["svg", "png"] {
                        files.push(format!("{what}_{layout}{budget}_{criterion}.{ext}"));
                    }
                }
            }
        }
    }
    for f in &files {
        let len = std::fs::metadata(out.join(f)).map(|m| m.len()).unwrap_or(0);
        assert!(len > 0, "{f} missing or empty");
    }

    // The runs: one agent once (both budgets give it 6 steps, both layouts the first start,
    // and its rows say `listed`); under each layout, 2 agents every scheme at 6 steps and at
    // round(6 / 2) = 3; 3 agents every scheme at 6 and round(6 / 3) = 2 steps.
    let mut expected: Vec<(String, String, String, String)> =
        vec![("1".into(), "single".into(), "6".into(), "listed".into())];
    for layout in ["listed", "together"] {
        for (n, short) in [("2", "3"), ("3", "2")] {
            for scheme in ["independent", "sequential", "rounds", "joint"] {
                for s in ["6", short] {
                    expected.push((n.into(), scheme.into(), s.into(), layout.into()));
                }
            }
        }
    }
    expected.sort();
    let runs_csv = read(&out.join("runs.csv"));
    assert!(
        runs_csv.starts_with("realization,agents,coordination,steps,measurements,criterion,sensor,loc_error,gamma_error,k_error,layout\n"),
        "{runs_csv}"
    );
    let runs = csv_rows(&runs_csv);
    for criterion in ["a_optimal", "d_optimal"] {
        let mut got: Vec<(String, String, String, String)> = runs
            .iter()
            .filter(|r| r["criterion"] == criterion)
            .map(|r| {
                (
                    r["agents"].clone(),
                    r["coordination"].clone(),
                    r["steps"].clone(),
                    r["layout"].clone(),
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
    let costs_csv = read(&out.join("costs.csv"));
    assert!(
        costs_csv.starts_with("realization,agents,coordination,steps,criterion,step,measurements,cost,plan_seconds,base_cost,planned_cost,joint_cost,layout\n"),
        "{costs_csv}"
    );
    let costs = csv_rows(&costs_csv);
    let num = |r: &HashMap<String, String>, k: &str| -> f64 { r[k].parse().expect(k) };
    let mut measured = 0;
    type Key = (usize, String, String, String, String);
    let mut first_step_joint: HashMap<Key, f64> = HashMap::new();
    let mut first_step_planned: HashMap<(Key, String), f64> = HashMap::new();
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
            r["layout"].clone(),
        );
        if n >= 2 && step == 0 {
            first_step_planned.insert((key.clone(), scheme.to_string()), num(r, "planned_cost"));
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
    // 2 layouts × 2 realizations × 2 criteria × 3 schemes × (2 agents: 5 + 2, 3 agents: 5 + 1
    // planning steps).
    assert_eq!(measured, 2 * 2 * 2 * 3 * (7 + 6));
    // At the first planning step every run of one team size and layout is in the same state
    // (same starts, same first measurements), so the `joint` runs' own plan costs what the
    // joint search found in the others' runs, and no scheme's plan costs less.
    assert_eq!(first_step_planned.len(), 2 * 2 * 2 * 2 * 2 * 4);
    for ((key, scheme), planned) in &first_step_planned {
        let joint = first_step_joint[key];
        if scheme == "joint" {
            assert!(
                (planned - joint).abs() <= 1e-9 * joint.abs(),
                "{planned} vs {joint}"
            );
        } else {
            assert!(*planned >= joint - 1e-9 * joint.abs());
        }
    }

    same_as_sim(&dir, &runs);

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
    assert_eq!(gap_rows, 2 * 2 * 2 * 3 * 2, "gap rows:\n{report}");
    assert!(report.contains("The ½ guarantee holds"), "{report}");
    team_paired_tests(&report);

    // As 3 shards of one thread each, merged: the same results as the default pool on one
    // host (deterministic per seed whatever --jobs is), figures and report.
    shards_merge_to_the_whole(&dir.join("shards"), cfg.to_str().expect("utf-8"), &out);
}

/// A run of the team sweep is `fimrh sim` of its team placed by hand: for each layout, 2 agents
/// or 3 under `sequential` at equal measurements (3 and 2 steps), `d_optimal`, realization 1,
/// with every agent at the first start for `together`; the final errors are the same numbers.
fn same_as_sim(dir: &std::path::Path, runs: &[HashMap<String, String>]) {
    let first = [100.0, -100.0, 50.0];
    for (layout, starts, steps) in [
        ("together", vec![first; 3], 2),
        ("together", vec![first; 2], 3),
        ("listed", vec![first, [-100.0, 100.0, 50.0]], 3),
    ] {
        let n = starts.len();
        let here = dir.join(format!("sim-{layout}-{n}"));
        std::fs::create_dir_all(&here).expect("sim dir");
        let cfg = quick_config(&here, |c| {
            c.steps = steps;
            c.realizations = 2;
            c.planner.horizon = 1;
            c.planner.coordination = Coordination::Sequential;
            c.planner.criterion = Criterion::DOptimal;
            c.agents = starts.iter().map(|&p| agent(p)).collect();
        });
        let out = here.join("out");
        let o = fimrh(&[
            "sim",
            cfg.to_str().expect("utf-8"),
            "--out",
            out.to_str().expect("utf-8"),
            "--realization",
            "1",
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        // The numbers as written: serde_json's default float parser is not exact to the last
        // bit, Rust's is.
        let summary = read(&out.join("summary.json"));
        let numbers = |key: &str| -> Vec<f64> {
            let open = format!("\"{key}\": [");
            let start = summary.find(&open).expect(key) + open.len();
            let len = summary[start..].find(']').expect("]");
            summary[start..start + len]
                .split(',')
                .map(|t| t.trim().parse().expect("number"))
                .collect()
        };
        let of_run: Vec<&HashMap<String, String>> = runs
            .iter()
            .filter(|r| {
                r["realization"] == "1"
                    && r["agents"] == n.to_string()
                    && r["coordination"] == "sequential"
                    && r["steps"] == steps.to_string()
                    && r["criterion"] == "d_optimal"
                    && r["layout"] == layout
            })
            .collect();
        for (column, key) in [("loc_error", "loc_error"), ("gamma_error", "gamma_error")] {
            let swept: Vec<f64> = of_run
                .iter()
                .map(|r| r[column].parse().expect("number"))
                .collect();
            assert_eq!(swept, numbers(key), "{layout}, {n} agents: {column}");
        }
        let crlb = csv_rows(&read(&dir.join("out").join("crlb.csv")));
        let swept: Vec<f64> = crlb
            .iter()
            .filter(|r| {
                r["realization"] == "1"
                    && r["agents"] == n.to_string()
                    && r["coordination"] == "sequential"
                    && r["steps"] == steps.to_string()
                    && r["criterion"] == "d_optimal"
                    && r["layout"] == layout
            })
            .map(|r| r["trace_crlb_at_truth"].parse().expect("number"))
            .collect();
        let key = "\"trace_crlb_at_truth\": ";
        let at = summary.find(key).expect(key) + key.len();
        let end = at + summary[at..].find([',', '\n']).expect("end");
        let truth: f64 = summary[at..end].trim().parse().expect("number");
        assert_eq!(
            swept,
            vec![truth],
            "{layout}, {n} agents: trace_crlb_at_truth"
        );
    }
}

/// The team report's paired tests: per criterion and layout, every pair of schemes of a team
/// size under a budget on three measures (2 and 3 agents: 4 schemes, 6 pairs each), 2
/// realizations each, adjusted over the whole report: 2 criteria × 2 layouts × 2 budgets × 12
/// pairs × 3.
fn team_paired_tests(report: &str) {
    let sections: Vec<&str> = report
        .split("### Paired tests between schemes\n")
        .skip(1)
        .map(|s| s.split("\n### ").next().unwrap_or(s))
        .collect();
    assert_eq!(sections.len(), 4, "{report}");
    for layout in ["listed", "together"] {
        for criterion in ["a_optimal", "d_optimal"] {
            let heading = format!("## Criterion `{criterion}`, layout `{layout}`\n");
            assert!(report.contains(&heading), "{heading}");
        }
    }
    for section in sections {
        assert!(section.contains("all 288 comparisons"), "{section}");
        let mut rows = 0;
        for line in section.lines() {
            let c: Vec<&str> = line.split('|').map(str::trim).collect();
            // | budget, agents | A | B | measure | pairs | equal | median | effect | p |
            // adjusted p |
            if c.len() != 12 || c[5].parse::<usize>().is_err() {
                continue;
            }
            rows += 1;
            assert_eq!(c[5], "2", "{line}");
            assert!(
                c[1].ends_with("2 agents") || c[1].ends_with("3 agents"),
                "{line}"
            );
            assert_ne!(c[2], c[3], "{line}");
            let (p, adj): (f64, f64) = (c[9].parse().expect("p"), c[10].parse().expect("adj"));
            assert!(p > 0.0 && p <= adj && adj <= 1.0, "{line}");
            // Two pairs: an interval at 1 − 2/2² = 50 % (or 0 % for one nonzero difference).
            assert!(
                c[8] == "all equal" || c[8].ends_with(" at 50.0 %") || c[8].ends_with(" at 0.0 %"),
                "{line}"
            );
            if c[4] == "final tr F⁻¹ at the truth" && c[8] != "all equal" {
                assert!(c[8].starts_with("ratio "), "{line}");
            }
        }
        assert_eq!(rows, 72, "{section}");
        assert!(section.contains("- none."), "{section}");
        assert!(
            section.contains("equal steps, 2 agents: no significant difference between `sequential` and `independent` on location error (")
                && section.contains("or final tr F⁻¹ at the truth ("),
            "{section}"
        );
    }
}
