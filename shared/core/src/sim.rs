//! The in-process closed loop: measure → estimate → plan → move, for N steps (the paper's
//! Algorithm 1). With several agents every agent measures once per step, all measurements go into
//! the one estimator, and the agents' plans are coordinated over the shared information as
//! `planner.coordination` says (see [`crate::team`]).

use crate::config::Config;
use crate::estimate::{Bounds, Estimator, EstimatorSettings};
use crate::fisher::{self, Block};
use crate::model::{NodeParams, Sensor};
use crate::plan::{
    self, Method, MoveSet, PlanError, PlanNode, PlanProblem, PlannerSettings, SearchStats,
};
use crate::scenario::{self, Stream, World};
use crate::team;
use nalgebra::Vector3;
use std::fmt::Write as _;
use std::time::Instant;

/// One agent's measurement position at one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryPoint {
    /// Step (0-based measurement index).
    pub step: usize,
    /// Agent index.
    pub agent: usize,
    /// Where the measurement was taken.
    pub position: Vector3<f64>,
}

/// Everything one realization produced.
#[derive(Debug, Clone)]
pub struct SimResult {
    /// The planner method used.
    pub method: Method,
    /// True sensors.
    pub truth: Vec<Sensor>,
    /// Measurement positions, by step then agent.
    pub trajectory: Vec<TrajectoryPoint>,
    /// Estimate after each step.
    pub estimates: Vec<Vec<NodeParams>>,
    /// tr(F⁻¹) at the estimate after each step.
    pub costs: Vec<f64>,
    /// Seconds spent planning at each step (all agents; none after the last step).
    pub plan_seconds: Vec<f64>,
    /// Seconds spent estimating at each step.
    pub estimate_seconds: Vec<f64>,
    /// Search counts over the run.
    pub search: SearchStats,
    /// tr(F⁻¹) of the final information at the final estimate.
    pub trace_crlb_at_estimate: f64,
    /// tr(F⁻¹) of the final information at the truth.
    pub trace_crlb_at_truth: f64,
}

impl SimResult {
    /// Final estimate.
    pub fn final_estimate(&self) -> &[NodeParams] {
        self.estimates.last().map_or(&[], |v| v.as_slice())
    }

    /// Per sensor: (‖ŝ − s‖, |γ̂ − γ|, |K̂ − K|) of the final estimate.
    pub fn errors(&self) -> Vec<(f64, f64, f64)> {
        self.truth
            .iter()
            .zip(self.final_estimate())
            .map(|(t, e)| {
                (
                    (e.position - t.params.position).norm(),
                    (e.gamma - t.params.gamma).abs(),
                    (e.k - t.params.k).abs(),
                )
            })
            .collect()
    }
}

/// trajectory.csv: `step,agent,x,y,z`, one row per measurement. Numbers are written in Rust's
/// shortest round-trip form, so the text is a pure function of the values.
pub fn trajectory_csv(points: &[TrajectoryPoint]) -> String {
    let mut s = String::from("step,agent,x,y,z\n");
    for p in points {
        let _ = writeln!(
            s,
            "{},{},{},{},{}",
            p.step, p.agent, p.position.x, p.position.y, p.position.z
        );
    }
    s
}

/// estimates.csv: `step,sensor,gamma,k,x,y,z`, the estimate after each step.
pub fn estimates_csv(estimates: &[Vec<NodeParams>]) -> String {
    let mut s = String::from("step,sensor,gamma,k,x,y,z\n");
    for (step, est) in estimates.iter().enumerate() {
        for (j, e) in est.iter().enumerate() {
            let _ = writeln!(
                s,
                "{step},{j},{},{},{},{},{}",
                e.gamma, e.k, e.position.x, e.position.y, e.position.z
            );
        }
    }
    s
}

/// truth.csv: `sensor,gamma,k,x,y,z,noise_var`.
pub fn truth_csv(truth: &[Sensor]) -> String {
    let mut s = String::from("sensor,gamma,k,x,y,z,noise_var\n");
    for (j, t) in truth.iter().enumerate() {
        let p = &t.params;
        let _ = writeln!(
            s,
            "{j},{},{},{},{},{},{}",
            p.gamma, p.k, p.position.x, p.position.y, p.position.z, t.noise_var
        );
    }
    s
}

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

/// Estimator settings of a config.
pub fn estimator_settings(config: &Config) -> EstimatorSettings {
    EstimatorSettings {
        solver: config.estimator.method,
        starts: config.estimator.starts,
        bounds: Bounds::from_ranges(&config.ranges()),
    }
}

/// The move set of a config.
pub fn move_set(config: &Config) -> MoveSet {
    MoveSet {
        step_length: config.moves.step_length,
        climb: config.moves.climb,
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
        settings: planner_settings(config, method),
    }
}

/// What the team planned after one step: handed to the observer of [`simulate_observed`].
#[derive(Debug, Clone, Copy)]
pub struct PlannedStep<'a> {
    /// Steps taken so far (the plan moves the agents for step `taken`, 0-based).
    pub taken: usize,
    /// Every agent's planning problem on the shared information.
    pub problems: &'a [PlanProblem],
    /// The coordinated plans, one per agent.
    pub plans: &'a [plan::Plan],
}

