//! Maximum-likelihood estimation of every node's parameters (docs/architecture.md).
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

mod cg;
mod lm;

use crate::model::{NodeParams, PARAMS};
use cg::conjugate_gradients;
use lm::levenberg_marquardt;
use nalgebra::{Vector3, Vector5};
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

#[cfg(test)]
mod tests;
