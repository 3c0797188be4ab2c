//! Planner tests against an independent brute force: every sequence enumerated, positions summed
//! move by move, information built with `fisher` and nalgebra, costs by nalgebra inverses.

use super::*;
use crate::fisher::{self, Block};
use nalgebra::{Matrix5, Vector3, Vector5};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub(crate) fn settings(method: Method, horizon: usize, discount: f64) -> PlannerSettings {
    PlannerSettings {
        method,
        horizon,
        discount,
        beam: 24,
        beta: 1.05,
        criterion: Criterion::AOptimal,
        branch_and_bound: true,
        deadline: None,
    }
}

/// A random problem: `m` nodes in the paper's ranges, information from `measurements` random
/// measurements, plus the uniform prior if `prior`.
pub(crate) fn random_problem(seed: u64, m: usize, measurements: usize, prior: bool) -> PlanProblem {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let ranges = [
        (5.0, 10.0),
        (-30.0, -10.0),
        (-100.0, 100.0),
        (-100.0, 100.0),
        (0.0, 10.0),
    ];
    let position = Vector3::new(
        rng.random_range(-60.0..60.0),
        rng.random_range(-60.0..60.0),
        rng.random_range(15.0..50.0),
    );
    let nodes = (0..m)
        .map(|_| {
            let params = NodeParams {
                gamma: rng.random_range(5.0..10.0),
                k: rng.random_range(-30.0..-10.0),
                position: Vector3::new(
                    rng.random_range(-100.0..100.0),
                    rng.random_range(-100.0..100.0),
                    rng.random_range(0.0..10.0),
                ),
            };
            let noise_var = rng.random_range(2.0..5.0);
            let mut information = if prior {
                fisher::uniform_prior(&ranges)
            } else {
                Block::zeros()
            };
            for _ in 0..measurements {
                let x = Vector3::new(
                    rng.random_range(-100.0..100.0),
                    rng.random_range(-100.0..100.0),
                    rng.random_range(10.0..60.0),
                );
                information += fisher::measurement_information(&params, noise_var, &x);
            }
            PlanNode {
                params,
                noise_var,
                information,
            }
        })
        .collect();
    PlanProblem {
        step: 4,
        position,
        nodes,
        moves: MoveSet {
            step_length: 10.0,
            climb: 3.0,
        },
        settings: settings(Method::Dp, 2, 1.0),
        envelope: crate::plan::Envelope::UNBOUNDED,
        keep_away: Vec::new(),
    }
}

/// Cost of a sequence, computed independently of the planner.
fn brute_cost(p: &PlanProblem, seq: &[usize], penalised: bool) -> f64 {
    let mut blocks: Vec<Block> = p.nodes.iter().map(|n| n.information).collect();
    let mut x = p.position;
    let mut w = 1.0;
    for &u in seq {
        let a = (u / 3) as f64 * std::f64::consts::FRAC_PI_4;
        let v = (u % 3) as f64 - 1.0;
        x += Vector3::new(
            p.moves.step_length * a.cos(),
            p.moves.step_length * a.sin(),
            p.moves.climb * v,
        );
        w *= p.settings.discount;
        for (b, n) in blocks.iter_mut().zip(&p.nodes) {
            *b += fisher::measurement_information(&n.params, n.noise_var, &x) * w;
        }
    }
    if penalised {
        let c = p.settings.beta.powi((p.step + seq.len()) as i32);
        fisher::penalised(&blocks, c)
    } else {
        fisher::cost(&blocks, p.settings.criterion)
    }
}

/// The minimum over all 24^T sequences and every sequence within `tol` of it.
/// How far two computations of one plan's cost may differ: 1e-9 relative, and more beyond a
/// cost of 1e5. A tr F⁻¹ that large means nearly singular information, whose inverse loses
/// digits with its condition number: the planner and the brute force differed by 2.8e-9
/// relative at a cost of 1.9e6 (1 node, 6 measurements for 5 parameters, no prior).
fn tolerance(cost: f64) -> f64 {
    1e-9 * cost.abs() * (1.0 + cost.abs() / 1e5)
}

