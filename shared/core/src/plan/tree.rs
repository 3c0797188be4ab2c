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

use super::{Best, Method, MoveSet, PlanError, PlanProblem, SearchStats, MAX_HORIZON, N_MOVES};
use crate::fisher::Criterion;
use crate::model::PARAMS;
use crate::packed::{self, Packed, DIAG, UNPACK};
use std::sync::OnceLock;
use std::time::Instant;

/// Relative margin by which a lower bound must exceed the best cost before a subtree is skipped;
/// it covers the rounding differences between the bound and the leaf arithmetic.
const PRUNE_MARGIN: f64 = 1e-10;
/// A rank-one leaf update that keeps less than this fraction of the parent's tr B has lost too
/// many digits to cancellation; that leaf is recomputed by a direct factorisation.
const CANCELLATION: f64 = 1e-6;
/// A Sherman–Morrison step with w hᵀBh above this loses digits; the inverse is refactorised.
const SHERMAN_MORRISON_LIMIT: f64 = 1e6;

/// Most memory the precomputed leaf layout may take (bytes).
const LEAF_LAYOUT_LIMIT: usize = 256 << 20;

/// Relative allowance by which a tangent bound's linear part is rounded up (on the diagonal of G)
/// and its constant rounded down; it covers the rounding of G = B² and of the sums, which is at
/// most about 1e-13 of the same diagonal functional (Cauchy–Schwarz on the entries of B²).
const TANGENT_SAFETY: f64 = 1e-12;

/// A tangent-plane lower bound (the convexity bound) with its tables.
///
/// For every symmetric B and positive definite X, tr(X⁻¹) ≥ 2 tr B − ⟨B², X⟩, because
/// tr((X^(−1/2) − B X^(1/2))(X^(−1/2) − X^(1/2) B)) ≥ 0; with B = X₀⁻¹ it is the tangent plane of the
/// convex tr(X⁻¹) at X₀, so it holds whatever rounding went into B. The right side is linear in
/// X, and a leaf's information is S_0 + Σ_i w_i h_i h_iᵀ (per node), so the bound of a leaf is
/// K − ⟨G, S_0⟩ − Σ_i w_i q(p_i) with q(p) = Σ_j h_j(p)ᵀ G_j h_j(p). Over a subtree its minimum is
/// the path's part plus the largest Σ w_i q(p_i) of a continuation, which a backward pass over
/// the lattice tabulates per position and remaining depth. Looking it up costs O(1) per node,
/// before any matrix work. For `dp_s`, Var(diag F) is a convex quadratic and its tangent plane
/// (exact up to Var(d − d₀) ≥ 0) adds a diagonal term to G.
#[derive(Debug, Clone)]
struct Tangent {
    /// K: 2 Σ_j tr B_j (minus the variance part's constant).
    constant: f64,
    /// ⟨G, S_0⟩.
    base: f64,
    /// q per position (0 where not reached).
    q: Vec<f64>,
    /// `rest[(k − 1) · positions + p]`: the largest Σ w_i q(p_i) over the k moves that follow
    /// position p at depth T − k (+∞ where not tabulated, which disables the bound there).
    rest: Vec<f64>,
}

/// The h of one node at the 24 children of a parent, parameter-major: `[a][c]` for the four
/// components a = γ, s_x, s_y, s_z (the K component is the constant 1/σ).
type Kids = [[f64; N_MOVES]; 4];

