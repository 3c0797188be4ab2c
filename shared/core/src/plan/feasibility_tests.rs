//! The flight envelope against an independent brute force: every sequence enumerated, positions
//! summed move by move with cos/sin, a sequence feasible only if every position it reaches is
//! inside the envelope (and apart from the others'), information and costs from `fisher`.

use super::tests::{random_problem, settings};
use super::*;
use crate::fisher;
use crate::team::{self, Coordination, InProcess};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The displacement of move `u`, from its definition (angle a·45°, vertical −h, 0, +h).
fn step(p: &PlanProblem, u: usize) -> Vector3<f64> {
    let a = (u / 3) as f64 * std::f64::consts::FRAC_PI_4;
    let v = (u % 3) as f64 - 1.0;
    Vector3::new(
        p.moves.step_length * a.cos(),
        p.moves.step_length * a.sin(),
        p.moves.climb * v,
    )
}

/// The positions a sequence reaches from `p`'s start.
fn path(p: &PlanProblem, seq: &[usize]) -> Vec<Vector3<f64>> {
    let mut x = p.position;
    seq.iter()
        .map(|&u| {
            x += step(p, u);
            x
        })
        .collect()
}

/// Every sequence of `horizon` moves, in lexicographic order.
fn sequences(horizon: usize) -> impl Iterator<Item = Vec<usize>> {
    (0..N_MOVES.pow(horizon as u32)).map(move |code| {
        let mut seq = vec![0; horizon];
        let mut c = code;
        for i in (0..horizon).rev() {
            seq[i] = c % N_MOVES;
            c /= N_MOVES;
        }
        seq
    })
}

/// The cost of a team plan (`seqs[a]` for agent a), from the definitions.
fn team_cost(problems: &[PlanProblem], seqs: &[Vec<usize>], penalised: bool) -> f64 {
    let first = &problems[0];
    let mut blocks: Vec<fisher::Block> = first.nodes.iter().map(|n| n.information).collect();
    for (p, seq) in problems.iter().zip(seqs) {
        let mut w = 1.0;
        for x in path(p, seq) {
            w *= p.settings.discount;
            for (b, n) in blocks.iter_mut().zip(&p.nodes) {
                *b += fisher::measurement_information(&n.params, n.noise_var, &x) * w;
            }
        }
    }
    if penalised {
        let c = first
            .settings
            .beta
            .powi((first.step + first.settings.horizon) as i32);
        fisher::penalised(&blocks, c)
    } else {
        fisher::cost(&blocks, first.settings.criterion)
    }
}

/// The least cost over the feasible team plans and the plans within rounding of it.
fn brute_force(problems: &[PlanProblem], penalised: bool) -> Option<(f64, Vec<Vec<Vec<usize>>>)> {
    let t = problems[0].settings.horizon;
    let env = problems[0].envelope;
    let per_agent: Vec<Vec<Vec<usize>>> = problems
        .iter()
        .map(|p| {
            sequences(t)
                .filter(|s| {
                    let along = path(p, s);
                    along.iter().all(|x| env.contains(x))
                        && p.keep_away.iter().zip(&along).all(|(others, x)| {
                            others.iter().all(|o| (x - o).norm() >= env.separation)
                        })
                })
                .collect()
        })
        .collect();
    let mut all: Vec<(f64, Vec<Vec<usize>>)> = Vec::new();
    let mut idx = vec![0usize; problems.len()];
    if per_agent.iter().any(Vec::is_empty) {
        return None;
    }
    loop {
        let seqs: Vec<Vec<usize>> = idx
            .iter()
            .zip(&per_agent)
            .map(|(&i, s)| s[i].clone())
            .collect();
        let paths: Vec<Vec<Vector3<f64>>> = problems
            .iter()
            .zip(&seqs)
            .map(|(p, s)| path(p, s))
            .collect();
        let apart = (0..t).all(|i| {
            (0..paths.len())
                .all(|a| (0..a).all(|b| (paths[a][i] - paths[b][i]).norm() >= env.separation))
        });
        if apart {
            all.push((team_cost(problems, &seqs, penalised), seqs));
        }
        // Next combination, the last agent fastest: lexicographic in the concatenation.
        let mut k = idx.len();
        loop {
            if k == 0 {
                let min = all.iter().map(|c| c.0).fold(f64::INFINITY, f64::min);
                if !min.is_finite() {
                    return None;
                }
                let near = all
                    .into_iter()
                    .filter(|c| c.0 <= min + 1e-9 * min.abs())
                    .map(|c| c.1)
                    .collect();
                return Some((min, near));
            }
            k -= 1;
            idx[k] += 1;
            if idx[k] < per_agent[k].len() {
                break;
            }
            idx[k] = 0;
        }
    }
}

