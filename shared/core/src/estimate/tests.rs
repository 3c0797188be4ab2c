//! Estimator tests: fits of noise-free and noisy data from a known node, with both solvers.

use super::*;
use nalgebra::Matrix5;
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
        window: None,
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
                window: None,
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
        folded: None,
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
                folded: None,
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

/// A quadratic c + bᵀd + ½ dᵀHd, d = θ − θ₀, written out term by term.
fn quadratic(
    theta: &Vector5<f64>,
    at: &Vector5<f64>,
    c: f64,
    b: &Vector5<f64>,
    h: &Matrix5<f64>,
) -> f64 {
    let d: Vec<f64> = (0..PARAMS).map(|a| theta[a] - at[a]).collect();
    let mut v = c;
    for a in 0..PARAMS {
        v += b[a] * d[a];
        for e in 0..PARAMS {
            v += 0.5 * d[a] * h[(a, e)] * d[e];
        }
    }
    v
}

/// Folded models add as their values do: the sum of two models, re-centred at the first one's
/// point, has at every θ the sum of their values, and its gradient is the sum of theirs (central
/// differences of the term-by-term quadratics).
#[test]
fn folded_models_add_as_their_values_do() {
    let mut rng = ChaCha8Rng::seed_from_u64(2801);
    let model = |rng: &mut ChaCha8Rng| {
        let g = Matrix5::from_fn(|_, _| rng.random_range(-1.0..1.0));
        let at = Vector5::from_fn(|_, _| rng.random_range(-50.0..50.0));
        let lin = Linearisation {
            objective: rng.random_range(0.0..1e3),
            gradient: Vector5::from_fn(|_, _| rng.random_range(-10.0..10.0)),
            gauss_newton: g.transpose() * g,
        };
        Folded::new(at, &lin, rng.random_range(1..100))
    };
    for _ in 0..20 {
        let (m1, m2) = (model(&mut rng), model(&mut rng));
        let mut sum = m1;
        sum.add(&m2);
        assert_eq!(sum.measurements, m1.measurements + m2.measurements);
        let value =
            |m: &Folded, t: &Vector5<f64>| quadratic(t, &m.at, m.value, &m.gradient, &m.hessian);
        for _ in 0..10 {
            let theta = Vector5::from_fn(|_, _| rng.random_range(-60.0..60.0));
            let want = value(&m1, &theta) + value(&m2, &theta);
            assert!(
                (sum.value_at(&theta) - want).abs() <= 1e-9 * want.abs().max(1.0),
                "{} vs {want}",
                sum.value_at(&theta)
            );
            let g = sum.gradient_at(&theta);
            for a in 0..PARAMS {
                let mut e = Vector5::zeros();
                e[a] = 1e-3;
                let fd = (value(&m1, &(theta + e)) + value(&m2, &(theta + e))
                    - value(&m1, &(theta - e))
                    - value(&m2, &(theta - e)))
                    / 2e-3;
                assert!(
                    (g[a] - fd).abs() <= 1e-6 * fd.abs().max(1.0),
                    "{a}: {} vs {fd}",
                    g[a]
                );
            }
        }
    }
}

/// With a folded model in the objective, the best γ and K for a position are found exactly:
/// the projection's objective is the objective at its point, and no point of a fine (γ, K)
/// grid over the box at that position does better.
#[test]
fn the_projection_is_exact_with_a_folded_model() {
    let b = bounds();
    let mut rng = ChaCha8Rng::seed_from_u64(2802);
    for case in 0..20 {
        let truth = random_node(&mut rng);
        let xs = positions(40, &mut rng);
        let ys: Vec<f64> = xs
            .iter()
            .map(|x| truth.mean_rss(x) + rng.random_range(-2.0..2.0))
            .collect();
        let pos = Positions::from(xs.as_slice());
        // A model of 40 further measurements folded at a point off the truth.
        let old = positions(40, &mut rng);
        let old_y: Vec<f64> = old
            .iter()
            .map(|x| truth.mean_rss(x) + rng.random_range(-2.0..2.0))
            .collect();
        let at =
            b.clamp(&(truth.to_vector() + Vector5::from_fn(|_, _| rng.random_range(-3.0..3.0))));
        let lin = kernel::linearise(&Positions::from(old.as_slice()), &old_y, 3.0, &at);
        let folded = Folded::new(at, &lin, old.len());
        let prior = Prior::of_box(&b);
        let problem = Problem {
            positions: &pos,
            rss: &ys,
            noise_var: 3.0,
            bounds: &b,
            prior: (case % 2 == 1).then_some(&prior),
            folded: Some(&folded),
        };
        let mut theta = random_node(&mut rng).to_vector();
        theta[4] = rng.random_range(0.0..10.0);
        let (t, f) = problem.projected_objective(&theta);
        assert_eq!((t[2], t[3], t[4]), (theta[2], theta[3], theta[4]));
        let exact = problem.objective(&t);
        assert!(
            (f - exact).abs() <= 1e-9 * exact.abs(),
            "case {case}: {f} vs {exact}"
        );
        let steps = 200;
        for gi in 0..=steps {
            for ki in 0..=steps {
                let mut p = t;
                p[0] = b.lo[0] + (b.hi[0] - b.lo[0]) * gi as f64 / steps as f64;
                p[1] = b.lo[1] + (b.hi[1] - b.lo[1]) * ki as f64 / steps as f64;
                let g = problem.objective(&p);
                assert!(
                    g >= f - 1e-9 * f.abs(),
                    "case {case}: grid {p:?} {g} below {f}"
                );
            }
        }
    }
}

