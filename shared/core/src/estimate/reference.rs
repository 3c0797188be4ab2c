//! A second, independent bounded fit, the yardstick of the estimator's tests: 64 Latin-hypercube
//! starts over the whole box, each descended by a projected Newton method with the exact
//! Hessian (second derivatives of the model included) and an Armijo search along the projection
//! arc, to the limit of the arithmetic. It shares nothing with the solver under test but the
//! box and the data: its own model arithmetic, its own starts, its own algorithm.
//!
//! The objective is ½ Σ ((y − μ)/σ)² and, with a prior, + ½ Σ_a w_a (θ_a − c_a)².

use nalgebra::{Matrix5, Vector3, Vector5};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::LN_10;

/// Starts of the reference.
pub const STARTS: usize = 64;

/// One node's bounded least-squares problem.
#[derive(Debug, Clone, Copy)]
pub struct Problem<'a> {
    /// Measurement positions.
    pub positions: &'a [Vector3<f64>],
    /// RSS measured at each.
    pub rss: &'a [f64],
    /// σ².
    pub noise_var: f64,
    /// Lower bounds [γ, K, x, y, z].
    pub lo: [f64; 5],
    /// Upper bounds.
    pub hi: [f64; 5],
    /// A Gaussian prior: weights w (the diagonal of the precision) and centre c.
    pub prior: Option<([f64; 5], [f64; 5])>,
}

/// A point of the reference's descent.
#[derive(Debug, Clone, Copy)]
pub struct Optimum {
    /// θ = [γ, K, x, y, z].
    pub theta: Vector5<f64>,
    /// The objective there.
    pub value: f64,
    /// Whether a Newton step on the free parameters would gain less than 10⁻¹² of the objective
    /// (a local minimum to the limit of the arithmetic).
    pub stationary: bool,
}

