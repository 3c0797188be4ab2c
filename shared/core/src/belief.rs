//! Planning under the estimate's uncertainty (`planner.belief = "samples"`).
//!
//! The point planner evaluates every planned measurement at one θ per sensor, as if it were
//! exact. Early in a mission θ̂ is far off, and a plan that is best for θ̂ may be poor for where
//! the sensors really are. The belief planner replaces each sensor's point by K draws from the
//! Gaussian approximation of the estimate's distribution, N(θ̂_j, F_j⁻¹) (F_j the information
//! the plan starts from, the prior included, so it is invertible), clipped to the box the
//! estimator searches, and plans on all K·M draws as the nodes of one problem: draw s of sensor
//! j is a node with parameters θ_{s,j}, the sensor's noise variance and its information F_j.
//!
//! The criteria of greedy, prune and dp are sums over nodes (A-optimal: Σ tr F⁻¹; D-optimal:
//! Σ −log det F), so the problem's cost is K times the mean over the draws of the cost of the
//! planned measurements' information added at that draw:
//!
//! J_belief(u) = Σ_s Σ_j J_j(F_j + Σ_i λ^i h_j(x̂_i; θ_{s,j}) h_j(x̂_i; θ_{s,j})ᵀ)
//!
//! and every planner is exact for it exactly where it is exact for the point cost (the exact
//! search, branch and bound included, optimises the same kind of sum). E-optimal's λ_max over
//! the nodes becomes the worst draw, and dp_s's variance penalty is taken over all K·M blocks
//! (see docs/architecture.md). This is a pseudo-Bayesian design in the sense of Chaloner and
//! Verdinelli (Bayesian experimental design: a review, Statistical Science 10(3), 1995): the
//! expected cost over a Laplace approximation of the posterior, by Monte Carlo, with the past
//! information kept at the point.
//!
//! The draws come from the run's own stream ([`crate::scenario::Stream::Belief`]), K per sensor
//! at every planning step, in step order, so `sim` and every pool of `run` draw the same.

use crate::estimate::Bounds;
use crate::fisher::Block;
use crate::model::NodeParams;
use crate::plan::{PlanNode, PlanProblem};
use nalgebra::Vector5;
use rand::Rng;
use rand_distr::StandardNormal;

/// One draw from N(`params`, `information`⁻¹), clipped to `bounds`. A block that is not
/// positive definite (no information to shape the spread) gives `params` itself.
pub fn draw<R: Rng + ?Sized>(
    rng: &mut R,
    params: &NodeParams,
    information: &Block,
    bounds: &Bounds,
) -> NodeParams {
    let z = Vector5::from_fn(|_, _| rng.sample::<f64, _>(StandardNormal));
    let Some(chol) = information.cholesky() else {
        return *params;
    };
    // F = L Lᵀ, so y = L⁻ᵀ z has covariance L⁻ᵀ L⁻¹ = F⁻¹.
    let Some(y) = chol.l().transpose().solve_upper_triangular(&z) else {
        return *params;
    };
    NodeParams::from_vector(&bounds.clamp(&(params.to_vector() + y)))
}

/// K draws of every node of `nodes` (draw-major: the first draw of every node, then the
/// second, …), each with its node's noise variance and information.
pub fn draw_nodes<R: Rng + ?Sized>(
    rng: &mut R,
    nodes: &[PlanNode],
    samples: usize,
    bounds: &Bounds,
) -> Vec<PlanNode> {
    let mut out = Vec::with_capacity(samples * nodes.len());
    for _ in 0..samples {
        for n in nodes {
            out.push(PlanNode {
                params: draw(rng, &n.params, &n.information, bounds),
                ..*n
            });
        }
    }
    out
}

/// Every problem of one planning step on the same draws: K draws per node of the first
/// problem (the agents of a step share their nodes), set as every problem's nodes.
pub fn on_draws<R: Rng + ?Sized>(
    rng: &mut R,
    problems: &mut [PlanProblem],
    samples: usize,
    bounds: &Bounds,
) {
    let Some(first) = problems.first() else {
        return;
    };
    let nodes = draw_nodes(rng, &first.nodes, samples, bounds);
    for p in problems {
        p.nodes.clone_from(&nodes);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{self, Stream};
    use nalgebra::Matrix5;

    fn wide_bounds() -> Bounds {
        Bounds {
            lo: [-1e9; 5],
            hi: [1e9; 5],
        }
    }

    /// Monte Carlo: the draws' mean and covariance are θ̂ and F⁻¹ (a covariance with strong
    /// correlations and scales from 1e-2 to 1e2), within five standard errors.
    #[test]
    fn draws_have_the_mean_and_covariance_of_the_inverse_information() {
        let a = Matrix5::from_fn(|i, j| {
            ((i * 7 + j * 3) % 5) as f64 - 2.0 + if i == j { 4.0 } else { 0.0 }
        });
        let scale = Matrix5::from_diagonal(&Vector5::new(0.1, 1.0, 10.0, 3.0, 0.5));
        let cov = scale * a * a.transpose() * scale;
        let info = cov.try_inverse().expect("invertible");
        let theta = NodeParams::from_vector(&Vector5::new(3.0, -40.0, 10.0, -20.0, 5.0));
        let mut rng = scenario::rng(5, 0, Stream::Belief);
        let n = 200_000;
        let mut mean = Vector5::zeros();
        let mut second = Matrix5::zeros();
        for _ in 0..n {
            let d = draw(&mut rng, &theta, &info, &wide_bounds()).to_vector() - theta.to_vector();
            mean += d;
            second += d * d.transpose();
        }
        mean /= n as f64;
        let got = second / n as f64 - mean * mean.transpose();
        for i in 0..5 {
            let se = (cov[(i, i)] / n as f64).sqrt();
            assert!(mean[i].abs() < 5.0 * se, "mean {i}: {} (se {se})", mean[i]);
            for j in 0..5 {
                // The sample covariance's standard error: sqrt((Σii Σjj + Σij²) / n).
                let se = ((cov[(i, i)] * cov[(j, j)] + cov[(i, j)].powi(2)) / n as f64).sqrt();
                assert!(
                    (got[(i, j)] - cov[(i, j)]).abs() < 5.0 * se,
                    "cov {i},{j}: {} against {} (se {se})",
                    got[(i, j)],
                    cov[(i, j)]
                );
            }
        }
    }

    /// Draws are clipped to the box, and a singular block gives the point itself.
    #[test]
    fn draws_stay_in_the_box_and_a_singular_block_gives_the_point() {
        let theta = NodeParams::from_vector(&Vector5::new(3.0, -40.0, 0.0, 0.0, 5.0));
        let bounds = Bounds {
            lo: [2.0, -45.0, -1.0, -1.0, 4.0],
            hi: [4.0, -35.0, 1.0, 1.0, 6.0],
        };
        let info = Matrix5::identity() * 0.01; // σ = 10: most draws leave the box
        let mut rng = scenario::rng(1, 0, Stream::Belief);
        let mut clipped = 0;
        for _ in 0..1000 {
            let v = draw(&mut rng, &theta, &info, &bounds).to_vector();
            for i in 0..5 {
                assert!((bounds.lo[i]..=bounds.hi[i]).contains(&v[i]), "{v}");
                clipped += usize::from(v[i] == bounds.lo[i] || v[i] == bounds.hi[i]);
            }
        }
        assert!(clipped > 1000, "{clipped}");
        let singular = Matrix5::from_diagonal(&Vector5::new(1.0, 1.0, 0.0, 1.0, 1.0));
        assert_eq!(draw(&mut rng, &theta, &singular, &bounds), theta);
    }
}
