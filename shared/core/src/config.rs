//! Run configuration: the TOML schema, its defaults and its validation.
//!
//! Parsing is strict (`deny_unknown_fields`), and [`Config::validate`] names the offending key
//! and the allowed range, so a config is either accepted whole or rejected with a message a user
//! can act on.

use crate::estimate::Solver;
use crate::fisher::Criterion;
use crate::plan::{Method, MAX_HORIZON};
use serde::{Deserialize, Serialize};

/// The paper's §V setup, embedded so that `fimrh` runs with no config file.
pub const PAPER_TOML: &str = include_str!("../../../config/paper.toml");

/// Most sensor nodes a run may have (the runtime's messages are sized for this many).
pub const MAX_SENSORS: usize = 64;
/// Most agents a run may have.
pub const MAX_AGENTS: usize = 8;
/// Most steps a run may have.
pub const MAX_STEPS: usize = 1_000_000;

/// A whole run configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Master seed; realization r of an experiment derives its own streams from it.
    pub seed: u64,
    /// Measurements per agent in one realization.
    pub steps: usize,
    /// Realizations in an experiment.
    pub realizations: usize,
    /// How worlds are drawn.
    pub world: WorldConfig,
    /// The agents (one or more).
    pub agents: Vec<AgentConfig>,
    /// The move set.
    pub moves: MovesConfig,
    /// The planner.
    pub planner: PlannerConfig,
    /// The estimator.
    pub estimator: EstimatorConfig,
}

/// Ranges the scenario draws sensors from, uniformly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldConfig {
    /// Number of sensor nodes M.
    pub sensors: usize,
    /// Range of s_x (m).
    pub x: [f64; 2],
    /// Range of s_y (m).
    pub y: [f64; 2],
    /// Range of s_z (m).
    pub z: [f64; 2],
    /// Range of the path-loss exponent γ.
    pub gamma: [f64; 2],
    /// Range of K (dB).
    pub k: [f64; 2],
    /// Range of the noise variance σ² (dB²).
    pub noise_var: [f64; 2],
}

/// One agent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentConfig {
    /// Start position [x, y, z] (m).
    pub start: [f64; 3],
}

/// The move set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MovesConfig {
    /// Horizontal move length r (m).
    pub step_length: f64,
    /// Vertical move h (m).
    pub climb: f64,
}

/// Planner keys.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerConfig {
    /// Method of `fimrh sim` and `fimrh run`.
    pub method: Method,
    /// Methods compared by `fimrh experiment`.
    pub methods: Vec<Method>,
    /// Horizon T.
    pub horizon: usize,
    /// Discount λ ∈ (0, 1].
    pub discount: f64,
    /// Beam width of `prune`.
    pub beam: usize,
    /// β > 1 of `dp_s`.
    pub beta: f64,
    /// Cost criterion of greedy, prune and dp.
    #[serde(default)]
    pub criterion: Criterion,
    /// Exact branch and bound in dp and dp_s.
    #[serde(default = "yes")]
    pub branch_and_bound: bool,
    /// How several agents' plans are coordinated.
    #[serde(default)]
    pub coordination: crate::team::Coordination,
    /// Most coordinate-descent rounds of `coordination = "rounds"`.
    #[serde(default = "ten")]
    pub rounds: usize,
    /// Anytime mode: stop `dp`/`dp_s` after this many milliseconds per planning step and use
    /// the best plan found (runs are then not reproducible).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deadline_ms: Option<u64>,
}

/// Estimator keys.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimatorConfig {
    /// The solver (`lm`).
    pub method: Solver,
    /// Starts per node and step (the warm start included).
    pub starts: usize,
    /// Start the information at the uniform prior (false: at zero, singular blocks handled).
    #[serde(default = "yes")]
    pub prior: bool,
}

fn yes() -> bool {
    true
}

fn ten() -> usize {
    10
}

/// A config that failed to parse or validate.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum ConfigError {
    /// TOML syntax, an unknown key, or a wrong type.
    #[error("{0}")]
    Parse(String),
    /// A value outside its allowed range.
    #[error("{key}: {message}")]
    Invalid {
        /// Dotted key, e.g. `planner.horizon`.
        key: String,
        /// What is allowed and what was given.
        message: String,
    },
}

fn invalid(key: &str, message: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        key: key.to_string(),
        message: message.into(),
    }
}

impl Config {
    /// The embedded paper configuration.
    pub fn paper() -> Self {
        // The embedded file is validated by a unit test, so this cannot fail at run time.
        Self::from_toml(PAPER_TOML).unwrap_or_else(|e| panic!("embedded config/paper.toml: {e}"))
    }

