//! Receding-horizon planners (design.md §1): the move set, `random`, `greedy`, `prune` (beam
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

use crate::fisher::{Block, Criterion};
use crate::model::{NodeParams, PARAMS};
use crate::packed::{self, Packed, DIAG};
use nalgebra::Vector3;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::f64::consts::FRAC_1_SQRT_2;

/// Number of moves: 8 horizontal directions × 3 vertical steps.
pub const N_MOVES: usize = 24;
/// Largest horizon any planner accepts.
pub const MAX_HORIZON: usize = 8;
/// Relative margin by which a lower bound must exceed the best cost before a subtree is skipped;
/// it covers the rounding differences between the bound and the leaf arithmetic.
const PRUNE_MARGIN: f64 = 1e-10;
/// A rank-one leaf update tr(A⁻¹) − w vᵀv/(1 + w uᵀ…) that keeps less than this fraction of the
/// parent's trace has lost too many digits to cancellation and is recomputed directly.
const CANCELLATION: f64 = 1e-6;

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
    pub moves: [u8; MAX_HORIZON],
    /// Number of moves.
    pub len: usize,
}

impl Best {
    /// The plan's moves.
    pub fn moves(&self) -> &[u8] {
        &self.moves[..self.len]
    }

    /// True if `self` beats `other` under design.md's rule: lower cost, then the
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
}

/// How a leaf is scored.
#[derive(Debug, Clone, Copy, PartialEq)]
enum LeafCost {
    Trace,
    Penalised(f64),
    LogDet,
    MaxEig,
}

/// The per-step search tree: gradient cache, child table, weights and base information.
#[derive(Debug, Clone)]
pub struct SearchTree {
    horizon: usize,
    nodes: usize,
    weights: [f64; MAX_HORIZON + 1],
    remaining: [f64; MAX_HORIZON + 1],
    leaf_cost: LeafCost,
    base: Vec<Packed>,
    /// h hᵀ per (position, node), packed.
    outer: Vec<Packed>,
    /// Children per position (24 each); `u32::MAX` for positions at the last level only.
    children: Vec<u32>,
    /// Per node, a matrix C_j ⪰ h hᵀ for every cached h of the node, so the remaining
    /// measurements add at most W · C_j to the node's information (see [`dominating_matrix`]).
    bound_matrix: Vec<Packed>,
    branch_and_bound: bool,
}

/// Reusable per-search scratch: information sums per depth and the current path.
struct Scratch {
    sums: Vec<Packed>,
    path: [u8; MAX_HORIZON],
    pos: [u32; MAX_HORIZON + 1],
    inv: Vec<Packed>,
    inv2: Vec<Packed>,
    trace: Vec<f64>,
    logdet: Vec<f64>,
    regular: Vec<bool>,
}

