//! `[sweep]`: an experiment over a grid of configs. Each entry is a dotted config key and the
//! list of values it takes; the grid is every combination of them (the first key varying
//! slowest), and each combination, a *point*, is the config with those keys set, parsed and
//! validated as any config is. `fimrh experiment` crosses the points with `planner.methods`
//! and the realizations.
//!
//! ```toml
//! [sweep]
//! "planner.horizon" = [3, 5]
//! "world.noise_var" = [[0.02, 0.05], [2.0, 5.0]]
//! "planner.plan_at" = ["estimate", "truth"]
//! ```

use super::{invalid, Config, ConfigError};
use crate::plan::Method;

/// Most points a sweep may have.
pub const MAX_POINTS: usize = 10_000;

/// Most runs (points × methods × realizations) an experiment may have.
pub const MAX_RUNS: usize = 10_000_000;

/// Keys a sweep may not set: the experiment's own axes and what it does not use.
const FIXED: [(&str, &str); 8] = [
    (
        "seed",
        "every point shares the seed, so that points are compared on the same worlds",
    ),
    (
        "realizations",
        "the realizations are crossed with every point already",
    ),
    (
        "planner.methods",
        "the methods are crossed with every point already",
    ),
    ("planner.method", "the experiment runs planner.methods"),
    ("sweep", "a sweep cannot sweep itself"),
    (
        "team_experiment",
        "the team experiment does not take a [sweep] yet",
    ),
    ("runtime", "the experiment runs in one process"),
    ("pool", "the experiment runs in one process"),
];

/// One point of a sweep: the swept keys' values and the config they make.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepPoint {
    /// Each swept key with its value at this point, in the sweep's order.
    pub values: Vec<(String, toml::Value)>,
    /// The config with those values set (and no `[sweep]`).
    pub config: Config,
}

