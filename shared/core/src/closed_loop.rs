//! The closed loop, once: measure → estimate → plan → move, for N steps (the paper's
//! Algorithm 1).
//!
//! Each role of the loop is a type here, and every way of running the loop drives the same
//! types through the same calls: [`simulate`] in one process, and the world, estimator and
//! planner services of `fimrh run` over IPC (the services add only transport). So the
//! in-process and the multi-process runs compute the same numbers by construction.
//!
//! - the world ([`crate::scenario::World`]) holds the truth, measures and applies moves;
//! - [`EstimatorRole`] takes one step's measurements (agent order) and re-estimates;
//! - [`PlannerRole`] turns an estimate into every agent's planning problem and coordinates the
//!   agents' plans over the shared information (see [`crate::team`]); the one-problem planner is
//!   a parameter (in process, or a worker pool).
//!
//! With several agents every agent measures once per step and all measurements go into the one
//! estimator.

use crate::config::Config;
use crate::estimate::Estimator;
use crate::fisher::{self, Block};
use crate::model::{NodeParams, Sensor};
use crate::plan::{Method, Plan, PlanError, PlanProblem, SearchStats};
use crate::scenario::{self, Stream, World};
use crate::settings::{estimator_settings, plan_problem};
use crate::team::{self, InProcess, TeamSolver};
use nalgebra::Vector3;
use rand_chacha::ChaCha8Rng;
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
    /// Sensors whose fit stopped at the iteration cap, at each step
    /// ([`crate::estimate::Status::Capped`]).
    pub capped: Vec<usize>,
    /// Search counts over the run.
    pub search: SearchStats,
    /// tr(F⁻¹) of the final information at the final estimate.
    pub trace_crlb_at_estimate: f64,
    /// tr(F⁻¹) of the final information at the truth.
    pub trace_crlb_at_truth: f64,
}

impl SimResult {
    /// Fits stopped at the iteration cap over the run (one per sensor and step at most).
    pub fn fits_capped(&self) -> usize {
        self.capped.iter().sum()
    }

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

/// The estimate after one step.
#[derive(Debug, Clone, PartialEq)]
pub struct StepEstimate {
    /// θ̂ of every sensor.
    pub params: Vec<NodeParams>,
    /// The accumulated information of every sensor at θ̂ (prior included).
    pub information: Vec<Block>,
    /// tr(F⁻¹) of that information.
    pub cost: f64,
    /// Sensors whose fit stopped at the iteration cap ([`crate::estimate::Status::Capped`]).
    pub capped: usize,
}

/// The estimator's part of the loop: every measurement so far, re-estimated after each step.
#[derive(Debug, Clone)]
pub struct EstimatorRole {
    estimator: Estimator,
}

impl EstimatorRole {
    /// A fresh estimator of `config` for sensors with these (known) noise variances.
    pub fn new(config: &Config, noise_var: Vec<f64>) -> Self {
        Self {
            estimator: Estimator::new(
                estimator_settings(config),
                noise_var,
                config.estimator.prior,
            ),
        }
    }

    /// Add one step's measurements — (position, RSS of every sensor), in agent order — and
    /// re-estimate from everything so far.
    pub fn step<'a>(
        &mut self,
        measurements: impl IntoIterator<Item = (Vector3<f64>, &'a [f64])>,
    ) -> StepEstimate {
        for (x, rss) in measurements {
            self.estimator.add(x, rss);
        }
        self.estimator.update();
        let information = self.estimator.information();
        StepEstimate {
            cost: fisher::a_optimal(&information),
            params: self.estimator.estimate().to_vec(),
            information,
            capped: self.estimator.capped(),
        }
    }

    /// The known noise variances.
    pub fn noise_var(&self) -> &[f64] {
        self.estimator.noise_var()
    }

    /// The accumulated information at `params` (e.g. the truth).
    pub fn information_at(&self, params: &[NodeParams]) -> Vec<Block> {
        self.estimator.information_at(params)
    }
}

/// The planner's part of the loop: every agent's problem on the shared information, and the
/// coordinated plans.
#[derive(Debug, Clone)]
pub struct PlannerRole {
    config: Config,
    method: Method,
    rng: ChaCha8Rng,
}

impl PlannerRole {
    /// The planner of realization `realization` of `config`, planning with `method`.
    pub fn new(config: &Config, method: Method, realization: usize) -> Self {
        Self {
            config: config.clone(),
            method,
            rng: scenario::rng(config.seed, realization, Stream::Planner),
        }
    }

