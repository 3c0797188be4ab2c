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

use crate::belief;
use crate::config::{Belief, Config, PlanAt, RoleHost};
use crate::estimate::{Bounds, Estimator};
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
    /// Every measurement's RSS (dB), in the order of `trajectory`, one value per sensor each
    /// (empty for a result read back from a run folder, whose measurements.csv holds them).
    pub rss: Vec<f64>,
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
    /// tr(F⁻¹) of the final information (the prior, if the config starts from it, and every
    /// measurement) at the final estimate.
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

    /// tr F⁻¹ at the truth of the information of the measurements alone, without the prior:
    /// the Cramér–Rao bound of an unbiased estimator from these measurements (+∞ where the
    /// information is singular).
    pub fn trace_crlb_at_truth_without_prior(&self) -> f64 {
        let params: Vec<_> = self.truth.iter().map(|s| s.params).collect();
        fisher::a_optimal(&self.information_at(None, &params))
    }

    /// The information of every measurement of the run at `params`, from `prior`: the run
    /// folder's, whatever the estimator kept (the fixed-lag mode folds old measurements).
    fn information_at(&self, prior: Option<Block>, params: &[NodeParams]) -> Vec<Block> {
        let positions: Vec<_> = self.trajectory.iter().map(|p| p.position).collect();
        let noise: Vec<f64> = self.truth.iter().map(|s| s.noise_var).collect();
        fisher::accumulated_information(
            prior,
            &crate::estimate::Positions::from(positions.as_slice()),
            params,
            &noise,
        )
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
}

/// The realization's true parameters, and the information of every measurement position so far
/// evaluated there (with the prior the estimator starts from): what `planner.plan_at = "truth"`
/// plans on, and where the planner evaluates its chosen plans at the truth. It sees the positions
/// the planner is given, so the in-process loop and the coordinator keep the same one and get
/// the same bits. The truth does not move, so the information is a running sum: one step costs
/// the same at step 10,000 as at step 10.
#[derive(Debug, Clone)]
struct Oracle {
    truth: Vec<NodeParams>,
    noise_var: Vec<f64>,
    prior: Option<Block>,
    /// Σ over the positions so far of each sensor's measurement information at the truth.
    data: Vec<Block>,
}

impl Oracle {
    fn new(config: &Config, realization: usize) -> Self {
        let sensors = scenario::draw_sensors(config, realization);
        let bounds = estimator_settings(config).bounds;
        Self {
            truth: sensors.iter().map(|s| s.params).collect(),
            noise_var: sensors.iter().map(|s| s.noise_var).collect(),
            prior: config
                .estimator
                .prior
                .then(|| fisher::uniform_prior(&bounds.ranges())),
            data: vec![Block::zeros(); sensors.len()],
        }
    }

    /// Count one step's measurement positions, and the information at the truth after them.
    fn step(&mut self, positions: &[Vector3<f64>]) -> Vec<Block> {
        for x in positions {
            for ((d, p), &v) in self.data.iter_mut().zip(&self.truth).zip(&self.noise_var) {
                *d += fisher::measurement_information(p, v, x);
            }
        }
        self.data
            .iter()
            .map(|d| self.prior.map_or(*d, |b| b + d))
            .collect()
    }
}

/// What the team's chosen plans cost ([`team::joint_cost`], the planner's cost of the shared
/// information plus everything the plans add) at the estimate, and at the truth where the
/// planner knows it (a world that fimrh runs): the per-step diagnostics of planner.csv.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanCosts {
    /// At the step's estimate θ̂ and the information evaluated there.
    pub at_estimate: f64,
    /// At the true parameters and the information of the same measurements evaluated there.
    pub at_truth: Option<f64>,
}

