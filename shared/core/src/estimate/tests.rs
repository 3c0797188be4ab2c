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