impl SearchTree {
    /// Build the tree for a problem with horizon `horizon` (greedy uses 1).
    pub fn new(problem: &PlanProblem, horizon: usize) -> Result<Self, PlanError> {
        let s = &problem.settings;
        if horizon == 0 || horizon > MAX_HORIZON {
            return Err(PlanError::Horizon(horizon));
        }
        if problem.nodes.is_empty() {
            return Err(PlanError::NoNodes);
        }
        if !(s.discount > 0.0 && s.discount <= 1.0) {
            return Err(PlanError::Discount(s.discount));
        }
        let mut weights = [0.0; MAX_HORIZON + 1];
        let mut w = 1.0;
        for wd in weights.iter_mut().take(horizon + 1).skip(1) {
            w *= s.discount;
            *wd = w;
        }
        let mut remaining = [0.0; MAX_HORIZON + 1];
        for d in (0..horizon).rev() {
            remaining[d] = remaining[d + 1] + weights[d + 1];
        }
        let leaf_cost = match (s.method, s.criterion) {
            (Method::DpS, _) => LeafCost::Penalised(s.beta.powi((problem.step + horizon) as i32)),
            (_, Criterion::AOptimal) => LeafCost::Trace,
            (_, Criterion::DOptimal) => LeafCost::LogDet,
            (_, Criterion::EOptimal) => LeafCost::MaxEig,
        };

        // Enumerate the lattice breadth first, level by level.
        let mut index: HashMap<[i8; 5], u32> = HashMap::new();
        let mut keys: Vec<[i8; 5]> = vec![[0; 5]];
        index.insert([0; 5], 0);
        let mut children: Vec<u32> = vec![u32::MAX; N_MOVES];
        let mut frontier: Vec<u32> = vec![0];
        let mut expanded: Vec<bool> = vec![false];
        let deltas: Vec<[i8; 5]> = (0..N_MOVES).map(MoveSet::lattice).collect();
        for _level in 0..horizon {
            let mut next = Vec::new();
            let mut in_next: Vec<bool> = vec![false; keys.len()];
            for &p in &frontier {
                let pi = p as usize;
                if !expanded[pi] {
                    expanded[pi] = true;
                    let key = keys[pi];
                    for (m, d) in deltas.iter().enumerate() {
                        let mut k = key;
                        for (kc, dc) in k.iter_mut().zip(d) {
                            *kc += dc;
                        }
                        let c = *index.entry(k).or_insert_with(|| {
                            keys.push(k);
                            children.extend_from_slice(&[u32::MAX; N_MOVES]);
                            expanded.push(false);
                            (keys.len() - 1) as u32
                        });
                        children[pi * N_MOVES + m] = c;
                    }
                }
                for m in 0..N_MOVES {
                    let c = children[pi * N_MOVES + m] as usize;
                    if in_next.len() < keys.len() {
                        in_next.resize(keys.len(), false);
                    }
                    if !in_next[c] {
                        in_next[c] = true;
                        next.push(c as u32);
                    }
                }
            }
            frontier = next;
        }

        let m = problem.nodes.len();
        let mut outer = Vec::with_capacity(keys.len() * m);
        let mut node_h: Vec<Vec<[f64; PARAMS]>> = vec![Vec::with_capacity(keys.len()); m];
        for key in &keys {
            let x = problem.position + problem.moves.displacement(key);
            for (j, node) in problem.nodes.iter().enumerate() {
                let g = node.params.gradient(&x);
                let sd = node.noise_var.sqrt();
                let h = [g[0] / sd, g[1] / sd, g[2] / sd, g[3] / sd, g[4] / sd];
                node_h[j].push(h);
                outer.push(packed::outer(&h));
            }
        }
        let base: Vec<Packed> = problem
            .nodes
            .iter()
            .map(|n| {
                let mut rows = [[0.0; PARAMS]; PARAMS];
                for (a, row) in rows.iter_mut().enumerate() {
                    for (b, v) in row.iter_mut().enumerate() {
                        *v = 0.5 * (n.information[(a, b)] + n.information[(b, a)]);
                    }
                }
                packed::pack(&rows)
            })
            .collect();
        let bound_matrix = node_h
            .iter()
            .zip(&base)
            .map(|(hs, b)| dominating_matrix(hs, b))
            .collect();
        Ok(Self {
            horizon,
            nodes: m,
            weights,
            remaining,
            leaf_cost,
            base,
            outer,
            children,
            bound_matrix,
            branch_and_bound: s.branch_and_bound,
        })
    }

    /// The horizon T.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Number of distinct positions cached.
    pub fn positions(&self) -> usize {
        self.children.len() / N_MOVES
    }

    /// Number of leaves of the subtree under a prefix of `len` moves.
    pub fn leaves_under(&self, len: usize) -> u64 {
        (N_MOVES as u64).pow((self.horizon - len.min(self.horizon)) as u32)
    }

    fn scratch(&self) -> Scratch {
        let m = self.nodes;
        Scratch {
            sums: vec![[0.0; 16]; (self.horizon + 1) * m],
            path: [0; MAX_HORIZON],
            pos: [0; MAX_HORIZON + 1],
            inv: vec![[0.0; 16]; m],
            inv2: vec![[0.0; 16]; m],
            trace: vec![0.0; m],
            logdet: vec![0.0; m],
            regular: vec![false; m],
        }
    }