/// Components of h stored in [`Kids`], in order.
const KID_PARAMS: [usize; 4] = [0, 2, 3, 4];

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

    /// True when this tree's searches use the tangent-plane bounds.
    fn uses_tangents(&self) -> bool {
        // Below T = 4 building the tables costs more than the leaves they would skip.
        self.branch_and_bound && self.horizon >= 4 && self.has_tangents()
    }

    /// True when the criterion has tangent-plane bounds (A-optimal and penalised costs).
    fn has_tangents(&self) -> bool {
        self.horizon >= 2 && matches!(self.leaf_cost, LeafCost::Trace | LeafCost::Penalised(_))
    }

    /// The greedy continuation of first move `first`: each later move minimises the cost of the
    /// partial plan (ties to the smaller move).
    fn greedy_from(&self, first: u8) -> [u8; MAX_HORIZON] {
        let mut sc = self.scratch();
        self.descend(&mut sc, 0, first);
        for d in 1..self.horizon {
            let mut choice = (f64::INFINITY, 0u8);
            for m in 0..N_MOVES as u8 {
                self.descend(&mut sc, d, m);
                let c = self.cost_at(&sc, d + 1);
                if c < choice.0 {
                    choice = (c, m);
                }
            }
            self.descend(&mut sc, d, choice.1);
        }
        sc.path
    }

    /// The tangent bound of first move `first`'s subtree (built on first use).
    fn local_tangent(&self, first: u8) -> Option<&Tangent> {
        self.local[first as usize]
            .get_or_init(|| {
                let path = self.greedy_from(first);
                self.tangent(&path[..self.horizon], 1)
            })
            .as_ref()
    }

    /// The tangent bound at the first incumbent any search was given (built on first use).
    fn global_tangent(&self, incumbent: &Best) -> Option<&Tangent> {
        if incumbent.len != self.horizon {
            return None;
        }
        self.global
            .get_or_init(|| self.tangent(incumbent.moves(), 0))
            .as_ref()
    }

    /// The tangent bound at the leaf of the full plan `point`, tabulated for the subtree of its
    /// first `start` moves (0: the whole tree). `None` where the leaf's information is singular.
    fn tangent(&self, point: &[u8], start: usize) -> Option<Tangent> {
        let (t, m) = (self.horizon, self.nodes);
        if point.len() != t || start > t {
            return None;
        }
        let mut sc = self.scratch();
        for (d, &mv) in point.iter().enumerate() {
            self.descend(&mut sc, d, mv);
        }
        let x0 = &sc.sums[t * m..(t + 1) * m];
        let mut g = Vec::with_capacity(m);
        let mut allow = Vec::with_capacity(m);
        let mut constant = 0.0;
        for x in x0 {
            let b = packed::inverse(x)?;
            constant += 2.0 * DIAG.iter().map(|&k| b[k]).sum::<f64>();
            let sq = packed::square(&b);
            allow.push(DIAG.map(|k| sq[k].abs()));
            g.push(sq);
        }
        if let LeafCost::Penalised(coef) = self.leaf_cost {
            let n = (m * PARAMS) as f64;
            let mean = x0
                .iter()
                .map(|x| DIAG.iter().map(|&k| x[k]).sum::<f64>())
                .sum::<f64>()
                / n;
            constant -= coef * diag_variance(x0.iter().map(|x| DIAG.map(|k| x[k])));
            for j in 0..m {
                for (a, &k) in DIAG.iter().enumerate() {
                    let e = coef * 2.0 / n * (x0[j][k] - mean);
                    g[j][k] -= e;
                    allow[j][a] += e.abs();
                }
            }
        }
        for (gj, al) in g.iter_mut().zip(&allow) {
            for (a, &k) in DIAG.iter().enumerate() {
                gj[k] += TANGENT_SAFETY * al[a];
            }
        }
        constant -= TANGENT_SAFETY * constant.abs();
        let gd: Vec<Packed> = g.iter().map(packed::doubled).collect();
        let base = gd
            .iter()
            .zip(&self.base)
            .map(|(g, s)| packed::dot(g, s))
            .sum();
        // Tiers of positions reachable from the start in exactly i moves.
        let npos = self.positions();
        let mut p0 = 0usize;
        for &mv in &point[..start] {
            p0 = self.children[p0 * N_MOVES + mv as usize] as usize;
        }
        let levels = t - start;
        let mut tiers: Vec<Vec<u32>> = vec![vec![p0 as u32]];
        let mut mark = vec![usize::MAX; npos];
        for i in 1..=levels {
            let mut next = Vec::new();
            for &p in &tiers[i - 1] {
                for &c in &self.children[p as usize * N_MOVES..(p as usize + 1) * N_MOVES] {
                    if mark[c as usize] != i {
                        mark[c as usize] = i;
                        next.push(c);
                    }
                }
            }
            tiers.push(next);
        }
        let mut q = vec![0.0; npos];
        let mut have = vec![false; npos];
        for &p in tiers.iter().flatten() {
            let p = p as usize;
            if !have[p] {
                have[p] = true;
                let mut acc = [0.0; 16];
                for (j, g) in gd.iter().enumerate() {
                    let o = packed::outer(&self.grad[p * m + j]);
                    for k in 0..16 {
                        acc[k] = g[k].mul_add(o[k], acc[k]);
                    }
                }
                q[p] = acc.iter().sum();
            }
        }
        let mut rest = vec![f64::INFINITY; levels * npos];
        for k in 1..=levels {
            let w = self.weights[t - k + 1];
            for &p in &tiers[levels - k] {
                let p = p as usize;
                let mut top = f64::NEG_INFINITY;
                for &c in &self.children[p * N_MOVES..(p + 1) * N_MOVES] {
                    let c = c as usize;
                    let after = if k == 1 {
                        0.0
                    } else {
                        rest[(k - 2) * npos + c]
                    };
                    top = top.max(w.mul_add(q[c], after));
                }
                rest[(k - 1) * npos + p] = top;
            }
        }
        Some(Tangent {
            constant,
            base,
            q,
            rest,
        })
    }

    /// Point the scratch's tangent bounds at the global one (if any) and the local one of
    /// `first` (if any), both at depth 0.
    fn set_tangents<'a>(
        &'a self,
        sc: &mut Scratch<'a>,
        global: Option<&'a Tangent>,
        first: Option<u8>,
    ) {
        sc.tables = [global, first.and_then(|f| self.local_tangent(f))];
        for (lin, tab) in sc.lin.iter_mut().zip(&sc.tables) {
            lin[0] = tab.map_or(0.0, |t| t.base);
        }
    }

    /// Extend the tangent bounds' linear terms from depth `d` to the child `child` at d + 1, and
    /// return the larger bound on the leaves below that child (−∞ without tangent bounds).
    #[inline]
    fn tangent_step(&self, sc: &mut Scratch, d: usize, child: usize) -> f64 {
        let w = self.weights[d + 1];
        let k = self.horizon - d - 1;
        let npos = self.children.len() / N_MOVES;
        let mut lb = f64::NEG_INFINITY;
        for (lin, tab) in sc.lin.iter_mut().zip(&sc.tables) {
            if let Some(tab) = tab {
                let l = w.mul_add(tab.q[child], lin[d]);
                lin[d + 1] = l;
                let rest = if k == 0 {
                    0.0
                } else {
                    tab.rest[(k - 1) * npos + child]
                };
                lb = lb.max(tab.constant - l - rest);
            }
        }
        lb
    }

    /// The tangent bounds' value at depth `d` of the current path (−∞ without them).
    fn tangent_bound(&self, sc: &Scratch, d: usize) -> f64 {
        let k = self.horizon - d;
        let npos = self.children.len() / N_MOVES;
        let p = sc.pos[d] as usize;
        let mut lb = f64::NEG_INFINITY;
        for (lin, tab) in sc.lin.iter().zip(&sc.tables) {
            if let Some(tab) = tab {
                let rest = if k == 0 {
                    0.0
                } else {
                    tab.rest[(k - 1) * npos + p]
                };
                lb = lb.max(tab.constant - lin[d] - rest);
            }
        }
        lb
    }

    /// Apply move `m` at depth `d` (the (d+1)-th move), filling depth d + 1.
    #[inline]
    fn descend(&self, sc: &mut Scratch, d: usize, m: u8) {
        let nodes = self.nodes;
        let child = self.children[sc.pos[d] as usize * N_MOVES + m as usize] as usize;
        sc.pos[d + 1] = child as u32;
        sc.path[d] = m;
        let w = self.weights[d + 1];
        let (cur, next) = (d * nodes, (d + 1) * nodes);
        for j in 0..nodes {
            let mut s = sc.sums[cur + j];
            packed::add_scaled(&mut s, &packed::outer(&self.grad[child * nodes + j]), w);
            sc.sums[next + j] = s;
        }
        if self.fast.is_none() {
            return;
        }
        for j in 0..nodes {
            let h = &self.grad[child * nodes + j];
            let b = &sc.invs[cur + j];
            let y = sym_mul(b, h);
            let u = h[0].mul_add(
                y[0],
                h[1].mul_add(y[1], h[2].mul_add(y[2], h[3].mul_add(y[3], h[4] * y[4]))),
            );
            let wu = w * u;
            let (inv, ld) = if wu < SHERMAN_MORRISON_LIMIT {
                let f = w / (1.0 + wu);
                let mut nb = *b;
                for (k, &(a, c)) in UNPACK.iter().enumerate() {
                    nb[k] -= f * y[a] * y[c];
                }
                let ld = if self.leaf_cost == LeafCost::LogDet {
                    sc.logdets[cur + j] + wu.ln_1p()
                } else {
                    0.0
                };
                (nb, ld)
            } else {
                let s = &sc.sums[next + j];
                match (packed::inverse(s), packed::log_det(s, 0.0)) {
                    (Some(i), Some(l)) => (i, l),
                    _ => (*b, sc.logdets[cur + j] + wu.ln_1p()),
                }
            };
            sc.invs[next + j] = inv;
            sc.logdets[next + j] = ld;
        }
    }

    /// Lower bound on every leaf below depth `d` of the current path: the cost of
    /// S_d + W_d · C_j, W_d the remaining weights and C_j ⪰ h hᵀ the node's dominating matrix.
    /// Valid because the costs are decreasing in the Loewner order.
    fn bound_at(&self, sc: &Scratch, d: usize) -> f64 {
        let nodes = self.nodes;
        let s = &sc.sums[d * nodes..(d + 1) * nodes];
        let wr = self.remaining[d];
        let mut t = 0.0;
        for j in 0..nodes {
            let shifted = with_added(&s[j], &self.bound_matrix[j], wr);
            let v = match self.leaf_cost {
                LeafCost::Trace | LeafCost::Penalised(_) => packed::trace_inverse(&shifted, 0.0),
                LeafCost::LogDet => packed::log_det(&shifted, 0.0).map(|v| -v),
                LeafCost::MaxEig => return f64::NEG_INFINITY,
            };
            match v {
                Some(v) => t += v,
                None => return f64::INFINITY,
            }
        }
        t
    }

    /// The cost of the partial plan ending at depth `d` of the current path.
    fn cost_at(&self, sc: &Scratch, d: usize) -> f64 {
        let nodes = self.nodes;
        let s = &sc.sums[d * nodes..(d + 1) * nodes];
        if self.fast.is_some() {
            let b = &sc.invs[d * nodes..(d + 1) * nodes];
            let tr = || {
                b.iter()
                    .map(|b| DIAG.iter().map(|&k| b[k]).sum::<f64>())
                    .sum::<f64>()
            };
            return match self.leaf_cost {
                LeafCost::Trace => tr(),
                LeafCost::Penalised(c) => {
                    tr() + c * diag_variance(s.iter().map(|s| DIAG.map(|k| s[k])))
                }
                LeafCost::LogDet => -sc.logdets[d * nodes..(d + 1) * nodes].iter().sum::<f64>(),
                LeafCost::MaxEig => max_eig_cost(s.iter().copied()),
            };
        }
        direct_cost(self.leaf_cost, s)
    }

    /// Score the children `moves` of the node at depth T − 1 of the current path as leaves and
    /// fold them into `best`.
    fn leaves(&self, sc: &mut Scratch, moves: std::ops::Range<usize>, best: &mut Option<Best>) {
        let d = self.horizon - 1;
        let costs = if self.fast.is_some() {
            self.leaf_costs_fast(sc, d)
        } else {
            self.leaf_costs_generic(sc, d)
        };
        // The first of the lowest costs is the lexicographically smallest of the siblings.
        let Some(m) = moves.reduce(|a, b| if costs[b] < costs[a] { b } else { a }) else {
            return;
        };
        sc.path[d] = m as u8;
        let cand = Best {
            cost: costs[m],
            moves: sc.path,
            len: self.horizon,
        };
        if best.is_none_or(|b| cand.beats(&b)) {
            *best = Some(cand);
        }
    }

    /// The 24 leaf costs under depth `d` on the fast path: per node, y = B h, u = hᵀy, v = yᵀy
    /// for all 24 children at once.
    fn leaf_costs_fast(&self, sc: &mut Scratch, d: usize) -> [f64; N_MOVES] {
        let nodes = self.nodes;
        let w = self.weights[self.horizon];
        let parent = sc.pos[d] as usize;
        let slot = self.leaf_slot.get(parent).copied().unwrap_or(u32::MAX);
        let kids: &[Kids] = if slot != u32::MAX && !self.leaf_kids.is_empty() {
            &self.leaf_kids[slot as usize * nodes..(slot as usize + 1) * nodes]
        } else {
            for j in 0..nodes {
                sc.kids[j] = gather(&self.children, &self.grad, nodes, parent, j);
            }
            &sc.kids
        };
        let mut costs = [0.0; N_MOVES];
        let base = d * nodes;
        let mut u = [0.0; N_MOVES];
        let mut v = [0.0; N_MOVES];
        for j in 0..nodes {
            let b = &sc.invs[base + j];
            quadratic_forms(b, self.inv_sd[j], &kids[j], &mut u, &mut v);
            if self.leaf_cost == LeafCost::LogDet {
                let ld = sc.logdets[base + j];
                for c in 0..N_MOVES {
                    costs[c] -= ld + (w * u[c]).ln_1p();
                }
                continue;
            }
            let t: f64 = DIAG.iter().map(|&k| b[k]).sum();
            let mut r = [0.0; N_MOVES];
            let mut safe = true;
            for c in 0..N_MOVES {
                r[c] = t - w * v[c] / w.mul_add(u[c], 1.0);
                safe &= r[c] > CANCELLATION * t;
            }
            if !safe {
                for c in 0..N_MOVES {
                    // NaN counts as unsafe too.
                    let kept = r[c] > CANCELLATION * t;
                    if !kept {
                        let mut s = sc.sums[base + j];
                        let h = self.grad[self.children[parent * N_MOVES + c] as usize * nodes + j];
                        packed::add_scaled(&mut s, &packed::outer(&h), w);
                        r[c] = packed::trace_inverse(&s, 0.0).unwrap_or(f64::INFINITY);
                    }
                }
            }
            for c in 0..N_MOVES {
                costs[c] += r[c];
            }
        }
        if let LeafCost::Penalised(coef) = self.leaf_cost {
            // Var(diag) = E[d²] − E[d]² over the 5M diagonal entries d = S_aa + w h_a², summed
            // for all 24 children at once.
            let mut s1 = [0.0; N_MOVES];
            let mut s2 = [0.0; N_MOVES];
            for (j, s) in sc.sums[base..base + nodes].iter().enumerate() {
                let dk = s[DIAG[1]] + w * self.inv_sd[j] * self.inv_sd[j];
                for c in 0..N_MOVES {
                    s1[c] += dk;
                    s2[c] = dk.mul_add(dk, s2[c]);
                }
                for (i, &a) in KID_PARAMS.iter().enumerate() {
                    let d0 = s[DIAG[a]];
                    let h = &kids[j][i];
                    for c in 0..N_MOVES {
                        let d = (w * h[c]).mul_add(h[c], d0);
                        s1[c] += d;
                        s2[c] = d.mul_add(d, s2[c]);
                    }
                }
            }
            let n = (nodes * PARAMS) as f64;
            for c in 0..N_MOVES {
                let mean = s1[c] / n;
                let var = (s2[c] / n - mean * mean).max(0.0);
                costs[c] += coef * var;
            }
        }
        costs
    }

    /// The 24 leaf costs under depth `d` on the generic path: factorise each node's block of the
    /// parent once, then a rank-one update per leaf where it is safe, a direct factorisation
    /// where it is not.
    fn leaf_costs_generic(&self, sc: &mut Scratch, d: usize) -> [f64; N_MOVES] {
        let nodes = self.nodes;
        let w = self.weights[self.horizon];
        let parent = sc.pos[d] as usize;
        let base = d * nodes;
        let mut costs = [0.0; N_MOVES];
        if self.leaf_cost == LeafCost::MaxEig {
            for (c, cost) in costs.iter_mut().enumerate() {
                let child = self.children[parent * N_MOVES + c] as usize;
                *cost = max_eig_cost((0..nodes).map(|j| {
                    let mut s = sc.sums[base + j];
                    packed::add_scaled(&mut s, &packed::outer(&self.grad[child * nodes + j]), w);
                    s
                }));
            }
            return costs;
        }
        for j in 0..nodes {
            let s = sc.sums[base + j];
            let inv = packed::inverse(&s);
            let ld = packed::log_det(&s, 0.0);
            for (c, cost) in costs.iter_mut().enumerate() {
                let child = self.children[parent * N_MOVES + c] as usize;
                let h = &self.grad[child * nodes + j];
                let mut leaf = s;
                packed::add_scaled(&mut leaf, &packed::outer(&self.grad[child * nodes + j]), w);
                *cost += match (self.leaf_cost, &inv, ld) {
                    (LeafCost::LogDet, Some(b), Some(ld)) => {
                        let y = sym_mul(b, h);
                        let u: f64 = (0..PARAMS).map(|a| h[a] * y[a]).sum();
                        -(ld + (w * u).ln_1p())
                    }
                    (LeafCost::LogDet, _, _) => {
                        packed::log_det(&leaf, 0.0).map_or(f64::INFINITY, |v| -v)
                    }
                    (_, Some(b), _) => {
                        let y = sym_mul(b, h);
                        let u: f64 = (0..PARAMS).map(|a| h[a] * y[a]).sum();
                        let v: f64 = y.iter().map(|x| x * x).sum();
                        let t: f64 = DIAG.iter().map(|&k| b[k]).sum();
                        let r = t - w * v / (1.0 + w * u);
                        if r > CANCELLATION * t {
                            r
                        } else {
                            packed::trace_inverse(&leaf, 0.0).unwrap_or(f64::INFINITY)
                        }
                    }
                    _ => packed::trace_inverse(&leaf, 0.0).unwrap_or(f64::INFINITY),
                };
            }
        }
        if let LeafCost::Penalised(coef) = self.leaf_cost {
            for (c, cost) in costs.iter_mut().enumerate() {
                let child = self.children[parent * N_MOVES + c] as usize;
                let diag = (0..nodes).map(|j| {
                    let s = &sc.sums[base + j];
                    let o = &packed::outer(&self.grad[child * nodes + j]);
                    DIAG.map(|k| s[k] + w * o[k])
                });
                *cost += coef * diag_variance(diag);
            }
        }
        costs
    }

    fn prune_here(&self, sc: &Scratch, d: usize, best: &Option<Best>) -> bool {
        if !self.branch_and_bound {
            return false;
        }
        let Some(b) = best else { return false };
        if !b.cost.is_finite() {
            return false;
        }
        let threshold = b.cost + PRUNE_MARGIN * b.cost.abs();
        if self.tangent_bound(sc, d) > threshold {
            return true;
        }
        // At the last level the 24 leaves cost about what this bound would.
        d + 1 < self.horizon && self.bound_at(sc, d) > threshold
    }

    /// Search below depth `d`; false if `deadline` passed first.
    fn visit<'a>(
        &'a self,
        sc: &mut Scratch<'a>,
        d: usize,
        best: &mut Option<Best>,
        stats: &mut SearchStats,
        deadline: Option<Instant>,
    ) -> bool {
        if d + 1 == self.horizon {
            self.leaves(sc, 0..N_MOVES, best);
            stats.leaves += N_MOVES as u64;
            return true;
        }
        for m in 0..N_MOVES as u8 {
            if deadline.is_some_and(|t| Instant::now() >= t) {
                return false;
            }
            if d == 0 && self.uses_tangents() {
                // The global bound alone may skip this first move; build its local bound only if
                // it does not.
                sc.tables[1] = None;
                let child = self.children[m as usize] as usize;
                if sc.tables[0].is_some() {
                    let lb = self.tangent_step(sc, 0, child);
                    if best.is_some_and(|b| lb > b.cost + PRUNE_MARGIN * b.cost.abs()) {
                        stats.subtrees_pruned += 1;
                        stats.leaves_skipped += self.leaves_under(1);
                        continue;
                    }
                }
                let local = self.local_tangent(m);
                sc.tables[1] = local;
                sc.lin[1][0] = local.map_or(0.0, |t| t.base);
            }
            if sc.tables.iter().any(Option::is_some) {
                // The tangent bounds need only the child's position: test before any matrix work.
                let child = self.children[sc.pos[d] as usize * N_MOVES + m as usize] as usize;
                let lb = self.tangent_step(sc, d, child);
                if best.is_some_and(|b| lb > b.cost + PRUNE_MARGIN * b.cost.abs()) {
                    stats.subtrees_pruned += 1;
                    stats.leaves_skipped += self.leaves_under(d + 1);
                    continue;
                }
                self.descend(sc, d, m);
            } else {
                self.descend(sc, d, m);
                if self.prune_here(sc, d + 1, best) {
                    stats.subtrees_pruned += 1;
                    stats.leaves_skipped += self.leaves_under(d + 1);
                    continue;
                }
            }
            if !self.visit(sc, d + 1, best, stats, deadline) {
                return false;
            }
        }
        true
    }

    /// The best leaf of the subtree under `prefix`, or `None` if branch and bound showed that no
    /// leaf there beats `incumbent`. The incumbent only sharpens pruning; it is not returned.
    pub fn best_in_subtree(
        &self,
        prefix: &[u8],
        incumbent: Option<Best>,
    ) -> Result<(Option<Best>, SearchStats), PlanError> {
        let o = self.search_until(prefix, incumbent, None)?;
        Ok((o.best, o.stats))
    }

    /// [`SearchTree::best_in_subtree`] that stops at `deadline` (if any).
    pub fn search_until(
        &self,
        prefix: &[u8],
        incumbent: Option<Best>,
        deadline: Option<Instant>,
    ) -> Result<Outcome, PlanError> {
        self.check_prefix(prefix)?;
        let mut sc = self.scratch();
        let mut stats = SearchStats::default();
        let mut best = incumbent;
        let mut finished = true;
        let full = prefix.len() == self.horizon;
        let walk = if full { prefix.len() - 1 } else { prefix.len() };
        if self.uses_tangents() {
            let global = incumbent.as_ref().and_then(|i| self.global_tangent(i));
            self.set_tangents(&mut sc, global, prefix.first().copied());
        }
        for (d, &m) in prefix[..walk].iter().enumerate() {
            self.walk(&mut sc, d, m);
        }
        if full {
            let m = prefix[walk] as usize;
            self.leaves(&mut sc, m..m + 1, &mut best);
            stats.leaves += 1;
        } else if walk > 0 && self.prune_here(&sc, walk, &best) {
            stats.subtrees_pruned += 1;
            stats.leaves_skipped += self.leaves_under(walk);
        } else {
            finished = self.visit(&mut sc, walk, &mut best, &mut stats, deadline);
        }
        // Report only a leaf found here (one that beat the incumbent).
        let found = match (best, incumbent) {
            (Some(b), Some(i)) if b == i => None,
            (b, _) => b,
        };
        Ok(Outcome {
            best: found,
            stats,
            finished,
        })
    }

    /// Lower bound on every leaf under `prefix` (the bound branch and bound uses; −∞ where the
    /// criterion has none).
    pub fn lower_bound(&self, prefix: &[u8]) -> Result<f64, PlanError> {
        self.check_prefix(prefix)?;
        let mut sc = self.scratch();
        if self.has_tangents() {
            let global = self.global.get().and_then(Option::as_ref);
            self.set_tangents(&mut sc, global, prefix.first().copied());
        }
        let d = prefix.len().min(self.horizon - 1);
        for (i, &m) in prefix[..d].iter().enumerate() {
            self.walk(&mut sc, i, m);
        }
        let mut lb = self.bound_at(&sc, d);
        if prefix.len() > d {
            let child = self.children[sc.pos[d] as usize * N_MOVES + prefix[d] as usize] as usize;
            lb = lb.max(self.tangent_step(&mut sc, d, child));
        } else {
            lb = lb.max(self.tangent_bound(&sc, d));
        }
        Ok(lb)
    }

    /// The tangent bound at the leaf of the full plan `point`, evaluated for the subtree under
    /// `prefix` (`None` where that leaf's information is singular or the criterion has none).
    #[cfg(test)]
    pub(crate) fn tangent_bound_at(&self, point: &[u8], prefix: &[u8]) -> Option<f64> {
        if !self.has_tangents() || prefix.len() > self.horizon {
            return None;
        }
        let tangent = self.tangent(point, 0)?;
        let mut sc = self.scratch();
        sc.tables = [Some(&tangent), None];
        sc.lin[0][0] = tangent.base;
        let mut lb = self.tangent_bound(&sc, 0);
        for (d, &m) in prefix.iter().enumerate() {
            let child = self.children[sc.pos[d] as usize * N_MOVES + m as usize] as usize;
            lb = self.tangent_step(&mut sc, d, child);
            sc.pos[d + 1] = child as u32;
        }
        Some(lb)
    }

    /// Apply move `m` at depth `d` to the matrices and to the tangent bounds' terms.
    fn walk(&self, sc: &mut Scratch, d: usize, m: u8) {
        let child = self.children[sc.pos[d] as usize * N_MOVES + m as usize] as usize;
        self.tangent_step(sc, d, child);
        self.descend(sc, d, m);
    }

    /// Cost of a full plan, evaluated exactly as the search evaluates that leaf.
    pub fn plan_cost(&self, moves: &[u8]) -> Result<f64, PlanError> {
        if moves.len() != self.horizon {
            return Err(PlanError::Prefix(moves.to_vec(), self.horizon));
        }
        let (b, _) = self.best_in_subtree(moves, None)?;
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
        let mut sc = self.scratch();
        let root = Kept {
            cost: 0.0,
            moves: Vec::new(),
            pos: 0,
            sums: self.base.clone(),
            invs: sc.invs[..nodes].to_vec(),
            logdets: sc.logdets[..nodes].to_vec(),
        };
        let mut kept = vec![root];
        for stage in 0..t - 1 {
            let mut cands: Vec<Kept> = Vec::with_capacity(kept.len() * N_MOVES);
            for k in &kept {
                k.load(&mut sc, stage, nodes);
                for m in 0..N_MOVES as u8 {
                    self.descend(&mut sc, stage, m);
                    let mut moves = k.moves.clone();
                    moves.push(m);
                    cands.push(Kept::store(
                        &sc,
                        stage + 1,
                        nodes,
                        self.cost_at(&sc, stage + 1),
                        moves,
                    ));
                }
            }
            stats.leaves += cands.len() as u64;
            cands.sort_by(|a, b| {
                a.cost
                    .total_cmp(&b.cost)
                    .then_with(|| a.moves.cmp(&b.moves))
            });
            cands.truncate(beam);
            kept = cands;
        }
        let mut best: Option<Best> = None;
        for k in &kept {
            k.load(&mut sc, t - 1, nodes);
            for (d, &m) in k.moves.iter().enumerate() {
                sc.path[d] = m;
            }
            self.leaves(&mut sc, 0..N_MOVES, &mut best);
            stats.leaves += N_MOVES as u64;
        }
        // `kept` is never empty: the first stage has 24 candidates and beam ≥ 1.
        best.map(|b| (b, stats)).ok_or(PlanError::Beam(beam))
    }
}

