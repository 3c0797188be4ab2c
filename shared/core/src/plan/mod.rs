//! Receding-horizon planners (docs/architecture.md): the move set, `random`, `greedy`, `prune` (beam
//! search), `dp` (exact search over all 24^T sequences) and `dp_s` (exact, penalised cost).
//!
//! All planners share one [`SearchTree`]: the per-step cache of the scaled gradient outer products
//! h hᵀ (h = g/σ) of every node at every position reachable within the horizon, and a table of
//! the 24 children of each position. The exhaustive search walks the tree depth first, carrying
//! the information sums down the tree and evaluating the 24 leaves under each last-level node with
//! a rank-one update of the parent's inverse. With branch and bound it skips a subtree only when a
//! valid lower bound on its best leaf is above the best leaf found so far, so it stays exact.
//!
//! Ties: the lexicographically smallest move sequence wins. Every leaf's cost is computed by the
//! same arithmetic whatever part of the tree a search covers, so splitting the search into
//! subtrees (threads, worker processes) cannot change the result.

mod envelope;
mod tree;

pub use envelope::Envelope;
pub use tree::SearchTree;

use crate::fisher::{Block, Criterion};
use crate::model::NodeParams;
use nalgebra::Vector3;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::FRAC_1_SQRT_2;

/// Number of moves: 8 horizontal directions × 3 vertical steps.
pub const N_MOVES: usize = 24;
/// Largest horizon any planner accepts.
pub const MAX_HORIZON: usize = 8;
/// The beam width of `prune` where a config or a problem file gives none.
pub const DEFAULT_BEAM: usize = 24;
/// β of `dp_s` where a config or a problem file gives none.
pub const DEFAULT_BETA: f64 = 1.02;
/// Deepest search tree: the moves of a whole team plan (agents × horizon) in a joint search.
pub const MAX_DEPTH: usize = 16;
/// The version of the search's arithmetic: the tree, its bounds, the leaf kernel and the
/// tie-break. Two builds with the same version find the same plan, bit for bit, for the same
/// problem; a change that could alter any cost or the order of a tie must raise it. The planner
/// pool across hosts refuses a remote worker whose version differs from the coordinator's.
pub const KERNEL_VERSION: u32 = 1;

/// The 24 moves: direction a·45° (a = 0..7, counter-clockwise from +x) of length `step_length`,
/// combined with a vertical step −climb, 0, +climb. Move index = 3a + v.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MoveSet {
    /// Horizontal length r of every move (m).
    pub step_length: f64,
    /// Vertical step h (m).
    pub climb: f64,
}

impl MoveSet {
    /// Integer lattice coordinates (axis x, axis y, diagonal x, diagonal y, vertical) of a move:
    /// the displacement is r·(n + m/√2, …) horizontally and h·v vertically.
    pub fn lattice(m: usize) -> [i8; 5] {
        let (a, v) = (m / 3, m % 3);
        let vz = v as i8 - 1;
        match a {
            0 => [1, 0, 0, 0, vz],
            1 => [0, 0, 1, 1, vz],
            2 => [0, 1, 0, 0, vz],
            3 => [0, 0, -1, 1, vz],
            4 => [-1, 0, 0, 0, vz],
            5 => [0, 0, -1, -1, vz],
            6 => [0, -1, 0, 0, vz],
            _ => [0, 0, 1, -1, vz],
        }
    }

    /// Displacement of a lattice point relative to the start.
    pub fn displacement(&self, key: &[i8; 5]) -> Vector3<f64> {
        let r = self.step_length;
        let rd = r * FRAC_1_SQRT_2;
        Vector3::new(
            r * f64::from(key[0]) + rd * f64::from(key[2]),
            r * f64::from(key[1]) + rd * f64::from(key[3]),
            self.climb * f64::from(key[4]),
        )
    }

    /// Displacement u of move `m`.
    pub fn delta(&self, m: usize) -> Vector3<f64> {
        self.displacement(&Self::lattice(m))
    }
}

/// Planner methods; the names are part of the interface.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// A uniformly random move.
    Random,
    /// The best single move (T = 1).
    Greedy,
    /// Beam search keeping `beam` partial plans per stage.
    Prune,
    /// Exact minimum over all 24^T sequences.
    Dp,
    /// Exact minimum of the penalised cost J'.
    DpS,
}

