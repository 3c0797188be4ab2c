//! The checks of the settings that a config and a problem file share: the planner's
//! ([`PlannerSettings`]) and the move set's ([`MoveSet`]). One definition, so that a value refused
//! in one is refused in the other with the same message.

use super::{invalid, ConfigError, MAX_DEADLINE_MS, MAX_MOVE};
use crate::plan::{Method, MoveSet, PlannerSettings, MAX_HORIZON};

impl PlannerSettings {
    /// Every value outside its range, in the order of the fields, each named by its
    /// `planner.` key.
    pub fn problems(&self) -> Vec<ConfigError> {
        let mut out = Vec::new();
        if self.horizon == 0 || self.horizon > MAX_HORIZON {
            out.push(invalid(
                "planner.horizon",
                format!("must be in 1..={MAX_HORIZON}, got {}", self.horizon),
            ));
        }
        if !(self.discount > 0.0 && self.discount <= 1.0) {
            out.push(invalid(
                "planner.discount",
                format!("must be in (0, 1], got {}", self.discount),
            ));
        }
        if self.beam == 0 {
            out.push(invalid("planner.beam", "must be at least 1, got 0"));
        }
        if let Some(d) = self.deadline {
            let ms = d.as_millis();
            if ms == 0 || ms > u128::from(MAX_DEADLINE_MS) {
                out.push(invalid(
                    "planner.deadline_ms",
                    format!("must be in 1..={MAX_DEADLINE_MS} (a year), or absent, got {ms}"),
                ));
            }
        }
        if self.method == Method::DpS && !(self.beta.is_finite() && self.beta > 1.0) {
            out.push(beta_for_dp_s(self.beta));
        } else if !self.beta.is_finite() || self.beta <= 0.0 {
            out.push(invalid(
                "planner.beta",
                format!("must be a positive finite number, got {}", self.beta),
            ));
        }
        out
    }
}

/// β of `dp_s` is not above 1.
pub(super) fn beta_for_dp_s(beta: f64) -> ConfigError {
    invalid(
        "planner.beta",
        format!("must be a finite number > 1 for dp_s, got {beta}"),
    )
}

impl MoveSet {
    /// Every value outside its range, each named by its key in `section` (`moves` in a config,
    /// `planner` in a problem file).
    pub fn problems(&self, section: &str) -> Vec<ConfigError> {
        let mut out = Vec::new();
        let key = |name: &str| format!("{section}.{name}");
        if !(self.step_length.is_finite() && self.step_length > 0.0) {
            out.push(invalid(
                &key("step_length"),
                format!("must be a positive finite number, got {}", self.step_length),
            ));
        } else if self.step_length > MAX_MOVE {
            out.push(too_long(&key("step_length"), self.step_length));
        }
        if !(self.climb.is_finite() && self.climb >= 0.0) {
            out.push(invalid(
                &key("climb"),
                format!("must be a finite number ≥ 0, got {}", self.climb),
            ));
        } else if self.climb > MAX_MOVE {
            out.push(too_long(&key("climb"), self.climb));
        }
        out
    }
}

/// A move longer than [`MAX_MOVE`].
fn too_long(key: &str, value: f64) -> ConfigError {
    invalid(
        key,
        format!("a move (m) must be in [0, {MAX_MOVE}], got {value:?}"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fisher::Criterion;

    fn settings() -> PlannerSettings {
        PlannerSettings {
            method: Method::Dp,
            horizon: 3,
            discount: 1.0,
            beam: 24,
            beta: 1.02,
            criterion: Criterion::AOptimal,
            branch_and_bound: true,
            deadline: None,
        }
    }

    fn keys(problems: &[ConfigError]) -> Vec<String> {
        problems
            .iter()
            .map(|p| match p {
                ConfigError::Invalid { key, .. } => key.clone(),
                other => panic!("not an invalid value: {other}"),
            })
            .collect()
    }

    #[test]
    fn every_bad_planner_value_is_named_at_once() {
        assert!(settings().problems().is_empty());
        let bad = PlannerSettings {
            horizon: 0,
            discount: 1.5,
            beam: 0,
            beta: -1.0,
            deadline: Some(std::time::Duration::ZERO),
            ..settings()
        };
        assert_eq!(
            keys(&bad.problems()),
            [
                "planner.horizon",
                "planner.discount",
                "planner.beam",
                "planner.deadline_ms",
                "planner.beta"
            ]
        );
        // β ≤ 1 is refused for dp_s alone; β ≤ 0 for every method.
        let low = PlannerSettings {
            beta: 1.0,
            ..settings()
        };
        assert!(low.problems().is_empty());
        let dp_s = PlannerSettings {
            method: Method::DpS,
            ..low
        };
        assert_eq!(
            dp_s.problems()[0].to_string(),
            "planner.beta: must be a finite number > 1 for dp_s, got 1"
        );
    }

    #[test]
    fn moves_are_named_in_their_section() {
        let ok = MoveSet {
            step_length: 10.0,
            climb: 0.0,
        };
        assert!(ok.problems("moves").is_empty());
        let bad = MoveSet {
            step_length: f64::NAN,
            climb: MAX_MOVE * 2.0,
        };
        let p = bad.problems("planner");
        assert_eq!(keys(&p), ["planner.step_length", "planner.climb"]);
        assert!(
            p[1].to_string().contains("a move (m) must be in"),
            "{}",
            p[1]
        );
    }
}
