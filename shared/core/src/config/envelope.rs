//! `[envelope]`: where the agents may fly. Every key is optional; by default the agents fly
//! anywhere at least `sensor_clearance` (1 m, the path-loss model's reference distance) above the
//! top of the sensors' height range, so no measurement is ever taken closer than that to a
//! sensor, whatever the estimates.

use super::{invalid, Config, ConfigError};
use crate::plan::Envelope;
use crate::team::Coordination;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// The `[envelope]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvelopeConfig {
    /// Lowest altitude (m); by default the top of `world.z` plus `sensor_clearance`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub floor: Option<f64>,
    /// Highest altitude (m); none by default.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ceiling: Option<f64>,
    /// How far above the sensors' height range the default floor lies (m).
    pub sensor_clearance: f64,
    /// The horizontal box's x range (m); none by default.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub x: Option<[f64; 2]>,
    /// The horizontal box's y range (m); none by default.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub y: Option<[f64; 2]>,
    /// Least distance between two agents at the same step (m); 0 for none.
    pub separation: f64,
}

impl Default for EnvelopeConfig {
    fn default() -> Self {
        Self {
            floor: None,
            ceiling: None,
            sensor_clearance: 1.0,
            x: None,
            y: None,
            separation: 0.0,
        }
    }
}

impl Config {
    /// The flight envelope the config describes.
    pub fn envelope(&self) -> Envelope {
        let e = &self.envelope;
        let unbounded = [f64::NEG_INFINITY, f64::INFINITY];
        Envelope {
            z: [
                e.floor.unwrap_or(self.world.z[1] + e.sensor_clearance),
                e.ceiling.unwrap_or(f64::INFINITY),
            ],
            x: e.x.unwrap_or(unbounded),
            y: e.y.unwrap_or(unbounded),
            separation: e.separation,
        }
    }

    /// Check `[envelope]` and that every agent starts inside it, apart from the others.
    pub(super) fn validate_envelope(&self) -> Result<(), ConfigError> {
        let e = &self.envelope;
        // Each key's own value, every problem at once; what depends on several keys (the
        // floor below the ceiling, the starts inside) only once each key is sound.
        let mut keys = Vec::new();
        if !(e.sensor_clearance.is_finite() && e.sensor_clearance >= 0.0) {
            keys.push(invalid(
                "envelope.sensor_clearance",
                format!("must be a finite number ≥ 0, got {}", e.sensor_clearance),
            ));
        }
        for (key, v) in [("envelope.floor", e.floor), ("envelope.ceiling", e.ceiling)] {
            if let Some(v) = v {
                if !v.is_finite() {
                    keys.push(invalid(key, format!("must be a finite number, got {v}")));
                }
            }
        }
        for (key, r) in [("envelope.x", e.x), ("envelope.y", e.y)] {
            if let Some(r) = r {
                if !(r[0].is_finite() && r[1].is_finite() && r[0] < r[1]) {
                    keys.push(invalid(
                        key,
                        format!("must be two finite numbers with min < max, got {r:?}"),
                    ));
                }
            }
        }
        if !(e.separation.is_finite() && e.separation >= 0.0) {
            keys.push(invalid(
                "envelope.separation",
                format!("must be a finite number ≥ 0, got {}", e.separation),
            ));
        }
        super::all_of(keys)?;
        let env = self.envelope();
        if !(env.z[0].is_finite() && env.z[0] < env.z[1]) {
            return Err(invalid(
                "envelope.floor",
                format!(
                    "the floor {} must be finite and below the ceiling {}",
                    env.z[0], env.z[1]
                ),
            ));
        }
        if e.separation > 0.0
            && self.agents.len() > 1
            && self.planner.coordination == Coordination::Independent
        {
            return Err(invalid(
                "envelope.separation",
                "needs agents that see each other's plans: planner.coordination `sequential`, \
                 `rounds` or `joint`, not `independent`",
            ));
        }
        let starts: Vec<Vector3<f64>> =
            self.agents.iter().map(|a| Vector3::from(a.start)).collect();
        for (i, x) in starts.iter().enumerate() {
            if let Some(why) = env.violation(x) {
                let default = if e.floor.is_none() {
                    " (the default floor is the top of world.z plus envelope.sensor_clearance)"
                } else {
                    ""
                };
                return Err(invalid(
                    &format!("agents[{i}].start"),
                    format!("is outside the flight envelope: {why}{default}"),
                ));
            }
            for (j, y) in starts.iter().enumerate().take(i) {
                if !env.apart(x, y) {
                    return Err(invalid(
                        &format!("agents[{i}].start"),
                        format!(
                            "is {:.3} m from agents[{j}].start, closer than envelope.separation = {}",
                            (x - y).norm(),
                            e.separation
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}
