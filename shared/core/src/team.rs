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
//!   concatenation (agent 0's moves first). [`joint_search`] enumerates the first n − 1 agents'
//!   sequences and solves the last agent's problem with the exact single-agent planner for each.
//!
//! With one agent every scheme is the single-agent planner.

use crate::fisher::{self, Block};
use crate::plan::{self, Method, Plan, PlanError, PlanProblem, SearchStats, N_MOVES};
use rand::SeedableRng;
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

/// Whether the exact joint search is offered for `agents` agents at horizon `horizon`
/// (agents × horizon ≤ [`MAX_JOINT_MOVES`]; one agent always, where it is the single planner).
pub fn joint_feasible(agents: usize, horizon: usize) -> bool {
    agents <= 1 || agents * horizon <= MAX_JOINT_MOVES
}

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

fn with_added(problem: &PlanProblem, added: &[Block]) -> PlanProblem {
    let mut p = problem.clone();
    for (n, a) in p.nodes.iter_mut().zip(added) {
        n.information += a;
    }
    p
}

/// Plan every agent's moves. `problems[a]` is agent a's problem on the shared information;
/// `planner` solves one problem (in process, or over a worker pool).
/// `joint` does not call `planner`: it runs [`joint_search`] in process.
pub fn plan_team<F, E>(
    problems: &[PlanProblem],
    coordination: Coordination,
    max_rounds: usize,
    mut planner: F,
) -> Result<Vec<Plan>, E>
where
    F: FnMut(&PlanProblem) -> Result<Plan, E>,
    E: From<PlanError>,
{
    let n = problems.len();
    if coordination == Coordination::Joint && n > 1 {
        return Ok(joint_search(problems)?);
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

/// Scores every T-move sequence (T ≤ 2) of the last agent on a fixed shared information S by
/// rank-T updates of S⁻¹ per node, for the A- and D-optimal costs: with U = [h_1 … h_T]
/// (h = g/σ at the sequence's positions) and W = diag(λ, λ²),
/// tr((S + U W Uᵀ)⁻¹) = tr S⁻¹ − tr((W⁻¹ + UᵀS⁻¹U)⁻¹ UᵀS⁻²U) and
/// log det(S + U W Uᵀ) = log det S + log det(I + W UᵀS⁻¹U).
#[derive(Debug)]
struct LastAgentKernel {
    horizon: usize,
    weights: [f64; 2],
    d_optimal: bool,
    nodes: usize,
    /// h of every node at every distinct position the agent reaches, `[position * nodes + j]`.
    h: Vec<nalgebra::Vector5<f64>>,
    /// The positions of each sequence's steps, sequences in lexicographic order.
    steps: Vec<[usize; 2]>,
    /// Scratch: S⁻¹h, hᵀS⁻¹h and ‖S⁻¹h‖² per position and node.
    v: Vec<nalgebra::Vector5<f64>>,
    a: Vec<f64>,
    n: Vec<f64>,
}

impl LastAgentKernel {
    /// `None` where the kernel does not apply: T > 2, `e_optimal`, or `dp_s`.
    fn new(problem: &PlanProblem) -> Option<Self> {
        let s = &problem.settings;
        let d_optimal = match (s.method, s.criterion) {
            (Method::DpS, _) | (_, fisher::Criterion::EOptimal) => return None,
            (_, c) => c == fisher::Criterion::DOptimal,
        };
        if !(1..=2).contains(&s.horizon) {
            return None;
        }
        let mut keys: std::collections::BTreeMap<[i8; 5], usize> = Default::default();
        let mut positions: Vec<nalgebra::Vector3<f64>> = Vec::new();
        let mut place = |key: [i8; 5], x: nalgebra::Vector3<f64>| -> usize {
            *keys.entry(key).or_insert_with(|| {
                positions.push(x);
                positions.len() - 1
            })
        };
        let mut steps = Vec::with_capacity(N_MOVES.pow(s.horizon as u32));
        for m1 in 0..N_MOVES {
            let k1 = plan::MoveSet::lattice(m1);
            let x1 = problem.position + problem.moves.delta(m1);
            let p1 = place(k1, x1);
            if s.horizon == 1 {
                steps.push([p1, p1]);
                continue;
            }
            for m2 in 0..N_MOVES {
                let k2 = plan::MoveSet::lattice(m2);
                let key = std::array::from_fn(|i| k1[i] + k2[i]);
                steps.push([p1, place(key, x1 + problem.moves.delta(m2))]);
            }
        }
        let nodes = problem.nodes.len();
        let h: Vec<nalgebra::Vector5<f64>> = positions
            .iter()
            .flat_map(|x| {
                problem
                    .nodes
                    .iter()
                    .map(move |n| n.params.gradient(x) / n.noise_var.sqrt())
            })
            .collect();
        let len = h.len();
        Some(Self {
            horizon: s.horizon,
            weights: [s.discount, s.discount * s.discount],
            d_optimal,
            nodes,
            h,
            steps,
            v: vec![nalgebra::Vector5::zeros(); len],
            a: vec![0.0; len],
            n: vec![0.0; len],
        })
    }

    /// The least cost over the sequences on information `s` (one block per node) and the
    /// index of the first sequence reaching it; `None` if a block is not positive definite.
    fn best(&mut self, s: &[Block]) -> Option<(f64, usize)> {
        let m = self.nodes;
        let mut base = 0.0;
        let mut inverses = Vec::with_capacity(m);
        for b in s {
            // The same positive-definiteness test as the costs, then the inverse.
            let t = fisher::trace_inverse(b)?;
            base += if self.d_optimal {
                -fisher::log_det(b)?
            } else {
                t
            };
            inverses.push(b.cholesky()?.inverse());
        }
        for (i, h) in self.h.iter().enumerate() {
            let v = inverses[i % m] * h;
            self.a[i] = h.dot(&v);
            self.n[i] = v.norm_squared();
            self.v[i] = v;
        }
        let [w1, w2] = self.weights;
        let mut best: Option<(f64, usize)> = None;
        for (q, &[p1, p2]) in self.steps.iter().enumerate() {
            let (r1, r2) = (p1 * m, p2 * m);
            let cost = match (self.d_optimal, self.horizon) {
                (false, 1) => {
                    let mut c = base;
                    for j in 0..m {
                        c -= self.n[r1 + j] / (1.0 / w1 + self.a[r1 + j]);
                    }
                    c
                }
                (false, _) => {
                    let mut c = base;
                    for j in 0..m {
                        let (i1, i2) = (r1 + j, r2 + j);
                        let a12 = self.h[i1].dot(&self.v[i2]);
                        let n12 = self.v[i1].dot(&self.v[i2]);
                        let m11 = 1.0 / w1 + self.a[i1];
                        let m22 = 1.0 / w2 + self.a[i2];
                        c -= (m22 * self.n[i1] - 2.0 * a12 * n12 + m11 * self.n[i2])
                            / (m11 * m22 - a12 * a12);
                    }
                    c
                }
                (true, 1) => {
                    let mut det = 1.0;
                    for j in 0..m {
                        det *= 1.0 + w1 * self.a[r1 + j];
                    }
                    base - det.ln()
                }
                (true, _) => {
                    let mut det = 1.0;
                    for j in 0..m {
                        let (i1, i2) = (r1 + j, r2 + j);
                        let a12 = self.h[i1].dot(&self.v[i2]);
                        det *=
                            (1.0 + w1 * self.a[i1]) * (1.0 + w2 * self.a[i2]) - w1 * w2 * a12 * a12;
                    }
                    base - det.ln()
                }
            };
            let cost = if cost.is_nan() { f64::INFINITY } else { cost };
            if best.is_none_or(|(b, _)| cost < b) {
                best = Some((cost, q));
            }
        }
        best
    }

    /// The moves of sequence `q`.
    fn moves(&self, q: usize) -> Vec<usize> {
        if self.horizon == 1 {
            vec![q]
        } else {
            vec![q / N_MOVES, q % N_MOVES]
        }
    }
}

/// The exact joint optimum: the team plan of least [`joint_cost`] over every combination of
/// every agent's T-move sequence (24^(agents·T) of them).
///
/// It enumerates the first n − 1 agents' sequences in lexicographic order and, for each, finds
/// the last agent's best sequence on the shared information plus what those sequences add: by
/// rank-T updates of the inverse for the A- and D-optimal costs at T ≤ 2 (every case the config
/// allows for teams), otherwise with the exact single-agent planner (`dp`, or `dp_s` for a
/// `dp_s` team, at the team's horizon and criterion, without deadline). The first combination
/// with the least cost wins, so ties go to the lexicographically smallest concatenation (agent
/// 0's moves first), up to the rounding of that arithmetic. The plans' `cost` is the
/// [`joint_cost`] of the whole team plan.
///
/// The work grows as 24^(agents·T): callers keep agents × T within [`MAX_JOINT_MOVES`]
/// ([`joint_feasible`]; the config checks it for `coordination = "joint"`).
pub fn joint_search(problems: &[PlanProblem]) -> Result<Vec<Plan>, PlanError> {
    let Some((last, others)) = problems.split_last() else {
        return Ok(Vec::new());
    };
    let horizon = last.settings.horizon;
    let mut inner = last.clone();
    inner.settings.method = match last.settings.method {
        Method::DpS => Method::DpS,
        _ => Method::Dp,
    };
    inner.settings.deadline = None;
    let mut kernel = LastAgentKernel::new(&inner);
    let base: Vec<Block> = inner.nodes.iter().map(|x| x.information).collect();
    let mut shared = base.clone();
    let digits = others.len() * horizon;
    let total = N_MOVES.pow(digits as u32);
    // The exact planners draw nothing; the generator only satisfies the signature.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut stats = SearchStats::default();
    let mut best: Option<(f64, Vec<usize>)> = None;
    let mut code_moves = vec![0usize; digits];
    for code in 0..total {
        let mut c = code;
        for d in (0..digits).rev() {
            code_moves[d] = c % N_MOVES;
            c /= N_MOVES;
        }
        shared.copy_from_slice(&base);
        for (a, p) in others.iter().enumerate() {
            let added = plan_information(p, &code_moves[a * horizon..(a + 1) * horizon]);
            for (s, add) in shared.iter_mut().zip(added) {
                *s += add;
            }
        }
        let fast = kernel.as_mut().and_then(|k| {
            let (cost, q) = k.best(&shared)?;
            Some((cost, k.moves(q)))
        });
        let (cost, last_moves) = match fast {
            Some(found) => {
                stats.leaves += N_MOVES.pow(horizon as u32) as u64;
                found
            }
            None => {
                for (node, s) in inner.nodes.iter_mut().zip(&shared) {
                    node.information = *s;
                }
                let plan = plan::plan(&inner, &mut rng)?;
                stats.merge(&plan.stats);
                (plan.cost, plan.moves)
            }
        };
        // Codes count up in lexicographic order: strict < keeps the first of equal costs.
        if best.as_ref().is_none_or(|(bc, _)| cost < *bc) {
            let mut moves = code_moves.clone();
            moves.extend_from_slice(&last_moves);
            best = Some((cost, moves));
        }
    }
    let moves = best.map_or_else(|| vec![0; problems.len() * horizon], |(_, m)| m);
    let mut plans: Vec<Plan> = (0..problems.len())
        .map(|a| Plan {
            moves: moves[a * horizon..(a + 1) * horizon].to_vec(),
            cost: f64::NAN,
            stats: if a == 0 {
                stats
            } else {
                SearchStats::default()
            },
            gap: None,
        })
        .collect();
    let cost = joint_cost(problems, &plans);
    for p in &mut plans {
        p.cost = cost;
    }
    Ok(plans)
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
                let plans = plan_team(&problems, c, 10, exact).expect("team");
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