impl Method {
    /// All methods, in the order reports list them.
    pub const ALL: [Method; 5] = [
        Method::Random,
        Method::Greedy,
        Method::Prune,
        Method::Dp,
        Method::DpS,
    ];

    /// Name as written in configs and files.
    pub fn name(self) -> &'static str {
        match self {
            Method::Random => "random",
            Method::Greedy => "greedy",
            Method::Prune => "prune",
            Method::Dp => "dp",
            Method::DpS => "dp_s",
        }
    }

    /// Parse a config name.
    pub fn from_name(s: &str) -> Option<Method> {
        Method::ALL.into_iter().find(|m| m.name() == s)
    }

    /// Whether this method's flights depend on the config key `key` (dotted, as a `[sweep]`
    /// writes it). Every key but the planner's own is used by all; of `planner.*`, `random`
    /// draws its moves from its own stream and uses none, `greedy` looks one move ahead (no
    /// horizon, beam, β or branch and bound), `prune` has no β, deadline or branch and bound,
    /// and `dp` and `dp_s` have no beam (and `dp` no β). A sweep does not repeat a method's
    /// runs over values of a key it does not use.
    pub fn uses(self, key: &str) -> bool {
        let Some(planner_key) = key.strip_prefix("planner.") else {
            return true;
        };
        let unused: &[&str] = match self {
            Method::Random => &[
                "horizon",
                "beam",
                "beta",
                "discount",
                "criterion",
                "branch_and_bound",
                "truncate_at_end",
                "deadline_ms",
                "plan_at",
                "belief",
                "belief_samples",
            ],
            Method::Greedy => &[
                "horizon",
                "beam",
                "beta",
                "branch_and_bound",
                "truncate_at_end",
                "deadline_ms",
            ],
            Method::Prune => &["beta", "branch_and_bound", "deadline_ms"],
            Method::Dp => &["beam", "beta"],
            Method::DpS => &["beam"],
        };
        !unused.contains(&planner_key)
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Planner settings shared by all methods.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlannerSettings {
    /// Which planner.
    pub method: Method,
    /// Horizon T (ignored by `greedy` and `random`, which plan one move).
    pub horizon: usize,
    /// Discount λ ∈ (0, 1]: the i-th planned measurement is weighted λ^i.
    pub discount: f64,
    /// Beam width of `prune`.
    pub beam: usize,
    /// β > 1 of the penalised cost (`dp_s`).
    pub beta: f64,
    /// Cost criterion for `greedy`, `prune` and `dp` (`dp_s` always uses the penalised A cost).
    pub criterion: Criterion,
    /// Skip subtrees whose lower bound is above the best leaf (exact).
    pub branch_and_bound: bool,
    /// Anytime mode for `dp` and `dp_s`: stop the search after this long and return the best
    /// plan found so far with its certified gap. Results then depend on timing.
    pub deadline: Option<std::time::Duration>,
}

/// One node as the planner sees it: the current estimate and its accumulated information.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanNode {
    /// Estimated parameters θ̂_j.
    pub params: NodeParams,
    /// Known noise variance σ_j².
    pub noise_var: f64,
    /// Accumulated information F_j (prior included).
    pub information: Block,
}

/// One receding-horizon planning problem.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanProblem {
    /// k: measurement steps taken so far (sets the penalty weight β^(k+T)).
    pub step: usize,
    /// Current position x_k.
    pub position: Vector3<f64>,
    /// The nodes, estimate and information.
    pub nodes: Vec<PlanNode>,
    /// The move set.
    pub moves: MoveSet,
    /// Planner settings.
    pub settings: PlannerSettings,
    /// Where the agent may fly: plans leave it at no step.
    pub envelope: Envelope,
    /// Where other agents will be at each planned step (`keep_away[i]`: at the (i+1)-th move),
    /// which the plan keeps `envelope.separation` from; empty when no other plan is known.
    pub keep_away: Vec<Vec<Vector3<f64>>>,
}

