//! The nonlinear conjugate-gradient solver (the `argmin` crate) on the box-transformed
//! parameters ([`Transformed`]).

use super::lm::converged;
use super::{Descent, Problem, Status, MAX_ITERATIONS};
use crate::model::PARAMS;
use nalgebra::Vector5;

/// The objective in unconstrained variables φ for the conjugate-gradient solver: θ = lo + (hi −
/// lo)(1 + sin φ)/2 maps every φ into the box (the bounded-variable transform of MINUIT).
struct Transformed<'a> {
    problem: &'a Problem<'a>,
}

impl Transformed<'_> {
    fn theta(&self, phi: &[f64]) -> Vector5<f64> {
        let b = self.problem.bounds;
        Vector5::from_fn(|i, _| b.lo[i] + (b.hi[i] - b.lo[i]) * 0.5 * (1.0 + phi[i].sin()))
    }

    fn phi(&self, theta: &Vector5<f64>) -> Vec<f64> {
        let b = self.problem.bounds;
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
        Ok(self.problem.objective(&self.theta(phi)))
    }
}

impl argmin::core::Gradient for Transformed<'_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, phi: &Vec<f64>) -> Result<Vec<f64>, argmin::core::Error> {
        let g = self.problem.linearise(&self.theta(phi)).gradient;
        let b = self.problem.bounds;
        Ok((0..PARAMS)
            .map(|i| g[i] * 0.5 * (b.hi[i] - b.lo[i]) * phi[i].cos())
            .collect())
    }
}

/// Nonlinear conjugate gradients from `theta0`.
pub(crate) fn conjugate_gradients(problem: &Problem, theta0: &Vector5<f64>) -> Descent {
    use argmin::core::{Executor, State};
    use argmin::solver::conjugategradient::{beta::PolakRibiere, NonlinearConjugateGradient};
    use argmin::solver::linesearch::MoreThuenteLineSearch;
    let transformed = Transformed { problem };
    // From the best γ and K for the start's position, as the LM starts.
    let start = transformed.phi(&problem.project(&problem.bounds.clamp(theta0)).0);
    let at = |phi: &[f64]| {
        let t = Transformed { problem }.theta(phi);
        (t, problem.objective(&t))
    };
    let solver = NonlinearConjugateGradient::new(MoreThuenteLineSearch::new(), PolakRibiere::new())
        .restart_iters(PARAMS as u64)
        .restart_orthogonality(0.1);
    let result = Executor::new(transformed, solver)
        .configure(|s| s.param(start.clone()).max_iters(MAX_ITERATIONS as u64))
        .run();
    match result {
        Ok(r) => {
            let st = r.state();
            let evaluations = st.get_func_counts().values().sum::<u64>() as usize;
            let (theta, objective) = at(st.get_best_param().unwrap_or(&start));
            let status = if converged(problem, &theta, &problem.linearise(&theta)) {
                Status::Converged
            } else if st.get_iter() >= MAX_ITERATIONS as u64 {
                Status::Capped
            } else {
                Status::Stalled
            };
            Descent {
                theta,
                objective,
                evaluations,
                status,
                abandoned: None,
            }
        }
        // A line search that cannot make progress ends the fit where it started.
        Err(_) => {
            let (theta, objective) = at(&start);
            Descent {
                theta,
                objective,
                evaluations: 1,
                status: Status::Stalled,
                abandoned: None,
            }
        }
    }
}