    fn check_prefix(&self, prefix: &[u8]) -> Result<(), PlanError> {
        if prefix.len() > self.horizon || prefix.iter().any(|&m| m as usize >= N_MOVES) {
            return Err(PlanError::Prefix(prefix.to_vec(), self.horizon));
        }
        Ok(())
    }

    /// Apply move `m` at depth `d` (0-based: the d-th move), filling depth d + 1.
    #[inline]
    fn descend(&self, sc: &mut Scratch, d: usize, m: u8) {
        let nodes = self.nodes;
        let child = self.children[sc.pos[d] as usize * N_MOVES + m as usize];
        sc.pos[d + 1] = child;
        sc.path[d] = m;
        let w = self.weights[d + 1];
        let (lo, hi) = sc.sums.split_at_mut((d + 1) * nodes);
        let src = &lo[d * nodes..];
        let dst = &mut hi[..nodes];
        let o = &self.outer[child as usize * nodes..(child as usize + 1) * nodes];
        for j in 0..nodes {
            dst[j] = src[j];
            packed::add_scaled(&mut dst[j], &o[j], w);
        }
    }

    /// Lower bound on every leaf below depth `d` of the current path: the cost of
    /// S_d + W_d · C_j, W_d the remaining weights and C_j ⪰ h hᵀ the node's dominating matrix.
    /// Valid because the costs are decreasing in the Loewner order.
    fn bound_at(&self, sc: &Scratch, d: usize) -> f64 {
        let nodes = self.nodes;
        let s = &sc.sums[d * nodes..(d + 1) * nodes];
        let wr = self.remaining[d];
        match self.leaf_cost {
            LeafCost::Trace | LeafCost::Penalised(_) => {
                let mut t = 0.0;
                for j in 0..nodes {
                    match packed::trace_inverse(&with_added(&s[j], &self.bound_matrix[j], wr), 0.0)
                    {
                        Some(v) => t += v,
                        None => return f64::INFINITY,
                    }
                }
                t
            }
            LeafCost::LogDet => {
                let mut t = 0.0;
                for j in 0..nodes {
                    match packed::log_det(&with_added(&s[j], &self.bound_matrix[j], wr), 0.0) {
                        Some(v) => t -= v,
                        None => return f64::INFINITY,
                    }
                }
                t
            }
            LeafCost::MaxEig => f64::NEG_INFINITY,
        }
    }

    /// The exact cost of the information `s` (one packed block per node).
    fn direct_cost(&self, s: &[Packed]) -> f64 {
        match self.leaf_cost {
            LeafCost::Trace => trace_sum(s),
            LeafCost::Penalised(c) => trace_sum(s) + c * diag_variance(s, None, 0.0),
            LeafCost::LogDet => {
                let mut t = 0.0;
                for b in s {
                    match packed::log_det(b, 0.0) {
                        Some(v) => t -= v,
                        None => return f64::INFINITY,
                    }
                }
                t
            }
            LeafCost::MaxEig => {
                let mut worst: f64 = 0.0;
                for b in s {
                    let l = min_eig(b);
                    if l <= 0.0 || !l.is_finite() {
                        return f64::INFINITY;
                    }
                    worst = worst.max(1.0 / l);
                }
                worst
            }
        }
    }

