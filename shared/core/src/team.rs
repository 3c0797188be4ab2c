//! Several agents sharing one information matrix: how their plans are coordinated
//! (`planner.coordination`).
//!
//! - `independent`: every agent plans as if alone, on the shared information.
//! - `sequential`: agents plan in turn; agent i plans on the shared information plus what the
//!   chosen plans of agents 0..i−1 will add (the usual sequential scheme of multi-robot active
//!   information acquisition).
//! - `rounds`: coordinate descent: after a sequential pass, every agent replans on the
//!   information plus what all the others' current plans add, until a round changes no plan or
//!   `planner.rounds` rounds have run. With an exact planner each replan cannot raise the joint
//!   cost, so `rounds` never ends worse than `sequential`.
//! - `joint`: the exact minimum of the joint cost over every feasible combination of the
//!   agents' move sequences: one search tree of depth agents × T whose levels are agent 0's
//!   moves, then agent 1's, and so on ([`SearchTree::team`]), searched with the single-agent
//!   machinery (branch and bound, the vectorised last level, the tie-break: the
//!   lexicographically smallest concatenation, agent 0's moves first).
//!
//! With a separation in the flight envelope, `sequential` and `rounds` plan each agent away from
//! the others' planned positions at every step, and `joint` keeps every pair of agents apart.
//! With one agent every scheme is the single-agent planner.

use crate::fisher::{self, Block};
use crate::plan::{self, Method, Plan, PlanError, PlanProblem, SearchTree};
use nalgebra::Vector3;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// How the agents' plans are coordinated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Coordination {
    /// Each agent plans as if alone.
    Independent,
    /// Agents plan in turn, each counting the earlier agents' plans.
    #[default]
    Sequential,
    /// Sequential, then coordinate descent until no plan changes.
    Rounds,
    /// The exact joint search over all agents' move sequences (24^(agents·T) of them): the
    /// yardstick for the others.
    Joint,
}

/// Largest agents × horizon the exact joint search runs to the end (2 agents × T = 3, 3 agents ×
/// T = 2: 24⁶ team plans before branch and bound).
pub const MAX_JOINT_MOVES: usize = 6;
/// Largest agents × horizon of a joint search with a deadline (`planner.deadline_ms`), which
/// stops with the best team plan found and its certified gap.
pub const MAX_JOINT_MOVES_WITH_DEADLINE: usize = plan::MAX_DEPTH;

impl Coordination {
    /// All schemes, in the order reports list them.
    pub const ALL: [Coordination; 4] = [
        Coordination::Independent,
        Coordination::Sequential,
        Coordination::Rounds,
        Coordination::Joint,
    ];

    /// Name as written in configs and files.
    pub fn name(self) -> &'static str {
        match self {
            Coordination::Independent => "independent",
            Coordination::Sequential => "sequential",
            Coordination::Rounds => "rounds",
            Coordination::Joint => "joint",
        }
    }
}

