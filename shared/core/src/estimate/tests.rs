//! Estimator tests: fits of noise-free and noisy data from a known node, with both solvers.

use super::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

fn bounds() -> Bounds {
    Bounds::from_ranges(&[
        (5.0, 10.0),
        (-30.0, -10.0),
        (-100.0, 100.0),
        (-100.0, 100.0),
        (0.0, 10.0),
    ])
}

fn settings() -> EstimatorSettings {
    EstimatorSettings {
        solver: Solver::Lm,
        starts: 8,
        bounds: bounds(),
        objective: Objective::Mle,
    }
}

fn truth() -> NodeParams {
    NodeParams {
        gamma: 7.5,
        k: -22.0,
        position: Vector3::new(35.0, -20.0, 6.0),
    }
}

/// Measurement positions spread over the region at varying altitude.
/// A node drawn inside the paper's ranges (γ, K, then x, y, z, in that order from `rng`).
fn random_node(rng: &mut ChaCha8Rng) -> NodeParams {
    NodeParams {
        gamma: rng.random_range(5.0..10.0),
        k: rng.random_range(-30.0..-10.0),
        position: Vector3::new(
            rng.random_range(-90.0..90.0),
            rng.random_range(-90.0..90.0),
            rng.random_range(0.0..10.0),
        ),
    }
}

fn positions(n: usize, rng: &mut ChaCha8Rng) -> Vec<Vector3<f64>> {
    (0..n)
        .map(|_| {
            Vector3::new(
                rng.random_range(-100.0..100.0),
                rng.random_range(-100.0..100.0),
                rng.random_range(20.0..70.0),
            )
        })
        .collect()
}

#[test]
fn recovers_the_truth_from_noise_free_data() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let t = truth();
    let xs = positions(30, &mut rng);
    let ys: Vec<f64> = xs.iter().map(|x| t.mean_rss(x)).collect();
    let warm = NodeParams::from_vector(&bounds().centre());
    let fit = fit_node(
        &Positions::from(xs.as_slice()),
        &ys,
        3.0,
        &warm,
        &settings(),
    );
    let err = (fit.params.to_vector() - t.to_vector()).abs();
    assert!(fit.objective < 1e-12, "objective {}", fit.objective);
    assert!(err.max() < 1e-4, "error {err:?}");
}

#[test]
fn error_shrinks_as_measurements_grow() {
    // Mean location error over 20 noisy data sets for 10, 40 and 160 measurements.
    let t = truth();
    let noise = Normal::new(0.0, 2.0f64.sqrt()).expect("normal");
    let mut errs = Vec::new();
    for n in [10, 40, 160] {
        let mut total = 0.0;
        for trial in 0..20u64 {
            let mut rng = ChaCha8Rng::seed_from_u64(1000 * n as u64 + trial);
            let xs = positions(n, &mut rng);
            let ys: Vec<f64> = xs
                .iter()
                .map(|x| t.mean_rss(x) + noise.sample(&mut rng))
                .collect();
            let warm = NodeParams::from_vector(&bounds().centre());
            let fit = fit_node(
                &Positions::from(xs.as_slice()),
                &ys,
                2.0,
                &warm,
                &settings(),
            );
            total += (fit.params.position - t.position).norm();
        }
        errs.push(total / 20.0);
    }
    assert!(errs[0] > errs[1] && errs[1] > errs[2], "errors {errs:?}");
    assert!(errs[2] < 0.5 * errs[0], "errors {errs:?}");
}

#[test]
fn conjugate_gradients_fit_noise_free_data() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let t = truth();
    let xs = positions(30, &mut rng);
    let ys: Vec<f64> = xs.iter().map(|x| t.mean_rss(x)).collect();
    let warm = NodeParams::from_vector(&bounds().centre());
    let cg = EstimatorSettings {
        solver: Solver::Cg,
        ..settings()
    };
    let fit = fit_node(&Positions::from(xs.as_slice()), &ys, 3.0, &warm, &cg);
    let err = (fit.params.position - t.position).norm();
    // CG converges more slowly than LM; it still finds the truth's basin and fits closely.
    assert!(fit.objective < 1e-4, "objective {}", fit.objective);
    assert!(err < 0.5, "location error {err}");
}