fn brute_force(p: &PlanProblem, horizon: usize, penalised: bool) -> (f64, Vec<Vec<usize>>) {
    let total = N_MOVES.pow(horizon as u32);
    let mut costs = Vec::with_capacity(total);
    for code in 0..total {
        let mut seq = vec![0; horizon];
        let mut c = code;
        for i in (0..horizon).rev() {
            seq[i] = c % N_MOVES;
            c /= N_MOVES;
        }
        costs.push((brute_cost(p, &seq, penalised), seq));
    }
    let min = costs.iter().map(|c| c.0).fold(f64::INFINITY, f64::min);
    let near: Vec<Vec<usize>> = costs
        .into_iter()
        .filter(|c| c.0 <= min + tolerance(min))
        .map(|c| c.1)
        .collect();
    (min, near)
}

fn assert_matches_brute(p: &PlanProblem, horizon: usize, penalised: bool, what: &str) {
    let plan = plan(p, &mut ChaCha8Rng::seed_from_u64(0)).expect("plan");
    let (min, near) = brute_force(p, horizon, penalised);
    assert!(
        (plan.cost - min).abs() <= tolerance(min),
        "{what}: planner cost {} vs brute force {min}",
        plan.cost
    );
    assert!(
        near.contains(&plan.moves),
        "{what}: planner moves {:?} not among the optimal {:?}",
        plan.moves,
        near
    );
    // The tie-break: the first (lexicographically smallest) of the near-optimal sequences, unless
    // the near set holds distinct plans whose costs differ only by rounding.
    if near.len() == 1 {
        assert_eq!(plan.moves, near[0], "{what}");
    }
}

#[test]
fn move_set_is_ordered_as_documented() {
    let ms = MoveSet {
        step_length: 10.0,
        climb: 3.0,
    };
    for m in 0..N_MOVES {
        let a = (m / 3) as f64 * std::f64::consts::FRAC_PI_4;
        let d = ms.delta(m);
        let want = Vector3::new(10.0 * a.cos(), 10.0 * a.sin(), 3.0 * ((m % 3) as f64 - 1.0));
        assert!((d - want).norm() < 1e-12, "move {m}: {d:?} vs {want:?}");
    }
}

#[test]
fn dp_equals_brute_force() {
    for seed in 0..12u64 {
        for &(horizon, discount) in &[(1, 1.0), (2, 1.0), (2, 0.7), (3, 0.9)] {
            if horizon == 3 && seed >= 4 {
                continue;
            }
            for prior in [true, false] {
                let mut p = random_problem(seed, 2 + (seed as usize % 3), 6, prior);
                p.settings = settings(Method::Dp, horizon, discount);
                assert_matches_brute(
                    &p,
                    horizon,
                    false,
                    &format!("dp seed {seed} T {horizon} λ {discount} prior {prior}"),
                );
                p.settings.method = Method::DpS;
                assert_matches_brute(
                    &p,
                    horizon,
                    true,
                    &format!("dp_s seed {seed} T {horizon} λ {discount} prior {prior}"),
                );
            }
        }
    }
}

#[test]
fn dp_handles_singular_information_without_prior() {
    // Two measurements per node and no prior: every block is singular before the plan, and some
    // parents of leaves are singular, which takes the direct (non rank-one) leaf path.
    for seed in 0..6u64 {
        let mut p = random_problem(100 + seed, 2, 2, false);
        p.settings = settings(Method::Dp, 3, 1.0);
        assert_matches_brute(&p, 3, false, &format!("singular seed {seed}"));
        let plan = plan(&p, &mut ChaCha8Rng::seed_from_u64(0)).expect("plan");
        assert!(
            plan.cost.is_finite(),
            "three more measurements make 5 → full rank"
        );
    }
    // One measurement and T = 2: every plan is singular, all costs +∞, so the tie-break picks
    // the first sequence.
    let mut p = random_problem(7, 2, 1, false);
    p.settings = settings(Method::Dp, 2, 1.0);
    let plan = plan(&p, &mut ChaCha8Rng::seed_from_u64(0)).expect("plan");
    assert_eq!(plan.cost, f64::INFINITY);
    assert_eq!(plan.moves, vec![0, 0]);
}

