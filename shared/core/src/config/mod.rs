//! Run configuration: the TOML schema, its defaults and its validation.
//!
//! Parsing is strict (`deny_unknown_fields`), and [`Config::validate`] names the offending key
//! and the allowed range, so a config is either accepted whole or rejected with a message a user
//! can act on.

use crate::estimate::{Objective, Solver};
use crate::fisher::Criterion;
use crate::plan::Method;
use serde::{Deserialize, Serialize};

mod checks;
mod effort;
mod envelope;
pub mod limits;
mod pool;
mod runtime;
mod sweep;

pub use effort::{Effort, PLAN_LEAVES_WARNING};
pub use envelope::EnvelopeConfig;
pub use pool::{parse_endpoint, PoolConfig, DEFAULT_LISTEN};
pub use runtime::{
    NoWorkers, PipelineCpu, RoleHost, RuntimeConfig, Wait, MAX_TIMEOUT_S, MAX_WORKERS,
    MAX_WORKER_THREADS,
};
pub use sweep::{value_text, SweepPoint, MAX_POINTS, MAX_RUNS};

/// The paper's §V setup, embedded so that `fimrh` runs with no config file.
pub const PAPER_TOML: &str = include_str!("../../paper.toml");

/// Most sensor nodes a run may have (the runtime's messages are sized for this many).
pub const MAX_SENSORS: usize = 64;
/// Most agents a run may have.
pub const MAX_AGENTS: usize = 8;
/// Most steps a run may have.
pub const MAX_STEPS: usize = 1_000_000;
/// Smallest fixed-lag window (measurements per sensor): a smaller one would fold at nearly
/// every step, at estimates made from a handful of measurements.
pub const MIN_WINDOW: usize = 10;
/// Largest fixed-lag window: every measurement of the longest run of the most agents.
pub const MAX_WINDOW: usize = MAX_STEPS * MAX_AGENTS;

// Limits that keep every quantity of a run finite. Each value below is legal alone far beyond
// any physical use; together they bound what a run computes: a distance stays below 1e11 m, an
// RSS below 1e5 dB in size, a gradient entry below 1e8, one measurement's information below
// 1e28, and a million steps of eight agents below 1e35, all far inside f64. The bounds of a
// measurement ([`limits`]: where it was taken, its RSS and noise variance) hold for every
// measurement a legal config can make, and are checked wherever measurements come from outside
// (a flight file, an external world).

/// Largest size of a coordinate (m) of a sensor range or an agent start.
pub const MAX_COORDINATE: f64 = 1e6;
/// Largest size of a coordinate (m) of where an agent measures: a start's bound plus the most
/// steps of the longest moves (the farthest a run's agent can fly).
pub const MAX_POSITION: f64 = MAX_COORDINATE + MAX_STEPS as f64 * MAX_MOVE;
/// Largest size of an RSS (dB). Every measurement a legal run makes is far inside: its mean has
/// |K| ≤ 1e4 plus γ ≤ 1e3 times |log10 d|, which is below 324 for any nonzero f64 distance d
/// below 1e11 m, so |μ| < 3.4e5, and its noise has σ ≤ 1e3. And it keeps the estimator's sums
/// finite: a residual stays below 1.4e6, its square over σ² ≥ 1e-6 below 2e18, and the sum over
/// a million steps of eight agents below 2e25 (an RSS of 1e155 would overflow its own square).
pub const MAX_ABS_RSS: f64 = 1e6;
/// Longest move (m): `moves.step_length` and `moves.climb`.
pub const MAX_MOVE: f64 = 1e4;
/// Largest path-loss exponent γ.
pub const MAX_GAMMA: f64 = 1e3;
/// Largest size of K (dB).
pub const MAX_ABS_K: f64 = 1e4;
/// Smallest noise variance σ² (dB²): the information of a measurement grows as 1/σ².
pub const MIN_NOISE_VAR: f64 = 1e-6;
/// Largest noise variance σ² (dB²).
pub const MAX_NOISE_VAR: f64 = 1e6;
/// Narrowest range that is not a single value: the uniform prior's information is 12/width².
pub const MIN_WIDTH: f64 = 1e-6;
/// Longest planning deadline (ms): a year.
pub const MAX_DEADLINE_MS: u64 = 365 * 24 * 3600 * 1000;
/// Largest dp_s penalty weight β^(step + T), as a power of ten.
pub const MAX_PENALTY_LOG10: f64 = 100.0;