/// Errors of the planners.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum PlanError {
    /// The horizon is 0 or above [`MAX_HORIZON`].
    #[error("planner.horizon must be in 1..={MAX_HORIZON}, got {0}")]
    Horizon(usize),
    /// There is nothing to plan for.
    #[error("a planning problem needs at least one sensor")]
    NoNodes,
    /// The discount is outside (0, 1].
    #[error("planner.discount must be in (0, 1], got {0}")]
    Discount(f64),
    /// The beam is zero.
    #[error("planner.beam must be at least 1, got {0}")]
    Beam(usize),
    /// A prefix names a move outside 0..24 or is longer than the horizon.
    #[error("invalid move prefix {0:?} for horizon {1}")]
    Prefix(Vec<u8>, usize),
    /// No sequence of moves stays inside the flight envelope.
    #[error("no feasible plan: {0}")]
    Infeasible(String),
    /// A joint search over more moves than a search tree holds.
    #[error(
        "a joint search of {agents} agents × horizon {horizon} is deeper than {MAX_DEPTH} moves"
    )]
    TooDeep {
        /// Agents.
        agents: usize,
        /// Horizon.
        horizon: usize,
    },
}

/// What a search did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct SearchStats {
    /// Leaves whose cost was evaluated.
    pub leaves: u64,
    /// Leaves skipped inside pruned subtrees.
    pub leaves_skipped: u64,
    /// Subtrees skipped by branch and bound.
    pub subtrees_pruned: u64,
}

impl SearchStats {
    /// Add another search's counts.
    pub fn merge(&mut self, o: &SearchStats) {
        self.leaves += o.leaves;
        self.leaves_skipped += o.leaves_skipped;
        self.subtrees_pruned += o.subtrees_pruned;
    }
}

/// A full plan with its cost; ordered by (cost, moves) for the tie-break.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Best {
    /// Cost of the plan.
    pub cost: f64,
    /// The move indices; the first `len` are used.
    pub moves: [u8; MAX_DEPTH],
    /// Number of moves.
    pub len: usize,
}

impl Best {
    /// The plan's moves.
    pub fn moves(&self) -> &[u8] {
        &self.moves[..self.len]
    }

    /// True if `self` beats `other` under the tie-break rule: lower cost, then the
    /// lexicographically smaller sequence.
    pub fn beats(&self, other: &Best) -> bool {
        self.cost < other.cost || (self.cost == other.cost && self.moves() < other.moves())
    }
}

/// Keep the better of an optional incumbent and a candidate.
pub fn better(a: Option<Best>, b: Option<Best>) -> Option<Best> {
    match (a, b) {
        (Some(x), Some(y)) => Some(if y.beats(&x) { y } else { x }),
        (x, None) => x,
        (None, y) => y,
    }
}

/// The chosen plan of one planning step.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The planned move indices (T of them; one for `greedy` and `random`).
    pub moves: Vec<usize>,
    /// J of the plan under the planner's cost.
    pub cost: f64,
    /// Search counts.
    pub stats: SearchStats,
    /// For an exact search stopped by its deadline: cost of the plan minus the lowest lower
    /// bound among the subtrees it did not finish (≥ 0; the optimum is at most this much
    /// better). `None` when the search finished.
    pub gap: Option<f64>,
}

/// Plan one step with the problem's method. `rng` is used by `random` only.
pub fn plan<R: Rng + ?Sized>(problem: &PlanProblem, rng: &mut R) -> Result<Plan, PlanError> {
    let s = &problem.settings;
    match s.method {
        Method::Random => {
            let tree = SearchTree::new(problem, 1)?;
            // Uniform over the feasible moves (all 24 inside an envelope that bounds nothing).
            let feasible: Vec<u8> = (0..N_MOVES as u8)
                .filter(|&m| tree.first_move_allowed(m))
                .collect();
            if feasible.is_empty() {
                return Err(no_feasible_move(problem));
            }
            let m = feasible[rng.random_range(0..feasible.len())];
            let cost = tree.plan_cost(&[m])?;
            Ok(Plan {
                moves: vec![m as usize],
                cost,
                stats: SearchStats {
                    leaves: 1,
                    ..Default::default()
                },
                gap: None,
            })
        }
        Method::Greedy => exhaustive(&SearchTree::new(problem, 1)?, None),
        Method::Dp | Method::DpS => {
            let tree = SearchTree::new(problem, s.horizon)?;
            let incumbent = exact_incumbent(&tree, s)?;
            // A deadline too far to be a time on this clock is no deadline.
            let deadline = s
                .deadline
                .filter(|d| std::time::Instant::now().checked_add(*d).is_some());
            let mut plan = match deadline {
                None => exhaustive(&tree, incumbent.map(|b| b.0))?,
                Some(d) => {
                    // With a deadline there must be a plan even if the search barely starts.
                    let start = match incumbent {
                        Some(i) => Some(i.0),
                        None => Some(tree.beam_search(N_MOVES)?.0),
                    };
                    exhaustive_until(&tree, start, std::time::Instant::now() + d)?
                }
            };
            if let Some((_, st)) = incumbent {
                plan.stats.merge(&st);
            }
            Ok(plan)
        }
        Method::Prune => {
            let tree = SearchTree::new(problem, s.horizon)?;
            let (b, stats) = tree.beam_search(s.beam)?;
            Ok(Plan {
                moves: b.moves().iter().map(|&m| m as usize).collect(),
                cost: b.cost,
                stats,
                gap: None,
            })
        }
    }
}

