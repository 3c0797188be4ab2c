//! A finished run rebuilt from its folder: what `fimrh run` summarises once its processes are
//! done, from the files they wrote.

use super::{
    read, DirError, EstimateRow, EstimatorRow, PlannerRow, TruthRow, ESTIMATES, ESTIMATOR_LOG,
    PLANNER_LOG, TRAJECTORY, TRUTH,
};
use fimrh_core::closed_loop::{SimResult, TrajectoryPoint};
use fimrh_core::config::{Config, RoleHost};
use fimrh_core::estimate::Positions;
use fimrh_core::fisher;
use fimrh_core::model::{NodeParams, Sensor};
use fimrh_core::nalgebra::Vector3;
use fimrh_core::plan::SearchStats;
use std::path::Path;

/// The result of the run of `config` whose files are in `dir`: the same [`SimResult`] as
/// `fimrh sim` computes in process, timings aside.
///
/// With an external world (`runtime.world`) the truth is unknown: `truth` is empty,
/// tr F⁻¹ at the truth is NaN, and tr F⁻¹ at the estimate is the estimator's last one. With an
/// external planner there is no planner.csv: no planning time or search counts.
pub fn load(config: &Config, dir: &Path) -> Result<SimResult, DirError> {
    let known = config.runtime.world == RoleHost::Process;
    let truth: Vec<Sensor> = if known {
        read::<TruthRow>(dir, TRUTH)?
            .into_iter()
            .map(|r| r.truth)
            .collect()
    } else {
        Vec::new()
    };
    let trajectory: Vec<TrajectoryPoint> = read(dir, TRAJECTORY)?;
    let mut estimates: Vec<Vec<NodeParams>> = vec![Vec::new(); config.steps];
    for r in read::<EstimateRow>(dir, ESTIMATES)? {
        estimates
            .get_mut(r.step)
            .ok_or_else(|| DirError::Parse {
                file: ESTIMATES.to_string(),
                line: 0,
                what: format!("step {} is beyond the run's {} steps", r.step, config.steps),
            })?
            .push(r.params);
    }
    let estimator: Vec<EstimatorRow> = read(dir, ESTIMATOR_LOG)?;
    let mut plan_seconds = vec![0.0; config.steps.saturating_sub(1)];
    let mut search = SearchStats::default();
    let planned: Vec<PlannerRow> = match config.runtime.planner {
        RoleHost::Process => read(dir, PLANNER_LOG)?,
        RoleHost::External => Vec::new(),
    };
    for r in planned {
        if let Some(s) = plan_seconds.get_mut(r.step) {
            *s += r.seconds;
        }
        search.merge(&SearchStats {
            leaves: r.leaves,
            leaves_skipped: r.leaves_skipped,
            subtrees_pruned: r.subtrees_pruned,
        });
    }
    let prior = config
        .estimator
        .prior
        .then(|| fisher::uniform_prior(&config.ranges()));
    let positions: Vec<Vector3<f64>> = trajectory.iter().map(|p| p.position).collect();
    let positions = Positions::from(positions.as_slice());
    let noise: Vec<f64> = truth.iter().map(|s| s.noise_var).collect();
    let truth_params: Vec<NodeParams> = truth.iter().map(|s| s.params).collect();
    let last = estimates.last().cloned().unwrap_or_default();
    let at = |params: &[NodeParams]| {
        fisher::a_optimal(&fisher::accumulated_information(
            prior, &positions, params, &noise,
        ))
    };
    let (at_estimate, at_truth) = if known {
        (at(&last), at(&truth_params))
    } else {
        (estimator.last().map_or(f64::NAN, |r| r.cost), f64::NAN)
    };
    Ok(SimResult {
        method: config.planner.method,
        trace_crlb_at_estimate: at_estimate,
        trace_crlb_at_truth: at_truth,
        truth,
        trajectory,
        rss: Vec::new(),
        estimates,
        costs: estimator.iter().map(|r| r.cost).collect(),
        plan_seconds,
        estimate_seconds: estimator.iter().map(|r| r.seconds).collect(),
        capped: estimator.iter().map(|r| r.capped).collect(),
        search,
    })
}
