//! `fimrh sim`: one realization in process, and the files every run writes.

use crate::cli::{user, CliError};
use anyhow::{Context, Result};
use fimrh_core::config::Config;
use fimrh_core::sim::{self, SimResult};
use serde::Serialize;
use std::path::Path;

/// Run one realization with the config's method and write its files to `out`.
pub fn sim(config: &Config, realization: usize, out: &Path) -> Result<(), CliError> {
    if realization >= config.realizations {
        return Err(user(anyhow::anyhow!(
            "--realization {realization} is out of range: the config has realizations = {}",
            config.realizations
        )));
    }
    let result = sim::simulate(config, config.planner.method, realization)
        .map_err(|e| user(anyhow::Error::new(e).context("cannot plan")))?;
    write_run(out, config, realization, &result)?;
    let errors = result.errors();
    let median_loc = median(errors.iter().map(|e| e.0).collect());
    eprintln!(
        "{}: {} steps, median location error {:.2} m, tr(F⁻¹) at the truth {:.3}; wrote {}",
        result.method,
        config.steps,
        median_loc,
        result.trace_crlb_at_truth,
        out.display()
    );
    Ok(())
}

/// Create `dir` and write a file into it.
pub fn write_file(dir: &Path, name: &str, contents: &str) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let path = dir.join(name);
    std::fs::write(&path, contents).with_context(|| format!("cannot write {}", path.display()))
}

#[derive(Serialize)]
struct Summary<'a> {
    method: &'a str,
    seed: u64,
    realization: usize,
    steps: usize,
    agents: usize,
    sensors: usize,
    loc_error: Vec<f64>,
    gamma_error: Vec<f64>,
    k_error: Vec<f64>,
    trace_crlb_at_estimate: f64,
    trace_crlb_at_truth: f64,
    timings: Timings,
    search: Search,
}

#[derive(Serialize)]
struct Timings {
    plan_seconds_total: f64,
    plan_seconds_median: f64,
    estimate_seconds_total: f64,
    estimate_seconds_median: f64,
}

#[derive(Serialize)]
struct Search {
    leaves_evaluated: u64,
    leaves_skipped: u64,
    subtrees_pruned: u64,
}

/// summary.json.
pub fn summary_json(config: &Config, realization: usize, r: &SimResult) -> Result<String> {
    let errors = r.errors();
    let s = Summary {
        method: r.method.name(),
        seed: config.seed,
        realization,
        steps: config.steps,
        agents: config.agents.len(),
        sensors: r.truth.len(),
        loc_error: errors.iter().map(|e| e.0).collect(),
        gamma_error: errors.iter().map(|e| e.1).collect(),
        k_error: errors.iter().map(|e| e.2).collect(),
        trace_crlb_at_estimate: r.trace_crlb_at_estimate,
        trace_crlb_at_truth: r.trace_crlb_at_truth,
        timings: Timings {
            plan_seconds_total: r.plan_seconds.iter().sum(),
            plan_seconds_median: median(r.plan_seconds.clone()),
            estimate_seconds_total: r.estimate_seconds.iter().sum(),
            estimate_seconds_median: median(r.estimate_seconds.clone()),
        },
        search: Search {
            leaves_evaluated: r.search.leaves,
            leaves_skipped: r.search.leaves_skipped,
            subtrees_pruned: r.search.subtrees_pruned,
        },
    };
    let mut text = serde_json::to_string_pretty(&s).context("cannot encode summary.json")?;
    text.push('\n');
    Ok(text)
}

/// Write the four files of one run.
pub fn write_run(dir: &Path, config: &Config, realization: usize, r: &SimResult) -> Result<()> {
    write_file(dir, "trajectory.csv", &sim::trajectory_csv(&r.trajectory))?;
    write_file(dir, "estimates.csv", &sim::estimates_csv(&r.estimates))?;
    write_file(dir, "truth.csv", &sim::truth_csv(&r.truth))?;
    write_file(dir, "summary.json", &summary_json(config, realization, r)?)
}

/// Median of finite values (NaN if there are none).
pub fn median(v: Vec<f64>) -> f64 {
    quantile(v, 0.5)
}

/// Linear-interpolation quantile of the finite values (NaN if there are none).
pub fn quantile(mut v: Vec<f64>, q: f64) -> f64 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let pos = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    v[lo] + (v[hi] - v[lo]) * (pos - lo as f64)
}