impl Problem<'_> {
    /// μ at x, its gradient and its Hessian in θ, written out from μ = K − γ ln(d²) / (2 ln 10).
    fn model(theta: &Vector5<f64>, x: &Vector3<f64>) -> (f64, Vector5<f64>, Matrix5<f64>) {
        let (g, k) = (theta[0], theta[1]);
        let u = Vector3::new(x.x - theta[2], x.y - theta[3], x.z - theta[4]);
        let d2 = (u.x * u.x + u.y * u.y + u.z * u.z).max(1e-12);
        let half_log10 = d2.ln() / (2.0 * LN_10);
        let mu = k - g * half_log10;
        // ∂μ/∂s = γ u / (d² ln 10), since ∂d²/∂s = −2u.
        let q = 1.0 / (d2 * LN_10);
        let grad = Vector5::new(-half_log10, 1.0, g * q * u.x, g * q * u.y, g * q * u.z);
        let mut hess = Matrix5::zeros();
        for a in 0..3 {
            // ∂²μ/∂γ∂s_a = u_a / (d² ln 10)
            hess[(0, 2 + a)] = q * u[a];
            hess[(2 + a, 0)] = q * u[a];
            for b in 0..3 {
                // ∂²μ/∂s_a∂s_b = γ/ln 10 · (2 u_a u_b / d⁴ − δ_ab / d²)
                let delta = if a == b { 1.0 } else { 0.0 };
                hess[(2 + a, 2 + b)] = g / LN_10 * (2.0 * u[a] * u[b] / (d2 * d2) - delta / d2);
            }
        }
        (mu, grad, hess)
    }

    /// The objective alone.
    pub fn value(&self, theta: &Vector5<f64>) -> f64 {
        let mut s = 0.0;
        for (x, y) in self.positions.iter().zip(self.rss) {
            let r = y - Self::model(theta, x).0;
            s += r * r;
        }
        let mut v = 0.5 * s / self.noise_var;
        if let Some((w, c)) = &self.prior {
            for a in 0..5 {
                v += 0.5 * w[a] * (theta[a] - c[a]).powi(2);
            }
        }
        v
    }

    /// The objective, its gradient and its exact Hessian.
    pub fn derivatives(&self, theta: &Vector5<f64>) -> (f64, Vector5<f64>, Matrix5<f64>) {
        let mut f = 0.0;
        let mut grad = Vector5::zeros();
        let mut hess = Matrix5::zeros();
        for (x, y) in self.positions.iter().zip(self.rss) {
            let (mu, dmu, d2mu) = Self::model(theta, x);
            let r = y - mu;
            f += r * r;
            // f = ½ Σ r², r = y − μ: ∇f = −Σ r ∇μ, ∇²f = Σ (∇μ ∇μᵀ − r ∇²μ).
            grad -= dmu * r;
            hess += dmu * dmu.transpose() - d2mu * r;
        }
        let s = 1.0 / self.noise_var;
        let (mut f, mut grad, mut hess) = (0.5 * f * s, grad * s, hess * s);
        if let Some((w, c)) = &self.prior {
            for a in 0..5 {
                f += 0.5 * w[a] * (theta[a] - c[a]).powi(2);
                grad[a] += w[a] * (theta[a] - c[a]);
                hess[(a, a)] += w[a];
            }
        }
        (f, grad, hess)
    }

    fn clamp(&self, theta: &Vector5<f64>) -> Vector5<f64> {
        Vector5::from_fn(|a, _| theta[a].clamp(self.lo[a], self.hi[a]))
    }

    /// Bertsekas' ε-active set: a parameter within ε of a bound whose gradient points out of the
    /// box, or a parameter with an empty range.
    fn active(&self, theta: &Vector5<f64>, grad: &Vector5<f64>) -> [bool; 5] {
        std::array::from_fn(|a| {
            let w = self.hi[a] - self.lo[a];
            let eps = 1e-9 * w;
            w <= 0.0
                || (theta[a] <= self.lo[a] + eps && grad[a] > 0.0)
                || (theta[a] >= self.hi[a] - eps && grad[a] < 0.0)
        })
    }

    /// Descend from `start` until no step lowers the objective.
    pub fn descend(&self, start: &Vector5<f64>) -> Optimum {
        let mut theta = self.clamp(start);
        for _ in 0..5000 {
            let (_, grad, _) = self.derivatives(&theta);
            let active = self.active(&theta, &grad);
            // A parameter held near its bound goes onto it: with the gradient pointing out of
            // the box, that lowers the objective to first order.
            for a in 0..5 {
                if active[a] {
                    theta[a] = if grad[a] > 0.0 {
                        self.lo[a]
                    } else {
                        self.hi[a]
                    };
                }
            }
            let (f, grad, hess) = self.derivatives(&theta);
            let active = self.active(&theta, &grad);
            let next = self
                .newton_direction(&grad, &hess, &active)
                .and_then(|d| self.arc_search(&theta, f, &grad, &d))
                .or_else(|| {
                    // Scaled steepest descent on the free parameters.
                    let d = Vector5::from_fn(|a, _| {
                        let w = self.hi[a] - self.lo[a];
                        if active[a] {
                            0.0
                        } else {
                            -grad[a] * w * w
                        }
                    });
                    self.arc_search(&theta, f, &grad, &d)
                });
            match next {
                Some(t) => theta = t,
                None => break,
            }
        }
        let (value, grad, hess) = self.derivatives(&theta);
        Optimum {
            theta,
            value,
            stationary: self.newton_decrement(&theta, &grad, &hess) <= 1e-12 * (1.0 + value),
        }
    }

    /// ½ g_Fᵀ H_FF⁻¹ g_F over the parameters not held at a bound: what a Newton step would still
    /// gain; +∞ where the Hessian of the free parameters is not positive definite.
    pub fn newton_decrement(
        &self,
        theta: &Vector5<f64>,
        grad: &Vector5<f64>,
        hess: &Matrix5<f64>,
    ) -> f64 {
        let free: [bool; 5] = std::array::from_fn(|a| {
            let at_lo = theta[a] <= self.lo[a] && grad[a] > 0.0;
            let at_hi = theta[a] >= self.hi[a] && grad[a] < 0.0;
            self.hi[a] > self.lo[a] && !at_lo && !at_hi
        });
        let mut m = *hess;
        let mut g = *grad;
        for a in 0..5 {
            if !free[a] {
                for c in 0..5 {
                    m[(a, c)] = 0.0;
                    m[(c, a)] = 0.0;
                }
                m[(a, a)] = 1.0;
                g[a] = 0.0;
            }
        }
        m.cholesky()
            .map_or(f64::INFINITY, |ch| 0.5 * g.dot(&ch.solve(&g)))
    }

    /// The Newton direction on the free parameters, the Hessian shifted up to positive
    /// definiteness where it is not.
    fn newton_direction(
        &self,
        grad: &Vector5<f64>,
        hess: &Matrix5<f64>,
        active: &[bool; 5],
    ) -> Option<Vector5<f64>> {
        let scale = (0..5).map(|a| hess[(a, a)].abs()).fold(0.0, f64::max);
        let mut shift = 0.0;
        for _ in 0..40 {
            let mut m = *hess;
            let mut b = -grad;
            for a in 0..5 {
                if active[a] {
                    for c in 0..5 {
                        m[(a, c)] = 0.0;
                        m[(c, a)] = 0.0;
                    }
                    m[(a, a)] = 1.0;
                    b[a] = 0.0;
                } else {
                    m[(a, a)] += shift;
                }
            }
            if let Some(ch) = m.cholesky() {
                return Some(ch.solve(&b));
            }
            shift = if shift == 0.0 {
                1e-10 * scale.max(1e-300)
            } else {
                shift * 10.0
            };
        }
        None
    }

    /// Armijo backtracking along θ(α) = P(θ + α d): the first α = 2^−i with
    /// f(θ(α)) ≤ f + 10⁻⁴ ∇fᵀ(θ(α) − θ) and a strict decrease.
    fn arc_search(
        &self,
        theta: &Vector5<f64>,
        f: f64,
        grad: &Vector5<f64>,
        d: &Vector5<f64>,
    ) -> Option<Vector5<f64>> {
        let mut alpha = 1.0;
        for _ in 0..80 {
            let t = self.clamp(&(theta + d * alpha));
            if t == *theta {
                return None;
            }
            let ft = self.value(&t);
            if ft < f && ft <= f + 1e-4 * grad.dot(&(t - theta)) {
                return Some(t);
            }
            alpha *= 0.5;
        }
        None
    }

    /// The best of [`STARTS`] Latin-hypercube starts (from `seed`): one stratum of 1/64 of
    /// every range per start, the strata paired at random.
    pub fn global(&self, seed: u64) -> Optimum {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let strata: Vec<Vec<usize>> = (0..5)
            .map(|_| {
                let mut p: Vec<usize> = (0..STARTS).collect();
                for i in (1..STARTS).rev() {
                    p.swap(i, rng.random_range(0..=i));
                }
                p
            })
            .collect();
        let mut best: Option<Optimum> = None;
        for s in 0..STARTS {
            let start = Vector5::from_fn(|a, _| {
                let u = (strata[a][s] as f64 + rng.random::<f64>()) / STARTS as f64;
                self.lo[a] + u * (self.hi[a] - self.lo[a])
            });
            let o = self.descend(&start);
            if best.is_none_or(|b| o.value < b.value) {
                best = Some(o);
            }
        }
        best.unwrap_or(Optimum {
            theta: self.clamp(&Vector5::zeros()),
            value: f64::INFINITY,
            stationary: false,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problem<'a>(xs: &'a [Vector3<f64>], ys: &'a [f64]) -> Problem<'a> {
        Problem {
            positions: xs,
            rss: ys,
            noise_var: 2.5,
            lo: [5.0, -30.0, -100.0, -100.0, 0.0],
            hi: [10.0, -10.0, 100.0, 100.0, 10.0],
            prior: Some(([0.48, 0.03, 3e-4, 3e-4, 0.12], [7.5, -20.0, 0.0, 0.0, 5.0])),
        }
    }

    /// The reference's own derivatives against central differences of its objective.
    #[test]
    fn reference_derivatives_match_central_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let xs: Vec<Vector3<f64>> = (0..12)
            .map(|_| {
                Vector3::new(
                    rng.random_range(-100.0..100.0),
                    rng.random_range(-100.0..100.0),
                    rng.random_range(5.0..60.0),
                )
            })
            .collect();
        let ys: Vec<f64> = (0..12).map(|_| rng.random_range(-60.0..-20.0)).collect();
        let p = problem(&xs, &ys);
        let theta = Vector5::new(6.3, -17.0, 20.0, -35.0, 4.0);
        let (f, g, h) = p.derivatives(&theta);
        assert!((f - p.value(&theta)).abs() <= 1e-12 * f);
        for a in 0..5 {
            let step = 1e-5 * theta[a].abs().max(1.0);
            let mut tp = theta;
            let mut tm = theta;
            tp[a] += step;
            tm[a] -= step;
            let fd = (p.value(&tp) - p.value(&tm)) / (2.0 * step);
            assert!((fd - g[a]).abs() <= 1e-6 * (1.0 + g[a].abs()), "g[{a}]");
            let gp = p.derivatives(&tp).1;
            let gm = p.derivatives(&tm).1;
            for b in 0..5 {
                let fd = (gp[b] - gm[b]) / (2.0 * step);
                assert!(
                    (fd - h[(a, b)]).abs() <= 1e-5 * (1.0 + h[(a, b)].abs()),
                    "h[{a},{b}]: {fd} vs {}",
                    h[(a, b)]
                );
            }
        }
    }

    /// On noise-free data from a point inside the box the reference finds that point.
    #[test]
    fn reference_finds_the_truth_of_noise_free_data() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let truth = Vector5::new(7.1, -23.0, 31.0, -44.0, 6.5);
        let xs: Vec<Vector3<f64>> = (0..25)
            .map(|_| {
                Vector3::new(
                    rng.random_range(-100.0..100.0),
                    rng.random_range(-100.0..100.0),
                    rng.random_range(20.0..70.0),
                )
            })
            .collect();
        let ys: Vec<f64> = xs.iter().map(|x| Problem::model(&truth, x).0).collect();
        let p = Problem {
            prior: None,
            ..problem(&xs, &ys)
        };
        let o = p.global(1);
        assert!(o.stationary && o.value < 1e-20, "{o:?}");
        assert!((o.theta - truth).abs().max() < 1e-6, "{o:?}");
    }
}
