//! The per-step search tree behind every planner.
//!
//! [`SearchTree::new`] caches, for every position reachable within the horizon, the scaled
//! gradient h = g/σ of every node and its outer product h hᵀ, and a table of the 24 children of
//! each position. The exhaustive search walks the tree depth first and carries, per node, the
//! information sum S and (on the fast path) its inverse B = S⁻¹, updated move by move with
//! Sherman–Morrison. The 24 leaves under a last-level node cost, per node, y = B h, u = hᵀy and
//! v = yᵀy: tr((S + w h hᵀ)⁻¹) = tr B − w v / (1 + w u). Those are computed for all 24 siblings
//! at once in a loop the compiler vectorises.
//!
//! The fast path needs every base block positive definite (the prior makes it so). Without it,
//! and for the E-optimal criterion, the generic path factorises each last-level node's blocks
//! instead. Both paths fall back to a direct factorisation wherever an update would cancel.
//!
//! Branch and bound skips a subtree only when a valid lower bound on its best leaf is above the
//! best leaf found so far, so every search stays exact. From T = 4 the bound is the tangent plane
//! of the convex cost (see [`Tangent`]), tested per node before any matrix work; below that, and
//! for the D-optimal criterion, it is the dominating-matrix bound (see [`dominating_matrix`]). Every leaf's
//! cost is computed by the same arithmetic whatever part of the tree a search covers, so
//! splitting the search (threads, processes) cannot change the result.

mod beam;
mod bound;
mod exhaustive;
mod kernel;
mod lattice;

pub use exhaustive::Outcome;

use super::{Method, PlanError, PlanProblem, MAX_HORIZON, N_MOVES};
use crate::fisher::Criterion;
use crate::model::PARAMS;
use crate::packed::{self, Packed};
use bound::{dominating_matrix, Tangent};
use lattice::{gather, lattice, Kids};
use std::sync::OnceLock;

/// Most memory the precomputed leaf layout may take (bytes).
const LEAF_LAYOUT_LIMIT: usize = 256 << 20;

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
    /// S_0 per node.
    base: Vec<Packed>,
    /// B_0 = S_0⁻¹ and log det S_0 per node when the fast path applies.
    fast: Option<(Vec<Packed>, Vec<f64>)>,
    /// h per (position, node).
    grad: Vec<[f64; PARAMS]>,
    /// Children per position (24 each); `u32::MAX` for positions at the last level only.
    children: Vec<u32>,
    /// The 24 children's h of every last-level parent, laid out for the leaf kernel:
    /// `leaf_kids[slot * nodes + j]`; empty when too large (then gathered per parent).
    leaf_kids: Vec<Kids>,
    /// Slot in `leaf_kids` per position (`u32::MAX` if none).
    leaf_slot: Vec<u32>,
    /// 1/σ_j: the K-component of every h_j, since ∂μ/∂K = 1.
    inv_sd: Vec<f64>,
    /// Per node, C_j ⪰ h hᵀ for every cached h of the node (see [`dominating_matrix`]).
    bound_matrix: Vec<Packed>,
    branch_and_bound: bool,
    /// Tangent-plane bound whose tangent point is the first incumbent a search was given.
    global: OnceLock<Option<Tangent>>,
    /// Per first move, the tangent-plane bound at the leaf of that move's greedy continuation.
    local: Vec<OnceLock<Option<Tangent>>>,
}

