//! The log-distance path-loss model and its gradient (docs/architecture.md).
//!
//! A node j with parameters θ_j = [γ_j, K_j, s_jx, s_jy, s_jz] is heard by an agent at x with mean
//! received signal strength μ_j(x) = K_j − γ_j · log10 ‖x − s_j‖ (dB) and Gaussian noise of
//! variance σ_j².

use nalgebra::{Vector3, Vector5};

use std::f64::consts::LN_10;

/// Number of unknowns per node: γ, K, s_x, s_y, s_z (in this order everywhere).
pub const PARAMS: usize = 5;

/// Distances below this are clamped when evaluating the model, so that an agent exactly on a node
/// gives a finite (if huge) gradient instead of a NaN.
pub const MIN_DISTANCE: f64 = 1e-6;

/// The unknown parameters of one sensor node.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NodeParams {
    /// Path-loss exponent γ.
    pub gamma: f64,
    /// Received power at 1 m, K (dB).
    pub k: f64,
    /// Node position s (m).
    pub position: Vector3<f64>,
}

impl NodeParams {
    /// The parameters as the vector [γ, K, s_x, s_y, s_z].
    pub fn to_vector(&self) -> Vector5<f64> {
        Vector5::new(
            self.gamma,
            self.k,
            self.position.x,
            self.position.y,
            self.position.z,
        )
    }

    /// Inverse of [`NodeParams::to_vector`].
    pub fn from_vector(v: &Vector5<f64>) -> Self {
        Self {
            gamma: v[0],
            k: v[1],
            position: Vector3::new(v[2], v[3], v[4]),
        }
    }

    /// Mean RSS μ(x) in dB.
    pub fn mean_rss(&self, x: &Vector3<f64>) -> f64 {
        let d = (x - self.position).norm().max(MIN_DISTANCE);
        self.k - self.gamma * d.log10()
    }

    /// Gradient of μ(x) with respect to θ = [γ, K, s]:
    /// g(x) = [−log10 d, 1, γ (x − s) / (d² ln 10)].
    pub fn gradient(&self, x: &Vector3<f64>) -> Vector5<f64> {
        let diff = x - self.position;
        let d2 = diff.norm_squared().max(MIN_DISTANCE * MIN_DISTANCE);
        let c = self.gamma / (d2 * LN_10);
        Vector5::new(-0.5 * d2.log10(), 1.0, c * diff.x, c * diff.y, c * diff.z)
    }
}

/// A sensor node as the world knows it: true parameters and noise variance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensor {
    /// True parameters.
    pub params: NodeParams,
    /// Measurement noise variance σ² (dB²); known to the estimator.
    pub noise_var: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gradient_matches_central_differences() {
        let p = NodeParams {
            gamma: 7.3,
            k: -17.0,
            position: Vector3::new(12.0, -40.0, 4.0),
        };
        for x in [
            Vector3::new(100.0, -100.0, 50.0),
            Vector3::new(13.0, -38.0, 5.0),
            Vector3::new(-80.0, 60.0, 20.0),
        ] {
            let g = p.gradient(&x);
            let theta = p.to_vector();
            for i in 0..PARAMS {
                let h = 1e-6 * theta[i].abs().max(1.0);
                let mut tp = theta;
                let mut tm = theta;
                tp[i] += h;
                tm[i] -= h;
                let fd = (NodeParams::from_vector(&tp).mean_rss(&x)
                    - NodeParams::from_vector(&tm).mean_rss(&x))
                    / (2.0 * h);
                assert!(
                    (fd - g[i]).abs() <= 1e-6 * (1.0 + g[i].abs()),
                    "component {i}: finite difference {fd} vs analytic {}",
                    g[i]
                );
            }
        }
    }
}