#[test]
fn other_criteria_equal_brute_force() {
    for seed in 0..4u64 {
        for criterion in [Criterion::DOptimal, Criterion::EOptimal] {
            let mut p = random_problem(200 + seed, 3, 6, true);
            p.settings = settings(Method::Dp, 2, 0.9);
            p.settings.criterion = criterion;
            assert_matches_brute(&p, 2, false, &format!("{criterion:?} seed {seed}"));
        }
    }
}

#[test]
fn branch_and_bound_is_exact() {
    for seed in 0..6u64 {
        let mut p = random_problem(300 + seed, 5, 10, true);
        p.settings = settings(Method::Dp, 4, 1.0);
        let with = plan(&p, &mut ChaCha8Rng::seed_from_u64(0)).expect("plan");
        p.settings.branch_and_bound = false;
        let without = plan(&p, &mut ChaCha8Rng::seed_from_u64(0)).expect("plan");
        assert_eq!(with.moves, without.moves, "seed {seed}");
        assert_eq!(with.cost, without.cost, "seed {seed}");
        assert_eq!(without.stats.leaves, 24u64.pow(4));
        // Every leaf is either evaluated or inside a skipped subtree (beam incumbent aside).
        let beam_leaves = 24 * 24 * 3 + 24;
        assert_eq!(
            with.stats.leaves + with.stats.leaves_skipped,
            24u64.pow(4) + beam_leaves
        );
    }
}

#[test]
fn lower_bound_is_below_every_leaf_of_its_subtree() {
    for seed in 0..6u64 {
        let mut p = random_problem(400 + seed, 3, 8, seed % 2 == 0);
        p.settings = settings(Method::Dp, 3, 0.8);
        let tree = SearchTree::new(&p, 3).expect("tree");
        let unbounded = tree.clone().with_branch_and_bound(false);
        for first in [0u8, 5, 13, 23] {
            for prefix in [vec![], vec![first], vec![first, (first + 7) % 24]] {
                let lb = tree.lower_bound(&prefix).expect("bound");
                let (b, _) = unbounded.best_in_subtree(&prefix, None).expect("search");
                let min = b.expect("some leaf").cost;
                assert!(
                    lb <= min * (1.0 + 1e-12),
                    "seed {seed} prefix {prefix:?}: bound {lb} > min {min}"
                );
            }
        }
    }
}

#[test]
fn prune_with_full_beam_equals_dp() {
    for seed in 0..8u64 {
        let mut p = random_problem(500 + seed, 3, 7, seed % 2 == 0);
        p.settings = settings(Method::Dp, 3, 0.9);
        let dp = plan(&p, &mut ChaCha8Rng::seed_from_u64(0)).expect("dp");
        p.settings.method = Method::Prune;
        p.settings.beam = 24 * 24;
        let pr = plan(&p, &mut ChaCha8Rng::seed_from_u64(0)).expect("prune");
        assert_eq!(pr.moves, dp.moves, "seed {seed}");
        assert_eq!(pr.cost, dp.cost, "seed {seed}");
        // A narrow beam can only be worse or equal.
        p.settings.beam = 2;
        let narrow = plan(&p, &mut ChaCha8Rng::seed_from_u64(0)).expect("prune");
        assert!(narrow.cost >= dp.cost);
    }
}

#[test]
fn greedy_equals_dp_at_horizon_one() {
    for seed in 0..10u64 {
        let mut p = random_problem(600 + seed, 4, 6, true);
        p.settings = settings(Method::Greedy, 5, 1.0);
        let g = plan(&p, &mut ChaCha8Rng::seed_from_u64(0)).expect("greedy");
        p.settings = settings(Method::Dp, 1, 1.0);
        let d = plan(&p, &mut ChaCha8Rng::seed_from_u64(0)).expect("dp");
        assert_eq!(g.moves, d.moves);
        assert_eq!(g.moves.len(), 1);
        assert_eq!(g.cost, d.cost);
    }
}

