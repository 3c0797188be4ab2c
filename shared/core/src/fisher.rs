//! Fisher information blocks, the prior, and the costs of docs/architecture.md.
//!
//! The information matrix of all M nodes is block diagonal with one 5×5 block per node, so every
//! cost here is computed block by block. A block that is not positive definite has no inverse:
//! the A- and E-optimal costs of such a matrix are +∞ and so is the D-optimal cost −log det F.
//! Planners compare costs with that convention, so a singular plan never beats a regular one.

use crate::model::{NodeParams, PARAMS};
use nalgebra::{Matrix5, Vector3, Vector5};
use serde::{Deserialize, Serialize};

/// One node's 5×5 information block, order [γ, K, s_x, s_y, s_z].
pub type Block = Matrix5<f64>;

/// Optimality criteria offered for the planned information matrix F.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Criterion {
    /// tr(F⁻¹), the paper's cost (A-optimal design).
    #[default]
    AOptimal,
    /// −log det F (D-optimal design).
    DOptimal,
    /// Largest eigenvalue of F⁻¹ (E-optimal design).
    EOptimal,
}

impl Criterion {
    /// Name as written in configs.
    pub fn name(self) -> &'static str {
        match self {
            Criterion::AOptimal => "a_optimal",
            Criterion::DOptimal => "d_optimal",
            Criterion::EOptimal => "e_optimal",
        }
    }
}

/// The information of one measurement of a node with parameters `p` from `x`: g gᵀ / σ².
pub fn measurement_information(p: &NodeParams, noise_var: f64, x: &Vector3<f64>) -> Block {
    let g = p.gradient(x);
    g * g.transpose() / noise_var
}

/// The accumulated information of every node at parameters `params`: the prior (if any) plus one
/// measurement from each of `positions` (summed by [`crate::estimate::Positions`]'s fixed
/// order, so every caller gets the same bits).
pub fn accumulated_information(
    prior: Option<Block>,
    positions: &crate::estimate::Positions,
    params: &[NodeParams],
    noise_var: &[f64],
) -> Vec<Block> {
    params
        .iter()
        .zip(noise_var)
        .map(|(p, &v)| {
            let data = crate::estimate::information(positions, v, &p.to_vector());
            prior.map_or(data, |b| b + data)
        })
        .collect()
}

/// The default prior block diag(1/v), v = (b − a)²/12 the variance of the uniform range each
/// parameter is drawn from. `ranges` are [γ, K, s_x, s_y, s_z] as (low, high).
pub fn uniform_prior(ranges: &[(f64, f64); PARAMS]) -> Block {
    let mut d = Vector5::zeros();
    for (i, (a, b)) in ranges.iter().enumerate() {
        let v = (b - a) * (b - a) / 12.0;
        d[i] = if v > 0.0 { 1.0 / v } else { 0.0 };
    }
    Matrix5::from_diagonal(&d)
}

/// Cholesky factorisation of a block, `None` unless positive definite: every pivot must keep
/// more than [`crate::packed::PIVOT_TOLERANCE`] of its diagonal entry, so a block that is
/// singular up to rounding counts as singular.
fn cholesky(block: &Block) -> Option<nalgebra::Cholesky<f64, nalgebra::U5>> {
    let chol = block.cholesky()?;
    let l = chol.l_dirty();
    for i in 0..PARAMS {
        if l[(i, i)] * l[(i, i)] <= crate::packed::PIVOT_TOLERANCE * block[(i, i)] {
            return None;
        }
    }
    Some(chol)
}

/// The Cramér–Rao standard deviations of one block, √diag(F⁻¹) in the order γ, K, s_x, s_y,
/// s_z; infinite where F is singular.
pub fn crlb_sd(block: &Block) -> [f64; PARAMS] {
    match block.cholesky() {
        Some(c) => {
            let inv = c.inverse();
            std::array::from_fn(|i| inv[(i, i)].max(0.0).sqrt())
        }
        None => [f64::INFINITY; PARAMS],
    }
}

/// tr(F⁻¹) of one block, `None` when the block is not positive definite.
pub fn trace_inverse(block: &Block) -> Option<f64> {
    let chol = cholesky(block)?;
    let inv = chol.inverse();
    let t = inv.trace();
    t.is_finite().then_some(t)
}

/// log det of one block, `None` when the block is not positive definite.
pub fn log_det(block: &Block) -> Option<f64> {
    let chol = cholesky(block)?;
    let l = chol.l_dirty();
    let mut s = 0.0;
    for i in 0..PARAMS {
        s += l[(i, i)].ln();
    }
    Some(2.0 * s)
}

/// Smallest eigenvalue of one (symmetric) block.
pub fn min_eigenvalue(block: &Block) -> f64 {
    block.symmetric_eigenvalues().min()
}