/// An envelope around `p`'s start whose bounds fall between lattice points: a floor `below` m
/// under the start, a ceiling `above` m over it, and a box reaching `east` m east of the start
/// (unbounded elsewhere).
fn envelope_around(p: &PlanProblem, below: f64, above: f64, east: f64) -> Envelope {
    Envelope {
        z: [p.position.z - below, p.position.z + above],
        x: [f64::NEG_INFINITY, p.position.x + east],
        y: [f64::NEG_INFINITY, f64::INFINITY],
        separation: 0.0,
    }
}

#[test]
fn exact_planners_minimise_over_the_feasible_sequences_only() {
    // Cases whose optimum without the envelope leaves it: the envelope must have mattered.
    let mut constrained = 0;
    for seed in 0..6u64 {
        for &(horizon, method) in &[
            (1, Method::Greedy),
            (2, Method::Dp),
            (3, Method::Dp),
            (2, Method::DpS),
            (3, Method::Prune),
        ] {
            let mut p = random_problem(seed, 2 + seed as usize % 2, 6, seed % 3 != 0);
            p.settings = settings(method, horizon, 0.9);
            // Prune with a beam of 24^(T−1) keeps every partial plan: it must equal dp.
            p.settings.beam = N_MOVES.pow(horizon as u32 - 1);
            p.envelope = envelope_around(&p, 4.5, 1.5, 13.3);
            if seed % 2 == 1 {
                p.settings.criterion = fisher::Criterion::DOptimal;
            }
            let what = format!("seed {seed} {method} T {horizon}");
            let (min, near) =
                brute_force(std::slice::from_ref(&p), method == Method::DpS).expect(&what);
            let got = plan(&p, &mut ChaCha8Rng::seed_from_u64(0)).expect(&what);
            assert!(
                (got.cost - min).abs() <= 1e-9 * min.abs(),
                "{what}: {} vs brute force {min}",
                got.cost
            );
            assert!(
                near.iter().any(|n| n[0] == got.moves),
                "{what}: {:?} is not among the feasible optima {near:?}",
                got.moves
            );
            if near.len() == 1 {
                assert_eq!(got.moves, near[0][0], "{what}: the tie-break");
            }
            for x in path(&p, &got.moves) {
                assert!(p.envelope.contains(&x), "{what}: {x:?} outside");
            }
            let mut free = p.clone();
            free.envelope = Envelope::UNBOUNDED;
            let unconstrained = plan(&free, &mut ChaCha8Rng::seed_from_u64(0)).expect(&what);
            if path(&p, &unconstrained.moves)
                .iter()
                .any(|x| !p.envelope.contains(x))
            {
                constrained += 1;
            }
        }
    }
    assert!(
        constrained >= 10,
        "the envelope changed only {constrained} of 30 plans"
    );
}

#[test]
fn random_draws_uniformly_among_the_feasible_moves_only() {
    let mut p = random_problem(3, 2, 6, true);
    p.settings = settings(Method::Random, 1, 1.0);
    // No descent and nothing east of the start: 24 − 8 (down) − 2 (east, level and up) −
    // 4 (north-east, south-east: level and up) = 10 moves.
    p.envelope = envelope_around(&p, 1.0, 5.0, 5.0);
    let feasible: Vec<usize> = (0..N_MOVES)
        .filter(|&u| p.envelope.contains(&(p.position + step(&p, u))))
        .collect();
    assert_eq!(feasible.len(), 10, "{feasible:?}");
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut counts = [0usize; N_MOVES];
    let draws = 20_000;
    for _ in 0..draws {
        let got = plan(&p, &mut rng).expect("random");
        counts[got.moves[0]] += 1;
    }
    let expected = draws as f64 / feasible.len() as f64;
    let chi2: f64 = feasible
        .iter()
        .map(|&u| (counts[u] as f64 - expected).powi(2) / expected)
        .sum();
    // 9 degrees of freedom: P(χ² > 27.9) = 0.001.
    assert!(chi2 < 27.9, "χ² = {chi2}: {counts:?}");
    for u in 0..N_MOVES {
        if !feasible.contains(&u) {
            assert_eq!(counts[u], 0, "infeasible move {u} drawn");
        }
    }
}