#[test]
fn ties_go_to_the_lexicographically_smallest_sequence() {
    // One node right below the agent, diagonal information poor in y: a plan and its mirror
    // image in y (direction a ↔ 8 − a) have bit-identical costs, so the smaller sequence must win.
    let node = PlanNode {
        params: NodeParams {
            gamma: 7.0,
            k: -20.0,
            position: Vector3::new(0.0, 0.0, 2.0),
        },
        noise_var: 3.0,
        information: Matrix5::from_diagonal(&Vector5::new(0.5, 0.1, 0.1, 0.001, 0.2)),
    };
    for horizon in [1, 2, 3] {
        let p = PlanProblem {
            step: 1,
            position: Vector3::new(0.0, 0.0, 20.0),
            nodes: vec![node],
            moves: MoveSet {
                step_length: 10.0,
                climb: 3.0,
            },
            settings: settings(Method::Dp, horizon, 1.0),
            envelope: crate::plan::Envelope::UNBOUNDED,
            keep_away: Vec::new(),
        };
        let plan = plan(&p, &mut ChaCha8Rng::seed_from_u64(0)).expect("plan");
        let mirror: Vec<u8> = plan
            .moves
            .iter()
            .map(|&m| {
                let (a, v) = (m / 3, m % 3);
                (((8 - a) % 8) * 3 + v) as u8
            })
            .collect();
        let tree = SearchTree::new(&p, horizon).expect("tree");
        let mirrored_cost = tree.plan_cost(&mirror).expect("cost");
        let chosen: Vec<u8> = plan.moves.iter().map(|&m| m as u8).collect();
        assert_eq!(
            mirrored_cost, plan.cost,
            "T {horizon}: the mirror plan ties exactly"
        );
        assert!(
            chosen <= mirror,
            "T {horizon}: chose {chosen:?} over its mirror {mirror:?}"
        );
        // And the chosen plan is not just its own mirror (the test would then be vacuous).
        assert_ne!(
            chosen, mirror,
            "T {horizon}: the optimum should not be mirror symmetric"
        );
    }
}

#[test]
fn subtree_results_combine_to_the_full_search() {
    let mut p = random_problem(700, 4, 8, true);
    p.settings = settings(Method::Dp, 3, 1.0);
    let tree = SearchTree::new(&p, 3).expect("tree");
    let (full, _) = tree.best_in_subtree(&[], None).expect("full");
    let mut best = None;
    for a in 0..24u8 {
        for b in 0..24u8 {
            best = better(best, tree.best_in_subtree(&[a, b], None).expect("part").0);
        }
    }
    assert_eq!(best, full);
}

mod properties {
    use super::*;
    use proptest::prelude::*;