#[test]
fn estimates_stay_inside_the_box() {
    // Data from a node outside the box: the fit must still land inside it.
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let outside = NodeParams {
        gamma: 12.0,
        k: -5.0,
        position: Vector3::new(150.0, 0.0, 3.0),
    };
    let xs = positions(25, &mut rng);
    let ys: Vec<f64> = xs.iter().map(|x| outside.mean_rss(x)).collect();
    let b = bounds();
    let fit = fit_node(
        &Positions::from(xs.as_slice()),
        &ys,
        3.0,
        &NodeParams::from_vector(&b.centre()),
        &settings(),
    );
    let v = fit.params.to_vector();
    for i in 0..PARAMS {
        assert!(
            v[i] >= b.lo[i] && v[i] <= b.hi[i],
            "component {i} = {} outside",
            v[i]
        );
    }
}

/// With γ and the position fixed (empty ranges), K is the only unknown and enters linearly:
/// the MLE is the mean of y + γ L, and the MAP estimate the precision-weighted mean of that
/// and the prior's centre, clamped into the box.
#[test]
fn map_and_mle_of_k_alone_have_their_closed_forms() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let t = truth();
    let xs = positions(20, &mut rng);
    let noise = Normal::new(0.0, 2.0).expect("normal");
    let ys: Vec<f64> = xs
        .iter()
        .map(|x| t.mean_rss(x) + noise.sample(&mut rng))
        .collect();
    let v = 4.0;
    let s = t.position;
    for (k_lo, k_hi) in [(-30.0, -10.0), (-21.0, -10.0)] {
        let b = Bounds::from_ranges(&[
            (t.gamma, t.gamma),
            (k_lo, k_hi),
            (s.x, s.x),
            (s.y, s.y),
            (s.z, s.z),
        ]);
        let n = xs.len() as f64;
        let sum: f64 = xs
            .iter()
            .zip(&ys)
            .map(|(x, y)| y + t.gamma * (x - s).norm().log10())
            .sum();
        let w = 12.0 / ((k_hi - k_lo) * (k_hi - k_lo));
        let c = 0.5 * (k_lo + k_hi);
        for (objective, want) in [
            (Objective::Mle, sum / n),
            (Objective::Map, (sum / v + w * c) / (n / v + w)),
        ] {
            let settings = EstimatorSettings {
                solver: Solver::Lm,
                starts: 3,
                bounds: b,
                objective,
            };
            let fit = fit_node(
                &Positions::from(xs.as_slice()),
                &ys,
                v,
                &NodeParams::from_vector(&b.centre()),
                &settings,
            );
            let want = want.clamp(k_lo, k_hi);
            assert!(
                (fit.params.k - want).abs() < 1e-9,
                "{objective:?} in [{k_lo}, {k_hi}]: K {} against {want}",
                fit.params.k
            );
            assert_eq!(fit.status, Status::Converged);
        }
    }
}

/// The MAP objective against the reference's own arithmetic, and its gradient against central
/// differences of the objective.
#[test]
fn map_objective_and_gradient_match_independent_arithmetic() {
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let xs = positions(17, &mut rng);
    let ys: Vec<f64> = (0..17).map(|_| rng.random_range(-60.0..-20.0)).collect();
    let b = bounds();
    let prior = Prior::of_box(&b);
    let pos = Positions::from(xs.as_slice());
    let problem = Problem {
        positions: &pos,
        rss: &ys,
        noise_var: 2.5,
        bounds: &b,
        prior: Some(&prior),
    };
    let reference = super::reference::Problem {
        positions: &xs,
        rss: &ys,
        noise_var: 2.5,
        lo: b.lo,
        hi: b.hi,
        prior: Some((
            [0.48, 12.0 / 400.0, 12.0 / 40_000.0, 12.0 / 40_000.0, 0.12],
            [7.5, -20.0, 0.0, 0.0, 5.0],
        )),
    };
    for _ in 0..5 {
        let theta = Vector5::from_fn(|a, _| rng.random_range(b.lo[a]..b.hi[a]));
        let lin = problem.linearise(&theta);
        let want = reference.value(&theta);
        assert!((lin.objective - want).abs() <= 1e-12 * want, "objective");
        for a in 0..PARAMS {
            let h = 1e-6 * (b.hi[a] - b.lo[a]);
            let (mut tp, mut tm) = (theta, theta);
            tp[a] += h;
            tm[a] -= h;
            let fd = (problem.objective(&tp) - problem.objective(&tm)) / (2.0 * h);
            assert!(
                (fd - lin.gradient[a]).abs() <= 1e-6 * (1.0 + fd.abs()),
                "gradient {a}: {} against {fd}",
                lin.gradient[a]
            );
        }
    }
}

