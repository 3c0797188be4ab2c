//! The flight envelope: where an agent may fly. A move is feasible only if it ends inside the
//! envelope — an altitude range, a horizontal box, and a least distance to the other agents at
//! the same step. Every planner minimises over feasible sequences only, and the world refuses
//! an infeasible move.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Where an agent may fly.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Envelope {
    /// Lowest and highest altitude (m).
    pub z: [f64; 2],
    /// The horizontal box: the x range (m).
    pub x: [f64; 2],
    /// The horizontal box: the y range (m).
    pub y: [f64; 2],
    /// Least distance between two agents at the same step (m); 0 for none.
    pub separation: f64,
}

impl Envelope {
    /// No bound at all: every position is feasible.
    pub const UNBOUNDED: Envelope = Envelope {
        z: [f64::NEG_INFINITY, f64::INFINITY],
        x: [f64::NEG_INFINITY, f64::INFINITY],
        y: [f64::NEG_INFINITY, f64::INFINITY],
        separation: 0.0,
    };

    /// True if `p` lies inside the altitude range and the horizontal box (bounds included). A
    /// position with a non-finite coordinate is never inside.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        let inside = |v: f64, r: [f64; 2]| v.is_finite() && r[0] <= v && v <= r[1];
        inside(p.x, self.x) && inside(p.y, self.y) && inside(p.z, self.z)
    }

    /// True if the envelope bounds nothing (every position is feasible, no separation).
    pub fn is_unbounded(&self) -> bool {
        *self == Self::UNBOUNDED
    }

    /// True if `a` and `b` keep the separation.
    pub fn apart(&self, a: &Vector3<f64>, b: &Vector3<f64>) -> bool {
        self.separation <= 0.0 || (a - b).norm() >= self.separation
    }

    /// Why `p` is outside, in words (`None` if it is inside).
    pub fn violation(&self, p: &Vector3<f64>) -> Option<String> {
        if !p.iter().all(|v| v.is_finite()) {
            return Some(format!("position {p:?} is not finite"));
        }
        if p.z < self.z[0] {
            return Some(format!("z = {} is below the floor {}", p.z, self.z[0]));
        }
        if p.z > self.z[1] {
            return Some(format!("z = {} is above the ceiling {}", p.z, self.z[1]));
        }
        for (name, v, r) in [("x", p.x, self.x), ("y", p.y, self.y)] {
            if v < r[0] || v > r[1] {
                return Some(format!("{name} = {v} is outside [{}, {}]", r[0], r[1]));
            }
        }
        None
    }
}

impl Default for Envelope {
    fn default() -> Self {
        Self::UNBOUNDED
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn containment_includes_the_bounds_and_refuses_non_finite_positions() {
        let e = Envelope {
            z: [11.0, 100.0],
            x: [-50.0, 50.0],
            y: [-50.0, 50.0],
            separation: 5.0,
        };
        assert!(e.contains(&Vector3::new(50.0, -50.0, 11.0)));
        assert!(!e.contains(&Vector3::new(0.0, 0.0, 10.999)));
        assert!(!e.contains(&Vector3::new(50.001, 0.0, 20.0)));
        assert!(!e.contains(&Vector3::new(0.0, f64::NAN, 20.0)));
        assert!(e.violation(&Vector3::new(0.0, 0.0, 5.0)).is_some());
        assert!(e.violation(&Vector3::new(0.0, 0.0, 50.0)).is_none());
        assert!(e.apart(&Vector3::zeros(), &Vector3::new(3.0, 4.0, 0.0)));
        assert!(!e.apart(&Vector3::zeros(), &Vector3::new(3.0, 3.9, 0.0)));
        assert!(Envelope::UNBOUNDED.contains(&Vector3::new(1e300, -1e300, -1e300)));
        assert!(Envelope::UNBOUNDED.is_unbounded());
    }
}