    /// Branch and bound returns exactly the plan and cost of the full enumeration (problems
    /// whose optimum is above 1e12, nearly singular information, are skipped).
    fn pruning_is_exact(mut p: PlanProblem) -> Result<(), TestCaseError> {
        let with = plan(&p, &mut ChaCha8Rng::seed_from_u64(0)).expect("plan");
        p.settings.branch_and_bound = false;
        let without = plan(&p, &mut ChaCha8Rng::seed_from_u64(0)).expect("plan");
        prop_assume!(!(without.cost.is_finite() && without.cost > 1e12));
        prop_assert_eq!(with.cost, without.cost);
        prop_assert_eq!(with.moves, without.moves);
        Ok(())
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 48, .. ProptestConfig::default() })]

        /// Every optimisation (Sherman–Morrison fast path, vectorised leaves, branch and bound,
        /// beam incumbent, parallel split) agrees with the brute force: same cost within
        /// [`tolerance`], and the same moves unless two plans tie within it.
        #[test]
        fn exact_planners_agree_with_brute_force(
            seed in 0u64..1_000_000,
            nodes in 1usize..4,
            measurements in 0usize..9,
            prior in any::<bool>(),
            discount in prop_oneof![Just(1.0), 0.5f64..1.0],
            penalised in any::<bool>(),
            horizon in 1usize..4,
        ) {
            let mut p = random_problem(seed, nodes, measurements, prior);
            let method = if penalised { Method::DpS } else { Method::Dp };
            p.settings = settings(method, horizon, discount);
            let plan = plan(&p, &mut ChaCha8Rng::seed_from_u64(0)).expect("plan");
            let (min, near) = brute_force(&p, horizon, penalised);
            // Plans that are singular up to rounding have costs of order 1/ε that no two
            // computations agree on; they say nothing about the planner.
            prop_assume!(!(min.is_finite() && min > 1e12));
            // Nor does a plan the brute force calls singular and the planner of cost > 1e12
            // (the two pivot tests disagree at that edge).
            prop_assume!(!(min.is_infinite() && plan.cost.is_finite() && plan.cost > 1e12));
            if min.is_finite() {
                prop_assert!((plan.cost - min).abs() <= tolerance(min), "cost {} vs brute force {}", plan.cost, min);
                prop_assert!(near.contains(&plan.moves), "moves {:?} not among {:?}", plan.moves, near);
            } else {
                // Every plan is singular: all tie at +∞ and the first sequence wins.
                prop_assert_eq!(plan.cost, f64::INFINITY);
                prop_assert_eq!(plan.moves, vec![0; horizon]);
            }
        }

        /// The tangent-plane bounds (at any plan's leaf, and the per-first-move ones that
        /// `lower_bound` includes) are never above the brute-force minimum of their subtree, for
        /// `dp` (A- and D-optimal) and `dp_s`, with and without the prior, for any discount.
        #[test]
        fn tangent_bounds_are_below_the_brute_force_subtree_minimum(
            seed in 0u64..1_000_000,
            nodes in 1usize..4,
            measurements in 0usize..10,
            prior in any::<bool>(),
            discount in prop_oneof![Just(1.0), 0.5f64..1.0],
            penalised in any::<bool>(),
            d_optimal in any::<bool>(),
            point in proptest::array::uniform3(0u8..24),
            path in proptest::array::uniform3(0u8..24),
        ) {
            let mut p = random_problem(seed, nodes, measurements, prior);
            let method = if penalised { Method::DpS } else { Method::Dp };
            p.settings = settings(method, 3, discount);
            if d_optimal && !penalised {
                p.settings.criterion = Criterion::DOptimal;
            }
            let tree = SearchTree::new(&p, 3).expect("tree").with_branch_and_bound(false);
            for len in 0..=3 {
                let prefix = &path[..len];
                // Brute force over every completion of the prefix, independently of the planner.
                let mut min = f64::INFINITY;
                for code in 0..N_MOVES.pow((3 - len) as u32) {
                    let mut seq: Vec<usize> = prefix.iter().map(|&m| m as usize).collect();
                    let mut c = code;
                    let mut tail = vec![0; 3 - len];
                    for t in tail.iter_mut().rev() {
                        *t = c % N_MOVES;
                        c /= N_MOVES;
                    }
                    seq.extend(tail);
                    min = min.min(brute_cost(&p, &seq, penalised));
                }
                prop_assume!(!(min.is_finite() && min > 1e12));
                let at_point = tree.tangent_bound_at(&point, prefix);
                let used = tree.lower_bound(prefix).expect("bound");
                for lb in [at_point.unwrap_or(f64::NEG_INFINITY), used] {
                    prop_assert!(lb <= min + 1e-12 * min.abs().max(1.0), "prefix {:?}: bound {} > brute-force min {}", prefix, lb, min);
                }
            }
            // At its own leaf the bound is that leaf's cost, up to rounding (so it is not vacuous).
            let own: Vec<usize> = point.iter().map(|&m| m as usize).collect();
            let cost = brute_cost(&p, &own, penalised);
            if let (Some(lb), true) = (tree.tangent_bound_at(&point, &point), cost < 1e6) {
                let scale = cost.abs().max(1.0);
                prop_assert!(lb <= cost + 1e-12 * scale && lb >= cost - 1e-3 * scale, "at its point: {} vs {}", lb, cost);
            }
        }

        /// With the tangent bounds pruning (T = 4), branch and bound returns exactly what the
        /// full enumeration returns, for `dp` (A- and D-optimal) and `dp_s`, with and without the
        /// prior.
        #[test]
        fn tangent_pruning_is_exact(
            seed in 0u64..1_000_000,
            nodes in 1usize..4,
            measurements in 0usize..12,
            prior in any::<bool>(),
            discount in prop_oneof![Just(1.0), 0.5f64..1.0],
            penalised in any::<bool>(),
            d_optimal in any::<bool>(),
        ) {
            let mut p = random_problem(seed, nodes, measurements, prior);
            let method = if penalised { Method::DpS } else { Method::Dp };
            p.settings = settings(method, 4, discount);
            if d_optimal && !penalised {
                p.settings.criterion = Criterion::DOptimal;
            }
            pruning_is_exact(p)?;
        }

        /// The near tangent of a node at depth T − 2 never bounds a leaf parent below it above
        /// the brute-force best of that parent's leaves (every criterion with tangents, prior
        /// or not, any discount, horizons 2 and 3), and with it branch and bound returns exactly
        /// what the full enumeration returns.
        #[test]
        fn near_tangent_is_below_the_leaf_parent_minimum(
            seed in 0u64..1_000_000,
            nodes in 1usize..4,
            measurements in 0usize..12,
            prior in any::<bool>(),
            discount in prop_oneof![Just(1.0), 0.5f64..1.0],
            horizon in 2usize..4,
            cost in 0usize..3,
            moves in proptest::collection::vec(0u8..24, 2),
        ) {
            let mut p = random_problem(seed, nodes, measurements, prior);
            let penalised = cost == 2;
            p.settings = settings(if penalised { Method::DpS } else { Method::Dp }, horizon, discount);
            if cost == 1 {
                p.settings.criterion = Criterion::DOptimal;
            }
            let tree = SearchTree::new(&p, horizon).expect("tree");
            let prefix = &moves[..horizon - 1];
            if let Some(lb) = tree.near_bound_at(prefix) {
                let mut seq: Vec<usize> = prefix.iter().map(|&m| m as usize).collect();
                seq.push(0);
                let min = (0..N_MOVES)
                    .map(|last| {
                        seq[horizon - 1] = last;
                        brute_cost(&p, &seq, penalised)
                    })
                    .fold(f64::INFINITY, f64::min);
                prop_assume!(min.is_finite() && min < 1e12);
                prop_assert!(lb <= min + 1e-12 * min.abs().max(1.0), "prefix {:?}: bound {} > brute-force min {}", prefix, lb, min);
            }
            pruning_is_exact(p)?;
        }

        /// The bound is never above the true minimum of its subtree.
        #[test]
        fn bound_is_below_the_subtree_minimum(
            seed in 0u64..1_000_000,
            nodes in 1usize..4,
            measurements in 3usize..12,
            discount in prop_oneof![Just(1.0), 0.5f64..1.0],
            first in 0u8..24,
            second in 0u8..24,
        ) {
            let mut p = random_problem(seed, nodes, measurements, true);
            p.settings = settings(Method::Dp, 3, discount);
            let tree = SearchTree::new(&p, 3).expect("tree").with_branch_and_bound(false);
            for prefix in [vec![], vec![first], vec![first, second]] {
                let lb = tree.lower_bound(&prefix).expect("bound");
                let (b, _) = tree.best_in_subtree(&prefix, None).expect("search");
                let min = b.expect("a leaf").cost;
                prop_assert!(lb <= min * (1.0 + 1e-12), "prefix {:?}: bound {} > min {}", prefix, lb, min);
            }
        }
    }
}