/// What one subtree search produced.
#[derive(Debug, Clone, Copy)]
pub struct Outcome {
    /// Best leaf found that beats the incumbent.
    pub best: Option<Best>,
    /// Search counts.
    pub stats: SearchStats,
    /// False if the deadline stopped the search before the subtree was covered.
    pub finished: bool,
}

/// A partial plan kept by the beam search, with its state at its depth.
struct Kept {
    cost: f64,
    moves: Vec<u8>,
    pos: u32,
    sums: Vec<Packed>,
    invs: Vec<Packed>,
    logdets: Vec<f64>,
}

impl Kept {
    fn store(sc: &Scratch, d: usize, nodes: usize, cost: f64, moves: Vec<u8>) -> Self {
        let r = d * nodes..(d + 1) * nodes;
        Self {
            cost,
            moves,
            pos: sc.pos[d],
            sums: sc.sums[r.clone()].to_vec(),
            invs: sc.invs[r.clone()].to_vec(),
            logdets: sc.logdets[r].to_vec(),
        }
    }

    fn load(&self, sc: &mut Scratch, d: usize, nodes: usize) {
        let r = d * nodes..(d + 1) * nodes;
        sc.sums[r.clone()].copy_from_slice(&self.sums);
        sc.invs[r.clone()].copy_from_slice(&self.invs);
        sc.logdets[r].copy_from_slice(&self.logdets);
        sc.pos[d] = self.pos;
    }
}