/// Run realization `realization` of `config` with `method`, in process.
pub fn simulate(
    config: &Config,
    method: Method,
    realization: usize,
) -> Result<SimResult, PlanError> {
    simulate_observed(config, method, realization, |_| Ok::<(), PlanError>(()))
}

/// [`simulate`], calling `observe` after every planning step (outside the timed planning, so
/// what it does shows in no timing). An error from `observe` ends the run.
pub fn simulate_observed<F, E>(
    config: &Config,
    method: Method,
    realization: usize,
    mut observe: F,
) -> Result<SimResult, E>
where
    F: FnMut(&PlannedStep<'_>) -> Result<(), E>,
    E: From<PlanError>,
{
    let mut world = World::new(config, realization);
    let truth = world.sensors().to_vec();
    let noise_var: Vec<f64> = truth.iter().map(|s| s.noise_var).collect();
    let mut estimator = Estimator::new(
        estimator_settings(config),
        noise_var.clone(),
        config.estimator.prior,
    );
    let mut planner_rng = scenario::rng(config.seed, realization, Stream::Planner);
    let agents = config.agents.len();
    let mut out = SimResult {
        method,
        truth,
        trajectory: Vec::with_capacity(config.steps * agents),
        estimates: Vec::with_capacity(config.steps),
        costs: Vec::with_capacity(config.steps),
        plan_seconds: Vec::with_capacity(config.steps),
        estimate_seconds: Vec::with_capacity(config.steps),
        search: SearchStats::default(),
        trace_crlb_at_estimate: f64::INFINITY,
        trace_crlb_at_truth: f64::INFINITY,
    };
    let mut rss = vec![0.0; config.world.sensors];
    for step in 0..config.steps {
        for agent in 0..agents {
            world.measure_into(agent, &mut rss);
            let x = world.agents()[agent];
            estimator.add(x, &rss);
            out.trajectory.push(TrajectoryPoint {
                step,
                agent,
                position: x,
            });
        }
        let t0 = Instant::now();
        estimator.update();
        out.estimate_seconds.push(t0.elapsed().as_secs_f64());
        let information = estimator.information();
        out.costs.push(fisher::a_optimal(&information));
        out.estimates.push(estimator.estimate().to_vec());
        if step + 1 == config.steps {
            break;
        }
        let t0 = Instant::now();
        let problems: Vec<PlanProblem> = world
            .agents()
            .iter()
            .map(|&x| {
                plan_problem(
                    config,
                    method,
                    step + 1,
                    x,
                    estimator.estimate(),
                    &noise_var,
                    &information,
                )
            })
            .collect();
        let plans = team::plan_team(
            &problems,
            config.planner.coordination,
            config.planner.rounds,
            |p| plan::plan(p, &mut planner_rng),
        )?;
        let mut chosen = Vec::with_capacity(agents);
        for p in &plans {
            out.search.merge(&p.stats);
            chosen.push(p.moves[0]);
        }
        out.plan_seconds.push(t0.elapsed().as_secs_f64());
        observe(&PlannedStep {
            taken: step + 1,
            problems: &problems,
            plans: &plans,
        })?;
        for (agent, m) in chosen.into_iter().enumerate() {
            world.apply(agent, m);
        }
    }
    let truth_params: Vec<NodeParams> = out.truth.iter().map(|s| s.params).collect();
    out.trace_crlb_at_estimate = fisher::a_optimal(&estimator.information());
    out.trace_crlb_at_truth = fisher::a_optimal(&estimator.information_at(&truth_params));
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::PAPER_TOML;

    fn quick() -> Config {
        let text = PAPER_TOML
            .replace("horizon = 5", "horizon = 2")
            .replace("steps = 30", "steps = 12");
        Config::from_toml(&text).expect("config")
    }

    #[test]
    fn simulation_is_deterministic_and_shaped() {
        let c = quick();
        let a = simulate(&c, Method::Dp, 3).expect("sim");
        let b = simulate(&c, Method::Dp, 3).expect("sim");
        assert_eq!(a.trajectory, b.trajectory);
        assert_eq!(a.estimates, b.estimates);
        assert_eq!(a.trajectory.len(), 12);
        assert_eq!(a.estimates.len(), 12);
        assert_eq!(a.plan_seconds.len(), 11);
        assert_eq!(a.trajectory[0].position, Vector3::new(100.0, -100.0, 50.0));
        // Consecutive positions differ by one of the 24 moves.
        let ms = move_set(&c);
        for w in a.trajectory.windows(2) {
            let d = w[1].position - w[0].position;
            assert!(
                (0..24).any(|m| (ms.delta(m) - d).norm() < 1e-9),
                "step {d:?} is no move"
            );
        }
    }

    #[test]
    fn information_cost_falls_as_measurements_accumulate() {
        let c = quick();
        let r = simulate(&c, Method::Greedy, 0).expect("sim");
        assert!(r.costs.last() < r.costs.first(), "{:?}", r.costs);
        assert!(r.trace_crlb_at_truth.is_finite() && r.trace_crlb_at_estimate.is_finite());
    }
}
