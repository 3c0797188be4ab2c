//! The lower bounds of branch and bound: the tangent-plane bound ([`Tangent`]) with its
//! tables, looked up per node before any matrix work, and the dominating-matrix bound
//! ([`dominating_matrix`], evaluated by [`SearchTree::bound_at`]).

use super::kernel::diag_variance;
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

impl SearchTree {
    /// True when this tree's searches use the tangent-plane bounds.
    pub(super) fn uses_tangents(&self) -> bool {
        // Below T = 4 building the tables costs more than the leaves they would skip.
        self.branch_and_bound && self.horizon >= 4 && self.has_tangents()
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
        let mut g = Vec::with_capacity(m);
        let mut allow = Vec::with_capacity(m);
        let mut constant = 0.0;
        for x in x0 {
            let b = packed::inverse(x)?;
            if self.leaf_cost == LeafCost::LogDet {
                // −log det X ≥ n + log det B − ⟨B, X⟩ for every B ≻ 0 (log λ ≤ λ − 1 for the
                // eigenvalues λ of BX): with G = B the bound is linear in X like the trace's.
                constant += PARAMS as f64 + packed::log_det(&b, 0.0)?;
                allow.push(DIAG.map(|k| b[k].abs()));
                g.push(b);
                continue;
            }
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
        let mut t = 0.0;
        for j in 0..nodes {
            let shifted = with_added(&s[j], &self.shift[d * nodes + j], 1.0);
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