/// One search's working memory, allocated once per search: per depth and node the information
/// sum, its inverse and log det; the current path; the gathered children of a leaf parent.
struct Scratch<'a> {
    /// The tangent bounds in use (global, and local to the current first move) and, per bound
    /// and depth, the linear term ⟨G, S_d⟩ of the current path.
    tables: [Option<&'a Tangent>; 2],
    lin: [[f64; MAX_HORIZON + 1]; 2],
    sums: Vec<Packed>,
    invs: Vec<Packed>,
    logdets: Vec<f64>,
    path: [u8; MAX_HORIZON],
    pos: [u32; MAX_HORIZON + 1],
    /// The gathered children of one parent when `leaf_kids` is not precomputed.
    kids: Vec<Kids>,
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
        let (keys, children, parents) = lattice(horizon);

        let m = problem.nodes.len();
        let mut grad = Vec::with_capacity(keys.len() * m);
        for key in &keys {
            let x = problem.position + problem.moves.displacement(key);
            for node in &problem.nodes {
                let g = node.params.gradient(&x);
                let sd = node.noise_var.sqrt();
                let h = [g[0] / sd, g[1] / sd, g[2] / sd, g[3] / sd, g[4] / sd];
                grad.push(h);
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
        let inv_sd: Vec<f64> = problem
            .nodes
            .iter()
            .map(|n| 1.0 / n.noise_var.sqrt())
            .collect();
        let mut leaf_slot = vec![u32::MAX; keys.len()];
        let mut leaf_kids = Vec::new();
        // With branch and bound few leaf parents are visited, each a few times: gathering their
        // children when visited is cheaper than laying out every one.
        if !s.branch_and_bound
            && parents.len() * m * std::mem::size_of::<Kids>() <= LEAF_LAYOUT_LIMIT
        {
            leaf_kids.reserve(parents.len() * m);
            for (slot, &p) in parents.iter().enumerate() {
                leaf_slot[p as usize] = slot as u32;
                for j in 0..m {
                    leaf_kids.push(gather(&children, &grad, m, p as usize, j));
                }
            }
        }
        let fast = if leaf_cost == LeafCost::MaxEig {
            None
        } else {
            base.iter()
                .map(|b| Some((packed::inverse(b)?, packed::log_det(b, 0.0)?)))
                .collect::<Option<Vec<_>>>()
                .map(|v| v.into_iter().unzip())
        };
        let bound_matrix = base
            .iter()
            .enumerate()
            .map(|(j, b)| dominating_matrix(|| grad.iter().skip(j).step_by(m), b))
            .collect();
        Ok(Self {
            horizon,
            nodes: m,
            weights,
            remaining,
            leaf_cost,
            base,
            fast,
            grad,
            children,
            leaf_kids,
            leaf_slot,
            inv_sd,
            bound_matrix,
            branch_and_bound: s.branch_and_bound,
            global: OnceLock::new(),
            local: (0..N_MOVES).map(|_| OnceLock::new()).collect(),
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

    /// True when the search runs on the Sherman–Morrison fast path.
    pub fn is_fast(&self) -> bool {
        self.fast.is_some()
    }

    /// The same tree with branch and bound switched on or off.
    pub fn with_branch_and_bound(mut self, on: bool) -> Self {
        self.branch_and_bound = on;
        self
    }

    /// Number of leaves of the subtree under a prefix of `len` moves.
    pub fn leaves_under(&self, len: usize) -> u64 {
        (N_MOVES as u64).pow((self.horizon - len.min(self.horizon)) as u32)
    }

    fn scratch(&self) -> Scratch<'_> {
        let m = self.nodes;
        let per_depth = (self.horizon + 1) * m;
        let mut sc = Scratch {
            tables: [None; 2],
            lin: [[0.0; MAX_HORIZON + 1]; 2],
            sums: vec![[0.0; 16]; per_depth],
            invs: vec![[0.0; 16]; per_depth],
            logdets: vec![0.0; per_depth],
            path: [0; MAX_HORIZON],
            pos: [0; MAX_HORIZON + 1],
            kids: vec![[[0.0; N_MOVES]; 4]; m],
        };
        sc.sums[..m].copy_from_slice(&self.base);
        if let Some((inv, ld)) = &self.fast {
            sc.invs[..m].copy_from_slice(inv);
            sc.logdets[..m].copy_from_slice(ld);
        }
        sc
    }

    fn check_prefix(&self, prefix: &[u8]) -> Result<(), PlanError> {
        if prefix.len() > self.horizon || prefix.iter().any(|&m| m as usize >= N_MOVES) {
            return Err(PlanError::Prefix(prefix.to_vec(), self.horizon));
        }
        Ok(())
    }
}