    /// Every agent's planning problem after `taken` steps, from the agents' positions and the
    /// step's estimate.
    pub fn problems(
        &self,
        taken: usize,
        positions: &[Vector3<f64>],
        estimate: &[NodeParams],
        noise_var: &[f64],
        information: &[Block],
    ) -> Vec<PlanProblem> {
        positions
            .iter()
            .map(|&x| {
                plan_problem(
                    &self.config,
                    self.method,
                    taken,
                    x,
                    estimate,
                    noise_var,
                    information,
                )
            })
            .collect()
    }

    /// Plan every agent's moves as `planner.coordination` says; `solver` plans one problem or
    /// a joint search (in process, or over a worker pool), drawing from the planner's random
    /// stream where it needs one (`random`).
    pub fn plan<S: TeamSolver>(
        &mut self,
        problems: &[PlanProblem],
        solver: &mut S,
    ) -> Result<Vec<Plan>, S::Error> {
        team::plan_team(
            problems,
            self.config.planner.coordination,
            self.config.planner.rounds,
            solver,
            &mut self.rng,
        )
    }

    /// [`PlannerRole::plan`] in this process.
    pub fn plan_here(&mut self, problems: &[PlanProblem]) -> Result<Vec<Plan>, PlanError> {
        self.plan(problems, &mut InProcess)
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
    pub plans: &'a [Plan],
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
    let mut estimator = EstimatorRole::new(config, noise_var.clone());
    let mut planner = PlannerRole::new(config, method, realization);
    let agents = config.agents.len();
    let mut out = SimResult {
        method,
        truth,
        trajectory: Vec::with_capacity(config.steps * agents),
        estimates: Vec::with_capacity(config.steps),
        costs: Vec::with_capacity(config.steps),
        plan_seconds: Vec::with_capacity(config.steps),
        estimate_seconds: Vec::with_capacity(config.steps),
        capped: Vec::with_capacity(config.steps),
        search: SearchStats::default(),
        trace_crlb_at_estimate: f64::INFINITY,
        trace_crlb_at_truth: f64::INFINITY,
    };
    let mut rss = vec![vec![0.0; config.world.sensors]; agents];
    for step in 0..config.steps {
        for (agent, y) in rss.iter_mut().enumerate() {
            world.measure_into(agent, y);
            out.trajectory.push(TrajectoryPoint {
                step,
                agent,
                position: world.agents()[agent],
            });
        }
        let t0 = Instant::now();
        let estimate = estimator.step(
            world
                .agents()
                .iter()
                .zip(&rss)
                .map(|(&x, y)| (x, y.as_slice())),
        );
        out.estimate_seconds.push(t0.elapsed().as_secs_f64());
        out.costs.push(estimate.cost);
        out.capped.push(estimate.capped);
        if step + 1 == config.steps {
            out.trace_crlb_at_estimate = fisher::a_optimal(&estimate.information);
            out.estimates.push(estimate.params);
            break;
        }
        let t0 = Instant::now();
        let problems = planner.problems(
            step + 1,
            world.agents(),
            &estimate.params,
            &noise_var,
            &estimate.information,
        );
        out.estimates.push(estimate.params);
        let plans = planner.plan_here(&problems)?;
        for p in &plans {
            out.search.merge(&p.stats);
        }
        out.plan_seconds.push(t0.elapsed().as_secs_f64());
        observe(&PlannedStep {
            taken: step + 1,
            problems: &problems,
            plans: &plans,
        })?;
        let first: Vec<usize> = plans.iter().map(|p| p.moves[0]).collect();
        world
            .apply(&first)
            .map_err(|r| PlanError::Infeasible(r.to_string()))?;
    }
    let truth_params: Vec<NodeParams> = out.truth.iter().map(|s| s.params).collect();
    out.trace_crlb_at_truth = fisher::a_optimal(&estimator.information_at(&truth_params));
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::settings::move_set;

    fn quick() -> Config {
        let mut c = Config::paper();
        c.planner.horizon = 2;
        c.steps = 12;
        c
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
