//! The wire types.

use iceoryx2::prelude::ZeroCopySend;

/// Most sensors a message can carry (= `fimrh_core::config::MAX_SENSORS`).
pub const MAX_SENSORS: usize = fimrh_core::config::MAX_SENSORS;
/// Most planner workers in a run: the services are sized for them, with room for restarts
/// (= `fimrh_core::config::MAX_WORKERS`).
pub const MAX_WORKERS: usize = fimrh_core::config::MAX_WORKERS;
/// Most agents a message can carry (= `fimrh_core::config::MAX_AGENTS`).
pub const MAX_AGENTS: usize = fimrh_core::config::MAX_AGENTS;
/// Longest plan of one agent a message can carry (= `fimrh_core::plan::MAX_HORIZON`).
pub const MAX_HORIZON: usize = fimrh_core::plan::MAX_HORIZON;
/// Most moves of a search-tree path a message can carry: a whole team plan of a joint search
/// (= `fimrh_core::plan::MAX_DEPTH`).
pub const MAX_DEPTH: usize = fimrh_core::plan::MAX_DEPTH;

/// Nanoseconds on the host's monotonic clock, which every process reads alike: a receiver's
/// `clock_ns() - sent_ns` is a message's latency from the send to its use. 0 if the clock cannot
/// be read.
pub fn clock_ns() -> u64 {
    use nix::time::{clock_gettime, ClockId};
    clock_gettime(ClockId::CLOCK_MONOTONIC).map_or(0, |t| {
        (t.tv_sec() as u64)
            .saturating_mul(1_000_000_000)
            .saturating_add(t.tv_nsec() as u64)
    })
}

/// Seconds since `sent_ns` (a message's latency), if it was stamped.
pub fn latency_s(sent_ns: u64) -> Option<f64> {
    (sent_ns > 0).then(|| clock_ns().saturating_sub(sent_ns) as f64 * 1e-9)
}

/// One agent's measurement of every sensor at one step (world → estimator).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("fimrh::Measurement")]
pub struct Measurement {
    /// Step (0-based).
    pub step: u64,
    /// Agent index.
    pub agent: u32,
    /// Sensors used in `rss` and `noise_var`.
    pub sensors: u32,
    /// Where the measurement was taken.
    pub position: [f64; 3],
    /// Received signal strength of each sensor (dB).
    pub rss: [f64; MAX_SENSORS],
    /// Each sensor's (known) noise variance.
    pub noise_var: [f64; MAX_SENSORS],
    /// When it was sent ([`clock_ns`]; 0 if never, as for a measurement read from the log).
    pub sent_ns: u64,
}

impl Default for Measurement {
    /// All zero (what a [`crate::Sender`] loans ahead of a send).
    fn default() -> Self {
        Self {
            step: 0,
            agent: 0,
            sensors: 0,
            position: [0.0; 3],
            rss: [0.0; MAX_SENSORS],
            noise_var: [0.0; MAX_SENSORS],
            sent_ns: 0,
        }
    }
}

impl Measurement {
    /// True if every used value is finite (and variances positive).
    pub fn is_valid(&self) -> bool {
        let m = self.sensors as usize;
        (1..=MAX_SENSORS).contains(&m)
            && self.position.iter().all(|v| v.is_finite())
            && self.rss[..m].iter().all(|v| v.is_finite())
            && self.noise_var[..m]
                .iter()
                .all(|v| v.is_finite() && *v > 0.0)
    }
}

/// The estimate after one step and the information accumulated at it (estimator → planner).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("fimrh::Estimate")]
pub struct Estimate {
    /// Step (0-based) whose measurements are included.
    pub step: u64,
    /// Sensors used.
    pub sensors: u32,
    /// Agents used.
    pub agents: u32,
    /// Where each agent measured at this step.
    pub positions: [[f64; 3]; MAX_AGENTS],
    /// θ̂ per sensor: [γ, K, s_x, s_y, s_z].
    pub params: [[f64; 5]; MAX_SENSORS],
    /// Known noise variance per sensor.
    pub noise_var: [f64; MAX_SENSORS],
    /// Accumulated information per sensor (row-major 5×5, prior included) at θ̂.
    pub information: [[f64; 25]; MAX_SENSORS],
    /// tr(F⁻¹) at θ̂.
    pub trace: f64,
    /// Seconds the estimator spent on this step.
    pub seconds: f64,
    /// When it was sent ([`clock_ns`]).
    pub sent_ns: u64,
}