#[test]
fn deadline_returns_a_plan_with_a_certified_gap() {
    let mut p = random_problem(900, 5, 10, true);
    p.settings = settings(Method::Dp, 5, 1.0);
    // With the tangent bound the whole search can take only a few ms, so stop it at once.
    p.settings.deadline = Some(std::time::Duration::from_micros(200));
    let stopped = plan(&p, &mut ChaCha8Rng::seed_from_u64(0)).expect("plan");
    assert_eq!(stopped.moves.len(), 5);
    let gap = stopped.gap.expect("200 µs cannot cover 24^5 leaves");
    p.settings.deadline = None;
    let exact = plan(&p, &mut ChaCha8Rng::seed_from_u64(0)).expect("plan");
    assert_eq!(exact.gap, None);
    // The optimum lies within the certified gap below the anytime plan.
    assert!(stopped.cost >= exact.cost);
    assert!(
        stopped.cost - exact.cost <= gap * (1.0 + 1e-12),
        "gap {gap} does not cover {}",
        stopped.cost - exact.cost
    );
    // A generous deadline finishes and agrees with the exact search.
    p.settings.deadline = Some(std::time::Duration::from_secs(600));
    let long = plan(&p, &mut ChaCha8Rng::seed_from_u64(0)).expect("plan");
    assert_eq!(
        (long.moves, long.cost, long.gap),
        (exact.moves, exact.cost, None)
    );
}