    /// Evaluate the children `moves` of the node at depth T − 1 of the current path as leaves,
    /// folding them into `best`.
    fn leaves(&self, sc: &mut Scratch, moves: std::ops::Range<usize>, best: &mut Option<Best>) {
        let nodes = self.nodes;
        let d = self.horizon - 1;
        let w = self.weights[self.horizon];
        let base = d * nodes;
        // Per-parent preparation: inverse, its square and trace for the rank-one update.
        for j in 0..nodes {
            let s = &sc.sums[base + j];
            sc.regular[j] = false;
            if matches!(self.leaf_cost, LeafCost::MaxEig) {
                continue;
            }
            if let Some(l) = packed::cholesky(s, 0.0) {
                let x = packed::invert_lower(&l);
                let mut b = [0.0; 16];
                for (k, &(a, c)) in packed::UNPACK.iter().enumerate() {
                    let mut v = 0.0;
                    for row in x.iter().skip(a.max(c)) {
                        v += row[a] * row[c];
                    }
                    b[k] = v;
                }
                sc.trace[j] = DIAG.iter().map(|&k| b[k]).sum();
                sc.logdet[j] = 2.0 * (0..PARAMS).map(|i| l[i][i].ln()).sum::<f64>();
                sc.inv2[j] = packed::doubled(&packed::square(&b));
                sc.inv[j] = packed::doubled(&b);
                sc.regular[j] = true;
            }
        }
        let parent = sc.pos[d] as usize;
        let mut leaf_sums = [[0.0; 16]; 1];
        for m in moves {
            let child = self.children[parent * N_MOVES + m] as usize;
            let o = &self.outer[child * nodes..(child + 1) * nodes];
            let cost = match self.leaf_cost {
                LeafCost::Trace | LeafCost::Penalised(_) => {
                    let mut t = 0.0;
                    for j in 0..nodes {
                        let rank_one = if sc.regular[j] {
                            let u = packed::dot(&sc.inv[j], &o[j]);
                            let v = packed::dot(&sc.inv2[j], &o[j]);
                            sc.trace[j] - w * v / (1.0 + w * u)
                        } else {
                            f64::NAN
                        };
                        // The update cancels when the parent is nearly singular and this leaf
                        // is what makes it regular; then recompute the leaf directly.
                        t += if rank_one > CANCELLATION * sc.trace[j] {
                            rank_one
                        } else {
                            leaf_sums[0] = sc.sums[base + j];
                            packed::add_scaled(&mut leaf_sums[0], &o[j], w);
                            packed::trace_inverse(&leaf_sums[0], 0.0).unwrap_or(f64::INFINITY)
                        };
                    }
                    if let LeafCost::Penalised(c) = self.leaf_cost {
                        t += c * diag_variance(&sc.sums[base..base + nodes], Some(o), w);
                    }
                    t
                }
                LeafCost::LogDet => {
                    let mut t = 0.0;
                    for j in 0..nodes {
                        t -= if sc.regular[j] {
                            let u = packed::dot(&sc.inv[j], &o[j]);
                            sc.logdet[j] + (w * u).ln_1p()
                        } else {
                            leaf_sums[0] = sc.sums[base + j];
                            packed::add_scaled(&mut leaf_sums[0], &o[j], w);
                            packed::log_det(&leaf_sums[0], 0.0).unwrap_or(f64::NEG_INFINITY)
                        };
                    }
                    t
                }
                LeafCost::MaxEig => {
                    let mut worst: f64 = 0.0;
                    for j in 0..nodes {
                        leaf_sums[0] = sc.sums[base + j];
                        packed::add_scaled(&mut leaf_sums[0], &o[j], w);
                        let l = min_eig(&leaf_sums[0]);
                        worst = if l > 0.0 && l.is_finite() {
                            worst.max(1.0 / l)
                        } else {
                            f64::INFINITY
                        };
                    }
                    worst
                }
            };
            sc.path[d] = m as u8;
            let cand = Best {
                cost,
                moves: sc.path,
                len: self.horizon,
            };
            if best.is_none_or(|b| cand.beats(&b)) {
                *best = Some(cand);
            }
        }
    }

    fn prune_here(&self, sc: &Scratch, d: usize, best: &Option<Best>) -> bool {
        if !self.branch_and_bound {
            return false;
        }
        let Some(b) = best else { return false };
        if !b.cost.is_finite() {
            return false;
        }
        let lb = self.bound_at(sc, d);
        lb > b.cost + PRUNE_MARGIN * b.cost.abs()
    }

    fn visit(&self, sc: &mut Scratch, d: usize, best: &mut Option<Best>, stats: &mut SearchStats) {
        if d + 1 == self.horizon {
            self.leaves(sc, 0..N_MOVES, best);
            stats.leaves += N_MOVES as u64;
            return;
        }
        for m in 0..N_MOVES as u8 {
            self.descend(sc, d, m);
            if self.prune_here(sc, d + 1, best) {
                stats.subtrees_pruned += 1;
                stats.leaves_skipped += self.leaves_under(d + 1);
                continue;
            }
            self.visit(sc, d + 1, best, stats);
        }
    }

