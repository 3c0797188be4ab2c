//! A config's settings for each part of the closed loop: the planner's, the estimator's, the move
//! set, and the planning problem of one agent.

use crate::config::{Belief, Config};
use crate::estimate::{Bounds, EstimatorSettings};
use crate::fisher::Block;
use crate::model::NodeParams;
use crate::plan::{Method, MoveSet, PlanNode, PlanProblem, PlannerSettings};
use nalgebra::Vector3;

/// Planner settings of a config for `method`.
pub fn planner_settings(config: &Config, method: Method) -> PlannerSettings {
    let p = &config.planner;
    PlannerSettings {
        method,
        horizon: p.horizon,
        discount: p.discount,
        beam: p.beam,
        beta: p.beta,
        criterion: p.criterion,
        branch_and_bound: p.branch_and_bound,
        deadline: p.deadline_ms.map(std::time::Duration::from_millis),
    }
}

/// The horizon of the planning step after `taken` steps: `planner.horizon`, or with
/// `planner.truncate_at_end` no more than the moves that remain (`steps − taken`, at least 1).
pub fn horizon_at(config: &Config, taken: usize) -> usize {
    let t = config.planner.horizon;
    if config.planner.truncate_at_end {
        t.min(config.steps.saturating_sub(taken)).max(1)
    } else {
        t
    }
}

/// Estimator settings of a config.
pub fn estimator_settings(config: &Config) -> EstimatorSettings {
    EstimatorSettings {
        solver: config.estimator.method,
        starts: config.estimator.starts,
        bounds: Bounds::from_ranges(&config.ranges()),
        objective: config.estimator.objective,
        window: config.estimator.window,
    }
}

/// The move set of a config.
pub fn move_set(config: &Config) -> MoveSet {
    MoveSet {
        step_length: config.moves.step_length,
        climb: config.moves.climb,
    }
}

/// The nodes of a planning problem of `config`: one per sensor, or with `planner.belief =
/// "samples"` one per draw of each sensor ([`crate::belief`]).
pub fn plan_nodes(config: &Config) -> usize {
    match config.planner.belief {
        Belief::Point => config.world.sensors,
        Belief::Samples => config.world.sensors * config.planner.belief_samples,
    }
}

/// The planning problem of one agent: current estimate and information, after `taken` steps.
pub fn plan_problem(
    config: &Config,
    method: Method,
    taken: usize,
    position: Vector3<f64>,
    estimate: &[NodeParams],
    noise_var: &[f64],
    information: &[Block],
) -> PlanProblem {
    PlanProblem {
        step: taken,
        position,
        nodes: estimate
            .iter()
            .zip(noise_var)
            .zip(information)
            .map(|((p, &v), f)| PlanNode {
                params: *p,
                noise_var: v,
                information: *f,
            })
            .collect(),
        moves: move_set(config),
        settings: PlannerSettings {
            horizon: horizon_at(config, taken),
            ..planner_settings(config, method)
        },
        envelope: config.envelope(),
        keep_away: Vec::new(),
    }
}