/// Why `value` of `key` is outside `[low, high]`, if it is.
fn within(key: &str, what: &str, value: f64, low: f64, high: f64) -> Result<(), ConfigError> {
    if value.is_finite() && (low..=high).contains(&value) {
        Ok(())
    } else {
        Err(invalid(
            key,
            format!("{what} must be in [{low}, {high}], got {value:?}"),
        ))
    }
}

/// Why `value` of `key` is outside `limit`, if it is.
fn limit(key: &str, limit: limits::Limit, value: f64) -> Result<(), ConfigError> {
    limit
        .check(value)
        .map(|_| ())
        .map_err(|e| invalid(key, e.to_string()))
}

/// Why `beta`, over `steps` steps of horizon `horizon`, gives a dp_s penalty that overflows.
pub fn check_penalty(steps: usize, horizon: usize, beta: f64) -> Result<(), String> {
    let power = (steps + horizon) as f64 * beta.log10();
    if power.is_finite() && power <= MAX_PENALTY_LOG10 {
        Ok(())
    } else {
        Err(format!(
            "dp_s weighs its penalty by beta^(step + horizon), which must stay below \
             1e{MAX_PENALTY_LOG10}: beta = {beta} over {steps} steps at horizon {horizon} gives \
             1e{power:.0}"
        ))
    }
}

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
    /// `fimrh experiment` over team sizes and coordination schemes instead of over methods.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub team_experiment: Option<TeamExperimentConfig>,
    /// Where the agents may fly.
    #[serde(default)]
    pub envelope: EnvelopeConfig,
    /// How `fimrh run` runs its processes.
    #[serde(default)]
    pub runtime: RuntimeConfig,
    /// Planner workers on other hosts (`fimrh run` with the `remote` feature).
    #[serde(default)]
    pub pool: PoolConfig,
    /// `fimrh experiment` over a grid of configs: dotted keys to the lists of values they take
    /// ([`Config::sweep_points`]), in the order written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sweep: Option<toml::Table>,
}

/// `[team_experiment]`: compare team sizes and coordination schemes at equal steps and/or equal
/// measurements. With n agents the first n `[[agents]]` starts are used; every run plans with
/// `planner.method` at `planner.horizon`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TeamExperimentConfig {
    /// Team sizes compared.
    pub agents: Vec<usize>,
    /// Coordination schemes compared (for teams of two or more; one agent has no scheme).
    pub coordination: Vec<crate::team::Coordination>,
    /// Budgets: the same steps per agent, the same total measurements, or both. Written as
    /// `"steps"`, `"measurements"`, `"both"`, or a list of the first two.
    #[serde(deserialize_with = "budgets")]
    pub budget: Vec<Budget>,
    /// Planner criteria compared; `[planner.criterion]` when absent.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub criterion: Vec<Criterion>,
    /// Start layouts compared: `listed` (n agents at the first n `[[agents]]` starts) and/or
    /// `together` (all n agents at the first start); `["listed"]` when absent.
    #[serde(default = "listed_only")]
    pub layouts: Vec<Layout>,
}

fn listed_only() -> Vec<Layout> {
    vec![Layout::Listed]
}

/// Where the agents of a team start in the team experiment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Layout {
    /// n agents at the first n `[[agents]]` starts.
    Listed,
    /// All n agents at the first `[[agents]]` start.
    Together,
}

impl Layout {
    /// Both layouts, in the order reports list them.
    pub const ALL: [Layout; 2] = [Layout::Listed, Layout::Together];

