//! The lower bounds of branch and bound: the tangent-plane bound ([`Tangent`]) with its
//! tables, looked up per node before any matrix work, and the dominating-matrix bound
//! ([`dominating_matrix`], evaluated by [`SearchTree::bound_at`]).

use super::kernel::diag_variance;
use super::lattice::Kids;
use super::{LeafCost, Scratch, SearchTree};
use crate::isa::dispatch;
use crate::model::PARAMS;
use crate::packed::{self, Packed, DIAG};
use crate::plan::{Best, PlanError, MAX_DEPTH, N_MOVES};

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
pub(super) struct Tangent {
    /// K: 2 Σ_j tr B_j (minus the variance part's constant).
    constant: f64,
    /// ⟨G, S_0⟩.
    pub(super) base: f64,
    /// q per position (0 where not reached).
    q: Vec<f64>,
    /// `rest[(k − 1) · positions + p]`: the largest Σ w_i q(p_i) over the k moves that follow
    /// position p at depth T − k (+∞ where not tabulated, which disables the bound there).
    rest: Vec<f64>,
}

/// The near tangent of the current node at depth T − 2: the tangent plane of the cost at a
/// point inside the node's subtree, which bounds each of the 24 leaf parents below it far more
/// tightly than the tables of [`Tangent`], whose point may lie many moves away.
#[derive(Debug, Clone)]
pub(super) struct Near {
    /// The tangent point per node.
    y: Vec<Packed>,
    /// Per node, the doubled G_j of the plane at `y`.
    g: Vec<Packed>,
    /// Per node, q_j(h) = h_jᵀ G_j h_j as the coefficients of [`add_quadratic_forms`].
    forms: Vec<[f64; 15]>,
    /// K − ⟨G, S_(T−2)⟩.
    head: f64,
    /// `None` until set up at the current node; then whether the plane exists.
    pub(super) ready: Option<bool>,
}

impl Near {
    pub(super) fn new(nodes: usize) -> Self {
        Self {
            y: vec![[0.0; 16]; nodes],
            g: vec![[0.0; 16]; nodes],
            forms: vec![[0.0; 15]; nodes],
            head: 0.0,
            ready: None,
        }
    }
}

impl SearchTree {
    /// True when this tree's searches use the tangent-plane bounds.
    pub(super) fn uses_tangents(&self) -> bool {
        // Below T = 4 building the tables costs more than the leaves they would skip.
        self.branch_and_bound && self.horizon >= 4 && self.has_tangents()
    }

    /// True when this tree's searches bound the leaf parents below each node at depth T − 2
    /// with that node's near tangent (see [`Near`]).
    pub(super) fn uses_near(&self) -> bool {
        self.branch_and_bound && self.has_tangents()
    }

    /// The mean of h_j h_jᵀ over the 24 children of position `p`, per node (made on first use).
    fn spread(&self, p: usize) -> &[Packed] {
        self.spread[p].get_or_init(|| {
            let m = self.nodes;
            let kids = &self.children[p * N_MOVES..(p + 1) * N_MOVES];
            (0..m)
                .map(|j| {
                    let mut acc = [0.0; 16];
                    for &c in kids {
                        let h = &self.grad[c as usize * m + j];
                        packed::add_scaled(&mut acc, &packed::outer(h), 1.0 / N_MOVES as f64);
                    }
                    acc
                })
                .collect()
        })
    }