    /// Parse and validate.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let c: Config = toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// Check every value against its allowed range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.steps == 0 || self.steps > MAX_STEPS {
            return Err(invalid(
                "steps",
                format!("must be in 1..={MAX_STEPS}, got {}", self.steps),
            ));
        }
        if self.realizations == 0 {
            return Err(invalid("realizations", "must be at least 1, got 0"));
        }
        let w = &self.world;
        if w.sensors == 0 || w.sensors > MAX_SENSORS {
            return Err(invalid(
                "world.sensors",
                format!("must be in 1..={MAX_SENSORS}, got {}", w.sensors),
            ));
        }
        for (key, r) in [
            ("world.x", w.x),
            ("world.y", w.y),
            ("world.z", w.z),
            ("world.gamma", w.gamma),
            ("world.k", w.k),
            ("world.noise_var", w.noise_var),
        ] {
            if !r[0].is_finite() || !r[1].is_finite() {
                return Err(invalid(
                    key,
                    format!("must be two finite numbers, got {r:?}"),
                ));
            }
            if r[0] > r[1] {
                return Err(invalid(
                    key,
                    format!("min must not exceed max, got [{}, {}]", r[0], r[1]),
                ));
            }
        }
        if w.gamma[0] <= 0.0 {
            return Err(invalid(
                "world.gamma",
                format!("must be positive, got [{}, {}]", w.gamma[0], w.gamma[1]),
            ));
        }
        if w.noise_var[0] <= 0.0 {
            return Err(invalid(
                "world.noise_var",
                format!(
                    "must be positive, got [{}, {}]",
                    w.noise_var[0], w.noise_var[1]
                ),
            ));
        }
        if self.agents.is_empty() || self.agents.len() > MAX_AGENTS {
            return Err(invalid(
                "agents",
                format!(
                    "need 1..={MAX_AGENTS} [[agents]] tables, got {}",
                    self.agents.len()
                ),
            ));
        }
        for (i, a) in self.agents.iter().enumerate() {
            if a.start.iter().any(|v| !v.is_finite()) {
                return Err(invalid(
                    &format!("agents[{i}].start"),
                    format!("must be three finite numbers, got {:?}", a.start),
                ));
            }
        }
        let m = &self.moves;
        if !(m.step_length.is_finite() && m.step_length > 0.0) {
            return Err(invalid(
                "moves.step_length",
                format!("must be a positive finite number, got {}", m.step_length),
            ));
        }
        if !(m.climb.is_finite() && m.climb >= 0.0) {
            return Err(invalid(
                "moves.climb",
                format!("must be a finite number ≥ 0, got {}", m.climb),
            ));
        }
        let p = &self.planner;
        if p.horizon == 0 || p.horizon > MAX_HORIZON {
            return Err(invalid(
                "planner.horizon",
                format!("must be in 1..={MAX_HORIZON}, got {}", p.horizon),
            ));
        }
        if !(p.discount > 0.0 && p.discount <= 1.0) {
            return Err(invalid(
                "planner.discount",
                format!("must be in (0, 1], got {}", p.discount),
            ));
        }
        if p.beam == 0 {
            return Err(invalid("planner.beam", "must be at least 1, got 0"));
        }
        if p.coordination == crate::team::Coordination::Joint
            && self.agents.len() > 1
            && self.agents.len() * p.horizon > crate::team::MAX_JOINT_MOVES
        {
            return Err(invalid(
                "planner.coordination",
                format!(
                    "`joint` searches 24^(agents × horizon) plans and needs agents × horizon ≤ {}, got {} × {}",
                    crate::team::MAX_JOINT_MOVES,
                    self.agents.len(),
                    p.horizon
                ),
            ));
        }
        if p.rounds == 0 {
            return Err(invalid("planner.rounds", "must be at least 1, got 0"));
        }
        if p.deadline_ms == Some(0) {
            return Err(invalid(
                "planner.deadline_ms",
                "must be at least 1 (or absent), got 0",
            ));
        }
        if p.methods.is_empty() {
            return Err(invalid("planner.methods", "must list at least one method"));
        }
        for (i, a) in p.methods.iter().enumerate() {
            if p.methods[..i].contains(a) {
                return Err(invalid("planner.methods", format!("lists `{a}` twice")));
            }
        }
        let uses_dp_s = p.method == Method::DpS || p.methods.contains(&Method::DpS);
        if uses_dp_s && !(p.beta.is_finite() && p.beta > 1.0) {
            return Err(invalid(
                "planner.beta",
                format!("must be a finite number > 1 for dp_s, got {}", p.beta),
            ));
        }
        if !p.beta.is_finite() || p.beta <= 0.0 {
            return Err(invalid(
                "planner.beta",
                format!("must be a positive finite number, got {}", p.beta),
            ));
        }
        let e = &self.estimator;
        if e.starts == 0 || e.starts > 64 {
            return Err(invalid(
                "estimator.starts",
                format!("must be in 1..=64, got {}", e.starts),
            ));
        }
        Ok(())
    }

    /// The parameter box [γ, K, s_x, s_y, s_z] as (low, high).
    pub fn ranges(&self) -> [(f64, f64); 5] {
        let w = &self.world;
        [
            (w.gamma[0], w.gamma[1]),
            (w.k[0], w.k[1]),
            (w.x[0], w.x[1]),
            (w.y[0], w.y[1]),
            (w.z[0], w.z[1]),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_paper_config_is_valid_and_matches_the_paper() {
        let c = Config::from_toml(PAPER_TOML).expect("paper.toml");
        assert_eq!(c.world.sensors, 5);
        assert_eq!(c.agents[0].start, [100.0, -100.0, 50.0]);
        assert_eq!(c.steps, 30);
        assert_eq!(c.realizations, 50);
        assert_eq!(c.planner.horizon, 5);
        assert_eq!(c.planner.beam, 24);
        assert_eq!(c.planner.methods, Method::ALL.to_vec());
        assert_eq!((c.moves.step_length, c.moves.climb), (10.0, 3.0));
    }

    #[test]
    fn messages_name_the_key() {
        let bad = PAPER_TOML.replace("horizon = 5", "horizon = 0");
        let e = Config::from_toml(&bad).expect_err("horizon 0");
        assert!(e.to_string().starts_with("planner.horizon:"), "{e}");
        let bad = PAPER_TOML.replace("seed = 7", "seed = 7\nsede = 3");
        let e = Config::from_toml(&bad).expect_err("unknown key");
        assert!(e.to_string().contains("sede"), "{e}");
    }
}
