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
//! - `joint`: the exact minimum of the joint cost over every combination of the agents' move
//!   sequences, for agents × T ≤ [`MAX_JOINT_MOVES`]; ties go to the lexicographically smallest
//!   concatenation (agent 0's moves first).
//!
//! With one agent every scheme is the single-agent planner.

use crate::fisher::{self, Block};
use crate::plan::{Plan, PlanProblem, N_MOVES};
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
    /// yardstick for the others, for small teams and horizons only.
    Joint,
}

/// Largest agents × horizon the joint search accepts (24⁴ = 331,776 joint plans).
pub const MAX_JOINT_MOVES: usize = 4;

/// Information (at the estimate `params`) that a plan from `start` adds:
/// Σ_l λ^l g(x̂_l) g(x̂_l)ᵀ / σ², x̂_l the plan's predicted positions.
pub fn plan_information(problem: &PlanProblem, moves: &[usize]) -> Vec<Block> {
    let mut x = problem.position;
    let mut w = 1.0;
    let mut out = vec![Block::zeros(); problem.nodes.len()];
    for &m in moves {
        x += problem.moves.delta(m);
        w *= problem.settings.discount;
        for (o, n) in out.iter_mut().zip(&problem.nodes) {
            *o += fisher::measurement_information(&n.params, n.noise_var, &x) * w;
        }
    }
    out
}

/// The joint cost of a team plan: the criterion of the shared information plus everything the
/// plans add (the plans' own problems give the start positions and settings).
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
    fisher::cost(&total, first.settings.criterion)
}

fn with_added(problem: &PlanProblem, added: &[Block]) -> PlanProblem {
    let mut p = problem.clone();
    for (n, a) in p.nodes.iter_mut().zip(added) {
        n.information += a;
    }
    p
}

/// Plan every agent's moves. `problems[a]` is agent a's problem on the shared information;
/// `planner` solves one problem (in process, or over a worker pool).
pub fn plan_team<F, E>(
    problems: &[PlanProblem],
    coordination: Coordination,
    max_rounds: usize,
    mut planner: F,
) -> Result<Vec<Plan>, E>
where
    F: FnMut(&PlanProblem) -> Result<Plan, E>,
{
    let n = problems.len();
    if coordination == Coordination::Joint && n > 1 {
        return Ok(joint_search(problems));
    }
    let mut plans: Vec<Plan> = Vec::with_capacity(n);
    let added_by = |plans: &[Plan], skip: Option<usize>, upto: usize| -> Vec<Block> {
        let m = problems.first().map_or(0, |p| p.nodes.len());
        let mut sum = vec![Block::zeros(); m];
        for (b, plan) in plans.iter().enumerate().take(upto) {
            if Some(b) == skip {
                continue;
            }
            for (s, a) in sum
                .iter_mut()
                .zip(plan_information(&problems[b], &plan.moves))
            {
                *s += a;
            }
        }
        sum
    };
    for (a, problem) in problems.iter().enumerate() {
        let plan = match coordination {
            Coordination::Independent | Coordination::Joint => planner(problem)?,
            Coordination::Sequential | Coordination::Rounds => {
                planner(&with_added(problem, &added_by(&plans, None, a)))?
            }
        };
        plans.push(plan);
    }
    if coordination == Coordination::Rounds && n > 1 {
        for _ in 0..max_rounds {
            let mut changed = false;
            for a in 0..n {
                let plan = planner(&with_added(&problems[a], &added_by(&plans, Some(a), n)))?;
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

/// Exhaustive joint search: every combination of every agent's T-move sequence, scored by the
/// cost of the shared information plus all of them. Callers keep agents × T small
/// ([`MAX_JOINT_MOVES`], checked by the config).
fn joint_search(problems: &[PlanProblem]) -> Vec<Plan> {
    let n = problems.len();
    let horizon = problems[0].settings.horizon;
    let digits = n * horizon;
    let total = N_MOVES.pow(digits as u32);
    let base: Vec<Block> = problems[0].nodes.iter().map(|x| x.information).collect();
    let mut best: Option<(f64, Vec<usize>)> = None;
    let mut code_moves = vec![0usize; digits];
    for code in 0..total {
        let mut c = code;
        for d in (0..digits).rev() {
            code_moves[d] = c % N_MOVES;
            c /= N_MOVES;
        }
        let mut blocks = base.clone();
        for (a, p) in problems.iter().enumerate() {
            for (b, add) in blocks.iter_mut().zip(plan_information(
                p,
                &code_moves[a * horizon..(a + 1) * horizon],
            )) {
                *b += add;
            }
        }
        let cost = team_cost(&problems[0], &blocks, horizon);
        // Counting up visits the concatenations in lexicographic order: strict < keeps the first.
        if best.as_ref().is_none_or(|(bc, _)| cost < *bc) {
            best = Some((cost, code_moves.clone()));
        }
    }
    let (cost, moves) = best.unwrap_or((f64::INFINITY, vec![0; digits]));
    (0..n)
        .map(|a| Plan {
            moves: moves[a * horizon..(a + 1) * horizon].to_vec(),
            cost,
            stats: crate::plan::SearchStats {
                leaves: if a == 0 { total as u64 } else { 0 },
                ..Default::default()
            },
            gap: None,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::tests::{random_problem, settings};
    use crate::plan::{self, Method};
    use nalgebra::Vector3;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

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
                let plans = plan_team(&problems, c, 10, exact).expect("team");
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
        };
        let problems = vec![one.clone(), one];
        let ind = plan_team(&problems, Coordination::Independent, 10, exact).expect("team");
        assert_eq!(
            ind[0].moves, ind[1].moves,
            "alone, both agents make the same move"
        );
        let seq = plan_team(&problems, Coordination::Sequential, 10, exact).expect("team");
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
            let ind = plan_team(&problems, Coordination::Independent, 10, exact).expect("team");
            let seq = plan_team(&problems, Coordination::Sequential, 10, exact).expect("team");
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
            let joint = plan_team(&problems, Coordination::Joint, 10, exact).expect("team");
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
                let plans = plan_team(&problems, c, 10, exact).expect("team");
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
            let seq = plan_team(&problems, Coordination::Sequential, 10, exact).expect("team");
            let rounds = plan_team(&problems, Coordination::Rounds, 10, exact).expect("team");
            let (js, jr) = (joint_cost(&problems, &seq), joint_cost(&problems, &rounds));
            assert!(
                jr <= js * (1.0 + 1e-12),
                "seed {seed}: rounds {jr} > sequential {js}"
            );
        }
    }
}