impl SweepPoint {
    /// `planner.horizon = 5, planner.plan_at = truth`, or `the config as written` without keys.
    pub fn label(&self) -> String {
        if self.values.is_empty() {
            return "the config as written".to_string();
        }
        self.values
            .iter()
            .map(|(k, v)| format!("{k} = {}", value_text(v)))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// The text of each swept value for `method`: the value, or empty where `method` does not
    /// use the key ([`Method::uses`]).
    pub fn texts_for(&self, method: Method) -> Vec<String> {
        self.values
            .iter()
            .map(|(k, v)| {
                if method.uses(k) {
                    value_text(v)
                } else {
                    String::new()
                }
            })
            .collect()
    }
}

/// A value as the result tables and reports write it: a string without its quotes, anything
/// else as inline TOML (`5`, `0.5`, `[2.0, 5.0]`, `true`).
pub fn value_text(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// Set the dotted `key` of `table` to `value`, making the tables on the way where they are
/// missing.
fn set_dotted(table: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), String> {
    let mut parts = key.split('.').peekable();
    let mut at = table;
    let mut walked = String::new();
    while let Some(part) = parts.next() {
        if part.is_empty() {
            return Err("is not a dotted key (an empty part)".into());
        }
        if parts.peek().is_none() {
            at.insert(part.to_string(), value);
            return Ok(());
        }
        if !walked.is_empty() {
            walked.push('.');
        }
        walked.push_str(part);
        let next = at
            .entry(part.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        at = match next {
            toml::Value::Table(t) => t,
            _ => return Err(format!("`{walked}` is a value, not a table of keys")),
        };
    }
    Err("is empty".into())
}

/// The key of a `[sweep]` entry as messages name it.
fn entry(key: &str) -> String {
    format!("sweep.\"{key}\"")
}

impl Config {
    /// This config with each dotted key set to its value (`planner.horizon = 3`,
    /// `world.noise_var = [0.2, 0.5]`), parsed and validated as a config file is; an error names
    /// the key. Any key may be set, `planner.method` and `seed` among them.
    pub fn with_values(&self, values: &[(String, toml::Value)]) -> Result<Config, ConfigError> {
        let mut table = toml::Table::try_from(self)
            .map_err(|e| ConfigError::Parse(format!("the config as a table: {e}")))?;
        for (key, value) in values {
            set_dotted(&mut table, key, value.clone()).map_err(|m| invalid(key, m))?;
        }
        let config: Config = table
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::Parse(e.message().trim().to_string()))?;
        config.validate()?;
        Ok(config)
    }

    /// The config as TOML text, which [`Config::from_toml`] reads back to the same config.
    pub fn to_toml(&self) -> Result<String, ConfigError> {
        toml::to_string(self).map_err(|e| ConfigError::Parse(format!("the config as TOML: {e}")))
    }
}

impl Config {
    /// The points of this config's `[sweep]`, in its order (the first key varying slowest);
    /// without one, the one point of the config itself. Every point is validated as a config,
    /// with `planner.beta`'s penalty checked where `planner.methods` has `dp_s`; an error
    /// names the point and the key.
    pub fn sweep_points(&self) -> Result<Vec<SweepPoint>, ConfigError> {
        let mut base = self.clone();
        let Some(sweep) = base.sweep.take() else {
            return Ok(vec![SweepPoint {
                values: Vec::new(),
                config: base,
            }]);
        };
        if self.team_experiment.is_some() {
            return Err(invalid(
                "sweep",
                "the team experiment ([team_experiment]) does not take a [sweep] yet",
            ));
        }
        let mut axes: Vec<(&String, &Vec<toml::Value>)> = Vec::with_capacity(sweep.len());
        let mut points = 1usize;
        for (key, values) in &sweep {
            if let Some((fixed, why)) = FIXED
                .iter()
                .find(|(f, _)| key == f || key.starts_with(&format!("{f}.")))
            {
                return Err(invalid(
                    &entry(key),
                    format!("`{fixed}` cannot be swept: {why}"),
                ));
            }
            let toml::Value::Array(values) = values else {
                return Err(invalid(
                    &entry(key),
                    format!(
                        "must be a list of the values the key takes, got {}",
                        value_text(values)
                    ),
                ));
            };
            if values.is_empty() {
                return Err(invalid(&entry(key), "must list at least one value"));
            }
            if let Some((i, v)) = values
                .iter()
                .enumerate()
                .find(|(i, v)| values[..*i].contains(v))
            {
                return Err(invalid(
                    &entry(key),
                    format!(
                        "lists {} twice (as value {}), which would run the same point twice",
                        value_text(v),
                        i + 1
                    ),
                ));
            }
            points = points
                .checked_mul(values.len())
                .filter(|&n| n <= MAX_POINTS)
                .ok_or_else(|| {
                    invalid(
                        "sweep",
                        format!(
                            "has more than {MAX_POINTS} points (the product of its lists' lengths)"
                        ),
                    )
                })?;
            axes.push((key, values));
        }
        let runs = points
            .checked_mul(self.planner.methods.len())
            .and_then(|n| n.checked_mul(self.realizations))
            .filter(|&n| n <= MAX_RUNS);
        if runs.is_none() {
            return Err(invalid(
                "sweep",
                format!(
                    "{points} points × {} methods × {} realizations is more than {MAX_RUNS} runs",
                    self.planner.methods.len(),
                    self.realizations
                ),
            ));
        }
        let table = toml::Table::try_from(&base)
            .map_err(|e| ConfigError::Parse(format!("the config as a table: {e}")))?;
        let mut out = Vec::with_capacity(points);
        for n in 0..points {
            // Point n's index into each list, the last key varying fastest.
            let mut rest = n;
            let mut values = Vec::with_capacity(axes.len());
            for (key, list) in axes.iter().rev() {
                values.push(((*key).clone(), list[rest % list.len()].clone()));
                rest /= list.len();
            }
            values.reverse();
            let mut t = table.clone();
            let point = SweepPoint {
                values,
                config: base.clone(),
            };
            let cell = |m: String| {
                invalid(
                    "sweep",
                    format!("point {} of {points} ({}): {m}", n + 1, point.label()),
                )
            };
            for (key, value) in &point.values {
                set_dotted(&mut t, key, value.clone())
                    .map_err(|m| cell(format!("{}: {m}", entry(key))))?;
            }
            let config: Config = t
                .try_into()
                .map_err(|e: toml::de::Error| cell(e.message().trim().to_string()))?;
            config.validate().map_err(|e| cell(e.to_string()))?;
            if config.planner.methods.contains(&Method::DpS) {
                config.check_penalty().map_err(|e| cell(e.to_string()))?;
            }
            out.push(SweepPoint { config, ..point });
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_sweep(sweep: &str) -> Result<Config, ConfigError> {
        let text = format!("{}\n[sweep]\n{sweep}\n", super::super::PAPER_TOML);
        Config::from_toml(&text)
    }

    #[test]
    fn points_are_every_combination_first_key_slowest() {
        let c = with_sweep(
            "\"planner.horizon\" = [3, 5]\n\"world.noise_var\" = [[0.02, 0.05], [2.0, 5.0], [1.0, 1.5]]",
        )
        .expect("config");
        let points = c.sweep_points().expect("points");
        assert_eq!(points.len(), 6);
        let seen: Vec<(usize, [f64; 2])> = points
            .iter()
            .map(|p| (p.config.planner.horizon, p.config.world.noise_var))
            .collect();
        let want = [
            (3, [0.02, 0.05]),
            (3, [2.0, 5.0]),
            (3, [1.0, 1.5]),
            (5, [0.02, 0.05]),
            (5, [2.0, 5.0]),
            (5, [1.0, 1.5]),
        ];
        assert_eq!(seen, want);
        // Everything the sweep does not set is the config's.
        let base = Config::paper();
        for p in &points {
            let mut c = p.config.clone();
            c.planner.horizon = base.planner.horizon;
            c.world.noise_var = base.world.noise_var;
            assert_eq!(c, base);
            assert!(p.config.sweep.is_none());
        }
        assert_eq!(
            points[1].label(),
            "planner.horizon = 3, world.noise_var = [2.0, 5.0]"
        );
        // The columns keep the order the config gave, not the alphabet's.
        let c = with_sweep("\"world.noise_var\" = [[2.0, 5.0]]\n\"planner.horizon\" = [2]")
            .expect("config");
        let keys: Vec<String> = c.sweep_points().expect("points")[0]
            .values
            .iter()
            .map(|(k, _)| k.clone())
            .collect();
        assert_eq!(keys, ["world.noise_var", "planner.horizon"]);
    }

    /// The flights of `method` at every point of `sweep` over a small paper world: the path,
    /// the estimates after each step and the final information at the truth.
    fn flights(method: Method, sweep: &str) -> Vec<(Vec<[f64; 3]>, Vec<f64>, f64)> {
        let text = format!(
            "{}\n[sweep]\n{sweep}\n",
            super::super::PAPER_TOML
                .replace("steps = 30", "steps = 7")
                .replace("sensors = 5", "sensors = 3")
                .replace("horizon = 5", "horizon = 2")
        );
        let c = Config::from_toml(&text).expect("config");
        c.sweep_points()
            .expect("points")
            .iter()
            .map(|p| {
                let r = crate::closed_loop::simulate(&p.config, method, 1).expect("simulate");
                let path = r.trajectory.iter().map(|t| t.position.into()).collect();
                let estimates = r
                    .estimates
                    .iter()
                    .flatten()
                    .flat_map(|e| [e.gamma, e.k, e.position.x, e.position.y, e.position.z])
                    .collect();
                (path, estimates, r.trace_crlb_at_truth)
            })
            .collect()
    }

    /// Against the flights themselves: a method flies the same at every value of a key it does
    /// not use (so a sweep may run it once), and differently at some value of one it does.
    #[test]
    fn a_method_flies_alike_over_the_keys_it_does_not_use() {
        let alternatives = [
            ("planner.horizon", "[2, 3]"),
            ("planner.beam", "[2, 24]"),
            ("planner.beta", "[1.02, 1.5]"),
            ("planner.discount", "[1.0, 0.5]"),
            ("planner.criterion", "[\"a_optimal\", \"d_optimal\"]"),
            ("planner.branch_and_bound", "[true, false]"),
            ("planner.truncate_at_end", "[false, true]"),
            ("planner.deadline_ms", "[60000, 120000]"),
            ("planner.plan_at", "[\"estimate\", \"truth\"]"),
            ("planner.belief", "[\"point\", \"samples\"]"),
        ];
        let mut unused = 0;
        for method in Method::ALL {
            for (key, values) in alternatives {
                if method.uses(key) {
                    continue;
                }
                unused += 1;
                let f = flights(method, &format!("\"{key}\" = {values}"));
                assert_eq!(f[0], f[1], "{method} over {key} = {values}");
            }
            // belief_samples only matters with samples.
            if !method.uses("planner.belief_samples") {
                let f = flights(
                    method,
                    "\"planner.belief\" = [\"samples\"]\n\"planner.belief_samples\" = [2, 8]",
                );
                assert_eq!(f[0], f[1], "{method} over planner.belief_samples");
            }
        }
        assert_eq!(unused, 10 + 6 + 3 + 2 + 1);
        // Not vacuous: the keys each planner does use change its flight.
        for (method, key, values) in [
            (
                Method::Greedy,
                "planner.plan_at",
                "[\"estimate\", \"truth\"]",
            ),
            (Method::Prune, "planner.beam", "[1, 24]"),
            (Method::Dp, "planner.horizon", "[1, 3]"),
            (Method::DpS, "planner.beta", "[1.02, 3.0]"),
        ] {
            assert!(method.uses(key));
            let f = flights(method, &format!("\"{key}\" = {values}"));
            assert_ne!(f[0], f[1], "{method} over {key} = {values}");
        }
        // Keys outside the planner are every method's.
        assert!(Method::ALL.iter().all(|m| m.uses("world.noise_var")));
    }

    #[test]
    fn without_a_sweep_the_one_point_is_the_config() {
        let c = Config::paper();
        let points = c.sweep_points().expect("points");
        assert_eq!(points.len(), 1);
        assert_eq!(points[0].config, c);
        assert!(points[0].values.is_empty());
    }

    #[test]
    fn a_bad_point_is_refused_naming_the_point_and_the_key() {
        let msg = |s: &str| match with_sweep(s) {
            Ok(c) => c.sweep_points().expect_err(s).to_string(),
            Err(e) => e.to_string(),
        };
        let m = msg("\"planner.horizon\" = [3, 99]");
        assert!(
            m.contains("point 2 of 2 (planner.horizon = 99)") && m.contains("planner.horizon"),
            "{m}"
        );
        let m = msg("\"planner.horizn\" = [3]");
        assert!(m.contains("point 1 of 1") && m.contains("horizn"), "{m}");
        let m = msg("\"planner.plan_at\" = [\"estimate\", \"guess\"]");
        assert!(m.contains("point 2 of 2") && m.contains("guess"), "{m}");
        let m = msg("\"steps.x\" = [3]");
        assert!(m.contains("`steps` is a value"), "{m}");
        let m = msg("\"seed\" = [1, 2]");
        assert!(m.contains("`seed` cannot be swept"), "{m}");
        let m = msg("\"runtime.workers\" = [1, 2]");
        assert!(m.contains("`runtime` cannot be swept"), "{m}");
        let m = msg("\"planner.horizon\" = 3");
        assert!(m.contains("must be a list"), "{m}");
        let m = msg("\"planner.horizon\" = []");
        assert!(m.contains("at least one value"), "{m}");
        let m = msg("\"planner.horizon\" = [3, 3]");
        assert!(m.contains("twice"), "{m}");
        let m = msg("\"planner..horizon\" = [3]");
        assert!(m.contains("empty part"), "{m}");
        // Legal alone, too many together.
        let many = (0..101)
            .map(|i| i.to_string())
            .collect::<Vec<_>>()
            .join(", ");
        let m = msg(&format!(
            "\"planner.beam\" = [{many}]\n\"estimator.starts\" = [{many}]"
        ));
        assert!(m.contains("more than 10000 points"), "{m}");
        // dp_s's penalty is checked at every point where dp_s runs.
        let m = msg("\"planner.beta\" = [1.5, 1e30]");
        assert!(
            m.contains("point 2 of 2") && m.contains("planner.beta"),
            "{m}"
        );
    }

    #[test]
    fn values_set_their_keys_and_nothing_else() {
        let paper = Config::paper();
        let c = paper
            .with_values(&[
                ("planner.horizon".into(), toml::Value::Integer(3)),
                (
                    "world.noise_var".into(),
                    toml::Value::try_from([0.2, 0.5]).expect("value"),
                ),
            ])
            .expect("config");
        let mut want = paper.clone();
        want.planner.horizon = 3;
        want.world.noise_var = [0.2, 0.5];
        assert_eq!(c, want);
        // The text written reads back to the same config.
        let text = c.to_toml().expect("toml");
        assert_eq!(Config::from_toml(&text).expect("read back"), c);
    }

    #[test]
    fn a_bad_value_is_refused_as_a_config_file_would_be() {
        let paper = Config::paper();
        let e = paper
            .with_values(&[("planner.horizon".into(), toml::Value::Integer(0))])
            .expect_err("horizon 0");
        let file = Config::from_toml(&paper_with("horizon = 5", "horizon = 0")).expect_err("file");
        assert_eq!(e.to_string(), file.to_string());
        let e = paper
            .with_values(&[("steps.x".into(), toml::Value::Integer(1))])
            .expect_err("steps is a value");
        assert!(e.to_string().contains("steps.x"), "{e}");
        let e = paper
            .with_values(&[("planner.no_such_key".into(), toml::Value::Integer(1))])
            .expect_err("unknown key");
        assert!(e.to_string().contains("no_such_key"), "{e}");
    }

    fn paper_with(from: &str, to: &str) -> String {
        let paper = super::super::PAPER_TOML;
        assert!(paper.contains(from), "{from}");
        paper.replacen(from, to, 1)
    }
}