impl std::fmt::Display for Coordination {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Whether the exact joint search runs to the end for `agents` agents at horizon `horizon`
/// (agents × horizon ≤ [`MAX_JOINT_MOVES`]; one agent always, where it is the single planner).
pub fn joint_feasible(agents: usize, horizon: usize) -> bool {
    agents <= 1 || agents * horizon <= MAX_JOINT_MOVES
}

/// The positions a plan from `problem`'s start reaches, one per move.
pub fn planned_positions(problem: &PlanProblem, moves: &[usize]) -> Vec<Vector3<f64>> {
    let mut x = problem.position;
    moves
        .iter()
        .map(|&m| {
            x += problem.moves.delta(m);
            x
        })
        .collect()
}

/// Information (at the estimate `params`) that a plan from `start` adds:
/// Σ_l λ^l g(x̂_l) g(x̂_l)ᵀ / σ², x̂_l the plan's predicted positions.
pub fn plan_information(problem: &PlanProblem, moves: &[usize]) -> Vec<Block> {
    let mut w = 1.0;
    let mut out = vec![Block::zeros(); problem.nodes.len()];
    for x in planned_positions(problem, moves) {
        w *= problem.settings.discount;
        for (o, n) in out.iter_mut().zip(&problem.nodes) {
            *o += fisher::measurement_information(&n.params, n.noise_var, &x) * w;
        }
    }
    out
}

/// The joint cost of a team plan: the team planner's cost (the criterion, or the penalised cost
/// of `dp_s`) of the shared information plus everything the plans add (the plans' own problems
/// give the start positions and settings).
pub fn joint_cost(problems: &[PlanProblem], plans: &[Plan]) -> f64 {
    let Some(first) = problems.first() else {
        return 0.0;
    };
    let mut total: Vec<Block> = first.nodes.iter().map(|n| n.information).collect();
    for (p, plan) in problems.iter().zip(plans) {
        for (t, a) in total.iter_mut().zip(plan_information(p, &plan.moves)) {
            *t += a;
        }
    }
    team_cost(first, &total, first.settings.horizon)
}

/// The team planner's cost of the shared information alone, before any plan adds to it.
pub fn base_cost(problems: &[PlanProblem]) -> f64 {
    let Some(first) = problems.first() else {
        return 0.0;
    };
    let total: Vec<Block> = first.nodes.iter().map(|n| n.information).collect();
    team_cost(first, &total, first.settings.horizon)
}

/// Agent `a`'s problem with the information the other plans add, and — with a separation — the
/// others' planned positions to keep away from.
fn with_others(problems: &[PlanProblem], a: usize, plans: &[Option<&Plan>]) -> PlanProblem {
    let mut p = problems[a].clone();
    let separated = p.envelope.separation > 0.0;
    let mut sum = vec![Block::zeros(); p.nodes.len()];
    for (b, plan) in plans.iter().enumerate() {
        let Some(plan) = plan else { continue };
        if b == a {
            continue;
        }
        for (s, add) in sum
            .iter_mut()
            .zip(plan_information(&problems[b], &plan.moves))
        {
            *s += add;
        }
        if separated {
            let at = planned_positions(&problems[b], &plan.moves);
            if p.keep_away.len() < at.len() {
                p.keep_away.resize(at.len(), Vec::new());
            }
            for (row, x) in p.keep_away.iter_mut().zip(at) {
                row.push(x);
            }
        }
    }
    for (n, add) in p.nodes.iter_mut().zip(sum) {
        n.information += add;
    }
    p
}

/// What plans a team's problems: one agent's problem, or the joint search over all of them (in
/// this process, or over a worker pool).
pub trait TeamSolver {
    /// The solver's error.
    type Error: From<PlanError>;

    /// The plan of one agent's problem; `rng` is the planner's random stream (`random` draws
    /// from it).
    fn plan(&mut self, problem: &PlanProblem, rng: &mut ChaCha8Rng) -> Result<Plan, Self::Error>;

    /// The exact joint plans of a team (see [`joint_search`]).
    fn joint(&mut self, team: &[PlanProblem]) -> Result<Vec<Plan>, Self::Error>;
}

/// The planners of this process.
#[derive(Debug, Clone, Copy, Default)]
pub struct InProcess;

impl TeamSolver for InProcess {
    type Error = PlanError;

    fn plan(&mut self, problem: &PlanProblem, rng: &mut ChaCha8Rng) -> Result<Plan, PlanError> {
        plan::plan(problem, rng)
    }

