//! The JSON problem file of `fimrh plan`: one planning step (state, estimates, information and
//! planner settings), parsed strictly and validated, every error naming the field.

use crate::config::{
    check_penalty, MAX_ABS_K, MAX_COORDINATE, MAX_GAMMA, MAX_NOISE_VAR, MAX_SENSORS, MAX_STEPS,
    MIN_NOISE_VAR,
};
use crate::fisher::{self, Block, Criterion};
use crate::model::NodeParams;
use crate::plan::{Envelope, Method, MoveSet, PlanNode, PlanProblem, PlannerSettings};
use nalgebra::Vector3;
use serde::Deserialize;

/// Why a problem file was refused; the message names the field.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct ProblemFileError(pub String);

macro_rules! err {
    ($($t:tt)*) => { ProblemFileError(format!($($t)*)) };
}

/// Parse and validate a problem file; returns the problem and the seed of `random`.
pub fn parse(text: &str) -> Result<(PlanProblem, u64), ProblemFileError> {
    let file: ProblemFile =
        serde_json::from_str(text).map_err(|e| ProblemFileError(e.to_string()))?;
    to_problem(file)
}

/// The problem file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProblemFile {
    /// k: measurement steps taken so far.
    pub step: usize,
    /// Current position.
    pub position: [f64; 3],
    /// Current estimate and information of every sensor.
    pub sensors: Vec<SensorEntry>,
    /// Planner settings.
    pub planner: PlannerEntry,
    /// Where the agent may fly; absent: anywhere (as before the envelope existed).
    #[serde(default)]
    pub envelope: Option<EnvelopeEntry>,
}

/// The flight envelope of a problem file; each bound is optional.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvelopeEntry {
    /// Lowest altitude (m).
    #[serde(default)]
    floor: Option<f64>,
    /// Highest altitude (m).
    #[serde(default)]
    ceiling: Option<f64>,
    /// The horizontal box's x range (m).
    #[serde(default)]
    x: Option<[f64; 2]>,
    /// The horizontal box's y range (m).
    #[serde(default)]
    y: Option<[f64; 2]>,
}

/// One sensor of the problem file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorEntry {
    gamma: f64,
    k: f64,
    position: [f64; 3],
    noise_var: f64,
    /// 5×5, order γ, K, s_x, s_y, s_z, prior included.
    information: Vec<Vec<f64>>,
}

/// The planner settings of the problem file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerEntry {
    method: Method,
    horizon: usize,
    #[serde(default = "one")]
    discount: f64,
    step_length: f64,
    climb: f64,
    #[serde(default = "default_beam")]
    beam: usize,
    #[serde(default = "default_beta")]
    beta: f64,
    #[serde(default)]
    criterion: Criterion,
    #[serde(default = "yes")]
    branch_and_bound: bool,
    /// Seed of the `random` method.
    #[serde(default)]
    seed: u64,
    /// Anytime mode of `dp`/`dp_s` (milliseconds).
    #[serde(default)]
    deadline_ms: Option<u64>,
}

fn one() -> f64 {
    1.0
}
fn default_beam() -> usize {
    crate::plan::DEFAULT_BEAM
}
fn default_beta() -> f64 {
    crate::plan::DEFAULT_BETA
}
fn yes() -> bool {
    true
}

/// Largest size of a coordinate (m) of the agent's position: the bound of a measurement's
/// position, one definition for every input ([`crate::config::limits`]).
pub use crate::config::MAX_POSITION;
/// Largest size of an entry of an information block: far above what a run accumulates, far
/// below what overflows when moves add to it.
pub const MAX_INFORMATION: f64 = 1e100;
/// Largest problem file read (bytes): far more than the most sensors take.
pub const MAX_FILE_BYTES: u64 = 16 * 1024 * 1024;