/// Short flights along a line leave mirror images and bound-hugging basins (the ambiguities the
/// start scan is for): from a warm start at the mirror image of the truth, every fit must reach
/// the global optimum of the 64-start reference, or beat it.
#[test]
fn fits_of_ambiguous_flights_reach_the_reference_optimum() {
    let b = bounds();
    let noise = Normal::new(0.0, 2.0f64.sqrt()).expect("normal");
    let mut misses = Vec::new();
    for trial in 0..24u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(500 + trial);
        let truth = random_node(&mut rng);
        // 8 to 15 measurements at 11–20 m along a line through the region: the fit cannot tell
        // the node from its mirror image across the line, except through the noise.
        let n = rng.random_range(8..16);
        let (y0, dy) = (rng.random_range(-60.0..60.0), rng.random_range(-0.3..0.3));
        let xs: Vec<Vector3<f64>> = (0..n)
            .map(|i| {
                let x = -90.0 + 180.0 * i as f64 / (n - 1) as f64;
                Vector3::new(x, y0 + dy * x, rng.random_range(11.0..20.0))
            })
            .collect();
        let ys: Vec<f64> = xs
            .iter()
            .map(|x| truth.mean_rss(x) + noise.sample(&mut rng))
            .collect();
        let mut mirror = truth;
        mirror.position.y =
            (2.0 * (y0 + dy * truth.position.x) - truth.position.y).clamp(-100.0, 100.0);
        let fit = fit_node(
            &Positions::from(xs.as_slice()),
            &ys,
            2.0,
            &mirror,
            &settings(),
        );
        let reference = super::reference::Problem {
            positions: &xs,
            rss: &ys,
            noise_var: 2.0,
            lo: b.lo,
            hi: b.hi,
            prior: None,
        };
        let best = reference.global(trial);
        let ours = reference.value(&fit.params.to_vector());
        if ours > best.value * (1.0 + 1e-6) {
            misses.push((trial, ours, best.value, fit.start, fit.status));
        }
    }
    assert!(
        misses.is_empty(),
        "fits above the reference's optimum: {misses:?}"
    );
}

/// Random problems for the start scan: `n` measurements of a node that may lie outside the box
/// in γ and K (so that the box's clamp of (γ, K) binds at many cells, on either edge), with noise.
fn scan_problem(n: usize, rng: &mut ChaCha8Rng) -> (Vec<Vector3<f64>>, Vec<f64>, f64) {
    let truth = NodeParams {
        gamma: rng.random_range(2.0..14.0),
        k: rng.random_range(-45.0..5.0),
        position: Vector3::new(
            rng.random_range(-120.0..120.0),
            rng.random_range(-120.0..120.0),
            rng.random_range(-2.0..12.0),
        ),
    };
    let noise_var = rng.random_range(0.5..6.0);
    let noise = Normal::new(0.0, f64::sqrt(noise_var)).expect("normal");
    let xs = positions(n, rng);
    let ys = xs
        .iter()
        .map(|x| truth.mean_rss(x) + noise.sample(rng))
        .collect();
    (xs, ys, noise_var)
}