    fn joint(&mut self, team: &[PlanProblem]) -> Result<Vec<Plan>, PlanError> {
        joint_search(team)
    }
}

/// Plan every agent's moves. `problems[a]` is agent a's problem on the shared information.
pub fn plan_team<S: TeamSolver>(
    problems: &[PlanProblem],
    coordination: Coordination,
    max_rounds: usize,
    solver: &mut S,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Plan>, S::Error> {
    let n = problems.len();
    if coordination == Coordination::Joint && n > 1 {
        return solver.joint(problems);
    }
    let mut plans: Vec<Plan> = Vec::with_capacity(n);
    for (a, problem) in problems.iter().enumerate() {
        let plan = match coordination {
            Coordination::Independent | Coordination::Joint => solver.plan(problem, rng)?,
            Coordination::Sequential | Coordination::Rounds => {
                let earlier: Vec<Option<&Plan>> = plans.iter().map(Some).collect();
                solver.plan(&with_others(problems, a, &earlier), rng)?
            }
        };
        plans.push(plan);
    }
    if coordination == Coordination::Rounds && n > 1 {
        for _ in 0..max_rounds {
            let mut changed = false;
            for a in 0..n {
                let others: Vec<Option<&Plan>> = plans.iter().map(Some).collect();
                let plan = solver.plan(&with_others(problems, a, &others), rng)?;
                if plan.moves != plans[a].moves {
                    changed = true;
                }
                plans[a] = plan;
            }
            if !changed {
                break;
            }
        }
    }
    Ok(plans)
}

/// The cost the team's planner minimises for the shared information `blocks`.
fn team_cost(problem: &PlanProblem, blocks: &[Block], horizon: usize) -> f64 {
    let s = &problem.settings;
    match s.method {
        crate::plan::Method::DpS => {
            fisher::penalised(blocks, s.beta.powi((problem.step + horizon) as i32))
        }
        _ => fisher::cost(blocks, s.criterion),
    }
}

/// The problems of a joint search: the team's, planned with the exact planner (`dp`, or `dp_s`
/// for a `dp_s` team) at the team's horizon and criterion.
pub fn exact_team(problems: &[PlanProblem]) -> Vec<PlanProblem> {
    problems
        .iter()
        .map(|p| {
            let mut p = p.clone();
            p.settings.method = match p.settings.method {
                Method::DpS => Method::DpS,
                _ => Method::Dp,
            };
            p
        })
        .collect()
}

/// The exact joint optimum: the team plan of least [`joint_cost`] over every feasible
/// combination of the agents' T-move sequences, from one search tree of depth agents × T
/// ([`SearchTree::team`]) searched like the single-agent tree: a beam-search incumbent, branch
/// and bound, and the tie-break (the lexicographically smallest concatenation, agent 0's moves
/// first). With `planner.deadline_ms` the search stops there with the best team plan found, and
/// every plan's `gap` certifies how far the optimum can be below it. The plans' `cost` is the
/// [`joint_cost`] of the whole team plan.
pub fn joint_search(problems: &[PlanProblem]) -> Result<Vec<Plan>, PlanError> {
    let Some(first) = problems.first() else {
        return Ok(Vec::new());
    };
    let team = exact_team(problems);
    let steps = first.settings.horizon;
    let tree = SearchTree::team(&team, steps)?;
    let settings = &team[0].settings;
    let incumbent = plan::exact_incumbent(&tree, settings)?;
    let mut found = match settings.deadline {
        None => plan::exhaustive(&tree, incumbent.map(|b| b.0))?,
        Some(d) => {
            let start = match incumbent {
                Some(i) => Some(i.0),
                None => Some(tree.beam_search(plan::N_MOVES)?.0),
            };
            plan::exhaustive_until(&tree, start, std::time::Instant::now() + d)?
        }
    };
    if let Some((_, st)) = incumbent {
        found.stats.merge(&st);
    }
    Ok(split_team_plan(problems, &found))
}

/// One plan per agent from a team plan (`found.moves`: every agent's moves, agent 0's first);
/// each gets the team plan's [`joint_cost`] and gap, and agent 0's carries the search counts.
pub fn split_team_plan(problems: &[PlanProblem], found: &Plan) -> Vec<Plan> {
    let steps = found.moves.len() / problems.len().max(1);
    let mut plans: Vec<Plan> = (0..problems.len())
        .map(|a| Plan {
            moves: found.moves[a * steps..(a + 1) * steps].to_vec(),
            cost: f64::NAN,
            stats: if a == 0 {
                found.stats
            } else {
                Default::default()
            },
            gap: found.gap,
        })
        .collect();
    let cost = joint_cost(problems, &plans);
    for p in &mut plans {
        p.cost = cost;
    }
    plans
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::tests::{random_problem, settings};
    use crate::plan::{self, Method};
    use nalgebra::Vector3;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn plan_with(problems: &[PlanProblem], c: Coordination) -> Vec<Plan> {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        plan_team(problems, c, 10, &mut InProcess, &mut rng).expect("team")
    }

    fn exact(p: &PlanProblem) -> Result<Plan, crate::plan::PlanError> {
        plan::plan(p, &mut ChaCha8Rng::seed_from_u64(0))
    }

    fn team(seed: u64, starts: &[[f64; 3]], horizon: usize) -> Vec<PlanProblem> {
        let mut base = random_problem(seed, 3, 8, true);
        base.settings = settings(Method::Dp, horizon, 1.0);
        starts
            .iter()
            .map(|s| PlanProblem {
                position: Vector3::from(*s),
                ..base.clone()
            })
            .collect()
    }

    #[test]
    fn with_one_agent_every_scheme_is_the_single_agent_planner() {
        for seed in 0..4 {
            let problems = team(seed, &[[10.0, -20.0, 30.0]], 3);
            let alone = exact(&problems[0]).expect("plan");
            for c in [
                Coordination::Independent,
                Coordination::Sequential,
                Coordination::Rounds,
            ] {
                let plans = plan_with(&problems, c);
                assert_eq!(plans.len(), 1);
                assert_eq!(
                    (plans[0].moves.clone(), plans[0].cost),
                    (alone.moves.clone(), alone.cost),
                    "{c:?}"
                );
            }
        }
    }

    #[test]
    fn a_plan_changes_when_another_agent_already_covers_it() {
        // One node right below two agents, information poor in y: alone, each agent's best move
        // is +y (tied with its mirror −y, which the tie-break drops). Planning in turn, the
        // second knows the first goes +y and goes −y: the two mirrored measurements decorrelate
        // s_y from γ and K, which a second +y measurement cannot.
        let node = crate::plan::PlanNode {
            params: crate::model::NodeParams {
                gamma: 7.0,
                k: -20.0,
                position: Vector3::new(0.0, 0.0, 2.0),
            },
            noise_var: 3.0,
            information: nalgebra::Matrix5::from_diagonal(&nalgebra::Vector5::new(
                0.5, 0.1, 0.1, 0.001, 0.2,
            )),
        };
        let one = PlanProblem {
            step: 1,
            position: Vector3::new(0.0, 0.0, 20.0),
            nodes: vec![node],
            moves: crate::plan::MoveSet {
                step_length: 10.0,
                climb: 3.0,
            },
            settings: settings(Method::Dp, 1, 1.0),
            envelope: crate::plan::Envelope::UNBOUNDED,
            keep_away: Vec::new(),
        };
        let problems = vec![one.clone(), one];
        let ind = plan_with(&problems, Coordination::Independent);
        assert_eq!(
            ind[0].moves, ind[1].moves,
            "alone, both agents make the same move"
        );
        let seq = plan_with(&problems, Coordination::Sequential);
        assert_eq!(
            seq[0].moves, ind[0].moves,
            "the first agent plans as if alone"
        );
        assert_ne!(
            seq[1].moves, seq[0].moves,
            "the second agent must go elsewhere"
        );
        assert!(joint_cost(&problems, &seq) < joint_cost(&problems, &ind));
    }

    #[test]
    fn sequential_never_loses_to_independent_on_random_teams() {
        for seed in 0..4 {
            let problems = team(seed, &[[0.0, 0.0, 25.0], [0.0, 0.0, 25.0]], 2);
            let ind = plan_with(&problems, Coordination::Independent);
            let seq = plan_with(&problems, Coordination::Sequential);
            assert!(
                joint_cost(&problems, &seq) <= joint_cost(&problems, &ind) * (1.0 + 1e-12),
                "seed {seed}"
            );
        }
    }

    #[test]
    fn joint_is_the_brute_force_optimum_and_bounds_the_others() {
        for seed in 0..3 {
            let problems = team(seed, &[[0.0, 0.0, 25.0], [30.0, -10.0, 40.0]], 1);
            let joint = plan_with(&problems, Coordination::Joint);
            // Brute force over all 24 × 24 pairs through the public joint cost.
            let mut best = (f64::INFINITY, (0, 0));
            for a in 0..24 {
                for b in 0..24 {
                    let plans: Vec<Plan> = [a, b]
                        .iter()
                        .map(|&m| Plan {
                            moves: vec![m],
                            cost: 0.0,
                            stats: Default::default(),
                            gap: None,
                        })
                        .collect();
                    let c = joint_cost(&problems, &plans);
                    if c < best.0 {
                        best = (c, (a, b));
                    }
                }
            }
            assert_eq!(
                (joint[0].moves[0], joint[1].moves[0]),
                best.1,
                "seed {seed}"
            );
            let jc = joint_cost(&problems, &joint);
            assert!((jc - best.0).abs() <= 1e-9 * best.0);
            for c in [
                Coordination::Independent,
                Coordination::Sequential,
                Coordination::Rounds,
            ] {
                let plans = plan_with(&problems, c);
                assert!(
                    joint_cost(&problems, &plans) >= jc * (1.0 - 1e-12),
                    "{c:?} beat the joint optimum"
                );
            }
        }
    }

    #[test]
    fn rounds_never_end_worse_than_sequential() {
        for seed in 0..6 {
            let problems = team(
                seed,
                &[[0.0, 0.0, 25.0], [30.0, -10.0, 40.0], [-20.0, 20.0, 30.0]],
                2,
            );
            let seq = plan_with(&problems, Coordination::Sequential);
            let rounds = plan_with(&problems, Coordination::Rounds);
            let (js, jr) = (joint_cost(&problems, &seq), joint_cost(&problems, &rounds));
            assert!(
                jr <= js * (1.0 + 1e-12),
                "seed {seed}: rounds {jr} > sequential {js}"
            );
        }
    }

    fn fixed(moves: &[usize]) -> Plan {
        Plan {
            moves: moves.to_vec(),
            cost: 0.0,
            stats: Default::default(),
            gap: None,
        }
    }

    #[test]
    fn joint_search_over_two_moves_each_is_the_brute_force_optimum() {
        // 2 agents × T = 2: all 24⁴ team plans scored through the public joint cost (Cholesky
        // per block), against the decomposed search: rank-2 updates for the A- and D-optimal
        // costs, the exact tree search for the E-optimal one.
        for (seed, criterion) in [
            (11, fisher::Criterion::AOptimal),
            (12, fisher::Criterion::DOptimal),
            (13, fisher::Criterion::EOptimal),
        ] {
            let mut problems = team(seed, &[[0.0, 0.0, 25.0], [30.0, -10.0, 40.0]], 2);
            for p in &mut problems {
                p.settings.criterion = criterion;
                p.settings.discount = 0.9;
            }
            let joint = joint_search(&problems).expect("joint");
            let mut best = (f64::INFINITY, [0usize; 4]);
            for code in 0..24usize.pow(4) {
                let m = [code / 13824, code / 576 % 24, code / 24 % 24, code % 24];
                let c = joint_cost(&problems, &[fixed(&m[..2]), fixed(&m[2..])]);
                if c < best.0 {
                    best = (c, m);
                }
            }
            let got = [
                joint[0].moves[0],
                joint[0].moves[1],
                joint[1].moves[0],
                joint[1].moves[1],
            ];
            let jc = joint_cost(&problems, &joint);
            assert!(
                (jc - best.0).abs() <= 1e-12 * best.0.abs(),
                "{criterion:?}: joint {jc} vs brute force {}",
                best.0
            );
            assert_eq!(got, best.1, "{criterion:?}");
            assert_eq!(joint[0].cost, jc);
        }
    }

    /// With a deadline the joint search returns a team plan no better than the optimum and a gap
    /// that certifies it: the optimum lies between the plan's cost minus the gap and the cost.
    #[test]
    fn a_joint_search_stopped_by_its_deadline_certifies_its_gap() {
        for (seed, nanos) in [(31, 1u64), (32, 200_000), (33, 2_000_000)] {
            let problems = team(seed, &[[0.0, 0.0, 25.0], [30.0, -10.0, 40.0]], 2);
            let exact = joint_cost(&problems, &joint_search(&problems).expect("joint"));
            let mut late = problems.clone();
            for p in &mut late {
                p.settings.deadline = Some(std::time::Duration::from_nanos(nanos));
            }
            let got = joint_search(&late).expect("joint with a deadline");
            let cost = joint_cost(&problems, &got);
            let tol = 1e-9 * exact.abs();
            assert!(
                cost >= exact - tol,
                "seed {seed}: {cost} below the optimum {exact}"
            );
            match got[0].gap {
                Some(gap) => {
                    assert!(gap >= 0.0);
                    assert!(
                        cost - gap <= exact + tol,
                        "seed {seed}: gap {gap} does not reach down to the optimum: {cost} − \
                         {gap} > {exact}"
                    );
                }
                // The search finished in time: then it is the optimum.
                None => assert!((cost - exact).abs() <= tol, "seed {seed}"),
            }
        }
    }

    #[test]
    fn joint_search_of_three_agents_one_move_each_is_the_brute_force_optimum() {
        for criterion in [fisher::Criterion::AOptimal, fisher::Criterion::DOptimal] {
            let mut problems = team(
                21,
                &[[0.0, 0.0, 25.0], [30.0, -10.0, 40.0], [-20.0, 20.0, 30.0]],
                1,
            );
            for p in &mut problems {
                p.settings.criterion = criterion;
            }
            let joint = joint_search(&problems).expect("joint");
            let mut best = (f64::INFINITY, [0usize; 3]);
            for code in 0..24usize.pow(3) {
                let m = [code / 576, code / 24 % 24, code % 24];
                let c = joint_cost(
                    &problems,
                    &[fixed(&m[..1]), fixed(&m[1..2]), fixed(&m[2..])],
                );
                if c < best.0 {
                    best = (c, m);
                }
            }
            let got = [joint[0].moves[0], joint[1].moves[0], joint[2].moves[0]];
            assert_eq!(got, best.1, "{criterion:?}");
        }
    }

    #[test]
    fn sequential_d_optimal_keeps_half_of_the_joint_information_gain() {
        // log det(F + Σ_S A_i) − log det F is monotone submodular in the set S of PSD terms, and
        // planning in turn with an exact planner is the locally greedy rule over a partition
        // matroid (one sequence per agent): it keeps at least half of the optimal gain
        // (Fisher, Nemhauser & Wolsey 1978). The cost here is −log det, so the gain is
        // base − cost.
        for seed in 0..6 {
            let mut problems = team(seed, &[[0.0, 0.0, 25.0], [30.0, -10.0, 40.0]], 2);
            for p in &mut problems {
                p.settings.criterion = fisher::Criterion::DOptimal;
            }
            let base = base_cost(&problems);
            let joint = joint_cost(&problems, &joint_search(&problems).expect("joint"));
            for c in [Coordination::Sequential, Coordination::Rounds] {
                let plans = plan_with(&problems, c);
                let got = joint_cost(&problems, &plans);
                assert!(
                    got >= joint - 1e-9 * joint.abs(),
                    "{c:?} beat the joint optimum"
                );
                assert!(
                    base - got >= 0.5 * (base - joint) - 1e-9,
                    "seed {seed} {c:?}: gain {} < half of {}",
                    base - got,
                    base - joint
                );
            }
        }
    }
}