    /// Set up the near tangent of the node at depth `d` = T − 2 of the current path, at the
    /// point Y_j = S_j + (w_(T−1) + w_T) · the mean of h_j h_jᵀ over the node's children (the
    /// information of a typical two-move continuation). False where some Y_j is singular.
    pub(super) fn near_setup(&self, sc: &mut Scratch, d: usize) -> bool {
        let m = self.nodes;
        let spread = self.spread(self.parent(sc, d));
        let w = self.weights[d + 1] + self.weights[d + 2];
        let s = &sc.sums[d * m..(d + 1) * m];
        let near = &mut sc.near;
        for ((y, s), c) in near.y.iter_mut().zip(s).zip(spread) {
            *y = *s;
            packed::add_scaled(y, c, w);
        }
        let Some(constant) = self.plane(&near.y, &mut near.g) else {
            return false;
        };
        let lin: f64 = near.g.iter().zip(s).map(|(g, s)| packed::dot(g, s)).sum();
        near.head = constant - lin;
        for ((form, g), &k) in near.forms.iter_mut().zip(&near.g).zip(&self.inv_sd) {
            *form = forms_of(g, k);
        }
        true
    }

    dispatch! {
        /// The near tangent's lower bound on every leaf below `child`, the position the move at
        /// depth `d` = T − 2 reaches (after [`SearchTree::near_setup`] at that depth):
        /// K − ⟨G, S⟩ − w_(T−1) q(child) − w_T max q over the feasible last moves.
        pub(super) fn near_bound / near_bound_avx2 / near_bound_portable
            (&self, sc: &mut Scratch, d: usize, child: usize) -> f64 = near_bound_body by self.isa
    }

    #[inline(always)]
    fn near_bound_body(&self, sc: &mut Scratch, d: usize, child: usize) -> f64 {
        let m = self.nodes;
        let near = &sc.near;
        // Plain loops: an iterator's fold would be compiled without this copy's FMA.
        let mut q = 0.0;
        for (j, form) in near.forms.iter().enumerate() {
            q += quadratic_form(form, &self.grad[child * m + j]);
        }
        // The leaves' parent: `child`, or the next agent's start where the last move is its own.
        let parent = if (d + 1) % self.steps == 0 {
            (d + 1) / self.steps * self.npos
        } else {
            child
        };
        let kids = self.kids_of(&mut sc.kids, parent);
        let near = &sc.near;
        let mut acc = [0.0; N_MOVES];
        for (form, k) in near.forms.iter().zip(kids) {
            add_quadratic_forms(form, k, &mut acc);
        }
        // Without a mask every leaf is feasible, or feasibility depends on the path: the
        // maximum over all 24 then bounds the feasible ones.
        let slot = self.leaf_slot[parent] as usize;
        let mask = self.leaf_mask.get(slot).copied().unwrap_or(u32::MAX);
        let top = (0..N_MOVES)
            .filter(|&c| mask >> c & 1 == 1)
            .map(|c| acc[c])
            .fold(f64::NEG_INFINITY, f64::max);
        near.head - self.weights[d + 1] * q - self.weights[d + 2] * top
    }

    /// True when the criterion has tangent-plane bounds (A-optimal and penalised costs).
    fn has_tangents(&self) -> bool {
        self.horizon >= 2
            && matches!(
                self.leaf_cost,
                LeafCost::Trace | LeafCost::Penalised(_) | LeafCost::LogDet
            )
    }

