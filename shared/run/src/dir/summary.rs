//! `summary.json`, and the four files of a finished run (`sim`'s output, and what `run` writes
//! after its processes are done).

use super::{
    write_atomic, write_table, DirError, EstimateRow, TruthRow, ESTIMATES, SUMMARY, TRAJECTORY,
    TRUTH,
};
use fimrh_core::closed_loop::SimResult;
use fimrh_core::config::Config;
use fimrh_core::stats::median;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// `summary.json`: the final errors per sensor, tr F⁻¹ of the final information at the estimate
/// and at the truth, timings, search counts, and the fits stopped at the iteration cap.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// The planner method.
    pub method: String,
    /// The master seed.
    pub seed: u64,
    /// The realization of the seed.
    pub realization: usize,
    /// Steps per agent.
    pub steps: usize,
    /// Agents.
    pub agents: usize,
    /// Sensors.
    pub sensors: usize,
    /// ‖ŝ − s‖ per sensor.
    pub loc_error: Vec<f64>,
    /// |γ̂ − γ| per sensor.
    pub gamma_error: Vec<f64>,
    /// |K̂ − K| per sensor.
    pub k_error: Vec<f64>,
    /// tr F⁻¹ of the final information at the final estimate.
    pub trace_crlb_at_estimate: f64,
    /// tr F⁻¹ of the final information at the truth.
    pub trace_crlb_at_truth: f64,
    /// Seconds spent planning and estimating.
    pub timings: Timings,
    /// Search counts over the run.
    pub search: Search,
    /// Fits that stopped at the estimator's iteration cap over the run (sensors × steps).
    #[serde(default)]
    pub fits_capped: usize,
}

/// The `timings` of [`Summary`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Timings {
    /// Planning seconds over the run.
    pub plan_seconds_total: f64,
    /// Median planning seconds of a step.
    pub plan_seconds_median: f64,
    /// Estimation seconds over the run.
    pub estimate_seconds_total: f64,
    /// Median estimation seconds of a step.
    pub estimate_seconds_median: f64,
}

/// The `search` of [`Summary`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Search {
    /// Leaves evaluated.
    pub leaves_evaluated: u64,
    /// Leaves skipped by branch and bound.
    pub leaves_skipped: u64,
    /// Subtrees pruned.
    pub subtrees_pruned: u64,
}

impl Summary {
    /// The summary of run `r` of realization `realization` of `config`.
    pub fn of(config: &Config, realization: usize, r: &SimResult) -> Self {
        let errors = r.errors();
        Self {
            method: r.method.name().to_string(),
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
                plan_seconds_median: median(&r.plan_seconds),
                estimate_seconds_total: r.estimate_seconds.iter().sum(),
                estimate_seconds_median: median(&r.estimate_seconds),
            },
            search: Search {
                leaves_evaluated: r.search.leaves,
                leaves_skipped: r.search.leaves_skipped,
                subtrees_pruned: r.search.subtrees_pruned,
            },
            fits_capped: r.fits_capped(),
        }
    }

    /// The JSON text (pretty, with a final line end).
    pub fn to_json(&self) -> Result<String, DirError> {
        let mut text = serde_json::to_string_pretty(self).map_err(|e| DirError::Encode {
            file: SUMMARY.to_string(),
            what: e.to_string(),
        })?;
        text.push('\n');
        Ok(text)
    }

    /// Write `summary.json` into `dir` (atomically).
    pub fn write(&self, dir: &Path) -> Result<(), DirError> {
        write_atomic(dir, SUMMARY, &self.to_json()?)
    }

    /// Read `summary.json` from `dir`.
    pub fn read(dir: &Path) -> Result<Self, DirError> {
        let path = dir.join(SUMMARY);
        let text = std::fs::read_to_string(&path).map_err(|source| DirError::Io {
            path: path.clone(),
            source,
        })?;
        serde_json::from_str(&text).map_err(|e| DirError::Parse {
            file: SUMMARY.to_string(),
            line: e.line(),
            what: e.to_string(),
        })
    }
}

/// Write the four files of a finished run into `dir`: trajectory.csv, estimates.csv,
/// truth.csv and summary.json.
pub fn write_sim(
    dir: &Path,
    config: &Config,
    realization: usize,
    r: &SimResult,
) -> Result<(), DirError> {
    write_table(dir, TRAJECTORY, &r.trajectory)?;
    write_table(dir, ESTIMATES, &EstimateRow::of(&r.estimates))?;
    write_table(dir, TRUTH, &TruthRow::of(&r.truth))?;
    Summary::of(config, realization, r).write(dir)
}