/// The scan's values and points from the running sums against the direct evaluation at every
/// cell (to 10⁻⁹ relative), for MLE and MAP, with the measurements taken in at once and a few
/// at a time; the cells whose best (γ, K) lies on the box's edges are among them; and the
/// starts chosen from both are the same points, bit for bit.
#[test]
fn scan_from_running_sums_matches_the_direct_scan() {
    let b = bounds();
    let map = Prior::of_box(&b);
    let mut rng = ChaCha8Rng::seed_from_u64(28);
    let close = |a: f64, b: f64| a == b || (a - b).abs() <= 1e-9 * a.abs().max(b.abs());
    let mut edges = [0usize; 4];
    for trial in 0..24 {
        let n = [0, 1, 2, 3, 7, 40, 333, 1_001][trial % 8];
        let (xs, ys, noise_var) = scan_problem(n, &mut rng);
        let pos = Positions::from(xs.as_slice());
        // All at once, and in chunks of 1 to 50, as an estimator's updates take them in.
        let mut whole = scan::ScanSums::new(&b, 1);
        whole.absorb(&pos, &[&ys]);
        let mut chunked = scan::ScanSums::new(&b, 1);
        let mut grown = Positions::new();
        let mut i = 0;
        while i < n {
            let end = (i + rng.random_range(1..50)).min(n);
            for x in &xs[i..end] {
                grown.push(x);
            }
            chunked.absorb(&grown, &[&ys[..end]]);
            i = end;
        }
        assert_eq!(chunked.count(0), n);
        assert_eq!(whole.count(0), n);
        for prior in [None, Some(&map)] {
            let problem = Problem {
                positions: &pos,
                rss: &ys,
                noise_var,
                bounds: &b,
                prior,
            };
            let direct = scan_direct(&problem);
            for sums in [&whole, &chunked] {
                let cells = sums.cells(0, &problem);
                for (c, ((f, t), (fd, td))) in cells.iter().zip(&direct).enumerate() {
                    assert!(close(*f, *fd), "trial {trial} cell {c}: {f} against {fd}");
                    for a in 0..PARAMS {
                        assert!(
                            close(t[a], td[a]),
                            "trial {trial} cell {c} parameter {a}: {} against {}",
                            t[a],
                            td[a]
                        );
                    }
                }
                let values: Vec<f64> = cells.iter().map(|c| c.0).collect();
                let direct_values: Vec<f64> = direct.iter().map(|c| c.0).collect();
                assert_eq!(
                    scan_minima(&values, 7),
                    scan_minima(&direct_values, 7),
                    "trial {trial}: the scan's minima"
                );
                let starts = scan_starts(&cells, 7);
                let want: Vec<Vector5<f64>> = scan_minima(&direct_values, 7)
                    .into_iter()
                    .map(|c| direct[c].1)
                    .collect();
                assert_eq!(starts.len(), want.len(), "trial {trial}: the starts");
                for (s, w) in starts.iter().zip(&want) {
                    assert!(
                        (0..PARAMS).all(|a| close(s[a], w[a])),
                        "trial {trial}: start {s:?} against {w:?}"
                    );
                }
            }
            for (_, t) in &direct {
                edges[0] += usize::from(t[0] == b.lo[0]);
                edges[1] += usize::from(t[0] == b.hi[0]);
                edges[2] += usize::from(t[1] == b.lo[1]);
                edges[3] += usize::from(t[1] == b.hi[1]);
            }
        }
    }
    assert!(
        edges.iter().all(|&e| e > 0),
        "cells on each edge of the (γ, K) box: {edges:?}"
    );
}

/// An estimator's fits, step after step with the scan's sums kept between updates, are bit for
/// bit those of fresh fits from all the measurements so far (whose scan sums everything again),
/// for MLE and MAP.
#[test]
fn kept_scan_sums_give_the_fits_of_fresh_ones() {
    for objective in [Objective::Mle, Objective::Map] {
        let mut rng = ChaCha8Rng::seed_from_u64(2828);
        let noise_var: Vec<f64> = (0..3).map(|_| rng.random_range(0.5..6.0)).collect();
        let truths: Vec<NodeParams> = (0..3).map(|_| random_node(&mut rng)).collect();
        let settings = EstimatorSettings {
            objective,
            ..settings()
        };
        let mut est = Estimator::new(settings, noise_var.clone(), true);
        let mut xs = Vec::new();
        let mut rss = vec![Vec::new(); 3];
        for step in 0..40 {
            // One to three measurements between updates.
            for _ in 0..1 + step % 3 {
                let x = positions(1, &mut rng)[0];
                let y: Vec<f64> = truths
                    .iter()
                    .zip(&noise_var)
                    .map(|(t, v)| t.mean_rss(&x) + rng.random_range(-1.0..1.0) * v.sqrt())
                    .collect();
                est.add(x, &y);
                xs.push(x);
                for (r, v) in rss.iter_mut().zip(&y) {
                    r.push(*v);
                }
            }
            let warm = est.estimate().to_vec();
            est.update();
            let pos = Positions::from(xs.as_slice());
            for j in 0..3 {
                let fresh = fit_node(&pos, &rss[j], noise_var[j], &warm[j], &settings);
                assert_eq!(
                    est.estimate()[j],
                    fresh.params,
                    "{objective:?} step {step} node {j}"
                );
            }
        }
    }
}