/// The lattice of positions reachable within `horizon` moves, breadth first; the table of each
/// position's 24 children (`u32::MAX` for positions reached only at the last level); and the
/// positions at depth `horizon − 1`, the parents of leaves.
fn lattice(horizon: usize) -> (Vec<[i8; 5]>, Vec<u32>, Vec<u32>) {
    // Every coordinate of a key reached within `horizon` moves lies in −horizon..=horizon, so
    // a dense grid indexes the keys.
    let side = 2 * horizon + 1;
    let cell = |k: &[i8; 5]| {
        k.iter().fold(0usize, |a, &c| {
            a * side + (isize::from(c) + horizon as isize) as usize
        })
    };
    let mut index: Vec<u32> = vec![u32::MAX; side.pow(5)];
    let mut keys: Vec<[i8; 5]> = vec![[0; 5]];
    index[cell(&[0; 5])] = 0;
    let mut children: Vec<u32> = vec![u32::MAX; N_MOVES];
    let mut expanded: Vec<bool> = vec![false];
    let mut frontier: Vec<u32> = vec![0];
    let deltas: Vec<[i8; 5]> = (0..N_MOVES).map(MoveSet::lattice).collect();
    let mut parents = frontier.clone();
    for level in 0..horizon {
        if level + 1 == horizon {
            parents = frontier.clone();
        }
        let mut next = Vec::new();
        let mut in_next: Vec<bool> = Vec::new();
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
                    let slot = &mut index[cell(&k)];
                    if *slot == u32::MAX {
                        keys.push(k);
                        children.extend_from_slice(&[u32::MAX; N_MOVES]);
                        expanded.push(false);
                        *slot = (keys.len() - 1) as u32;
                    }
                    let c = *slot;
                    children[pi * N_MOVES + m] = c;
                }
            }
            in_next.resize(keys.len(), false);
            for m in 0..N_MOVES {
                let c = children[pi * N_MOVES + m] as usize;
                if !in_next[c] {
                    in_next[c] = true;
                    next.push(c as u32);
                }
            }
        }
        frontier = next;
    }
    (keys, children, parents)
}

