//! The checks of the settings that a config and a problem file share: the planner's
//! ([`PlannerSettings`]) and the move set's ([`MoveSet`]). One definition, so that a value refused
//! in one is refused in the other with the same message.

use super::{
    invalid, limit, limits, within, ConfigError, EstimatorConfig, WorldConfig, MAX_ABS_K,
    MAX_DEADLINE_MS, MAX_GAMMA, MAX_MOVE, MAX_SENSORS, MAX_WINDOW, MIN_WIDTH, MIN_WINDOW,
};
use crate::estimate::Objective;
use crate::plan::{Method, MoveSet, PlannerSettings, MAX_HORIZON};

impl EstimatorConfig {
    /// Every value of `[estimator]` outside its range, each named by its `estimator.` key.
    pub fn problems(&self) -> Vec<ConfigError> {
        let mut out = Vec::new();
        if self.starts == 0 || self.starts > 64 {
            out.push(invalid(
                "estimator.starts",
                format!("must be in 1..=64, got {}", self.starts),
            ));
        }
        if let Some(w) = self.window {
            if !(MIN_WINDOW..=MAX_WINDOW).contains(&w) {
                out.push(invalid(
                    "estimator.window",
                    format!("must be in {MIN_WINDOW}..={MAX_WINDOW}, got {w}"),
                ));
            }
        }
        if self.objective == Objective::Map && !self.prior {
            out.push(invalid(
                "estimator.objective",
                "`map` fits with the prior the information starts from, so it needs \
                 estimator.prior = true",
            ));
        }
        out
    }
}

impl WorldConfig {
    /// Every value of `[world]` outside its range, each named by its `world.` key; a range
    /// that is not two ordered finite numbers is named once, for that.
    pub fn problems(&self) -> Vec<ConfigError> {
        let w = self;
        let mut out = Vec::new();
        if w.sensors == 0 || w.sensors > MAX_SENSORS {
            out.push(invalid(
                "world.sensors",
                format!("must be in 1..={MAX_SENSORS}, got {}", w.sensors),
            ));
        }
        // The keys already named: later checks of the same range would repeat the problem.
        let mut named: Vec<&str> = Vec::new();
        for (key, r) in [
            ("world.x", w.x),
            ("world.y", w.y),
            ("world.z", w.z),
            ("world.gamma", w.gamma),
            ("world.k", w.k),
            ("world.noise_var", w.noise_var),
        ] {
            let problem = if !r[0].is_finite() || !r[1].is_finite() {
                Some(format!("must be two finite numbers, got {r:?}"))
            } else if r[0] > r[1] {
                Some(format!("min must not exceed max, got [{}, {}]", r[0], r[1]))
            } else {
                let width = r[1] - r[0];
                if !width.is_finite() {
                    Some(format!(
                        "the range [{:?}, {:?}] is too wide: its width overflows",
                        r[0], r[1]
                    ))
                } else if width > 0.0 && width < MIN_WIDTH {
                    Some(format!(
                        "a range must be one value or at least {MIN_WIDTH:e} wide, got width \
                         {width:e} ([{:?}, {:?}])",
                        r[0], r[1]
                    ))
                } else {
                    None
                }
            };
            if let Some(message) = problem {
                out.push(invalid(key, message));
                named.push(key);
            }
        }
        let mut check = |key: &'static str, result: Result<(), ConfigError>| {
            if let Err(e) = result {
                if !named.contains(&key) {
                    out.push(e);
                    named.push(key);
                }
            }
        };
        for (key, r) in [("world.x", w.x), ("world.y", w.y), ("world.z", w.z)] {
            for v in r {
                check(key, limit(key, limits::COORDINATE, v));
            }
        }
        for v in w.k {
            check(
                "world.k",
                within("world.k", "K (dB)", v, -MAX_ABS_K, MAX_ABS_K),
            );
        }
        check(
            "world.gamma",
            within("world.gamma", "the largest γ", w.gamma[1], 0.0, MAX_GAMMA),
        );
        if w.noise_var[0] > 0.0 {
            for v in w.noise_var {
                check(
                    "world.noise_var",
                    limit("world.noise_var", limits::NOISE_VAR, v),
                );
            }
        }
        if w.gamma[0] <= 0.0 {
            check(
                "world.gamma",
                Err(invalid(
                    "world.gamma",
                    format!("must be positive, got [{}, {}]", w.gamma[0], w.gamma[1]),
                )),
            );
        }
        if w.noise_var[0] <= 0.0 {
            check(
                "world.noise_var",
                Err(invalid(
                    "world.noise_var",
                    format!(
                        "must be positive, got [{}, {}]",
                        w.noise_var[0], w.noise_var[1]
                    ),
                )),
            );
        }
        out
    }
}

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
    fn every_bad_range_of_the_world_is_named_once() {
        let mut w = crate::config::Config::paper().world;
        assert!(w.problems().is_empty());
        w.sensors = 0;
        w.x = [f64::NAN, 1.0];
        w.k = [-1e9, 0.0];
        w.noise_var = [0.0, 1.0];
        assert_eq!(
            keys(&w.problems()),
            ["world.sensors", "world.x", "world.k", "world.noise_var"]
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

    /// The config with `edits` applied (`from` → `to`, each once) to config/paper.toml.
    fn edited(edits: &[(&str, &str)]) -> Result<crate::config::Config, ConfigError> {
        let mut text = crate::config::PAPER_TOML.to_string();
        for (from, to) in edits {
            assert!(text.contains(from), "{from}");
            text = text.replacen(from, to, 1);
        }
        crate::config::Config::from_toml(&text)
    }

    #[test]
    fn every_problem_of_a_section_is_named_at_once_the_first_leading() {
        // [[agents]] (two of them bad), [planner]'s own keys, [envelope], [runtime] and
        // [team_experiment]: each problem alone, then with the others of its section.
        let start = "start = [100.0, -100.0, 50.0]";
        type Edits<'a> = Vec<(&'a str, &'a str)>;
        let cases: Vec<(Edits, Edits)> = vec![
            (
                vec![(start, "start = [1e9, 0.0, 50.0]")],
                vec![(
                    start,
                    "start = [1e9, 0.0, 50.0]\n\n[[agents]]\nstart = [0.0, nan, 50.0]",
                )],
            ),
            (
                vec![("method = \"dp\"\n", "method = \"dp\"\nrounds = 0\n")],
                vec![
                    ("method = \"dp\"\n", "method = \"dp\"\nrounds = 0\n"),
                    ("methods = [\"random\",", "methods = [\"dp\", \"random\","),
                ],
            ),
            (
                vec![(
                    "[estimator]",
                    "[envelope]\nsensor_clearance = -1.0\n\n[estimator]",
                )],
                vec![(
                    "[estimator]",
                    "[envelope]\nsensor_clearance = -1.0\nx = [5.0, 1.0]\n\n[estimator]",
                )],
            ),
            (
                vec![("[estimator]", "[runtime]\ntimeout_s = 0.0\n\n[estimator]")],
                vec![(
                    "[estimator]",
                    "[runtime]\ntimeout_s = 0.0\nworker_threads = 0\n\n[estimator]",
                )],
            ),
        ];
        for (alone, together) in cases {
            let one = edited(&alone).expect_err("one problem").to_string();
            let all = edited(&together).expect_err("two problems").to_string();
            assert!(all.starts_with(&format!("{one}; ")), "{all}\nafter\n{one}");
            assert_eq!(all.matches("; ").count(), 1, "{all}");
        }
    }
}