    /// The best leaf of the subtree under `prefix`, or `None` if branch and bound showed that no
    /// leaf there beats `incumbent`. The incumbent only sharpens pruning; it is not returned.
    pub fn best_in_subtree(
        &self,
        prefix: &[u8],
        incumbent: Option<Best>,
    ) -> Result<(Option<Best>, SearchStats), PlanError> {
        self.check_prefix(prefix)?;
        let mut sc = self.scratch();
        let nodes = self.nodes;
        sc.sums[..nodes].copy_from_slice(&self.base);
        let mut stats = SearchStats::default();
        let mut best = incumbent;
        let full = prefix.len() == self.horizon;
        let walk = if full { prefix.len() - 1 } else { prefix.len() };
        for (d, &m) in prefix[..walk].iter().enumerate() {
            self.descend(&mut sc, d, m);
        }
        if full {
            let m = prefix[walk] as usize;
            self.leaves(&mut sc, m..m + 1, &mut best);
            stats.leaves += 1;
        } else if walk > 0 && self.prune_here(&sc, walk, &best) {
            stats.subtrees_pruned += 1;
            stats.leaves_skipped += self.leaves_under(walk);
        } else {
            self.visit(&mut sc, walk, &mut best, &mut stats);
        }
        // Report only a leaf found here (one that beat the incumbent).
        let found = match (best, incumbent) {
            (Some(b), Some(i)) if b == i => None,
            (b, _) => b,
        };
        Ok((found, stats))
    }

    /// Lower bound on every leaf under `prefix` (the bound branch and bound uses; −∞ where the
    /// criterion has none).
    pub fn lower_bound(&self, prefix: &[u8]) -> Result<f64, PlanError> {
        self.check_prefix(prefix)?;
        let mut sc = self.scratch();
        sc.sums[..self.nodes].copy_from_slice(&self.base);
        for (d, &m) in prefix.iter().enumerate() {
            if d + 1 == self.horizon {
                break;
            }
            self.descend(&mut sc, d, m);
        }
        let d = prefix.len().min(self.horizon - 1);
        Ok(self.bound_at(&sc, d))
    }

    /// Cost of a full plan evaluated exactly as the search evaluates its leaf.
    pub fn plan_cost(&self, moves: &[u8]) -> Result<f64, PlanError> {
        if moves.len() != self.horizon {
            return Err(PlanError::Prefix(moves.to_vec(), self.horizon));
        }
        let mut t = self.clone();
        t.branch_and_bound = false;
        let (b, _) = t.best_in_subtree(moves, None)?;
        Ok(b.map_or(f64::INFINITY, |b| b.cost))
    }

    /// Beam search: at each stage expand every kept partial plan by all 24 moves, score each by
    /// the cost of the partial plan, keep the `beam` best; the last stage scores full plans exactly
    /// as the exhaustive search does, so a beam of 24^(T−1) reproduces `dp` bit for bit.
    pub fn beam_search(&self, beam: usize) -> Result<(Best, SearchStats), PlanError> {
        if beam == 0 {
            return Err(PlanError::Beam(beam));
        }
        let nodes = self.nodes;
        let t = self.horizon;
        let mut stats = SearchStats::default();
        // A kept partial plan: its moves and its information sums.
        let mut kept: Vec<(f64, Vec<u8>, Vec<Packed>)> = vec![(0.0, Vec::new(), self.base.clone())];
        let mut sc = self.scratch();
        for stage in 0..t - 1 {
            let mut cands: Vec<(f64, Vec<u8>, Vec<Packed>)> =
                Vec::with_capacity(kept.len() * N_MOVES);
            for (_, moves, sums) in &kept {
                sc.sums[stage * nodes..(stage + 1) * nodes].copy_from_slice(sums);
                sc.pos[0] = 0;
                // Recover the position of the partial plan.
                for (d, &m) in moves.iter().enumerate() {
                    sc.pos[d + 1] = self.children[sc.pos[d] as usize * N_MOVES + m as usize];
                }
                for m in 0..N_MOVES as u8 {
                    self.descend(&mut sc, stage, m);
                    let s = &sc.sums[(stage + 1) * nodes..(stage + 2) * nodes];
                    let mut mv = moves.clone();
                    mv.push(m);
                    cands.push((self.direct_cost(s), mv, s.to_vec()));
                }
            }
            stats.leaves += cands.len() as u64;
            cands.sort_by(|a, b| a.0.total_cmp(&b.0).then_with(|| a.1.cmp(&b.1)));
            cands.truncate(beam);
            kept = cands;
        }
        let mut best: Option<Best> = None;
        for (_, moves, sums) in &kept {
            sc.sums[(t - 1) * nodes..t * nodes].copy_from_slice(sums);
            sc.pos[0] = 0;
            for (d, &m) in moves.iter().enumerate() {
                sc.pos[d + 1] = self.children[sc.pos[d] as usize * N_MOVES + m as usize];
                sc.path[d] = m;
            }
            self.leaves(&mut sc, 0..N_MOVES, &mut best);
            stats.leaves += N_MOVES as u64;
        }
        // `kept` is never empty: the first stage has 24 candidates and beam ≥ 1.
        best.map(|b| (b, stats)).ok_or(PlanError::Beam(beam))
    }
}