    /// Name as written in configs and files.
    pub fn name(self) -> &'static str {
        match self {
            Layout::Listed => "listed",
            Layout::Together => "together",
        }
    }

    /// The starts of a team of `n` agents under this layout, from the config's `[[agents]]`.
    pub fn agents(self, agents: &[AgentConfig], n: usize) -> Vec<AgentConfig> {
        match self {
            Layout::Listed => agents.iter().take(n).cloned().collect(),
            Layout::Together => agents.iter().take(1).cycle().take(n).cloned().collect(),
        }
    }
}

impl std::fmt::Display for Layout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What teams of different sizes are given the same of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Budget {
    /// The same steps: every team takes `steps` steps, n agents take n × `steps` measurements.
    Steps,
    /// The same measurements: n agents take round(`steps` / n) steps (at least 1).
    Measurements,
}

impl Budget {
    /// Name as written in configs and files.
    pub fn name(self) -> &'static str {
        match self {
            Budget::Steps => "steps",
            Budget::Measurements => "measurements",
        }
    }

    /// Steps per agent for a team of `agents` when one agent takes `steps`: `steps` for equal
    /// steps; for equal measurements ⌊steps / agents + ½⌋ (half rounds up), at least 1, so
    /// that agents × steps is the one-agent count whenever `agents` divides it.
    pub fn steps(self, steps: usize, agents: usize) -> usize {
        match self {
            Budget::Steps => steps,
            Budget::Measurements => ((2 * steps + agents) / (2 * agents.max(1))).max(1),
        }
    }
}

/// `budget = "steps" | "measurements" | "both"`, or a list of budgets.
fn budgets<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<Budget>, D::Error> {
    struct Budgets;
    impl<'de> serde::de::Visitor<'de> for Budgets {
        type Value = Vec<Budget>;

        fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str(
                r#""steps", "measurements", "both", or a list of "steps" and "measurements""#,
            )
        }

        fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Self::Value, E> {
            match v {
                "steps" => Ok(vec![Budget::Steps]),
                "measurements" => Ok(vec![Budget::Measurements]),
                "both" => Ok(vec![Budget::Steps, Budget::Measurements]),
                _ => Err(E::invalid_value(serde::de::Unexpected::Str(v), &self)),
            }
        }

        fn visit_seq<A: serde::de::SeqAccess<'de>>(
            self,
            mut seq: A,
        ) -> Result<Self::Value, A::Error> {
            let mut out = Vec::new();
            while let Some(b) = seq.next_element::<Budget>()? {
                out.push(b);
            }
            Ok(out)
        }
    }
    d.deserialize_any(Budgets)
}

impl std::fmt::Display for Budget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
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
    /// Beam width of `prune` (default [`crate::plan::DEFAULT_BEAM`]).
    #[serde(default = "default_beam")]
    pub beam: usize,
    /// β > 1 of `dp_s` (default [`crate::plan::DEFAULT_BETA`]).
    #[serde(default = "default_beta")]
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
    /// What the planner evaluates its cost at: the current estimate (the paper's way) or the
    /// true parameters (an oracle arm, for studies).
    #[serde(default, skip_serializing_if = "PlanAt::is_estimate")]
    pub plan_at: PlanAt,
    /// Near the end of the mission, plan only the steps that remain (a horizon of
    /// min(T, steps − taken)).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub truncate_at_end: bool,
    /// What the planner believes the parameters are: the point it plans at, or samples of the
    /// estimate's uncertainty around it.
    #[serde(default, skip_serializing_if = "Belief::is_point")]
    pub belief: Belief,
    /// Draws per sensor of `belief = "samples"` (K).
    #[serde(default = "eight", skip_serializing_if = "is_eight")]
    pub belief_samples: usize,
}

fn eight() -> usize {
    8
}

fn is_eight(n: &usize) -> bool {
    *n == 8
}