/// The h of node `j` at the 24 children of `parent`, in the [`Kids`] layout.
fn gather(children: &[u32], grad: &[[f64; PARAMS]], nodes: usize, parent: usize, j: usize) -> Kids {
    let mut k = [[0.0; N_MOVES]; 4];
    for c in 0..N_MOVES {
        let h = &grad[children[parent * N_MOVES + c] as usize * nodes + j];
        for (i, &a) in KID_PARAMS.iter().enumerate() {
            k[i][c] = h[a];
        }
    }
    k
}

/// For each child c: u[c] = hᵀ B h and v[c] = ‖B h‖², h = (k[0][c], σ⁻¹, k[1][c], k[2][c],
/// k[3][c]). Straight loops over the 24 children with fused multiply-adds, so that they vectorise.
#[inline]
fn quadratic_forms(
    b: &Packed,
    inv_sd: f64,
    k: &Kids,
    u: &mut [f64; N_MOVES],
    v: &mut [f64; N_MOVES],
) {
    let e = |a: usize, c: usize| b[packed::idx(a, c)];
    // Row a of B without its K column, and the constant B_aK · σ⁻¹.
    let row = |a: usize| [e(a, 0), e(a, 2), e(a, 3), e(a, 4), e(a, 1) * inv_sd];
    let (r0, r1, r2, r3, r4) = (row(0), row(1), row(2), row(3), row(4));
    let [g, x, y, z] = k;
    for c in 0..N_MOVES {
        let lin = |r: &[f64; 5]| {
            r[0].mul_add(
                g[c],
                r[1].mul_add(x[c], r[2].mul_add(y[c], r[3].mul_add(z[c], r[4]))),
            )
        };
        let y0 = lin(&r0);
        let y1 = lin(&r1);
        let y2 = lin(&r2);
        let y3 = lin(&r3);
        let y4 = lin(&r4);
        u[c] = g[c].mul_add(
            y0,
            inv_sd.mul_add(y1, x[c].mul_add(y2, y[c].mul_add(y3, z[c] * y4))),
        );
        v[c] = y0.mul_add(y0, y1.mul_add(y1, y2.mul_add(y2, y3.mul_add(y3, y4 * y4))));
    }
}