/// `s + w · c`.
fn with_added(s: &Packed, c: &Packed, w: f64) -> Packed {
    let mut o = *s;
    packed::add_scaled(&mut o, c, w);
    o
}

/// A matrix C ⪰ h hᵀ for every h in `hs`, as small as cheaply possible in the directions where
/// `base` (the node's current information) is weak, since those dominate tr(F⁻¹).
///
/// In coordinates whitened by base = L Lᵀ (h̃ = L⁻¹ h) two dominating matrices are available:
/// α · Ā with Ā the mean of h̃ h̃ᵀ and α = max h̃ᵀ Ā⁻¹ h̃ (then h̃ᵀ (αĀ)⁻¹ h̃ ≤ 1 for all h̃,
/// which is h̃ h̃ᵀ ⪯ αĀ), and the diagonal max ‖h̃‖₁ |h̃_a| (Cauchy–Schwarz). The first is used;
/// the diagonal one is the fallback when Ā is singular. C = L C̃ Lᵀ.
fn dominating_matrix(hs: &[[f64; PARAMS]], base: &Packed) -> Packed {
    let Some(l) = packed::cholesky(base, 0.0) else {
        // Without a whitening, dominate with ‖h‖² I.
        let c = hs
            .iter()
            .map(|h| h.iter().map(|v| v * v).sum::<f64>())
            .fold(0.0, f64::max);
        let mut o = [0.0; 16];
        for &k in &DIAG {
            o[k] = c;
        }
        return o;
    };
    let li = packed::invert_lower(&l);
    let white = |h: &[f64; PARAMS]| {
        let mut o = [0.0; PARAMS];
        for (a, oa) in o.iter_mut().enumerate() {
            *oa = (0..=a).map(|b| li[a][b] * h[b]).sum();
        }
        o
    };
    let mut mean = [0.0; 16];
    for h in hs {
        packed::add_scaled(&mut mean, &packed::outer(&white(h)), 1.0 / hs.len() as f64);
    }
    let c_white = match packed::inverse(&mean) {
        Some(mi) => {
            let mi = packed::doubled(&mi);
            // 1 + 1e-9: the bound must dominate despite rounding in the leverages.
            let alpha = hs
                .iter()
                .map(|h| packed::dot(&mi, &packed::outer(&white(h))))
                .fold(0.0, f64::max)
                * (1.0 + 1e-9);
            let mut c = mean;
            c.iter_mut().for_each(|v| *v *= alpha);
            c
        }
        None => {
            let mut c = [0.0; 16];
            for h in hs {
                let hw = white(h);
                let l1: f64 = hw.iter().map(|v| v.abs()).sum();
                for (a, &k) in DIAG.iter().enumerate() {
                    c[k] = f64::max(c[k], l1 * hw[a].abs() * (1.0 + 1e-9));
                }
            }
            c
        }
    };
    // C = L C̃ Lᵀ
    let cw = packed::unpack(&c_white);
    let mut full = [[0.0; PARAMS]; PARAMS];
    for a in 0..PARAMS {
        for b in 0..PARAMS {
            let mut v = 0.0;
            for i in 0..=a {
                for k in 0..=b {
                    v += l[a][i] * cw[i][k] * l[b][k];
                }
            }
            full[a][b] = v;
        }
    }
    packed::pack(&full)
}