/// What the planner believes the parameters are (`planner.belief`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Belief {
    /// The point it plans at (`planner.plan_at`), as if it were exact (the paper's way).
    #[default]
    Point,
    /// `planner.belief_samples` draws per sensor from N(θ, F⁻¹) around that point, clipped to
    /// the box: a plan's cost is the cost of the draws' information together, as if each draw
    /// were a sensor (for A- and D-optimal, K times the mean over the draws; see
    /// docs/architecture.md).
    Samples,
}

impl Belief {
    fn is_point(&self) -> bool {
        *self == Belief::Point
    }

    /// The key's value, as a config writes it.
    pub fn as_str(self) -> &'static str {
        match self {
            Belief::Point => "point",
            Belief::Samples => "samples",
        }
    }
}

/// What the planner plans on (`planner.plan_at`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PlanAt {
    /// The current estimate θ̂ and the information evaluated there (the paper's way).
    #[default]
    Estimate,
    /// The true parameters and the information of every measurement so far evaluated there:
    /// an oracle arm, for studies of what the estimate's error costs. The estimator still
    /// estimates, and the errors reported are its errors.
    Truth,
}

impl PlanAt {
    fn is_estimate(&self) -> bool {
        *self == PlanAt::Estimate
    }

    /// The key's value, as a config writes it.
    pub fn as_str(self) -> &'static str {
        match self {
            PlanAt::Estimate => "estimate",
            PlanAt::Truth => "truth",
        }
    }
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
    /// What each fit minimises: `mle`, the paper's likelihood, or `map`, with the prior the
    /// information starts from (which needs `prior = true`).
    #[serde(default)]
    pub objective: Objective,
    /// The fixed-lag mode: keep this many measurements per sensor and fold older ones into a
    /// Gaussian prior (docs/architecture.md, "Missions without end"); absent: the batch fit
    /// of every measurement.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window: Option<usize>,
}

fn yes() -> bool {
    true
}

fn default_beam() -> usize {
    crate::plan::DEFAULT_BEAM
}

