//! The nonlinear conjugate-gradient solver (the `argmin` crate) on the box-transformed
//! parameters ([`Transformed`]).

use super::lm::linearise;
use super::{objective, Bounds, MAX_ITERATIONS};
use crate::model::{NodeParams, PARAMS};
use nalgebra::{Vector3, Vector5};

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
pub(super) fn conjugate_gradients(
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