impl Default for Estimate {
    /// All zero (what a [`crate::Sender`] loans ahead of a send, for the estimator to fill in
    /// place).
    fn default() -> Self {
        Self {
            step: 0,
            sensors: 0,
            agents: 0,
            positions: [[0.0; 3]; MAX_AGENTS],
            params: [[0.0; 5]; MAX_SENSORS],
            noise_var: [0.0; MAX_SENSORS],
            information: [[0.0; 25]; MAX_SENSORS],
            trace: 0.0,
            seconds: 0.0,
            sent_ns: 0,
        }
    }
}

/// One agent's next move (planner → world).
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("fimrh::Move")]
pub struct Move {
    /// Step after which the move is applied.
    pub step: u64,
    /// Agent index.
    pub agent: u32,
    /// Move index 0..24 (3a + v).
    pub index: u32,
    /// Displacement (m).
    pub u: [f64; 3],
    /// J of the chosen plan.
    pub cost: f64,
    /// When it was sent ([`clock_ns`]).
    pub sent_ns: u64,
}

/// The state every worker needs to search one planning problem (coordinator → workers).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("fimrh::Problem")]
pub struct Problem {
    /// Sequence number, unique within a run; jobs refer to it.
    pub seq: u64,
    /// k: steps taken so far.
    pub step: u64,
    /// The (first) agent being planned for.
    pub agent: u32,
    /// Sensors used.
    pub sensors: u32,
    /// Agents whose moves the search tree holds: 1, or the team of a joint search (agents
    /// `agent ..< agent + agents`, in order).
    pub agents: u32,
    /// Entries used in each row of `keep_away`.
    pub keep_away_len: [u32; MAX_HORIZON],
    /// Where each of those agents is now.
    pub positions: [[f64; 3]; MAX_AGENTS],
    /// Where other agents will be at each planned step (`keep_away[i]`: at the (i+1)-th move),
    /// which the plan keeps `envelope.separation` from.
    pub keep_away: [[[f64; 3]; MAX_AGENTS]; MAX_HORIZON],
    /// θ̂ per sensor.
    pub params: [[f64; 5]; MAX_SENSORS],
    /// Known noise variance per sensor.
    pub noise_var: [f64; MAX_SENSORS],
    /// Information per sensor the plan starts from (row-major 5×5).
    pub information: [[f64; 25]; MAX_SENSORS],
}

/// A plan: up to [`MAX_DEPTH`] move indices and a cost.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("fimrh::WirePlan")]
pub struct WirePlan {
    /// Cost.
    pub cost: f64,
    /// Move indices; the first `len` are used.
    pub moves: [u8; MAX_DEPTH],
    /// Number of moves; 0 for "none".
    pub len: u32,
}

impl WirePlan {
    /// "No plan".
    pub const NONE: WirePlan = WirePlan {
        cost: f64::INFINITY,
        moves: [0; MAX_DEPTH],
        len: 0,
    };
}

/// One subtree to search: the best leaf under `prefix` (coordinator → one worker).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("fimrh::Job")]
pub struct Job {
    /// The problem this job belongs to.
    pub seq: u64,
    /// Job index within the problem.
    pub id: u32,
    /// Prefix length.
    pub prefix_len: u32,
    /// The move prefix.
    pub prefix: [u8; MAX_DEPTH],
    /// Best plan known so far (sharpens branch and bound; `len` 0 if none).
    pub incumbent: WirePlan,
    /// With a deadline (`planner.deadline_ms`): nanoseconds the search may take from when the
    /// worker receives the job (relative, so that no two hosts' clocks are compared); 0: none.
    pub budget_ns: u64,
}

/// A worker's answer to a [`Job`] (worker → coordinator).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("fimrh::JobResult")]
pub struct JobResult {
    /// The problem.
    pub seq: u64,
    /// The job.
    pub id: u32,
    /// Which worker.
    pub worker: u32,
    /// Best leaf of the subtree that beats the job's incumbent (`len` 0 if none).
    pub best: WirePlan,
    /// Leaves evaluated.
    pub leaves: u64,
    /// Leaves skipped by branch and bound.
    pub leaves_skipped: u64,
    /// Subtrees pruned.
    pub subtrees_pruned: u64,
    /// 1 if the whole subtree was searched; 0 if the job's budget ran out first.
    pub finished: u32,
    /// Where unfinished: a lower bound on every leaf of the subtree (the certified gap of the
    /// search is its best cost minus the least of these).
    pub lower_bound: f64,
}