/// The fixed-lag mode: until the window first fills twice over, its fits are bit for bit the
/// batch fit's; afterwards it keeps at most 2W measurements, counts every one, and its estimate
/// stays near the batch fit's (a small fraction of the batch fit's own standard deviation from
/// the CRLB), as does its information.
#[test]
fn a_fixed_lag_estimator_tracks_the_batch_fit() {
    let window = 300;
    let mut rng = ChaCha8Rng::seed_from_u64(2803);
    let nodes = 3;
    let noise_var: Vec<f64> = (0..nodes).map(|_| rng.random_range(2.0..5.0)).collect();
    let truths: Vec<NodeParams> = (0..nodes).map(|_| random_node(&mut rng)).collect();
    let noise: Vec<Normal<f64>> = noise_var
        .iter()
        .map(|v| Normal::new(0.0, v.sqrt()).expect("σ"))
        .collect();
    let mut batch = Estimator::new(settings(), noise_var.clone(), true);
    let lag = EstimatorSettings {
        window: Some(window),
        ..settings()
    };
    let mut fixed = Estimator::new(lag, noise_var.clone(), true);
    let mut worst = vec![0.0f64; PARAMS];
    for step in 0..1000 {
        for _ in 0..4 {
            let x = positions(1, &mut rng)[0];
            let y: Vec<f64> = truths
                .iter()
                .zip(&noise)
                .map(|(t, n)| t.mean_rss(&x) + n.sample(&mut rng))
                .collect();
            batch.add(x, &y);
            fixed.add(x, &y);
        }
        let before_fold = fixed.kept() == fixed.measurements();
        batch.update();
        fixed.update();
        assert_eq!(fixed.measurements(), batch.measurements());
        assert!(
            fixed.kept() < 2 * window,
            "step {step}: {} kept",
            fixed.kept()
        );
        if before_fold {
            assert_eq!(fixed.estimate(), batch.estimate(), "step {step}");
            continue;
        }
        for f in fixed.folded() {
            let f = f.as_ref().expect("folded");
            assert_eq!(f.measurements + fixed.kept(), fixed.measurements());
        }
        if step < 500 {
            continue;
        }
        let info = batch.information();
        for j in 0..nodes {
            let cov = info[j].try_inverse().expect("invertible");
            let (a, b) = (
                fixed.estimate()[j].to_vector(),
                batch.estimate()[j].to_vector(),
            );
            for p in 0..PARAMS {
                worst[p] = worst[p].max((a[p] - b[p]).abs() / cov[(p, p)].sqrt());
            }
        }
    }
    // Measured: at most 1.22 σ (in K); the batch fit itself is up to 2.4 σ from the truth here.
    // A fold without its gradient moves it by 2 to 3 σ.
    assert!(
        worst.iter().all(|w| *w < 1.5),
        "|fixed − batch| / σ_CRLB per parameter, worst over steps 500..1000: {worst:?}"
    );
    let (fi, bi) = (fixed.information(), batch.information());
    for j in 0..nodes {
        let rel = (fi[j] - bi[j]).norm() / bi[j].norm();
        assert!(rel < 0.01, "node {j}: information differs by {rel:e}");
    }
}

/// Scan sums whose estimator drops its oldest measurements (the fixed-lag mode) hold what they
/// would had nothing been dropped: bit for bit the sums of every measurement at once.
#[test]
fn scan_sums_keep_what_the_estimator_drops() {
    let b = bounds();
    let mut rng = ChaCha8Rng::seed_from_u64(2804);
    let (xs, ys, _) = scan_problem(600, &mut rng);
    let mut whole = scan::ScanSums::new(&b, 1);
    whole.absorb(&Positions::from(xs.as_slice()), &[&ys]);
    let mut kept = scan::ScanSums::new(&b, 1);
    // The window the estimator holds: [first, end).
    let mut first = 0;
    let mut end = 0;
    while end < xs.len() {
        end = (end + rng.random_range(1..80)).min(xs.len());
        kept.absorb(&Positions::from(&xs[first..end]), &[&ys[first..end]]);
        let k = rng.random_range(0..=end - first);
        kept.dropped(k);
        first += k;
    }
    assert!(first > 0);
    assert_eq!(kept.count(0), xs.len());
    assert_eq!(kept, {
        let mut w = whole.clone();
        w.dropped(first);
        w
    });
}