/// The cost of the block-diagonal matrix with these blocks under `criterion` (+∞ if singular).
pub fn cost(blocks: &[Block], criterion: Criterion) -> f64 {
    match criterion {
        Criterion::AOptimal => a_optimal(blocks),
        Criterion::DOptimal => {
            let mut s = 0.0;
            for b in blocks {
                match log_det(b) {
                    Some(v) => s -= v,
                    None => return f64::INFINITY,
                }
            }
            s
        }
        Criterion::EOptimal => {
            let mut worst: f64 = 0.0;
            for b in blocks {
                let l = min_eigenvalue(b);
                if l <= 0.0 || !l.is_finite() {
                    return f64::INFINITY;
                }
                worst = worst.max(1.0 / l);
            }
            worst
        }
    }
}

/// A-optimal cost tr(F⁻¹) = Σ_j tr(F_j⁻¹) (+∞ if a block is singular).
pub fn a_optimal(blocks: &[Block]) -> f64 {
    let mut s = 0.0;
    for b in blocks {
        match trace_inverse(b) {
            Some(t) => s += t,
            None => return f64::INFINITY,
        }
    }
    s
}

/// Population variance of the 5M diagonal entries of the block-diagonal matrix.
pub fn diagonal_variance(blocks: &[Block]) -> f64 {
    let n = (blocks.len() * PARAMS) as f64;
    if n == 0.0 {
        return 0.0;
    }
    let mean = blocks.iter().map(|b| b.trace()).sum::<f64>() / n;
    let mut ss = 0.0;
    for b in blocks {
        for i in 0..PARAMS {
            let e = b[(i, i)] - mean;
            ss += e * e;
        }
    }
    ss / n
}

/// The paper's penalised cost J' = tr(F⁻¹) + coefficient · Var(diag F), coefficient = β^(k+T).
pub fn penalised(blocks: &[Block], coefficient: f64) -> f64 {
    a_optimal(blocks) + coefficient * diagonal_variance(blocks)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Sensor;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// The Fisher information is the covariance of the score. Simulate many single measurements,
    /// compute the score ∂ log p / ∂θ = (y − μ) g / σ² for each, and compare the sample
    /// covariance against g gᵀ / σ².
    #[test]
    fn information_matches_score_covariance() {
        let s = Sensor {
            params: NodeParams {
                gamma: 6.0,
                k: -20.0,
                position: Vector3::new(10.0, 20.0, 3.0),
            },
            noise_var: 3.0,
        };
        let x = Vector3::new(40.0, -10.0, 30.0);
        let mu = s.params.mean_rss(&x);
        let g = s.params.gradient(&x);
        let noise = Normal::new(0.0, s.noise_var.sqrt()).expect("valid normal");
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let n = 200_000;
        let mut cov = Block::zeros();
        for _ in 0..n {
            let y = mu + noise.sample(&mut rng);
            let score = g * ((y - mu) / s.noise_var);
            cov += score * score.transpose();
        }
        cov /= n as f64;
        let f = measurement_information(&s.params, s.noise_var, &x);
        for i in 0..PARAMS {
            for j in 0..PARAMS {
                let tol = 0.02 * (f[(i, i)] * f[(j, j)]).sqrt();
                assert!(
                    (cov[(i, j)] - f[(i, j)]).abs() < tol,
                    "entry ({i},{j}): sample {} vs Fisher {}",
                    cov[(i, j)],
                    f[(i, j)]
                );
            }
        }
    }

    #[test]
    fn singular_blocks_have_infinite_cost() {
        let g = Vector5::new(1.0, 1.0, 0.5, 0.2, 0.1);
        let rank_one = g * g.transpose();
        for c in [
            Criterion::AOptimal,
            Criterion::DOptimal,
            Criterion::EOptimal,
        ] {
            assert_eq!(cost(&[rank_one], c), f64::INFINITY, "{c:?}");
        }
    }

    #[test]
    fn costs_of_a_diagonal_block() {
        let b = Matrix5::from_diagonal(&Vector5::new(1.0, 2.0, 4.0, 5.0, 10.0));
        let tr = 1.0 + 0.5 + 0.25 + 0.2 + 0.1;
        assert!((cost(&[b], Criterion::AOptimal) - tr).abs() < 1e-12);
        assert!((cost(&[b], Criterion::DOptimal) + 400f64.ln()).abs() < 1e-12);
        assert!((cost(&[b], Criterion::EOptimal) - 1.0).abs() < 1e-12);
        // diag = 1,2,4,5,10: mean 4.4, squared deviations sum to 49.2, population variance 9.84.
        assert!((diagonal_variance(&[b]) - 9.84).abs() < 1e-12);
        assert!((penalised(&[b], 2.0) - (tr + 19.68)).abs() < 1e-12);
    }
}