fn finite3(v: &[f64; 3], what: &str, most: f64) -> Result<Vector3<f64>, ProblemFileError> {
    if !v.iter().all(|x| x.is_finite()) {
        return Err(err!("{what} must be three finite numbers, got {v:?}"));
    }
    if v.iter().any(|x| x.abs() > most) {
        return Err(err!(
            "{what}: every coordinate must be in [-{most}, {most}] m, got {v:?}"
        ));
    }
    Ok(Vector3::from(*v))
}

/// Validate a parsed problem file and turn it into a planning problem.
pub fn to_problem(f: ProblemFile) -> Result<(PlanProblem, u64), ProblemFileError> {
    let position = agent_position(&f.position)?;
    check_sizes(f.sensors.len(), f.step)?;
    let mut nodes = Vec::with_capacity(f.sensors.len());
    for (j, s) in f.sensors.iter().enumerate() {
        nodes.push(node(
            j,
            s.gamma,
            s.k,
            &s.position,
            s.noise_var,
            &s.information,
        )?);
    }
    let p = &f.planner;
    let moves = MoveSet {
        step_length: p.step_length,
        climb: p.climb,
    };
    let settings = PlannerSettings {
        method: p.method,
        horizon: p.horizon,
        discount: p.discount,
        beam: p.beam,
        beta: p.beta,
        criterion: p.criterion,
        branch_and_bound: p.branch_and_bound,
        deadline: p.deadline_ms.map(std::time::Duration::from_millis),
    };
    // The checks a config's [planner] and [moves] get, every problem at once.
    let problems: Vec<String> = moves
        .problems("planner")
        .into_iter()
        .chain(settings.problems())
        .map(|e| e.to_string())
        .collect();
    if !problems.is_empty() {
        return Err(ProblemFileError(problems.join("; ")));
    }
    if p.method == Method::DpS {
        check_penalty(f.step, p.horizon, p.beta).map_err(|m| err!("planner.beta: {m}"))?;
    }
    let envelope = match &f.envelope {
        None => Envelope::UNBOUNDED,
        Some(e) => envelope(e)?,
    };
    if let Some(why) = envelope.violation(&position) {
        return Err(err!("position is outside the envelope: {why}"));
    }
    let problem = PlanProblem {
        step: f.step,
        position,
        nodes,
        envelope,
        keep_away: Vec::new(),
        moves,
        settings,
    };
    Ok((problem, p.seed))
}

/// A planning problem's count of sensors (1 to [`MAX_SENSORS`]) and its step (at most
/// [`MAX_STEPS`]), checked as a problem file's are.
pub fn check_sizes(sensors: usize, step: usize) -> Result<(), ProblemFileError> {
    if sensors == 0 {
        return Err(err!("sensors must list at least one sensor"));
    }
    if sensors > MAX_SENSORS {
        return Err(err!(
            "sensors must list at most {MAX_SENSORS} sensors (as a config may), got {sensors}"
        ));
    }
    if step > MAX_STEPS {
        return Err(err!("step must be at most {MAX_STEPS}, got {step}"));
    }
    Ok(())
}

/// The agent's position of a planning problem, checked as a problem file's `position` is.
pub fn agent_position(v: &[f64; 3]) -> Result<Vector3<f64>, ProblemFileError> {
    finite3(v, "position", MAX_POSITION)
}

