//! The box-constrained Levenberg–Marquardt solver, and the linearisation (objective, gradient
//! and Gauss–Newton matrix) it shares with the conjugate-gradient solver.

use super::{Bounds, MAX_ITERATIONS};
use crate::model::{NodeParams, PARAMS};
use nalgebra::{Matrix5, Vector3, Vector5};

/// ½ Σ ((y − μ)/σ)², the gradient Jᵀr and the Gauss–Newton matrix JᵀJ, r = (y − μ)/σ.
pub(super) fn linearise(
    positions: &[Vector3<f64>],
    rss: &[f64],
    noise_var: f64,
    theta: &Vector5<f64>,
) -> (f64, Vector5<f64>, Matrix5<f64>) {
    let p = NodeParams::from_vector(theta);
    let mut obj = 0.0;
    let mut grad = Vector5::zeros();
    let mut h = Matrix5::zeros();
    for (x, y) in positions.iter().zip(rss) {
        let r = y - p.mean_rss(x);
        // ∂r/∂θ = −g
        let g = p.gradient(x);
        obj += r * r;
        grad -= g * r;
        h += g * g.transpose();
    }
    (0.5 * obj / noise_var, grad / noise_var, h / noise_var)
}

/// Box-constrained Levenberg–Marquardt from `theta0`; returns (θ̂, objective, evaluations).
pub(super) fn levenberg_marquardt(
    positions: &[Vector3<f64>],
    rss: &[f64],
    noise_var: f64,
    bounds: &Bounds,
    theta0: &Vector5<f64>,
) -> (Vector5<f64>, f64, usize) {
    let mut theta = bounds.clamp(theta0);
    let (mut obj, mut grad, mut h) = linearise(positions, rss, noise_var, &theta);
    let mut evaluations = 1;
    let mut mu = 1e-3;
    for _ in 0..MAX_ITERATIONS {
        // Active set: parameters on a bound with the descent direction pointing out of the box.
        let free: [bool; PARAMS] = std::array::from_fn(|a| {
            let at_lo = theta[a] <= bounds.lo[a] && grad[a] > 0.0;
            let at_hi = theta[a] >= bounds.hi[a] && grad[a] < 0.0;
            !(at_lo || at_hi) && bounds.hi[a] > bounds.lo[a]
        });
        let mut accepted = false;
        while mu < 1e16 {
            let mut a = h;
            let mut b = -grad;
            for i in 0..PARAMS {
                if free[i] {
                    a[(i, i)] += mu * h[(i, i)].max(1e-12);
                } else {
                    for j in 0..PARAMS {
                        a[(i, j)] = 0.0;
                        a[(j, i)] = 0.0;
                    }
                    a[(i, i)] = 1.0;
                    b[i] = 0.0;
                }
            }
            let Some(chol) = a.cholesky() else {
                mu *= 4.0;
                continue;
            };
            let step = chol.solve(&b);
            let trial = bounds.clamp(&(theta + step));
            let (t_obj, t_grad, t_h) = linearise(positions, rss, noise_var, &trial);
            evaluations += 1;
            if t_obj.is_finite() && t_obj < obj {
                let moved = (0..PARAMS)
                    .map(|i| {
                        (trial[i] - theta[i]).abs() / (bounds.hi[i] - bounds.lo[i]).max(1e-300)
                    })
                    .fold(0.0, f64::max);
                let decrease = (obj - t_obj) / obj.max(1e-300);
                theta = trial;
                obj = t_obj;
                grad = t_grad;
                h = t_h;
                mu = (mu / 3.0).max(1e-12);
                accepted = true;
                if moved < 1e-10 || decrease < 1e-13 {
                    return (theta, obj, evaluations);
                }
                break;
            }
            mu *= 4.0;
        }
        if !accepted {
            break;
        }
    }
    (theta, obj, evaluations)
}