/// The error of a problem whose agent has no feasible move.
fn no_feasible_move(problem: &PlanProblem) -> PlanError {
    PlanError::Infeasible(format!(
        "every move from {:?} leaves the flight envelope or comes within {} m of another agent",
        [problem.position.x, problem.position.y, problem.position.z],
        problem.envelope.separation
    ))
}

/// The incumbent the exact search starts from: with branch and bound and T > 2, the best plan of
/// a beam search of 24 (cheap, and good enough to make the bound bite); otherwise none.
pub fn exact_incumbent(
    tree: &SearchTree,
    settings: &PlannerSettings,
) -> Result<Option<(Best, SearchStats)>, PlanError> {
    if settings.branch_and_bound && tree.horizon() > 2 {
        tree.beam_search(N_MOVES).map(Some)
    } else {
        Ok(None)
    }
}

/// The move prefixes that split an exhaustive search of horizon `horizon` into subtrees for a
/// pool: depth 1 (24 subtrees) up to T = 5, depth 2 (576) beyond; empty below T = 2, where the
/// whole search is too small to hand out. With branch and bound a T = 5 search is so short that
/// 576 jobs spend about as much time in messages as in search, so it is dealt as 24 (see
/// docs/performance.md, "Planner pool").
pub fn split_prefixes(horizon: usize) -> Vec<Vec<u8>> {
    let n = N_MOVES as u8;
    match horizon {
        0 | 1 => Vec::new(),
        2..=5 => (0..n).map(|a| vec![a]).collect(),
        _ => (0..n)
            .flat_map(|a| (0..n).map(move |b| vec![a, b]))
            .collect(),
    }
}

/// Exhaustive search over the whole tree, split over the 24 first moves (in parallel on the
/// current rayon pool); the result does not depend on the split.
pub fn exhaustive(tree: &SearchTree, incumbent: Option<Best>) -> Result<Plan, PlanError> {
    search_parts(tree, incumbent, None)
}

/// [`exhaustive`] stopped at `deadline`: the best plan found by then, and the certified gap to
/// the lowest lower bound among the first-move subtrees left unfinished.
pub fn exhaustive_until(
    tree: &SearchTree,
    incumbent: Option<Best>,
    deadline: std::time::Instant,
) -> Result<Plan, PlanError> {
    search_parts(tree, incumbent, Some(deadline))
}

fn search_parts(
    tree: &SearchTree,
    incumbent: Option<Best>,
    deadline: Option<std::time::Instant>,
) -> Result<Plan, PlanError> {
    use rayon::prelude::*;
    let prefixes: Vec<Vec<u8>> = if tree.horizon() >= 3 {
        (0..N_MOVES as u8).map(|m| vec![m]).collect()
    } else {
        vec![Vec::new()]
    };
    let parts: Vec<Result<tree::Outcome, PlanError>> = prefixes
        .par_iter()
        .map(|p| tree.search_until(p, incumbent, deadline))
        .collect();
    let mut best = incumbent;
    let mut stats = SearchStats::default();
    let mut lowest_open = f64::INFINITY;
    let mut unfinished = false;
    for (p, part) in prefixes.iter().zip(parts) {
        let o = part?;
        best = better(best, o.best);
        stats.merge(&o.stats);
        if !o.finished {
            unfinished = true;
            lowest_open = lowest_open.min(tree.lower_bound(p)?);
        }
    }
    // With an incumbent `best` is at least it; without one, no leaf is feasible.
    let b = best.ok_or_else(|| {
        PlanError::Infeasible("every sequence of moves leaves the flight envelope".into())
    })?;
    Ok(Plan {
        moves: b.moves().iter().map(|&m| m as usize).collect(),
        cost: b.cost,
        stats,
        gap: unfinished.then(|| (b.cost - lowest_open).max(0.0)),
    })
}

#[cfg(test)]
mod feasibility_tests;
#[cfg(test)]
pub(crate) mod tests;