/// B h for a packed symmetric B.
#[inline]
fn sym_mul(b: &Packed, h: &[f64; PARAMS]) -> [f64; PARAMS] {
    let row = |i: [usize; PARAMS]| {
        b[i[0]].mul_add(
            h[0],
            b[i[1]].mul_add(
                h[1],
                b[i[2]].mul_add(h[2], b[i[3]].mul_add(h[3], b[i[4]] * h[4])),
            ),
        )
    };
    [
        row([0, 1, 2, 3, 4]),
        row([1, 5, 6, 7, 8]),
        row([2, 6, 9, 10, 11]),
        row([3, 7, 10, 12, 13]),
        row([4, 8, 11, 13, 14]),
    ]
}

/// The exact cost of the information `s` (one packed block per node), by factorisation.
fn direct_cost(leaf_cost: LeafCost, s: &[Packed]) -> f64 {
    let sum = |f: &dyn Fn(&Packed) -> Option<f64>| -> f64 {
        let mut t = 0.0;
        for b in s {
            match f(b) {
                Some(v) => t += v,
                None => return f64::INFINITY,
            }
        }
        t
    };
    let trace = || sum(&|b| packed::trace_inverse(b, 0.0));
    match leaf_cost {
        LeafCost::Trace => trace(),
        LeafCost::Penalised(c) => trace() + c * diag_variance(s.iter().map(|s| DIAG.map(|k| s[k]))),
        LeafCost::LogDet => sum(&|b| packed::log_det(b, 0.0).map(|v| -v)),
        LeafCost::MaxEig => max_eig_cost(s.iter().copied()),
    }
}

