//! The arithmetic of a search: one move down the tree ([`SearchTree::descend`], with
//! Sherman–Morrison on the fast path), the cost of a partial plan, and the leaf kernel that
//! scores the 24 leaves under a last-level node at once, with the direct factorisations it
//! falls back on.

use super::lattice::{Kids, KID_PARAMS};
use super::{LeafCost, Scratch, SearchTree};
use crate::isa::dispatch;
use crate::model::PARAMS;
use crate::packed::{self, Packed, DIAG, UNPACK};
use crate::plan::{Best, N_MOVES};

/// A rank-one leaf update that keeps less than this fraction of the parent's tr B has lost too
/// many digits to cancellation; that leaf is recomputed by a direct factorisation.
const CANCELLATION: f64 = 1e-6;
/// A Sherman–Morrison step with w hᵀBh above this loses digits; the inverse is refactorised.
const SHERMAN_MORRISON_LIMIT: f64 = 1e6;

impl SearchTree {
    dispatch! {
        /// Apply move `m` at depth `d` (the (d+1)-th move), filling depth d + 1.
        pub(super) fn descend / descend_avx2 / descend_portable
            (&self, sc: &mut Scratch, d: usize, m: u8) = descend_body by self.isa
    }

    dispatch! {
        /// Score the feasible children `moves` of the node at depth T − 1 of the current path
        /// as leaves and fold them into `best`.
        pub(super) fn leaves / leaves_avx2 / leaves_portable
            (&self, sc: &mut Scratch, moves: std::ops::Range<usize>, best: &mut Option<Best>)
            = leaves_body by self.isa
    }

    #[inline(always)]
    fn descend_body(&self, sc: &mut Scratch, d: usize, m: u8) {
        let nodes = self.nodes;
        let child = self.child(sc, d, m);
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
        let logdet = self.leaf_cost == LeafCost::LogDet;
        for j in 0..nodes {
            let h = &self.grad[child * nodes + j];
            let b = &sc.invs[cur + j];
            let y = sym_mul(b, h);
            let u = h[0].mul_add(
                y[0],
                h[1].mul_add(y[1], h[2].mul_add(y[2], h[3].mul_add(y[3], h[4] * y[4]))),
            );
            let wu = w * u;
            if wu < SHERMAN_MORRISON_LIMIT {
                let f = w / (1.0 + wu);
                let mut nb = *b;
                for (k, &(a, c)) in UNPACK.iter().enumerate() {
                    nb[k] -= f * y[a] * y[c];
                }
                sc.invs[next + j] = nb;
                // Only the D-optimal cost reads the log dets (the others leave them stale).
                if logdet {
                    sc.logdets[next + j] = sc.logdets[cur + j] + wu.ln_1p();
                }
            } else {
                let s = &sc.sums[next + j];
                let (inv, ld) = match (packed::inverse(s), packed::log_det(s, 0.0)) {
                    (Some(i), Some(l)) => (i, l),
                    _ => (*b, sc.logdets[cur + j] + wu.ln_1p()),
                };
                sc.invs[next + j] = inv;
                sc.logdets[next + j] = ld;
            }
        }
    }

    /// The cost of the partial plan ending at depth `d` of the current path.
    pub(super) fn cost_at(&self, sc: &Scratch, d: usize) -> f64 {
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

    #[inline(always)]
    fn leaves_body(
        &self,
        sc: &mut Scratch,
        moves: std::ops::Range<usize>,
        best: &mut Option<Best>,
    ) {
        let d = self.horizon - 1;
        let costs = if self.fast.is_some() {
            self.leaf_costs_fast_body(sc, d)
        } else {
            self.leaf_costs_generic_body(sc, d)
        };
        // The first of the lowest costs is the lexicographically smallest of the siblings.
        let lower = |a: usize, b: usize| if costs[b] < costs[a] { b } else { a };
        let chosen = if !self.constrained {
            moves.reduce(lower)
        } else {
            let parent = self.parent(sc, d);
            let slot = self.leaf_slot[parent] as usize;
            match self.leaf_mask.get(slot) {
                Some(&mask) => moves.filter(|&c| mask >> c & 1 == 1).reduce(lower),
                None => moves
                    .filter(|&c| self.allowed(sc, d, self.children[parent * N_MOVES + c] as usize))
                    .reduce(lower),
            }
        };
        let Some(m) = chosen else {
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
    #[inline(always)]
    fn leaf_costs_fast_body(&self, sc: &mut Scratch, d: usize) -> [f64; N_MOVES] {
        let nodes = self.nodes;
        let w = self.weights[self.horizon];
        let parent = self.parent(sc, d);
        let kids = self.kids_of(&mut sc.kids, parent);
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
    #[inline(always)]
    fn leaf_costs_generic_body(&self, sc: &mut Scratch, d: usize) -> [f64; N_MOVES] {
        let nodes = self.nodes;
        let w = self.weights[self.horizon];
        let parent = self.parent(sc, d);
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
}

/// For each child c: u[c] = hᵀ B h and v[c] = ‖B h‖², h = (k[0][c], σ⁻¹, k[1][c], k[2][c],
/// k[3][c]). Straight loops over the 24 children with fused multiply-adds, so that they vectorise.
#[inline(always)]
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
#[inline(always)]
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
pub(super) fn diag_variance<I: Iterator<Item = [f64; PARAMS]> + Clone>(diag: I) -> f64 {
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
