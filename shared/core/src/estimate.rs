//! Maximum-likelihood estimation of every node's parameters (design.md §1).
//!
//! With Gaussian noise the likelihood of node j's measurements is maximised by the weighted
//! nonlinear least-squares fit  min_θ ½ Σ_i (y_ij − μ_j(x_i; θ))² / σ_j², θ in the scenario's box.
//! The information matrix is block diagonal, so the M nodes are M independent 5-parameter fits.
//!
//! The solver is a box-constrained Levenberg–Marquardt with the analytic Jacobian: Marquardt's
//! diagonal scaling, a projected step, and the usual active set (a parameter on its bound whose
//! gradient points outward is held there for the step). It is written out here rather than taken
//! from the `levenberg-marquardt` crate because that crate has no bounds: with the bounded-variable
//! sine transform it crept along the flat valleys of distance-only data and ran out of patience
//! (1,200 evaluations) on most fits, 30,000 residual evaluations and 80 ms per 5-node update; this
//! one needs a few hundred evaluations per update (see benches/estimator.rs).
//!
//! Each fit starts from the last estimate (warm start) and from further spread-out starts across
//! the box, to escape the mirror ambiguities of distance-only data; the lowest objective wins, the
//! earlier start on a tie.

use crate::model::{NodeParams, PARAMS};
use nalgebra::{Matrix5, Vector3, Vector5};
use serde::{Deserialize, Serialize};

/// Largest number of iterations of one fit.
const MAX_ITERATIONS: usize = 200;

/// The box θ is constrained to: [γ, K, s_x, s_y, s_z] each as (low, high).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Lower bounds.
    pub lo: [f64; PARAMS],
    /// Upper bounds.
    pub hi: [f64; PARAMS],
}

impl Bounds {
    /// Build from (low, high) pairs.
    pub fn from_ranges(r: &[(f64, f64); PARAMS]) -> Self {
        Self {
            lo: r.map(|x| x.0),
            hi: r.map(|x| x.1),
        }
    }

    /// The box centre.
    pub fn centre(&self) -> Vector5<f64> {
        Vector5::from_fn(|i, _| 0.5 * (self.lo[i] + self.hi[i]))
    }

    /// The nearest point of the box.
    pub fn clamp(&self, theta: &Vector5<f64>) -> Vector5<f64> {
        Vector5::from_fn(|i, _| theta[i].clamp(self.lo[i], self.hi[i]))
    }
}

/// Which solver fits each node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Solver {
    /// Box-constrained Levenberg–Marquardt with the analytic Jacobian.
    #[default]
    Lm,
    /// Nonlinear conjugate gradients (Polak–Ribière, Moré–Thuente line search; the `argmin`
    /// crate), the paper's method, on the box-transformed parameters.
    Cg,
}

/// Estimator settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorSettings {
    /// The solver.
    pub solver: Solver,
    /// Number of starts per node (the warm start counts as one).
    pub starts: usize,
    /// Parameter box.
    pub bounds: Bounds,
}

/// Result of one node's fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NodeFit {
    /// The estimate.
    pub params: NodeParams,
    /// ½ Σ r², r = (y − μ)/σ, at the estimate.
    pub objective: f64,
    /// Residual evaluations spent over all starts.
    pub evaluations: usize,
    /// Index of the winning start (0 = warm start).
    pub start: usize,
}

/// ½ Σ ((y − μ)/σ)², the gradient Jᵀr and the Gauss–Newton matrix JᵀJ, r = (y − μ)/σ.
fn linearise(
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
fn levenberg_marquardt(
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

/// The objective in unconstrained variables φ for the conjugate-gradient solver: θ = lo + (hi −
/// lo)(1 + sin φ)/2 maps every φ into the box (the bounded-variable transform of MINUIT).
struct Transformed<'a> {
    positions: &'a [Vector3<f64>],
    rss: &'a [f64],
    noise_var: f64,
    bounds: &'a Bounds,
}

impl Transformed<'_> {
    fn theta(&self, phi: &[f64]) -> Vector5<f64> {
        let b = self.bounds;
        Vector5::from_fn(|i, _| b.lo[i] + (b.hi[i] - b.lo[i]) * 0.5 * (1.0 + phi[i].sin()))
    }

    fn phi(&self, theta: &Vector5<f64>) -> Vec<f64> {
        let b = self.bounds;
        (0..PARAMS)
            .map(|i| {
                let span = b.hi[i] - b.lo[i];
                if span <= 0.0 {
                    return 0.0;
                }
                // Off the bounds, where the transform's derivative vanishes.
                let u = ((theta[i] - b.lo[i]) / span).clamp(1e-6, 1.0 - 1e-6);
                (2.0 * u - 1.0).asin()
            })
            .collect()
    }
}

