//! `summary.json`, and the four files of a finished run (`sim`'s output, and what `run` writes
//! after its processes are done).

use super::{
    write_atomic, write_table, DirError, EstimateRow, TruthRow, ESTIMATES, SUMMARY, TRAJECTORY,
    TRUTH,
};
use fimrh_core::closed_loop::SimResult;
use fimrh_core::config::{Config, RoleHost};
use fimrh_core::stats::median;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// `summary.json`: the final errors per sensor, tr F⁻¹ of the final information at the estimate
/// and at the truth, timings and search counts. A run with an external world has no truth: it
/// has no errors nor tr F⁻¹ at the truth, and says so in `note`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// The planner method (`external` for an external planner).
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
    /// ‖ŝ − s‖ per sensor (none without the truth).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub loc_error: Option<Vec<f64>>,
    /// |γ̂ − γ| per sensor (none without the truth).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gamma_error: Option<Vec<f64>>,
    /// |K̂ − K| per sensor (none without the truth).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k_error: Option<Vec<f64>>,
    /// The final estimate per sensor: [γ, K, x, y, z] (only without the truth; with it,
    /// estimates.csv and the errors say it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_estimate: Option<Vec<[f64; 5]>>,
    /// tr F⁻¹ of the final information at the final estimate.
    pub trace_crlb_at_estimate: f64,
    /// tr F⁻¹ of the final information at the truth (none without the truth).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trace_crlb_at_truth: Option<f64>,
    /// What the summary cannot say, and why (a run without the truth).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    /// Seconds spent planning and estimating.
    pub timings: Timings,
    /// Search counts over the run.
    pub search: Search,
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
    /// The summary of run `r` of realization `realization` of `config`. A run whose truth is
    /// unknown (`r.truth` empty: an external world) gets the final estimate instead of errors.
    pub fn of(config: &Config, realization: usize, r: &SimResult) -> Self {
        let errors = r.errors();
        let known = !r.truth.is_empty();
        let per = |f: fn(&(f64, f64, f64)) -> f64| known.then(|| errors.iter().map(f).collect());
        let external_planner = config.runtime.planner == RoleHost::External;
        Self {
            method: if external_planner {
                RoleHost::External.name().to_string()
            } else {
                r.method.name().to_string()
            },
            seed: config.seed,
            realization,
            steps: config.steps,
            agents: config.agents.len(),
            sensors: if known {
                r.truth.len()
            } else {
                r.final_estimate().len()
            },
            loc_error: per(|e| e.0),
            gamma_error: per(|e| e.1),
            k_error: per(|e| e.2),
            final_estimate: (!known).then(|| {
                r.final_estimate()
                    .iter()
                    .map(|p| [p.gamma, p.k, p.position.x, p.position.y, p.position.z])
                    .collect()
            }),
            trace_crlb_at_estimate: r.trace_crlb_at_estimate,
            trace_crlb_at_truth: known.then_some(r.trace_crlb_at_truth),
            note: (!known).then(|| {
                "the world was external, so the truth is unknown: the errors and tr F⁻¹ at the \
                 truth need it; the final estimate and tr F⁻¹ at it are what can be known"
                    .to_string()
            }),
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