fn default_beta() -> f64 {
    crate::plan::DEFAULT_BETA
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

/// The first of `problems`, its message followed by the others (`; key: message` each); none:
/// Ok.
fn all_of(problems: Vec<ConfigError>) -> Result<(), ConfigError> {
    let mut rest = problems.into_iter();
    match rest.next() {
        None => Ok(()),
        Some(ConfigError::Invalid { key, mut message }) => {
            for other in rest {
                message.push_str(&format!("; {other}"));
            }
            Err(ConfigError::Invalid { key, message })
        }
        Some(other) => Err(other),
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
        all_of(self.world.problems())?;
        if self.agents.is_empty() || self.agents.len() > MAX_AGENTS {
            return Err(invalid(
                "agents",
                format!(
                    "need 1..={MAX_AGENTS} [[agents]] tables, got {}",
                    self.agents.len()
                ),
            ));
        }
        // Every agent's start, one problem each.
        all_of(
            self.agents
                .iter()
                .enumerate()
                .filter_map(|(i, a)| {
                    let key = format!("agents[{i}].start");
                    if a.start.iter().any(|v| !v.is_finite()) {
                        return Some(invalid(
                            &key,
                            format!("must be three finite numbers, got {:?}", a.start),
                        ));
                    }
                    a.start
                        .iter()
                        .find_map(|&v| limit(&key, limits::COORDINATE, v).err())
                })
                .collect(),
        )?;
        all_of(crate::settings::move_set(self).problems("moves"))?;
        let p = &self.planner;
        // `[planner]`: the checks a problem file shares, then the config's own, all at once.
        let mut planner = crate::settings::planner_settings(self, p.method).problems();
        let beta_named = planner
            .iter()
            .any(|e| matches!(e, ConfigError::Invalid { key, .. } if key == "planner.beta"));
        planner.extend(self.planner_problems(beta_named));
        all_of(planner)?;
        if p.method == Method::DpS {
            self.check_penalty()?;
        }
        all_of(self.estimator.problems())?;
        if let Some(t) = &self.team_experiment {
            all_of(self.team_experiment_problems(t))?;
        }
        if self.sweep.is_some() {
            self.sweep_points()?;
        }
        self.validate_envelope()?;
        self.runtime.validate()?;
        self.pool.validate(self.runtime.workers)
    }

    /// The problems of `[planner]` that only a config has (coordination, rounds, where and on
    /// what it plans, the methods of an experiment); `beta_named`: `planner.beta` is refused
    /// already.
    fn planner_problems(&self, beta_named: bool) -> Vec<ConfigError> {
        let p = &self.planner;
        let w = &self.world;
        let mut out = Vec::new();
        if p.coordination == crate::team::Coordination::Joint && self.agents.len() > 1 {
            let (a, t) = (self.agents.len(), p.horizon);
            let most = crate::team::MAX_JOINT_MOVES_WITH_DEADLINE;
            if a * t > most {
                out.push(invalid(
                    "planner.coordination",
                    format!(
                        "`joint` searches one tree of agents × horizon moves, at most {most}, \
                         got {a} agents × horizon {t} = {}",
                        a * t
                    ),
                ));
            } else if a * t > crate::team::MAX_JOINT_MOVES && p.deadline_ms.is_none() {
                out.push(invalid(
                    "planner.coordination",
                    format!(
                        "`joint` with {a} agents × horizon {t} = {} moves cannot search its \
                         24^{} team plans to the end; set planner.deadline_ms for an anytime \
                         search (the best team plan by then and its certified gap), or keep \
                         agents × horizon ≤ {}",
                        a * t,
                        a * t,
                        crate::team::MAX_JOINT_MOVES
                    ),
                ));
            }
        }
        if p.rounds == 0 {
            out.push(invalid("planner.rounds", "must be at least 1, got 0"));
        }
        if p.plan_at == PlanAt::Truth && self.runtime.world == RoleHost::External {
            out.push(invalid(
                "planner.plan_at",
                "`truth` plans at the true parameters, which an external world (runtime.world \
                 = \"external\") keeps to itself; plan at the `estimate`, or let fimrh run the \
                 world",
            ));
        }
        if p.plan_at == PlanAt::Truth && self.runtime.planner == RoleHost::External {
            out.push(invalid(
                "planner.plan_at",
                "`truth` is fimrh's planner planning at the true parameters; an external \
                 planner (runtime.planner = \"external\") plans on the estimates it is sent",
            ));
        }
        if p.belief == Belief::Samples {
            let most = MAX_SENSORS / w.sensors.max(1);
            if p.belief_samples == 0 || p.belief_samples > most {
                out.push(invalid(
                    "planner.belief_samples",
                    format!(
                        "must be in 1..={most} with {} sensors (draws × sensors are the nodes of \
                         a planning problem, at most {MAX_SENSORS}), got {}",
                        w.sensors, p.belief_samples
                    ),
                ));
            }
            if !self.estimator.prior {
                out.push(invalid(
                    "planner.belief",
                    "`samples` draws from N(θ̂, F⁻¹), which needs the information to be \
                     invertible from the first step: set estimator.prior = true",
                ));
            }
        }
        if p.methods.is_empty() {
            out.push(invalid("planner.methods", "must list at least one method"));
        }
        if let Some(a) = first_repeat(&p.methods) {
            out.push(invalid("planner.methods", format!("lists `{a}` twice")));
        }
        if !beta_named && p.methods.contains(&Method::DpS) && !(p.beta.is_finite() && p.beta > 1.0)
        {
            out.push(checks::beta_for_dp_s(p.beta));
        }
        out
    }

    /// Every problem of `[team_experiment]`, in the order of its keys.
    fn team_experiment_problems(&self, t: &TeamExperimentConfig) -> Vec<ConfigError> {
        let mut out = Vec::new();
        if t.agents.is_empty() {
            out.push(invalid(
                "team_experiment.agents",
                "must list at least one team size",
            ));
        }
        // One problem for the key: its first bad entry.
        let bad_size = t.agents.iter().enumerate().find_map(|(i, &n)| {
            if n == 0 || n > self.agents.len() {
                Some(format!(
                    "team sizes must be in 1..={} (the number of [[agents]] starts), got {n}",
                    self.agents.len()
                ))
            } else {
                t.agents[..i]
                    .contains(&n)
                    .then(|| format!("lists {n} twice"))
            }
        });
        if let Some(m) = bad_size {
            out.push(invalid("team_experiment.agents", m));
        }
        if t.coordination.is_empty() {
            out.push(invalid(
                "team_experiment.coordination",
                "must list at least one scheme",
            ));
        }
        if let Some(c) = first_repeat(&t.coordination) {
            out.push(invalid(
                "team_experiment.coordination",
                format!("lists `{c}` twice"),
            ));
        }
        if t.budget.is_empty() {
            out.push(invalid(
                "team_experiment.budget",
                "must list `steps`, `measurements` or both",
            ));
        }
        if let Some(b) = first_repeat(&t.budget) {
            out.push(invalid(
                "team_experiment.budget",
                format!("lists `{b}` twice"),
            ));
        }
        if let Some(c) = first_repeat(&t.criterion) {
            out.push(invalid(
                "team_experiment.criterion",
                format!("lists `{}` twice", c.name()),
            ));
        }
        if t.layouts.is_empty() {
            out.push(invalid(
                "team_experiment.layouts",
                "must list `listed`, `together` or both",
            ));
        }
        if let Some(l) = first_repeat(&t.layouts) {
            out.push(invalid(
                "team_experiment.layouts",
                format!("lists `{l}` twice"),
            ));
        }
        let separation = self.envelope.separation;
        if t.layouts.contains(&Layout::Together)
            && separation > 0.0
            && t.agents.iter().any(|&n| n > 1)
        {
            out.push(invalid(
                "team_experiment.layouts",
                format!(
                    "`together` starts every agent of a team at agents[0].start, 0 m apart, \
                     closer than envelope.separation = {separation}; leave `together` out or \
                     set the separation to 0"
                ),
            ));
        }
        let m = self.planner.method;
        if !t.criterion.is_empty() && matches!(m, Method::Random | Method::DpS) {
            out.push(invalid(
                "team_experiment.criterion",
                format!("planner.method = `{m}` ignores the criterion; leave the key out or plan with greedy, prune or dp"),
            ));
        }
        out
    }

    /// Err naming `planner.beta` if `dp_s` would weigh its penalty beyond
    /// [`MAX_PENALTY_LOG10`] over this config's steps ([`Config::validate`] checks it when
    /// `planner.method` is `dp_s`; an experiment that runs `dp_s` among its methods checks it
    /// too).
    pub fn check_penalty(&self) -> Result<(), ConfigError> {
        let p = &self.planner;
        check_penalty(self.steps, p.horizon, p.beta).map_err(|m| invalid("planner.beta", m))
    }

    /// The criteria a team experiment compares: `team_experiment.criterion`, else the planner's.
    pub fn team_criteria(&self) -> Vec<Criterion> {
        match &self.team_experiment {
            Some(t) if !t.criterion.is_empty() => t.criterion.clone(),
            _ => vec![self.planner.criterion],
        }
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

fn first_repeat<T: PartialEq + Copy>(v: &[T]) -> Option<T> {
    v.iter()
        .enumerate()
        .find(|(i, x)| v[..*i].contains(x))
        .map(|(_, &x)| x)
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

    #[test]
    fn equal_measurements_round_the_one_agent_steps_over_the_team() {
        assert_eq!(Budget::Steps.steps(30, 3), 30);
        assert_eq!(Budget::Measurements.steps(30, 1), 30);
        assert_eq!(Budget::Measurements.steps(30, 2), 15);
        assert_eq!(Budget::Measurements.steps(30, 3), 10);
        // 30 / 4 = 7.5 rounds up, 30 / 7 = 4.29 down, and a team never gets zero steps.
        assert_eq!(Budget::Measurements.steps(30, 4), 8);
        assert_eq!(Budget::Measurements.steps(30, 7), 4);
        assert_eq!(Budget::Measurements.steps(1, 3), 1);
    }

    #[test]
    fn a_team_experiment_section_is_checked() {
        let with = |section: &str| {
            let three = "[[agents]]\nstart = [0.0, 0.0, 30.0]\n\n[[agents]]\nstart = [0.0, 0.0, 40.0]\n\n[moves]";
            let text = format!(
                "{}\n[team_experiment]\n{section}\n",
                PAPER_TOML.replace("[moves]", three)
            );
            Config::from_toml(&text)
        };
        let ok = with(
            "agents = [1, 3]\ncoordination = [\"sequential\"]\nbudget = [\"measurements\", \"steps\"]\ncriterion = [\"d_optimal\"]",
        )
        .expect("valid section");
        assert_eq!(ok.team_criteria(), vec![Criterion::DOptimal]);
        for (text, budgets) in [
            ("\"both\"", vec![Budget::Steps, Budget::Measurements]),
            ("\"measurements\"", vec![Budget::Measurements]),
            ("[\"steps\"]", vec![Budget::Steps]),
        ] {
            let c = with(&format!(
                "agents = [2]\ncoordination = [\"joint\"]\nbudget = {text}"
            ))
            .expect("valid budget");
            assert_eq!(c.team_experiment.expect("section").budget, budgets);
        }
        let e = with("agents = [4]\ncoordination = [\"joint\"]\nbudget = [\"steps\"]")
            .expect_err("4 of 3 agents");
        assert!(e.to_string().starts_with("team_experiment.agents:"), "{e}");
        let e =
            with("agents = [1]\ncoordination = [\"joint\"]\nbudget = []").expect_err("no budget");
        assert!(e.to_string().starts_with("team_experiment.budget:"), "{e}");

        assert_eq!(
            ok.team_experiment.as_ref().map(|t| t.layouts.clone()),
            Some(vec![Layout::Listed]),
            "the default layout"
        );
        let both = "agents = [1, 2]\ncoordination = [\"joint\"]\nbudget = \"steps\"\nlayouts = [\"together\", \"listed\"]";
        let c = with(both).expect("two layouts");
        assert_eq!(
            c.team_experiment.map(|t| t.layouts),
            Some(vec![Layout::Together, Layout::Listed])
        );
        let e = with(&both.replace("\"listed\"", "\"together\"")).expect_err("repeated");
        assert!(e.to_string().starts_with("team_experiment.layouts:"), "{e}");
        // Co-located starts cannot keep a separation; teams of one agent are never co-located.
        let e = with(&format!("{both}\n\n[envelope]\nseparation = 5.0")).expect_err("separation");
        assert!(e.to_string().starts_with("team_experiment.layouts:"), "{e}");
        with("agents = [1]\ncoordination = [\"joint\"]\nbudget = \"steps\"\nlayouts = [\"together\"]\n\n[envelope]\nseparation = 5.0")
            .expect("a team of one is never co-located");
    }

    #[test]
    fn layouts_place_the_team() {
        let starts: Vec<AgentConfig> = [[1.0, 2.0, 30.0], [4.0, 5.0, 30.0], [7.0, 8.0, 30.0]]
            .map(|start| AgentConfig { start })
            .to_vec();
        let at = |l: Layout, n: usize| -> Vec<[f64; 3]> {
            l.agents(&starts, n).iter().map(|a| a.start).collect()
        };
        assert_eq!(
            at(Layout::Listed, 2),
            vec![[1.0, 2.0, 30.0], [4.0, 5.0, 30.0]]
        );
        assert_eq!(at(Layout::Together, 3), vec![[1.0, 2.0, 30.0]; 3]);
        assert_eq!(at(Layout::Together, 1), at(Layout::Listed, 1));
    }
}