    /// The greedy continuation of first move `first`: each later move minimises the cost of the
    /// partial plan (ties to the smaller move).
    fn greedy_from(&self, first: u8) -> [u8; MAX_DEPTH] {
        let mut sc = self.scratch();
        self.descend(&mut sc, 0, first);
        for d in 1..self.horizon {
            let mut choice = (f64::INFINITY, 0u8);
            for m in 0..N_MOVES as u8 {
                if !self.allowed(&sc, d, self.child(&sc, d, m)) {
                    continue;
                }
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
    pub(super) fn local_tangent(&self, first: u8) -> Option<&Tangent> {
        self.local[first as usize]
            .get_or_init(|| {
                let path = self.greedy_from(first);
                self.tangent(&path[..self.horizon], 1)
            })
            .as_ref()
    }

    /// The tangent bound at the first incumbent any search was given (built on first use).
    pub(super) fn global_tangent(&self, incumbent: &Best) -> Option<&Tangent> {
        if incumbent.len != self.horizon {
            return None;
        }
        self.global
            .get_or_init(|| self.tangent(incumbent.moves(), 0))
            .as_ref()
    }

    dispatch! {
        /// The tangent bound at the leaf of the full plan `point`, tabulated for the subtree of
        /// its first `start` moves (0: the whole tree). `None` where the leaf's information is
        /// singular.
        fn tangent / tangent_avx2 / tangent_portable
            (&self, point: &[u8], start: usize) -> Option<Tangent> = tangent_body by self.isa
    }

    #[inline(always)]
    fn tangent_body(&self, point: &[u8], start: usize) -> Option<Tangent> {
        let (t, m) = (self.horizon, self.nodes);
        if point.len() != t || start > t {
            return None;
        }
        let mut sc = self.scratch();
        for (d, &mv) in point.iter().enumerate() {
            self.descend(&mut sc, d, mv);
        }
        let x0 = &sc.sums[t * m..(t + 1) * m];
        let mut gd = vec![[0.0; 16]; m];
        let constant = self.plane(x0, &mut gd)?;
        let base = gd
            .iter()
            .zip(&self.base)
            .map(|(g, s)| packed::dot(g, s))
            .sum();
        // Tiers of positions reachable from the start in exactly i moves; at a depth where the
        // next agent's moves begin, the children are those of that agent's start.
        let npos = self.positions();
        let p0 = sc.pos[start] as usize;
        let levels = t - start;
        let parents_at = |d: usize, tier: &[u32]| -> Vec<u32> {
            if d % self.steps == 0 {
                vec![(d / self.steps * self.npos) as u32]
            } else {
                tier.to_vec()
            }
        };
        let mut tiers: Vec<Vec<u32>> = vec![vec![p0 as u32]];
        let mut mark = vec![usize::MAX; npos];
        for i in 1..=levels {
            let mut next = Vec::new();
            for p in parents_at(start + i - 1, &tiers[i - 1]) {
                for &c in &self.children[p as usize * N_MOVES..(p as usize + 1) * N_MOVES] {
                    if mark[c as usize] != i {
                        mark[c as usize] = i;
                        next.push(c);
                    }
                }
            }
            tiers.push(next);
        }
        let forms: Vec<[f64; 15]> = gd
            .iter()
            .zip(&self.inv_sd)
            .map(|(g, &k)| forms_of(g, k))
            .collect();
        let mut q = vec![0.0; npos];
        let mut have = vec![false; npos];
        for &p in tiers.iter().flatten() {
            let p = p as usize;
            if !have[p] {
                have[p] = true;
                // A plain loop: an iterator's fold would be compiled without this copy's FMA.
                let mut sum = 0.0;
                for (j, form) in forms.iter().enumerate() {
                    sum += quadratic_form(form, &self.grad[p * m + j]);
                }
                q[p] = sum;
            }
        }
        // The largest continuation over the feasible moves only: no search enters the others,
        // and a position with no feasible continuation gets −∞ (its bound is +∞).
        let mut rest = vec![f64::INFINITY; levels * npos];
        for k in 1..=levels {
            let w = self.weights[t - k + 1];
            let d = t - k;
            for &p in &tiers[levels - k] {
                let p = p as usize;
                let parent = if d % self.steps == 0 {
                    d / self.steps * self.npos
                } else {
                    p
                };
                let mut top = f64::NEG_INFINITY;
                for &c in &self.children[parent * N_MOVES..(parent + 1) * N_MOVES] {
                    let c = c as usize;
                    if !self.feasible[c] {
                        continue;
                    }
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

    /// The tangent plane of the cost at the information `x0` (one block per node): its constant
    /// K, returned, and per node the doubled G_j (off-diagonal entries twice, for
    /// [`packed::dot`]) written to `gd`, so that cost(X) ≥ K − Σ_j ⟨G_j, X_j⟩ for every X. The
    /// rounding of G and of the sums is covered by [`TANGENT_SAFETY`]. `None` where some block
    /// of `x0` is singular.
    #[inline(always)]
    fn plane(&self, x0: &[Packed], gd: &mut [Packed]) -> Option<f64> {
        // The penalised cost's Var(diag X) is a convex quadratic: its tangent (exact up to
        // Var(d − d₀) ≥ 0) adds a diagonal term to G.
        let penalty = match self.leaf_cost {
            LeafCost::Penalised(coef) => {
                let n = (x0.len() * PARAMS) as f64;
                let mean = x0
                    .iter()
                    .map(|x| DIAG.iter().map(|&k| x[k]).sum::<f64>())
                    .sum::<f64>()
                    / n;
                let var = diag_variance(x0.iter().map(|x| DIAG.map(|k| x[k])));
                Some((coef, n, mean, var))
            }
            _ => None,
        };
        let mut constant = 0.0;
        for (x, out) in x0.iter().zip(gd.iter_mut()) {
            let b = packed::inverse(x)?;
            let (mut g, mut allow) = if self.leaf_cost == LeafCost::LogDet {
                // −log det X ≥ n + log det B − ⟨B, X⟩ for every B ≻ 0 (log λ ≤ λ − 1 for the
                // eigenvalues λ of BX): with G = B the bound is linear in X like the trace's.
                constant += PARAMS as f64 + packed::log_det(&b, 0.0)?;
                (b, DIAG.map(|k| b[k].abs()))
            } else {
                constant += 2.0 * DIAG.iter().map(|&k| b[k]).sum::<f64>();
                let sq = packed::square(&b);
                (sq, DIAG.map(|k| sq[k].abs()))
            };
            if let Some((coef, n, mean, _)) = penalty {
                for (a, &k) in DIAG.iter().enumerate() {
                    let e = coef * 2.0 / n * (x[k] - mean);
                    g[k] -= e;
                    allow[a] += e.abs();
                }
            }
            for (a, &k) in DIAG.iter().enumerate() {
                g[k] += TANGENT_SAFETY * allow[a];
            }
            *out = packed::doubled(&g);
        }
        if let Some((coef, _, _, var)) = penalty {
            constant -= coef * var;
        }
        constant -= TANGENT_SAFETY * constant.abs();
        Some(constant)
    }

    /// Point the scratch's tangent bounds at the global one (if any) and the local one of
    /// `first` (if any), both at depth 0.
    pub(super) fn set_tangents<'a>(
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
    pub(super) fn tangent_step(&self, sc: &mut Scratch, d: usize, child: usize) -> f64 {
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
    pub(super) fn tangent_bound(&self, sc: &Scratch, d: usize) -> f64 {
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

    /// Lower bound on every leaf below depth `d` of the current path: the cost of
    /// S_d + W_d,j, W_d,j the weighted sum of the dominating matrices C ⪰ h hᵀ of the moves
    /// after depth d (per agent and move, over the positions that move can reach). Valid because
    /// the costs are decreasing in the Loewner order.
    pub(super) fn bound_at(&self, sc: &Scratch, d: usize) -> f64 {
        let nodes = self.nodes;
        let s = &sc.sums[d * nodes..(d + 1) * nodes];
        let shift = self.shift();
        let mut t = 0.0;
        for j in 0..nodes {
            let shifted = with_added(&s[j], &shift[d * nodes + j], 1.0);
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
            if !self.allowed(&sc, i, self.child(&sc, i, m)) {
                return Ok(f64::INFINITY);
            }
            self.walk(&mut sc, i, m);
        }
        let mut lb = self.bound_at(&sc, d);
        if prefix.len() > d {
            let child = self.child(&sc, d, prefix[d]);
            if !self.allowed(&sc, d, child) {
                return Ok(f64::INFINITY);
            }
            lb = lb.max(self.tangent_step(&mut sc, d, child));
        } else {
            lb = lb.max(self.tangent_bound(&sc, d));
        }
        Ok(lb)
    }

    /// The near tangent's bound on the leaves under `prefix`, a path to a leaf parent (T − 1
    /// moves), as the search evaluates it; `None` where it does not apply.
    #[cfg(test)]
    pub(crate) fn near_bound_at(&self, prefix: &[u8]) -> Option<f64> {
        if !self.uses_near() || prefix.len() + 1 != self.horizon {
            return None;
        }
        let mut sc = self.scratch();
        let d = self.horizon - 2;
        for (i, &m) in prefix[..d].iter().enumerate() {
            self.descend(&mut sc, i, m);
        }
        let child = self.child(&sc, d, prefix[d]);
        self.near_setup(&mut sc, d)
            .then(|| self.near_bound(&mut sc, d, child))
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
            let child = self.child(&sc, d, m);
            lb = self.tangent_step(&mut sc, d, child);
            sc.pos[d + 1] = child as u32;
        }
        Some(lb)
    }
}

/// The coefficients of h ↦ hᵀ G h for a doubled packed G, with h = (h₀, κ, h₂, h₃, h₄): the K
/// component of every h of a node is its constant κ = 1/σ (see [`add_quadratic_forms`]).
fn forms_of(g: &Packed, kappa: f64) -> [f64; 15] {
    let e = |a: usize, b: usize| g[packed::idx(a, b)];
    [
        e(0, 0),
        e(0, 2),
        e(0, 3),
        e(0, 4),
        e(0, 1) * kappa,
        e(2, 2),
        e(2, 3),
        e(2, 4),
        e(1, 2) * kappa,
        e(3, 3),
        e(3, 4),
        e(1, 3) * kappa,
        e(4, 4),
        e(1, 4) * kappa,
        e(1, 1) * kappa * kappa,
    ]
}

/// hᵀ G h by Horner's rule on the coefficients of [`forms_of`] (h's K component is their κ).
#[inline(always)]
fn quadratic_form(f: &[f64; 15], h: &[f64; PARAMS]) -> f64 {
    let [h0, _, h2, h3, h4] = *h;
    let t0 = f[0].mul_add(
        h0,
        f[1].mul_add(h2, f[2].mul_add(h3, f[3].mul_add(h4, f[4]))),
    );
    let t2 = f[5].mul_add(h2, f[6].mul_add(h3, f[7].mul_add(h4, f[8])));
    let t3 = f[9].mul_add(h3, f[10].mul_add(h4, f[11]));
    let t4 = f[12].mul_add(h4, f[13]);
    h0.mul_add(t0, h2.mul_add(t2, h3.mul_add(t3, h4.mul_add(t4, f[14]))))
}

/// acc[c] += hᵀ G h for the 24 children c of a parent (h in the [`Kids`] layout), by
/// [`quadratic_form`]: 14 fused multiply-adds per child, vectorised over the children.
#[inline(always)]
fn add_quadratic_forms(f: &[f64; 15], k: &Kids, acc: &mut [f64; N_MOVES]) {
    let [h0, h2, h3, h4] = k;
    for c in 0..N_MOVES {
        // The K component (index 1) is folded into the coefficients; its slot is not read.
        acc[c] += quadratic_form(f, &[h0[c], 0.0, h2[c], h3[c], h4[c]]);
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
/// In coordinates whitened by base = L Lᵀ (h̃ = L⁻¹ h): α · Ā with Ā the mean of h̃ h̃ᵀ and
/// α = max h̃ᵀ Ā⁻¹ h̃ dominates every h̃ h̃ᵀ (h̃ᵀ (αĀ)⁻¹ h̃ ≤ 1 is h̃ h̃ᵀ ⪯ αĀ); when Ā is
/// singular the diagonal max ‖h̃‖₁ |h̃_a| (Cauchy–Schwarz) is used. C = L C̃ Lᵀ. The remaining
/// measurements of a subtree then add at most W · C to the node's information.
pub(super) fn dominating_matrix<'a, I: Iterator<Item = &'a [f64; PARAMS]>>(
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
