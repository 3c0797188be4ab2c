//! What a config asks a run to compute, counted before it starts, so that a run that is legal but
//! cannot finish in reasonable time or memory says so instead of running silently for hours.
//!
//! The counts are upper bounds of the work (branch and bound usually skips most leaves), not
//! predictions of time. They are warnings, not refusals: a long run may be wanted.

use super::Config;
use crate::plan::{Method, N_MOVES};
use crate::team::Coordination;

/// Leaves of one exact planning step above which a warning is given.
pub const PLAN_LEAVES_WARNING: f64 = 1e9;
/// Leaves of a whole run above which a warning is given.
const RUN_LEAVES_WARNING: f64 = 1e11;
/// Residuals the estimator evaluates per fit iteration, summed over the run, above which a
/// warning is given (the estimator refits every measurement at each step).
const REFIT_WARNING: f64 = 1e12;
/// Bytes of measurements the estimator keeps, above which a warning is given.
const MEMORY_WARNING: f64 = 1024.0 * 1024.0 * 1024.0;

/// The work of one realization of a config.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Effort {
    /// Leaves of one exact planning step without a deadline (0 for the other methods).
    pub leaves_per_plan: f64,
    /// Leaves of the whole run.
    pub leaves: f64,
    /// Residual evaluations of the estimator per fit iteration, over the run.
    pub refits: f64,
    /// Bytes of measurements the estimator holds at the end.
    pub memory: f64,
}

impl Effort {
    /// The work of one realization of `config` with `method`.
    pub fn of(config: &Config, method: Method) -> Self {
        let p = &config.planner;
        let steps = config.steps as f64;
        let agents = config.agents.len() as f64;
        let exact = matches!(method, Method::Dp | Method::DpS) && p.deadline_ms.is_none();
        let leaves_per_plan = if exact {
            (N_MOVES as f64).powi(p.horizon as i32)
        } else {
            0.0
        };
        let plans_per_step = match p.coordination {
            Coordination::Rounds if agents > 1.0 => agents * (1.0 + p.rounds as f64),
            _ => agents,
        };
        let sensors = config.world.sensors as f64;
        let measurements = steps * agents;
        Self {
            leaves_per_plan,
            leaves: leaves_per_plan * plans_per_step * steps,
            refits: measurements * (measurements + 1.0) / 2.0
                * sensors
                * config.estimator.starts as f64,
            memory: measurements * (2.0 * sensors + 4.0) * 8.0,
        }
    }

    /// What may not finish, as sentences for a warning; `runs` realizations × methods are run.
    pub fn warnings(&self, config: &Config, runs: f64) -> Vec<String> {
        let mut out = Vec::new();
        let p = &config.planner;
        if self.leaves_per_plan > PLAN_LEAVES_WARNING || self.leaves * runs > RUN_LEAVES_WARNING {
            out.push(format!(
                "planner.horizon = {} searches up to 24^{} = {:.1e} leaves per planning step \
                 without a deadline, {:.1e} in all: this may run for hours; \
                 planner.deadline_ms bounds each step",
                p.horizon,
                p.horizon,
                self.leaves_per_plan,
                self.leaves * runs
            ));
        }
        if self.refits * runs > REFIT_WARNING {
            out.push(format!(
                "steps = {}: the estimator refits every measurement at every step, {:.1e} \
                 residuals per fit iteration in all: this may run for hours",
                config.steps,
                self.refits * runs
            ));
        }
        if self.memory > MEMORY_WARNING {
            out.push(format!(
                "steps = {}: the estimator keeps every measurement, {:.1} GiB at the end",
                config.steps,
                self.memory / MEMORY_WARNING
            ));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_is_quiet_and_long_searches_or_runs_are_named() {
        let c = Config::paper();
        assert!(Effort::of(&c, Method::Dp).warnings(&c, 1.0).is_empty());
        let mut t8 = c.clone();
        t8.planner.horizon = 8;
        let w = Effort::of(&t8, Method::Dp).warnings(&t8, 1.0);
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].contains("planner.horizon = 8"), "{w:?}");
        t8.planner.deadline_ms = Some(100);
        assert!(Effort::of(&t8, Method::Dp).warnings(&t8, 1.0).is_empty());
        let mut long = c.clone();
        long.steps = crate::config::MAX_STEPS;
        let w = Effort::of(&long, Method::Greedy).warnings(&long, 1.0);
        assert!(w.iter().any(|m| m.contains("refits")), "{w:?}");
    }
}