/// max_j 1/λ_min(S_j), +∞ if a block is not positive definite.
fn max_eig_cost(blocks: impl Iterator<Item = Packed>) -> f64 {
    let mut worst: f64 = 0.0;
    for p in blocks {
        let m = packed::unpack(&p);
        let l = nalgebra::Matrix5::from_fn(|i, j| m[i][j])
            .symmetric_eigenvalues()
            .min();
        if !(l > 0.0 && l.is_finite()) {
            return f64::INFINITY;
        }
        worst = worst.max(1.0 / l);
    }
    worst
}

/// Population variance of all diagonal entries (two passes).
fn diag_variance<I: Iterator<Item = [f64; PARAMS]> + Clone>(diag: I) -> f64 {
    let (mut n, mut sum) = (0usize, 0.0);
    for d in diag.clone() {
        n += PARAMS;
        sum += d.iter().sum::<f64>();
    }
    if n == 0 {
        return 0.0;
    }
    let mean = sum / n as f64;
    let ss: f64 = diag
        .map(|d| d.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>())
        .sum();
    ss / n as f64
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
/// In coordinates whitened by base = L Lᵀ (h̃ = L⁻¹ h): α · Ā with Ā the mean of h̃ h̃ᵀ and
/// α = max h̃ᵀ Ā⁻¹ h̃ dominates every h̃ h̃ᵀ (h̃ᵀ (αĀ)⁻¹ h̃ ≤ 1 is h̃ h̃ᵀ ⪯ αĀ); when Ā is
/// singular the diagonal max ‖h̃‖₁ |h̃_a| (Cauchy–Schwarz) is used. C = L C̃ Lᵀ. The remaining
/// measurements of a subtree then add at most W · C to the node's information.
fn dominating_matrix<'a, I: Iterator<Item = &'a [f64; PARAMS]>>(
    hs: impl Fn() -> I,
    base: &Packed,
) -> Packed {
    let Some(l) = packed::cholesky(base, 0.0) else {
        // Without a whitening, dominate with ‖h‖² I.
        let c = hs()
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
    let count = hs().count() as f64;
    for h in hs() {
        packed::add_scaled(&mut mean, &packed::outer(&white(h)), 1.0 / count);
    }
    let c_white = match packed::inverse(&mean) {
        Some(mi) => {
            let mi = packed::doubled(&mi);
            // 1 + 1e-9: the bound must dominate despite rounding in the leverages.
            let alpha = hs()
                .map(|h| packed::dot(&mi, &packed::outer(&white(h))))
                .fold(0.0, f64::max)
                * (1.0 + 1e-9);
            let mut c = mean;
            c.iter_mut().for_each(|v| *v *= alpha);
            c
        }
        None => {
            let mut c = [0.0; 16];
            for h in hs() {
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