#[test]
fn an_agent_with_no_feasible_move_is_an_error_not_a_panic() {
    let mut p = random_problem(1, 2, 6, true);
    // A floor and ceiling that allow no climb or descent, and a box smaller than one step.
    p.envelope = Envelope {
        z: [p.position.z - 1.0, p.position.z + 1.0],
        x: [p.position.x - 2.0, p.position.x + 2.0],
        y: [p.position.y - 2.0, p.position.y + 2.0],
        separation: 0.0,
    };
    for method in Method::ALL {
        p.settings = settings(method, 3, 1.0);
        let r = plan(&p, &mut ChaCha8Rng::seed_from_u64(0));
        assert!(
            matches!(r, Err(PlanError::Infeasible(_))),
            "{method}: {r:?}"
        );
    }
}

#[test]
fn joint_search_minimises_over_the_feasible_team_plans_and_keeps_agents_apart() {
    for seed in 0..4u64 {
        let mut base = random_problem(40 + seed, 2, 6, true);
        base.settings = settings(Method::Dp, 2, 0.9);
        let mut second = base.clone();
        second.position += Vector3::new(8.0, 3.0, 0.0);
        let mut env = envelope_around(&base, 3.5, 20.0, 25.0);
        env.separation = 9.5;
        let problems: Vec<PlanProblem> = [base, second]
            .into_iter()
            .map(|mut p| {
                p.envelope = env;
                p
            })
            .collect();
        let (min, near) = brute_force(&problems, false).expect("a feasible team plan");
        let joint = team::joint_search(&problems).expect("joint");
        let got: Vec<Vec<usize>> = joint.iter().map(|p| p.moves.clone()).collect();
        let cost = team_cost(&problems, &got, false);
        assert!(
            (cost - min).abs() <= 1e-9 * min,
            "seed {seed}: joint {cost} vs brute force {min}"
        );
        assert!(
            near.contains(&got),
            "seed {seed}: {got:?} not among {near:?}"
        );
        if near.len() == 1 {
            assert_eq!(got, near[0], "seed {seed}: the tie-break");
        }
    }
}

#[test]
fn sequential_plans_keep_the_separation_from_the_earlier_agents_plans() {
    let mut base = random_problem(7, 2, 6, true);
    base.settings = settings(Method::Dp, 2, 1.0);
    base.envelope.separation = 12.0;
    base.envelope.z = [base.position.z - 7.0, base.position.z + 7.0];
    let mut second = base.clone();
    second.position += Vector3::new(5.0, -5.0, 3.0);
    let problems = [base, second];
    for c in [Coordination::Sequential, Coordination::Rounds] {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let plans = team::plan_team(&problems, c, 10, &mut InProcess, &mut rng).expect("plans");
        let a = path(&problems[0], &plans[0].moves);
        let b = path(&problems[1], &plans[1].moves);
        for (i, (x, y)) in a.iter().zip(&b).enumerate() {
            assert!(
                (x - y).norm() >= 12.0,
                "{c}: step {i}: {x:?} and {y:?} are {} m apart",
                (x - y).norm()
            );
        }
        // The second agent's plan is the brute-force optimum given the first agent's.
        let mut second = problems[1].clone();
        for (n, add) in second
            .nodes
            .iter_mut()
            .zip(team::plan_information(&problems[0], &plans[0].moves))
        {
            n.information += add;
        }
        second.keep_away = a.iter().map(|x| vec![*x]).collect();
        if c == Coordination::Sequential {
            let (min, _) = brute_force(std::slice::from_ref(&second), false).expect("feasible");
            let got = team_cost(
                std::slice::from_ref(&second),
                std::slice::from_ref(&plans[1].moves),
                false,
            );
            assert!((got - min).abs() <= 1e-9 * min, "{got} vs {min}");
        }
    }
}