fn trace_sum(s: &[Packed]) -> f64 {
    let mut t = 0.0;
    for b in s {
        match packed::trace_inverse(b, 0.0) {
            Some(v) => t += v,
            None => return f64::INFINITY,
        }
    }
    t
}

/// Population variance of the diagonal entries of `s + w · o` (o per node, optional).
fn diag_variance(s: &[Packed], o: Option<&[Packed]>, w: f64) -> f64 {
    let n = (s.len() * PARAMS) as f64;
    let entry = |j: usize, a: usize| s[j][DIAG[a]] + o.map_or(0.0, |o| w * o[j][DIAG[a]]);
    let mut sum = 0.0;
    for j in 0..s.len() {
        for a in 0..PARAMS {
            sum += entry(j, a);
        }
    }
    let mean = sum / n;
    let mut ss = 0.0;
    for j in 0..s.len() {
        for a in 0..PARAMS {
            let e = entry(j, a) - mean;
            ss += e * e;
        }
    }
    ss / n
}

fn min_eig(p: &Packed) -> f64 {
    let m = packed::unpack(p);
    nalgebra::Matrix5::from_fn(|i, j| m[i][j])
        .symmetric_eigenvalues()
        .min()
}

/// Plan one step with the problem's method. `rng` is used by `random` only.
pub fn plan<R: Rng + ?Sized>(problem: &PlanProblem, rng: &mut R) -> Result<Plan, PlanError> {
    let s = &problem.settings;
    match s.method {
        Method::Random => {
            let tree = SearchTree::new(problem, 1)?;
            let m = rng.random_range(0..N_MOVES) as u8;
            let cost = tree.plan_cost(&[m])?;
            Ok(Plan {
                moves: vec![m as usize],
                cost,
                stats: SearchStats {
                    leaves: 1,
                    ..Default::default()
                },
            })
        }
        Method::Greedy => exhaustive(&SearchTree::new(problem, 1)?, None),
        Method::Dp | Method::DpS => {
            let tree = SearchTree::new(problem, s.horizon)?;
            // A beam of 24 gives a good incumbent cheaply, which makes branch and bound bite.
            let incumbent = if s.branch_and_bound && tree.horizon() > 2 {
                Some(tree.beam_search(N_MOVES)?)
            } else {
                None
            };
            let mut plan = exhaustive(&tree, incumbent.map(|b| b.0))?;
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
            })
        }
    }
}

/// Exhaustive search over the whole tree, split over the 24 first moves (in parallel on the
/// current rayon pool); the result does not depend on the split.
pub fn exhaustive(tree: &SearchTree, incumbent: Option<Best>) -> Result<Plan, PlanError> {
    use rayon::prelude::*;
    let parts: Vec<Result<(Option<Best>, SearchStats), PlanError>> = if tree.horizon() >= 3 {
        (0..N_MOVES as u8)
            .into_par_iter()
            .map(|m| tree.best_in_subtree(&[m], incumbent))
            .collect()
    } else {
        vec![tree.best_in_subtree(&[], incumbent)]
    };
    let mut best = incumbent;
    let mut stats = SearchStats::default();
    for p in parts {
        let (b, st) = p?;
        best = better(best, b);
        stats.merge(&st);
    }
    // With no incumbent the search always finds a leaf; with one, `best` is at least it.
    let b = best.ok_or(PlanError::NoNodes)?;
    Ok(Plan {
        moves: b.moves().iter().map(|&m| m as usize).collect(),
        cost: b.cost,
        stats,
    })
}

#[cfg(test)]
#[path = "plan_tests.rs"]
mod tests;