/// The planner's part of the loop: every agent's problem on the shared information, and the
/// coordinated plans.
#[derive(Debug, Clone)]
pub struct PlannerRole {
    config: Config,
    method: Method,
    rng: ChaCha8Rng,
    /// The truth, where the world is fimrh's (the coordinator draws it from the seed, as the
    /// world does); an external world keeps it to itself.
    oracle: Option<Oracle>,
    /// The last step's problems at the estimate and at the truth, for [`PlannerRole::costs`].
    last: Option<(Vec<PlanProblem>, Option<Vec<PlanProblem>>)>,
    /// With `planner.belief = "samples"`: the draws' stream, the box they are clipped to, and
    /// the draws per sensor ([`crate::belief`]).
    belief: Option<(ChaCha8Rng, Bounds, usize)>,
}

impl PlannerRole {
    /// The planner of realization `realization` of `config`, planning with `method`.
    pub fn new(config: &Config, method: Method, realization: usize) -> Self {
        Self {
            config: config.clone(),
            method,
            rng: scenario::rng(config.seed, realization, Stream::Planner),
            oracle: (config.runtime.world == RoleHost::Process)
                .then(|| Oracle::new(config, realization)),
            last: None,
            belief: (config.planner.belief == Belief::Samples).then(|| {
                (
                    scenario::rng(config.seed, realization, Stream::Belief),
                    estimator_settings(config).bounds,
                    config.planner.belief_samples,
                )
            }),
        }
    }

    /// Every agent's planning problem after `taken` steps, from the agents' positions (where
    /// this step's measurements were taken) and the step's estimate. With `planner.plan_at =
    /// "truth"` the problems hold the true parameters and the information there instead; with
    /// `planner.belief = "samples"` their nodes are draws around that point ([`crate::belief`]).
    /// Call it once per step, in step order.
    pub fn problems(
        &mut self,
        taken: usize,
        positions: &[Vector3<f64>],
        estimate: &[NodeParams],
        noise_var: &[f64],
        information: &[Block],
    ) -> Vec<PlanProblem> {
        let at_truth = self.oracle.as_mut().map(|o| {
            let f = o.step(positions);
            (o.truth.clone(), o.noise_var.clone(), f)
        });
        let build = |params: &[NodeParams], noise_var: &[f64], information: &[Block]| {
            positions
                .iter()
                .map(|&x| {
                    plan_problem(
                        &self.config,
                        self.method,
                        taken,
                        x,
                        params,
                        noise_var,
                        information,
                    )
                })
                .collect::<Vec<_>>()
        };
        let at_estimate = build(estimate, noise_var, information);
        let at_truth = at_truth.map(|(p, v, f)| build(&p, &v, &f));
        let mut planned = match (self.config.planner.plan_at, &at_truth) {
            (PlanAt::Truth, Some(t)) => t.clone(),
            _ => at_estimate.clone(),
        };
        if let Some((rng, bounds, samples)) = &mut self.belief {
            belief::on_draws(rng, &mut planned, *samples, bounds);
        }
        self.last = Some((at_estimate, at_truth));
        planned
    }