impl argmin::core::CostFunction for Transformed<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, phi: &Vec<f64>) -> Result<f64, argmin::core::Error> {
        Ok(objective(
            self.positions,
            self.rss,
            self.noise_var,
            &NodeParams::from_vector(&self.theta(phi)),
        ))
    }
}

impl argmin::core::Gradient for Transformed<'_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, phi: &Vec<f64>) -> Result<Vec<f64>, argmin::core::Error> {
        let (_, g, _) = linearise(self.positions, self.rss, self.noise_var, &self.theta(phi));
        let b = self.bounds;
        Ok((0..PARAMS)
            .map(|i| g[i] * 0.5 * (b.hi[i] - b.lo[i]) * phi[i].cos())
            .collect())
    }
}

/// Nonlinear conjugate gradients from `theta0`; returns (θ̂, objective, cost evaluations).
fn conjugate_gradients(
    positions: &[Vector3<f64>],
    rss: &[f64],
    noise_var: f64,
    bounds: &Bounds,
    theta0: &Vector5<f64>,
) -> (Vector5<f64>, f64, usize) {
    use argmin::core::{Executor, State};
    use argmin::solver::conjugategradient::{beta::PolakRibiere, NonlinearConjugateGradient};
    use argmin::solver::linesearch::MoreThuenteLineSearch;
    let problem = Transformed {
        positions,
        rss,
        noise_var,
        bounds,
    };
    let start = problem.phi(&bounds.clamp(theta0));
    let at = |phi: &[f64]| {
        let t = Transformed {
            positions,
            rss,
            noise_var,
            bounds,
        }
        .theta(phi);
        (
            t,
            objective(positions, rss, noise_var, &NodeParams::from_vector(&t)),
        )
    };
    let solver = NonlinearConjugateGradient::new(MoreThuenteLineSearch::new(), PolakRibiere::new())
        .restart_iters(PARAMS as u64)
        .restart_orthogonality(0.1);
    let result = Executor::new(problem, solver)
        .configure(|s| s.param(start.clone()).max_iters(MAX_ITERATIONS as u64))
        .run();
    match result {
        Ok(r) => {
            let st = r.state();
            let evals = st.get_func_counts().values().sum::<u64>() as usize;
            let (t, obj) = at(st.get_best_param().unwrap_or(&start));
            (t, obj, evals)
        }
        // A line search that cannot make progress ends the fit where it started.
        Err(_) => {
            let (t, obj) = at(&start);
            (t, obj, 1)
        }
    }
}

/// The fixed, spread-out starts after the warm start: a Kronecker (golden-ratio) sequence over
/// the horizontal box, the centre of the other ranges.
fn start_point(bounds: &Bounds, warm: &Vector5<f64>, index: usize) -> Vector5<f64> {
    if index == 0 {
        return *warm;
    }
    let c = bounds.centre();
    let (a1, a2) = (0.754_877_666_246_692_7, 0.569_840_290_998_053_3);
    let f = |x: f64| x - x.floor();
    let u = f(0.5 + a1 * index as f64);
    let v = f(0.5 + a2 * index as f64);
    Vector5::new(
        c[0],
        c[1],
        bounds.lo[2] + u * (bounds.hi[2] - bounds.lo[2]),
        bounds.lo[3] + v * (bounds.hi[3] - bounds.lo[3]),
        c[4],
    )
}

fn objective(positions: &[Vector3<f64>], rss: &[f64], noise_var: f64, p: &NodeParams) -> f64 {
    0.5 * positions
        .iter()
        .zip(rss)
        .map(|(x, y)| {
            let r = y - p.mean_rss(x);
            r * r
        })
        .sum::<f64>()
        / noise_var
}

