//! `fimrh bench runtime`: the closed loop of `fimrh run` against `fimrh sim`, and the pool.

use crate::{exe, us, BenchError};
use fimrh_core::config::Config;
use fimrh_core::plan::Method;
use fimrh_core::stats::{median, quantile};
use fimrh_run::dir::{self, EstimatorRow, PlannerRow, Summary, WorldRow};
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Run `fimrh args…` to the end.
fn fimrh(args: &[String]) -> Result<(), BenchError> {
    let o = Command::new(exe()?)
        .args(args)
        .output()
        .map_err(|e| BenchError::Run {
            args: args.join(" "),
            why: e.to_string(),
        })?;
    if !o.status.success() {
        return Err(BenchError::Run {
            args: args.join(" "),
            why: String::from_utf8_lossy(&o.stderr).into_owned(),
        });
    }
    Ok(())
}

/// The paper's config with `steps` steps and horizon `horizon`, written into `dir`.
fn config_file(dir: &Path, steps: usize, horizon: usize) -> Result<PathBuf, BenchError> {
    let mut c = Config::paper();
    c.steps = steps;
    c.planner.horizon = horizon;
    let name = format!("bench-t{horizon}-s{steps}.toml");
    let text = toml::to_string(&c).map_err(|e| BenchError::Run {
        args: String::new(),
        why: format!("cannot encode the config: {e}"),
    })?;
    dir::write_atomic(dir, &name, &text)?;
    Ok(dir.join(name))
}

/// Per step of a run folder: (compute, wall), compute = the estimator's and the planner's
/// seconds of that step, wall = the world's step; steps matched by number.
fn steps_of(dir: &Path) -> Result<(Vec<f64>, Vec<f64>), BenchError> {
    let world: Vec<WorldRow> = dir::read(dir, dir::WORLD_LOG)?;
    let est: HashMap<usize, f64> = dir::read::<EstimatorRow>(dir, dir::ESTIMATOR_LOG)?
        .into_iter()
        .map(|r| (r.step, r.seconds))
        .collect();
    let mut plan: HashMap<usize, f64> = HashMap::new();
    for r in dir::read::<PlannerRow>(dir, dir::PLANNER_LOG)? {
        *plan.entry(r.step).or_default() += r.seconds;
    }
    let mut compute = Vec::with_capacity(world.len());
    let mut wall = Vec::with_capacity(world.len());
    for w in &world {
        let Some(e) = est.get(&w.step) else {
            return Err(dir::DirError::Parse {
                file: dir::ESTIMATOR_LOG.into(),
                line: 0,
                what: format!("has no row for step {} of world.csv", w.step),
            }
            .into());
        };
        compute.push(e + plan.get(&w.step).copied().unwrap_or(0.0));
        wall.push(w.seconds);
    }
    Ok((compute, wall))
}

/// Median one-way latency (µs) of the measurement, estimate and move hops of a run folder.
fn hops(dir: &Path) -> Result<String, BenchError> {
    let m: Vec<f64> = dir::read::<EstimatorRow>(dir, dir::ESTIMATOR_LOG)?
        .iter()
        .filter_map(|r| r.measurement_latency)
        .collect();
    let e: Vec<f64> = dir::read::<PlannerRow>(dir, dir::PLANNER_LOG)?
        .iter()
        .filter_map(|r| r.estimate_latency)
        .collect();
    let w: Vec<f64> = dir::read::<WorldRow>(dir, dir::WORLD_LOG)?
        .iter()
        .filter_map(|r| r.move_latency)
        .collect();
    Ok(format!(
        "{} / {} / {}",
        us(median(&m)),
        us(median(&e)),
        us(median(&w))
    ))
}

/// The runtime table: closed-loop runs of `steps` steps in `out`, then the pool's speedup.
/// The table is also written to `out/bench.md`.
pub fn run(out: &Path, steps: usize) -> Result<String, BenchError> {
    if steps < 2 {
        return Err(BenchError::Usage("--steps must be at least 2".into()));
    }
    let mut s = String::from("| method | wait | sim step (ms) | run step (ms) | overhead per step (µs, median) | p90 (µs) | hops: measurement / estimate / move (µs, median) |\n|---|---|---|---|---|---|---|\n");
    for (method, horizon) in [(Method::Prune, 5), (Method::Dp, 4)] {
        let cfg = config_file(out, steps, horizon)?;
        let sim_dir = out.join(format!("sim-{method}"));
        let c = cfg.display().to_string();
        fimrh(&[
            "sim".into(),
            c.clone(),
            "--out".into(),
            sim_dir.display().to_string(),
            "--method".into(),
            method.name().into(),
        ])?;
        let t = Summary::read(&sim_dir)?.timings;
        let sim_step = (t.plan_seconds_median + t.estimate_seconds_median) * 1e3;
        for wait in ["spin", "event"] {
            let dir = out.join(format!("run-{method}-{wait}"));
            fimrh(&[
                "run".into(),
                c.clone(),
                "--out".into(),
                dir.display().to_string(),
                "--method".into(),
                method.name().into(),
                "--wait".into(),
                wait.into(),
                "--workers".into(),
                "2".into(),
            ])?;
            let (compute, wall) = steps_of(&dir)?;
            let overhead: Vec<f64> = wall.iter().zip(&compute).map(|(w, c)| w - c).collect();
            let _ = writeln!(
                s,
                "| {method} (T = {horizon}) | {wait} | {sim_step:.3} | {:.3} | {} | {} | {} |",
                median(&wall) * 1e3,
                us(median(&overhead)),
                us(quantile(&overhead, 0.9)),
                hops(&dir)?
            );
        }
    }
    let cfg = config_file(out, 6, 5)?;
    let mut per = Vec::new();
    for workers in [1, 2] {
        let dir = out.join(format!("pool-{workers}"));
        fimrh(&[
            "run".into(),
            cfg.display().to_string(),
            "--out".into(),
            dir.display().to_string(),
            "--method".into(),
            "dp".into(),
            "--workers".into(),
            workers.to_string(),
        ])?;
        let steps: Vec<f64> = dir::read::<PlannerRow>(&dir, dir::PLANNER_LOG)?
            .iter()
            .filter(|r| r.agent == 0)
            .map(|r| r.seconds)
            .collect();
        per.push(median(&steps));
    }
    let _ = writeln!(
        s,
        "\n| dp, T = 5 | 1 worker | 2 workers | speedup |\n|---|---|---|---|\n| planner step (ms, median of 5) | {:.1} | {:.1} | {:.2}× |",
        per[0] * 1e3,
        per[1] * 1e3,
        per[0] / per[1]
    );
    dir::write_atomic(out, "bench.md", &s)?;
    Ok(s)
}