    /// What `plans` (planned on the last [`PlannerRole::problems`]) cost at the estimate and at
    /// the truth; `None` before the first problems.
    pub fn costs(&self, plans: &[Plan]) -> Option<PlanCosts> {
        let (at_estimate, at_truth) = self.last.as_ref()?;
        Some(PlanCosts {
            at_estimate: team::joint_cost(at_estimate, plans),
            at_truth: at_truth.as_ref().map(|t| team::joint_cost(t, plans)),
        })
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
        rss: Vec::with_capacity(config.steps * agents * config.world.sensors),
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
            out.rss.extend_from_slice(y);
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
    let prior = config
        .estimator
        .prior
        .then(|| fisher::uniform_prior(&config.ranges()));
    let truth_params: Vec<NodeParams> = out.truth.iter().map(|s| s.params).collect();
    out.trace_crlb_at_truth = fisher::a_optimal(&out.information_at(prior, &truth_params));
    if let Some(last) = out.estimates.last() {
        out.trace_crlb_at_estimate = fisher::a_optimal(&out.information_at(prior, last));
    }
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

    /// With `plan_at = "truth"` every planning problem holds the true parameters and the
    /// information of the positions measured so far at the truth, checked against the design's
    /// formula written out here (prior diag(1/v) plus g gᵀ/σ² per measurement); the estimates
    /// stay the estimator's.
    #[test]
    fn planning_at_the_truth_plans_on_the_truth_and_its_information() {
        let mut c = quick();
        c.steps = 6;
        c.planner.plan_at = PlanAt::Truth;
        let mut seen = Vec::new();
        let r = simulate_observed(&c, Method::Dp, 2, |s| {
            seen.push((s.taken, s.problems.to_vec()));
            Ok::<(), PlanError>(())
        })
        .expect("sim");
        assert_eq!(seen.len(), 5);
        let ranges = c.ranges();
        for (taken, problems) in &seen {
            let positions: Vec<Vector3<f64>> =
                r.trajectory[..*taken].iter().map(|p| p.position).collect();
            for (j, sensor) in r.truth.iter().enumerate() {
                let node = &problems[0].nodes[j];
                assert_eq!(node.params, sensor.params);
                let f = by_hand(&ranges, &sensor.params, sensor.noise_var, &positions);
                for (a, b) in node.information.iter().zip(f.iter()) {
                    assert!(
                        (a - b).abs() <= 1e-9 * b.abs().max(1e-12),
                        "taken {taken}, sensor {j}: {a} against {b}"
                    );
                }
            }
        }
        // The estimator still estimates.
        let truth: Vec<NodeParams> = r.truth.iter().map(|s| s.params).collect();
        assert_ne!(r.final_estimate(), truth.as_slice());
        // And the flights differ from planning at the estimate.
        c.planner.plan_at = PlanAt::Estimate;
        let e = simulate(&c, Method::Dp, 2).expect("sim");
        assert_ne!(e.trajectory, r.trajectory);
    }

    /// The prior diag(12/(b−a)²) of `ranges` plus g gᵀ/σ² of each measurement at `positions`,
    /// g = ∂μ/∂θ at `p`, written out.
    fn by_hand(
        ranges: &[(f64, f64); 5],
        p: &NodeParams,
        noise_var: f64,
        positions: &[Vector3<f64>],
    ) -> nalgebra::Matrix5<f64> {
        let mut f = nalgebra::Matrix5::<f64>::zeros();
        for (i, (a, b)) in ranges.iter().enumerate() {
            f[(i, i)] = 12.0 / ((b - a) * (b - a));
        }
        for x in positions {
            let u = x - p.position;
            let d2 = u.norm_squared();
            let c = p.gamma / (d2 * std::f64::consts::LN_10);
            let g = nalgebra::Vector5::new(-d2.sqrt().log10(), 1.0, c * u.x, c * u.y, c * u.z);
            f += g * g.transpose() / noise_var;
        }
        f
    }

    /// tr F⁻¹ summed over sensors, by nalgebra's general inverse.
    fn trace_inverse_by_hand(blocks: &[nalgebra::Matrix5<f64>]) -> f64 {
        blocks
            .iter()
            .map(|f| f.try_inverse().expect("invertible").trace())
            .sum()
    }

    /// `PlannerRole::costs` evaluates the chosen plan at the estimate and at the truth: each
    /// equals tr F⁻¹ of the information written out by hand (the prior, the measurements so far,
    /// and the plan's planned measurements, every term at the estimate or at the truth), and the
    /// cost at whatever the planner planned on equals the plan's own cost.
    #[test]
    fn a_plans_cost_is_evaluated_at_the_estimate_and_at_the_truth() {
        for plan_at in [PlanAt::Estimate, PlanAt::Truth] {
            let mut c = quick();
            c.planner.discount = 1.0;
            c.planner.plan_at = plan_at;
            let truth = scenario::draw_sensors(&c, 1);
            let ranges = c.ranges();
            // An estimate off the truth, inside the box.
            let estimate: Vec<NodeParams> = truth
                .iter()
                .map(|s| {
                    let mut p = s.params;
                    p.position.x = (p.position.x + 40.0).min(ranges[2].1);
                    p.position.y = (p.position.y - 30.0).max(ranges[3].0);
                    p.gamma = (p.gamma * 1.1).min(ranges[0].1);
                    p
                })
                .collect();
            let noise: Vec<f64> = truth.iter().map(|s| s.noise_var).collect();
            let mut planner = PlannerRole::new(&c, Method::Dp, 1);
            let mut past = Vec::new();
            let mut x = Vector3::from(c.agents[0].start);
            for taken in 1..4 {
                past.push(x);
                let info: Vec<Block> = estimate
                    .iter()
                    .zip(&noise)
                    .map(|(p, &v)| by_hand(&ranges, p, v, &past))
                    .collect();
                let problems = planner.problems(taken, &[x], &estimate, &noise, &info);
                let plans = planner.plan_here(&problems).expect("plan");
                let costs = planner.costs(&plans).expect("costs");
                let mut planned = Vec::new();
                let mut at = x;
                for &m in &plans[0].moves {
                    at += problems[0].moves.delta(m);
                    planned.push(at);
                }
                let cost_at = |params: &[NodeParams]| {
                    let all: Vec<Vector3<f64>> = past.iter().chain(&planned).copied().collect();
                    let blocks: Vec<_> = params
                        .iter()
                        .zip(&noise)
                        .map(|(p, &v)| by_hand(&ranges, p, v, &all))
                        .collect();
                    trace_inverse_by_hand(&blocks)
                };
                let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs();
                let want_estimate = cost_at(&estimate);
                let true_params: Vec<NodeParams> = truth.iter().map(|s| s.params).collect();
                let want_truth = cost_at(&true_params);
                assert!(
                    close(costs.at_estimate, want_estimate),
                    "{costs:?} {want_estimate}"
                );
                let got_truth = costs.at_truth.expect("the truth is known");
                assert!(close(got_truth, want_truth), "{costs:?} {want_truth}");
                let planned_on = match plan_at {
                    PlanAt::Estimate => costs.at_estimate,
                    PlanAt::Truth => got_truth,
                };
                assert!(close(plans[0].cost, planned_on), "{plan_at:?}: {costs:?}");
                x = planned[0];
            }
        }
        // An external world keeps the truth: no cost at the truth.
        let mut c = quick();
        c.runtime.world = RoleHost::External;
        let mut planner = PlannerRole::new(&c, Method::Greedy, 0);
        let x = Vector3::from(c.agents[0].start);
        let truth = scenario::draw_sensors(&c, 0);
        let params: Vec<NodeParams> = truth.iter().map(|s| s.params).collect();
        let noise: Vec<f64> = truth.iter().map(|s| s.noise_var).collect();
        let info: Vec<Block> = params
            .iter()
            .zip(&noise)
            .map(|(p, &v)| by_hand(&c.ranges(), p, v, &[x]))
            .collect();
        let problems = planner.problems(1, &[x], &params, &noise, &info);
        let plans = planner.plan_here(&problems).expect("plan");
        assert_eq!(planner.costs(&plans).expect("costs").at_truth, None);
    }

    /// With `planner.belief = "samples"` the problem's nodes are K draws of every sensor, the
    /// same for every agent of the step, inside the box, and dp's plan is the exact optimum of
    /// the belief cost: the brute-force minimum over every feasible two-move plan of
    /// Σ_draws Σ_sensors tr F⁻¹, written out by hand.
    #[test]
    fn the_belief_planner_is_exact_for_the_cost_over_the_draws() {
        let mut c = quick();
        c.planner.discount = 1.0;
        c.planner.horizon = 2;
        c.planner.belief = Belief::Samples;
        c.planner.belief_samples = 3;
        c.agents.push(crate::config::AgentConfig {
            start: [-100.0, 100.0, 50.0],
        });
        c.validate().expect("valid");
        let truth = scenario::draw_sensors(&c, 0);
        let params: Vec<NodeParams> = truth.iter().map(|s| s.params).collect();
        let noise: Vec<f64> = truth.iter().map(|s| s.noise_var).collect();
        let ranges = c.ranges();
        let starts: Vec<Vector3<f64>> = c.agents.iter().map(|a| Vector3::from(a.start)).collect();
        let info: Vec<Block> = params
            .iter()
            .zip(&noise)
            .map(|(p, &v)| by_hand(&ranges, p, v, &starts))
            .collect();
        let mut planner = PlannerRole::new(&c, Method::Dp, 0);
        let problems = planner.problems(1, &starts, &params, &noise, &info);
        let m = c.world.sensors;
        assert_eq!(problems[0].nodes.len(), 3 * m);
        assert_eq!(
            problems[0].nodes, problems[1].nodes,
            "one set of draws per step"
        );
        let bounds = estimator_settings(&c).bounds;
        for (i, n) in problems[0].nodes.iter().enumerate() {
            let j = i % m;
            assert_eq!(n.noise_var, noise[j]);
            assert_eq!(n.information, info[j]);
            let v = n.params.to_vector();
            assert!((0..5).all(|k| (bounds.lo[k]..=bounds.hi[k]).contains(&v[k])));
            assert_ne!(n.params, params[j], "a draw, not the point");
        }
        // One agent's problem, by brute force.
        let p = &problems[0];
        let data = |n: &crate::plan::PlanNode, planned: &[Vector3<f64>]| {
            let mut f = nalgebra::Matrix5::<f64>::zeros();
            let q = &n.params;
            for x in planned {
                let u = x - q.position;
                let d2 = u.norm_squared();
                let g_c = q.gamma / (d2 * std::f64::consts::LN_10);
                let g = nalgebra::Vector5::new(
                    -d2.sqrt().log10(),
                    1.0,
                    g_c * u.x,
                    g_c * u.y,
                    g_c * u.z,
                );
                f += g * g.transpose() / n.noise_var;
            }
            f
        };
        let cost = |moves: &[usize]| -> Option<f64> {
            let mut at = p.position;
            let mut planned = Vec::new();
            for &mv in moves {
                at += p.moves.delta(mv);
                if !p.envelope.contains(&at) {
                    return None;
                }
                planned.push(at);
            }
            let blocks: Vec<_> = p
                .nodes
                .iter()
                .map(|n| n.information + data(n, &planned))
                .collect();
            Some(trace_inverse_by_hand(&blocks))
        };
        let n_moves = crate::plan::N_MOVES;
        let best = (0..n_moves * n_moves)
            .filter_map(|i| cost(&[i / n_moves, i % n_moves]))
            .fold(f64::INFINITY, f64::min);
        let plan = crate::plan::plan(p, &mut rand::rng()).expect("plan");
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs();
        assert!(
            close(plan.cost, best),
            "dp {} against brute force {best}",
            plan.cost
        );
        let own = cost(&plan.moves).expect("feasible");
        assert!(
            close(own, best),
            "dp's plan costs {own} by hand, the optimum {best}"
        );
    }

    /// With `truncate_at_end` the horizon of each planning step is min(T, steps − taken), and
    /// each plan has that many moves; without it, T to the end.
    #[test]
    fn truncate_at_end_plans_only_the_steps_that_remain() {
        for truncate in [false, true] {
            let mut c = quick();
            c.steps = 7;
            c.planner.horizon = 3;
            c.planner.truncate_at_end = truncate;
            let mut horizons = Vec::new();
            simulate_observed(&c, Method::Dp, 0, |s| {
                let h = s.problems[0].settings.horizon;
                assert_eq!(s.plans[0].moves.len(), h);
                horizons.push((s.taken, h));
                Ok::<(), PlanError>(())
            })
            .expect("sim");
            let want: Vec<(usize, usize)> = (1..7)
                .map(|taken| (taken, if truncate { 3.min(7 - taken) } else { 3 }))
                .collect();
            assert_eq!(horizons, want, "truncate_at_end = {truncate}");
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