/// Fit one node from its measurements (`positions[i]`, `rss[i]`), starting at `warm`.
pub fn fit_node(
    positions: &[Vector3<f64>],
    rss: &[f64],
    noise_var: f64,
    warm: &NodeParams,
    settings: &EstimatorSettings,
) -> NodeFit {
    let b = &settings.bounds;
    let warm_v = b.clamp(&warm.to_vector());
    let mut best: Option<NodeFit> = None;
    let mut evaluations = 0;
    for s in 0..settings.starts.max(1) {
        let theta0 = start_point(b, &warm_v, s);
        let (theta, obj, evals) = match settings.solver {
            Solver::Lm => levenberg_marquardt(positions, rss, noise_var, b, &theta0),
            Solver::Cg => conjugate_gradients(positions, rss, noise_var, b, &theta0),
        };
        evaluations += evals;
        if obj.is_finite() && best.is_none_or(|f| obj < f.objective) {
            best = Some(NodeFit {
                params: NodeParams::from_vector(&theta),
                objective: obj,
                evaluations: 0,
                start: s,
            });
        }
    }
    let mut fit = best.unwrap_or(NodeFit {
        params: NodeParams::from_vector(&warm_v),
        objective: objective(positions, rss, noise_var, &NodeParams::from_vector(&warm_v)),
        evaluations: 0,
        start: 0,
    });
    fit.evaluations = evaluations;
    fit
}

#[cfg(test)]
mod tests {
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
        let fit = fit_node(&xs, &ys, 3.0, &warm, &settings());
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
                let fit = fit_node(&xs, &ys, 2.0, &warm, &settings());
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
        let fit = fit_node(&xs, &ys, 3.0, &warm, &cg);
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
            &xs,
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
}

/// The whole-network estimator: every measurement so far, the current estimate, and the
/// accumulated information at the estimate.
#[derive(Debug, Clone)]
pub struct Estimator {
    settings: EstimatorSettings,
    noise_var: Vec<f64>,
    prior: Option<crate::fisher::Block>,
    positions: Vec<Vector3<f64>>,
    /// rss[j][i]: node j in measurement i.
    rss: Vec<Vec<f64>>,
    estimate: Vec<NodeParams>,
    evaluations: usize,
}

impl Estimator {
    /// A fresh estimator for nodes with these noise variances; the estimate starts at the box
    /// centre. `prior`: start the information at the uniform prior of the box.
    pub fn new(settings: EstimatorSettings, noise_var: Vec<f64>, prior: bool) -> Self {
        let m = noise_var.len();
        let centre = NodeParams::from_vector(&settings.bounds.centre());
        let ranges: [(f64, f64); PARAMS] =
            std::array::from_fn(|i| (settings.bounds.lo[i], settings.bounds.hi[i]));
        Self {
            settings,
            noise_var,
            prior: prior.then(|| crate::fisher::uniform_prior(&ranges)),
            positions: Vec::new(),
            rss: vec![Vec::new(); m],
            estimate: vec![centre; m],
            evaluations: 0,
        }
    }

    /// Record one measurement of every node from `position`.
    pub fn add(&mut self, position: Vector3<f64>, rss: &[f64]) {
        self.positions.push(position);
        for (r, y) in self.rss.iter_mut().zip(rss) {
            r.push(*y);
        }
    }

    /// Number of measurements recorded.
    pub fn measurements(&self) -> usize {
        self.positions.len()
    }

    /// Re-estimate every node from all measurements, warm-started at the last estimate.
    pub fn update(&mut self) {
        use rayon::prelude::*;
        let fits: Vec<NodeFit> = (0..self.estimate.len())
            .into_par_iter()
            .map(|j| {
                fit_node(
                    &self.positions,
                    &self.rss[j],
                    self.noise_var[j],
                    &self.estimate[j],
                    &self.settings,
                )
            })
            .collect();
        for (e, f) in self.estimate.iter_mut().zip(&fits) {
            *e = f.params;
        }
        self.evaluations = fits.iter().map(|f| f.evaluations).sum();
    }

    /// Residual evaluations of the last update.
    pub fn evaluations(&self) -> usize {
        self.evaluations
    }

    /// The current estimate.
    pub fn estimate(&self) -> &[NodeParams] {
        &self.estimate
    }

    /// Known noise variances.
    pub fn noise_var(&self) -> &[f64] {
        &self.noise_var
    }

    /// Accumulated information (prior plus every measurement) evaluated at `params`.
    pub fn information_at(&self, params: &[NodeParams]) -> Vec<crate::fisher::Block> {
        params
            .iter()
            .zip(&self.noise_var)
            .map(|(p, &v)| {
                let mut b = self.prior.unwrap_or_else(crate::fisher::Block::zeros);
                for x in &self.positions {
                    b += crate::fisher::measurement_information(p, v, x);
                }
                b
            })
            .collect()
    }

    /// Accumulated information at the current estimate.
    pub fn information(&self) -> Vec<crate::fisher::Block> {
        self.information_at(&self.estimate)
    }
}