/// Sensor `j` of a planning problem (its estimate, noise variance and 5×5 information, rows of
/// γ, K, s_x, s_y, s_z), checked as a problem file's `sensors[j]` is; the message names it so.
pub fn node(
    j: usize,
    gamma: f64,
    k: f64,
    position: &[f64; 3],
    noise_var: f64,
    information: &[Vec<f64>],
) -> Result<PlanNode, ProblemFileError> {
    let name = format!("sensors[{j}]");
    if !gamma.is_finite() || !k.is_finite() {
        return Err(err!(
            "{name}: gamma and k must be finite, got {} and {}",
            gamma,
            k
        ));
    }
    if !(gamma > 0.0 && gamma <= MAX_GAMMA) {
        return Err(err!(
            "{name}.gamma must be in (0, {MAX_GAMMA}] (as in a config), got {}",
            gamma
        ));
    }
    if k.abs() > MAX_ABS_K {
        return Err(err!(
            "{name}.k must be in [-{MAX_ABS_K}, {MAX_ABS_K}] dB, got {}",
            k
        ));
    }
    let pos = finite3(position, &format!("{name}.position"), MAX_COORDINATE)?;
    if !(noise_var.is_finite() && noise_var > 0.0) {
        return Err(err!(
            "{name}.noise_var must be a positive finite number, got {}",
            noise_var
        ));
    }
    if !(MIN_NOISE_VAR..=MAX_NOISE_VAR).contains(&noise_var) {
        return Err(err!(
            "{name}.noise_var must be in [{MIN_NOISE_VAR}, {MAX_NOISE_VAR}] dB², got {}",
            noise_var
        ));
    }
    Ok(PlanNode {
        params: NodeParams {
            gamma,
            k,
            position: pos,
        },
        noise_var,
        information: information_block(information)
            .map_err(|e| ProblemFileError(format!("{name}.information {}", e.0)))?,
    })
}

/// The envelope of a problem file, each given bound checked.
fn envelope(e: &EnvelopeEntry) -> Result<Envelope, ProblemFileError> {
    let mut out = Envelope::UNBOUNDED;
    for (name, v) in [("floor", e.floor), ("ceiling", e.ceiling)] {
        if v.is_some_and(|v| !v.is_finite()) {
            return Err(err!("envelope.{name} must be a finite number, got {v:?}"));
        }
    }
    out.z = [
        e.floor.unwrap_or(f64::NEG_INFINITY),
        e.ceiling.unwrap_or(f64::INFINITY),
    ];
    if out.z[0] >= out.z[1] {
        return Err(err!(
            "envelope.floor must be below envelope.ceiling, got {} and {}",
            out.z[0],
            out.z[1]
        ));
    }
    for (name, r, slot) in [("x", e.x, &mut out.x), ("y", e.y, &mut out.y)] {
        if let Some(r) = r {
            if !(r[0].is_finite() && r[1].is_finite() && r[0] < r[1]) {
                return Err(err!(
                    "envelope.{name} must be two finite numbers, min < max, got {r:?}"
                ));
            }
            *slot = r;
        }
    }
    Ok(out)
}

/// A 5×5 symmetric positive definite block from nested arrays.
fn information_block(rows: &[Vec<f64>]) -> Result<Block, ProblemFileError> {
    if rows.len() != 5 || rows.iter().any(|r| r.len() != 5) {
        let shape: Vec<usize> = rows.iter().map(Vec::len).collect();
        return Err(err!(
            "must be a 5×5 matrix (rows γ, K, s_x, s_y, s_z), got rows of lengths {shape:?}"
        ));
    }
    let b = Block::from_fn(|i, j| rows[i][j]);
    if b.iter().any(|v| !v.is_finite()) {
        return Err(err!("every entry must be a finite number"));
    }
    if b.iter().any(|v| v.abs() > MAX_INFORMATION) {
        return Err(err!(
            "every entry must be at most {MAX_INFORMATION:e} in size"
        ));
    }
    let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for i in 0..5 {
        for j in i + 1..5 {
            if (b[(i, j)] - b[(j, i)]).abs() > 1e-9 * scale {
                return Err(err!(
                    "must be symmetric, but entry ({i},{j}) = {} and ({j},{i}) = {}",
                    b[(i, j)],
                    b[(j, i)]
                ));
            }
        }
    }
    if !fisher::trace_inverse(&b).is_some_and(f64::is_finite) {
        return Err(err!(
            "must be positive definite (include the prior), but it is singular or indefinite"
        ));
    }
    Ok(b)
}