/// The search compiled for AVX2 and FMA and the baseline copy agree bit for bit: the best leaf
/// of every subtree (cost bits and moves) and the exact cost of single plans, for every leaf
/// cost, with and without a prior (the fast and the generic paths), with and without branch and
/// bound. Skipped (with a line on stderr) on a CPU without AVX2 and FMA, where both are one copy.
#[test]
fn both_instruction_sets_give_the_same_bits() {
    use crate::isa::Isa;
    if !Isa::detect().avx2_fma() {
        eprintln!("skipped: this CPU has no AVX2 and FMA, so only the portable copy runs");
        return;
    }
    let mut compared = 0;
    for seed in 0..3u64 {
        for (method, criterion) in [
            (Method::Dp, Criterion::AOptimal),
            (Method::Dp, Criterion::DOptimal),
            (Method::Dp, Criterion::EOptimal),
            (Method::DpS, Criterion::AOptimal),
        ] {
            for prior in [true, false] {
                for bnb in [true, false] {
                    let mut p = random_problem(900 + seed, 4, 3, prior);
                    p.settings = settings(method, 3, 0.9);
                    p.settings.criterion = criterion;
                    p.settings.branch_and_bound = bnb;
                    let fast = SearchTree::new(&p, 3).expect("tree");
                    assert!(fast.isa().avx2_fma());
                    let portable = SearchTree::new(&p, 3)
                        .expect("tree")
                        .with_isa(Isa::PORTABLE);
                    let what =
                        format!("seed {seed} {method:?} {criterion:?} prior {prior} b&b {bnb}");
                    for a in 0..24u8 {
                        let (x, _) = fast.best_in_subtree(&[a], None).expect("fast");
                        let (y, _) = portable.best_in_subtree(&[a], None).expect("portable");
                        let (x, y) = (x.expect("a leaf"), y.expect("a leaf"));
                        assert_eq!(x.cost.to_bits(), y.cost.to_bits(), "{what}, first move {a}");
                        assert_eq!(x.moves, y.moves, "{what}, first move {a}");
                        let plan = [a, (a * 7 + 3) % 24, (a * 5 + 11) % 24];
                        let (x, y) = (
                            fast.plan_cost(&plan).expect("fast"),
                            portable.plan_cost(&plan).expect("portable"),
                        );
                        assert_eq!(x.to_bits(), y.to_bits(), "{what}, plan {plan:?}");
                        compared += 2;
                    }
                }
            }
        }
    }
    assert_eq!(compared, 3 * 4 * 2 * 2 * 24 * 2);
}
