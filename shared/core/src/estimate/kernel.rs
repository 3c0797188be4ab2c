//! The sums over one node's measurements that every fit and every information matrix is made
//! of: the objective ½ Σ r²/σ², the gradient Jᵀr/σ² and the Gauss–Newton matrix JᵀJ/σ²
//! (docs/architecture.md, the estimator).
//!
//! The positions are held one array per coordinate ([`Positions`]), and the sums run over
//! [`LANES`] measurements at a time, each lane with its own partial sums, added up in a fixed
//! order at the end. So the compiler can put the lanes into one vector register, and the result
//! depends only on the data and θ: the same for every caller, thread count or process. The
//! logarithm is the only call per measurement; the rest is straight-line arithmetic.
//!
//! With g = [−L, 1, c·(x − s)], L = log10 d, c = γ / (d² ln 10) the gradient of μ = K − γL, the
//! Gauss–Newton matrix needs fifteen sums: Σ L², Σ L, Σ L c u_a, Σ c u_a and Σ c² u_a u_b
//! (u = x − s), and the count for K. The gradient needs Σ r, Σ L r and Σ c u_a r.

use crate::isa::Isa;
use crate::model::MIN_DISTANCE;
use nalgebra::{Matrix5, Vector3, Vector5};
use std::f64::consts::LN_10;

/// Measurements summed side by side.
pub const LANES: usize = 4;

/// d² below this is clamped, as in [`crate::model::NodeParams::gradient`].
const MIN_D2: f64 = MIN_DISTANCE * MIN_DISTANCE;

/// Measurement positions, one array per coordinate.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Positions {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
}

impl Positions {
    /// No positions.
    pub fn new() -> Self {
        Self::default()
    }

    /// Append one position.
    pub fn push(&mut self, p: &Vector3<f64>) {
        self.x.push(p.x);
        self.y.push(p.y);
        self.z.push(p.z);
    }

    /// Number of positions.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// No position yet.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Position `i`.
    pub fn get(&self, i: usize) -> Vector3<f64> {
        Vector3::new(self.x[i], self.y[i], self.z[i])
    }

    /// Remove the first `k` positions (all of them if there are fewer) and return them.
    pub fn split_front(&mut self, k: usize) -> Positions {
        let k = k.min(self.len());
        Positions {
            x: self.x.drain(..k).collect(),
            y: self.y.drain(..k).collect(),
            z: self.z.drain(..k).collect(),
        }
    }
}

impl From<&[Vector3<f64>]> for Positions {
    fn from(ps: &[Vector3<f64>]) -> Self {
        let mut out = Self {
            x: Vec::with_capacity(ps.len()),
            y: Vec::with_capacity(ps.len()),
            z: Vec::with_capacity(ps.len()),
        };
        for p in ps {
            out.push(p);
        }
        out
    }
}

/// The objective, gradient and Gauss–Newton matrix at one θ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linearisation {
    /// ½ Σ r² / σ², r = y − μ.
    pub objective: f64,
    /// ∇ of the objective: −Σ g r / σ².
    pub gradient: Vector5<f64>,
    /// Σ g gᵀ / σ² (the information of the measurements at θ).
    pub gauss_newton: Matrix5<f64>,
}

/// [`LANES`] numbers, one per measurement of a block, with lane-wise arithmetic.
#[derive(Debug, Clone, Copy, PartialEq)]
struct V([f64; LANES]);

impl V {
    const ZERO: V = V([0.0; LANES]);

    #[inline(always)]
    fn splat(x: f64) -> V {
        V([x; LANES])
    }

    #[inline(always)]
    fn load(s: &[f64], i: usize) -> V {
        let mut out = [0.0; LANES];
        out.copy_from_slice(&s[i..i + LANES]);
        V(out)
    }

    /// Lanes `i..n` of `s`, the lanes past `n` set to `pad`.
    #[inline(always)]
    fn load_partial(s: &[f64], i: usize, n: usize, pad: f64) -> V {
        V(std::array::from_fn(
            |l| if i + l < n { s[i + l] } else { pad },
        ))
    }

    #[inline(always)]
    fn max(self, o: V) -> V {
        V(std::array::from_fn(|l| self.0[l].max(o.0[l])))
    }

    /// The sum of the lanes, in a fixed order.
    #[inline(always)]
    fn total(self) -> f64 {
        (self.0[0] + self.0[1]) + (self.0[2] + self.0[3])
    }

    /// ln of every lane, for positive normal finite lanes (d² ≥ [`MIN_D2`]).
    #[inline(always)]
    fn ln(self) -> V {
        V(std::array::from_fn(|l| ln(self.0[l])))
    }
}

macro_rules! lane_op {
    ($trait:ident, $f:ident, $op:tt) => {
        impl std::ops::$trait for V {
            type Output = V;
            #[inline(always)]
            fn $f(self, o: V) -> V {
                V(std::array::from_fn(|l| self.0[l] $op o.0[l]))
            }
        }
    };
}
lane_op!(Add, add, +);
lane_op!(Sub, sub, -);
lane_op!(Mul, mul, *);
lane_op!(Div, div, /);

impl std::ops::AddAssign for V {
    #[inline(always)]
    fn add_assign(&mut self, o: V) {
        *self = *self + o;
    }
}

/// The natural logarithm of a positive normal finite `x`, to within one unit in the last
/// place: fdlibm's algorithm (x = 2^k (1 + f), ln(1 + f) = 2 atanh(f / (2 + f)) by a degree-14
/// polynomial), written without branches or calls so that the lanes of a block vectorise. The
/// kernel's sums call nothing else per measurement.
#[inline(always)]
fn ln(x: f64) -> f64 {
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    const LG1: f64 = 6.666_666_666_666_735e-1;
    const LG2: f64 = 3.999_999_999_940_942e-1;
    const LG3: f64 = 2.857_142_874_366_239e-1;
    const LG4: f64 = 2.222_219_843_214_978_4e-1;
    const LG5: f64 = 1.818_357_216_161_805e-1;
    const LG6: f64 = 1.531_383_769_920_937_3e-1;
    const LG7: f64 = 1.479_819_860_511_658_6e-1;
    // x = 2^k · m with m in [√2/2, √2): adding the top word of 1 − √2/2 to the exponent field
    // carries into it exactly when the mantissa is at least √2. All in 64-bit lanes.
    let ix = x.to_bits().wrapping_add((0x3ff0_0000 - 0x3fe6_a09e) << 32);
    let m = f64::from_bits((ix & 0x000f_ffff_ffff_ffff) + (0x3fe6_a09e << 32));
    // k + 1023, made a float through the bits of 2^52 + (k + 1023).
    let biased = f64::from_bits(0x4330_0000_0000_0000 | (ix >> 52)) - 4_503_599_627_370_496.0;
    let dk = biased - 1023.0;
    let f = m - 1.0;
    let hfsq = 0.5 * f * f;
    let s = f / (2.0 + f);
    let z = s * s;
    let w = z * z;
    let t1 = w * (LG2 + w * (LG4 + w * LG6));
    let t2 = z * (LG1 + w * (LG3 + w * (LG5 + w * LG7)));
    s * (hfsq + (t2 + t1)) + dk * LN2_LO - hfsq + f + dk * LN2_HI
}

/// 1 / (2 ln 10): log10 d = ln d² · HALF_LOG10_E.
const HALF_LOG10_E: f64 = 0.5 / LN_10;

/// The geometry of one block at the position s of θ: L = log10 d and q (x − s), q = 1 / (d²
/// ln 10), so that ∂μ/∂s = γ q (x − s).
#[inline(always)]
fn geometry(theta: &Vector5<f64>, x: V, y: V, z: V) -> (V, [V; 3]) {
    let (ux, uy, uz) = (
        x - V::splat(theta[2]),
        y - V::splat(theta[3]),
        z - V::splat(theta[4]),
    );
    let d2 = (ux * ux + uy * uy + uz * uz).max(V::splat(MIN_D2));
    let log_d = d2.ln() * V::splat(HALF_LOG10_E);
    let q = V::splat(1.0) / (d2 * V::splat(LN_10));
    (log_d, [q * ux, q * uy, q * uz])
}

/// L = log10 d alone.
#[inline(always)]
fn log_distance(theta: &Vector5<f64>, x: V, y: V, z: V) -> V {
    let (ux, uy, uz) = (
        x - V::splat(theta[2]),
        y - V::splat(theta[3]),
        z - V::splat(theta[4]),
    );
    let d2 = (ux * ux + uy * uy + uz * uz).max(V::splat(MIN_D2));
    d2.ln() * V::splat(HALF_LOG10_E)
}

/// L = log10 d from one measurement position `x` to each of `points`, into `out` (as long as
/// `points`): the arithmetic of [`log_distance`] (d² = ‖p − x‖², clamped at [`MIN_D2`]), over
/// [`LANES`] points at a time. The start scan's sums ([`super::scan`]) add one measurement with
/// it.
pub(crate) fn log_distances(points: &Positions, x: &Vector3<f64>, out: &mut [f64]) {
    let n = points.len().min(out.len());
    let at = Vector5::new(0.0, 0.0, x.x, x.y, x.z);
    let full = n / LANES * LANES;
    let mut i = 0;
    while i < full {
        let l = log_distance(
            &at,
            V::load(&points.x, i),
            V::load(&points.y, i),
            V::load(&points.z, i),
        );
        out[i..i + LANES].copy_from_slice(&l.0);
        i += LANES;
    }
    if full < n {
        // Padding lanes 1 m from x, so that they stay finite; they are not written.
        let l = log_distance(
            &at,
            V::load_partial(&points.x, full, n, x.x + 1.0),
            V::load_partial(&points.y, full, n, x.y),
            V::load_partial(&points.z, full, n, x.z),
        );
        out[full..n].copy_from_slice(&l.0[..n - full]);
    }
}

/// One block of measurements: the coordinates, the RSS and, for the last block of a count that
/// is no multiple of [`LANES`], the weight of each lane (0 for padding).
#[derive(Debug, Clone, Copy)]
struct Block {
    x: V,
    y: V,
    z: V,
    rss: V,
    weight: Option<V>,
}

/// Visit the blocks of the first `n` measurements: the full ones, then one for the rest whose
/// padding lanes sit 1 m from the node (so that they stay finite) with weight 0. A macro, not a
/// closure, so that the sums stay in registers.
macro_rules! for_blocks {
    ($pos:expr, $rss:expr, $n:expr, $theta:expr, |$b:ident| $body:block) => {{
        let n: usize = $n;
        let (xs, ys, zs) = (&$pos.x[..n], &$pos.y[..n], &$pos.z[..n]);
        let rss: Option<&[f64]> = $rss;
        let full = n / LANES * LANES;
        let mut i = 0;
        while i < full {
            let $b = Block {
                x: V::load(xs, i),
                y: V::load(ys, i),
                z: V::load(zs, i),
                rss: rss.map_or(V::ZERO, |r| V::load(r, i)),
                weight: None,
            };
            $body
            i += LANES;
        }
        if full < n {
            let theta: &Vector5<f64> = $theta;
            let $b = Block {
                x: V::load_partial(xs, full, n, theta[2] + 1.0),
                y: V::load_partial(ys, full, n, theta[3]),
                z: V::load_partial(zs, full, n, theta[4]),
                rss: rss.map_or(V::ZERO, |r| V::load_partial(r, full, n, 0.0)),
                weight: Some(V(std::array::from_fn(|l| {
                    if full + l < n {
                        1.0
                    } else {
                        0.0
                    }
                }))),
            };
            $body
        }
    }};
}

/// The sums over one node's measurements at a position s, from which the objective, gradient
/// and Gauss–Newton matrix follow for every γ and K ([`Sums::linearisation`]): μ is linear in
/// (γ, K), and ∂μ/∂s = γ q (x − s) with q independent of γ. The residuals r⁰ = y − (K₀ − γ₀ L)
/// are taken at a reference (γ₀, K₀), the θ the sums were taken at, so that no sum cancels
/// near it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sums {
    /// The θ of the sums (its γ₀ and K₀ are the reference).
    pub theta: Vector5<f64>,
    /// Number of measurements.
    pub n: f64,
    /// Σ L.
    pub l: f64,
    /// Σ L².
    pub ll: f64,
    /// Σ r⁰.
    pub r: f64,
    /// Σ L r⁰.
    pub lr: f64,
    /// Σ (r⁰)².
    pub rr: f64,
    /// Σ q u_a.
    pub qu: [f64; 3],
    /// Σ L q u_a.
    pub lqu: [f64; 3],
    /// Σ q u_a r⁰.
    pub qur: [f64; 3],
    /// Σ q² u_a u_b, a ≤ b: xx, xy, xz, yy, yz, zz.
    pub qquu: [f64; 6],
}

/// Sums at θ ([`Sums`]) of the first min(positions, `rss`) measurements; without `rss`, the
/// residual sums are 0 (for the information alone).
pub fn sums(pos: &Positions, rss: Option<&[f64]>, theta: &Vector5<f64>) -> Sums {
    sums_with(Isa::detect(), pos, rss, theta)
}

/// [`sums`] with the instructions of `isa` (the same bits at another speed; see [`crate::isa`]).
#[allow(unsafe_code)]
pub fn sums_with(isa: Isa, pos: &Positions, rss: Option<&[f64]>, theta: &Vector5<f64>) -> Sums {
    #[cfg(target_arch = "x86_64")]
    if isa.avx2_fma() {
        // SAFETY: an `Isa` chooses AVX2 and FMA only on a CPU that has them.
        return unsafe { sums_avx2(pos, rss, theta) };
    }
    sums_body::<false>(pos, rss, theta)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(unsafe_code)]
unsafe fn sums_avx2(pos: &Positions, rss: Option<&[f64]>, theta: &Vector5<f64>) -> Sums {
    sums_body::<true>(pos, rss, theta)
}

/// `AVX`: add the blocks with [`sums_block_avx2`] (only ever true on a CPU that has AVX2 and FMA).
#[inline(always)]
#[allow(unsafe_code)]
fn sums_body<const AVX: bool>(pos: &Positions, rss: Option<&[f64]>, theta: &Vector5<f64>) -> Sums {
    let n = rss.map_or(pos.len(), |r| pos.len().min(r.len()));
    let mut s = [V::ZERO; 20];
    let residuals = rss.is_some();
    for_blocks!(pos, rss.map(|r| &r[..n]), n, theta, |b| {
        #[cfg(target_arch = "x86_64")]
        if AVX {
            // SAFETY: AVX is true only when called from `sums_avx2`, on a CPU with AVX2 and FMA.
            unsafe { sums_block_avx2(&mut s, theta, &b, residuals) };
        } else {
            sums_block_portable(&mut s, theta, &b, residuals);
        }
        #[cfg(not(target_arch = "x86_64"))]
        sums_block_portable(&mut s, theta, &b, residuals);
    });
    let t = s.map(V::total);
    Sums {
        theta: *theta,
        n: n as f64,
        l: t[0],
        ll: t[1],
        qu: [t[2], t[3], t[4]],
        lqu: [t[5], t[6], t[7]],
        qquu: [t[8], t[9], t[10], t[11], t[12], t[13]],
        r: t[14],
        lr: t[15],
        rr: t[16],
        qur: [t[17], t[18], t[19]],
    }
}

/// [`sums_block`] compiled with AVX2 and FMA. Not inlined: on their own, the block's lanes
/// vectorise cleanly, with the sums in memory, where inlined into the loop they were split
/// across registers.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline(never)]
#[allow(unsafe_code)]
unsafe fn sums_block_avx2(s: &mut [V; 20], theta: &Vector5<f64>, b: &Block, residuals: bool) {
    if residuals {
        sums_block::<true>(s, theta, b);
    } else {
        sums_block::<false>(s, theta, b);
    }
}

/// [`sums_block`] for the baseline instructions (not inlined, as [`sums_block_avx2`]).
#[inline(never)]
fn sums_block_portable(s: &mut [V; 20], theta: &Vector5<f64>, b: &Block, residuals: bool) {
    if residuals {
        sums_block::<true>(s, theta, b);
    } else {
        sums_block::<false>(s, theta, b);
    }
}

/// Add one block to the sums (in the order of [`sums`]'s array). `RESIDUALS`: also the sums
/// with r⁰.
#[inline(always)]
fn sums_block<const RESIDUALS: bool>(s: &mut [V; 20], theta: &Vector5<f64>, b: &Block) {
    let (mut ld, [mut qx, mut qy, mut qz]) = geometry(theta, b.x, b.y, b.z);
    let mut r = b.rss - (V::splat(theta[1]) - V::splat(theta[0]) * ld);
    if let Some(w) = b.weight {
        (ld, qx, qy, qz, r) = (ld * w, qx * w, qy * w, qz * w, r * w);
    }
    s[0] += ld;
    s[1] += ld * ld;
    s[2] += qx;
    s[3] += qy;
    s[4] += qz;
    s[5] += ld * qx;
    s[6] += ld * qy;
    s[7] += ld * qz;
    s[8] += qx * qx;
    s[9] += qx * qy;
    s[10] += qx * qz;
    s[11] += qy * qy;
    s[12] += qy * qz;
    s[13] += qz * qz;
    if RESIDUALS {
        s[14] += r;
        s[15] += ld * r;
        s[16] += r * r;
        s[17] += qx * r;
        s[18] += qy * r;
        s[19] += qz * r;
    }
}

impl Sums {
    /// Objective, gradient and Gauss–Newton matrix at (γ, K, s), s the sums' position. With
    /// δγ = γ − γ₀, δK = K − K₀ the residuals are r = r⁰ − δK + δγ L.
    pub fn linearisation(&self, gamma: f64, k: f64, noise_var: f64) -> Linearisation {
        let inv = 1.0 / noise_var;
        let (dg, dk) = (gamma - self.theta[0], k - self.theta[1]);
        // Σ r², Σ L r, Σ r, Σ q u_a r.
        let rr = self.squares(dg, dk);
        let lr = self.lr - dk * self.l + dg * self.ll;
        let r = self.r - self.n * dk + dg * self.l;
        let qur: [f64; 3] =
            std::array::from_fn(|a| self.qur[a] - dk * self.qu[a] + dg * self.lqu[a]);
        Linearisation {
            objective: 0.5 * rr * inv,
            gradient: Vector5::new(lr, -r, -gamma * qur[0], -gamma * qur[1], -gamma * qur[2]) * inv,
            gauss_newton: self.gauss_newton(gamma) * inv,
        }
    }

    /// The objective alone at (γ, K, s): [`Sums::linearisation`]'s, bit for bit.
    pub fn objective(&self, gamma: f64, k: f64, noise_var: f64) -> f64 {
        0.5 * self.squares(gamma - self.theta[0], k - self.theta[1]) * (1.0 / noise_var)
    }

    /// Σ r² at γ₀ + δγ, K₀ + δK.
    #[inline]
    fn squares(&self, dg: f64, dk: f64) -> f64 {
        self.rr + self.n * dk * dk + self.ll * dg * dg - 2.0 * dk * self.r + 2.0 * dg * self.lr
            - 2.0 * dk * dg * self.l
    }

    /// Σ g gᵀ at (γ, s), g = [−L, 1, γ q u].
    fn gauss_newton(&self, gamma: f64) -> Matrix5<f64> {
        let mut h = Matrix5::zeros();
        h[(0, 0)] = self.ll;
        h[(0, 1)] = -self.l;
        h[(1, 1)] = self.n;
        for a in 0..3 {
            h[(0, 2 + a)] = -gamma * self.lqu[a];
            h[(1, 2 + a)] = gamma * self.qu[a];
        }
        let g2 = gamma * gamma;
        let mut idx = 0;
        for a in 0..3 {
            for b in a..3 {
                h[(2 + a, 2 + b)] = g2 * self.qquu[idx];
                idx += 1;
            }
        }
        for a in 0..5 {
            for b in 0..a {
                h[(a, b)] = h[(b, a)];
            }
        }
        h
    }
}

/// Objective, gradient and Gauss–Newton matrix at θ.
pub fn linearise(
    pos: &Positions,
    rss: &[f64],
    noise_var: f64,
    theta: &Vector5<f64>,
) -> Linearisation {
    sums(pos, Some(rss), theta).linearisation(theta[0], theta[1], noise_var)
}

/// The objective ½ Σ r²/σ² alone: the same number as [`linearise`]'s, bit for bit.
pub fn objective(pos: &Positions, rss: &[f64], noise_var: f64, theta: &Vector5<f64>) -> f64 {
    objective_with(Isa::detect(), pos, rss, noise_var, theta)
}

/// [`objective`] with the instructions of `isa` (the same bits; see [`crate::isa`]).
#[allow(unsafe_code)]
pub fn objective_with(
    isa: Isa,
    pos: &Positions,
    rss: &[f64],
    noise_var: f64,
    theta: &Vector5<f64>,
) -> f64 {
    #[cfg(target_arch = "x86_64")]
    if isa.avx2_fma() {
        // SAFETY: an `Isa` chooses AVX2 and FMA only on a CPU that has them.
        return unsafe { objective_avx2(pos, rss, noise_var, theta) };
    }
    objective_portable(pos, rss, noise_var, theta)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(unsafe_code)]
unsafe fn objective_avx2(
    pos: &Positions,
    rss: &[f64],
    noise_var: f64,
    theta: &Vector5<f64>,
) -> f64 {
    objective_body(pos, rss, noise_var, theta)
}

#[inline(never)]
fn objective_portable(pos: &Positions, rss: &[f64], noise_var: f64, theta: &Vector5<f64>) -> f64 {
    objective_body(pos, rss, noise_var, theta)
}

#[inline(always)]
fn objective_body(pos: &Positions, rss: &[f64], noise_var: f64, theta: &Vector5<f64>) -> f64 {
    let (gamma, k) = (V::splat(theta[0]), V::splat(theta[1]));
    let n = pos.len().min(rss.len());
    let mut s = V::ZERO;
    for_blocks!(pos, Some(&rss[..n]), n, theta, |b| {
        let ld = log_distance(theta, b.x, b.y, b.z);
        let mut r = b.rss - (k - gamma * ld);
        if let Some(w) = b.weight {
            r = r * w;
        }
        s += r * r;
    });
    0.5 * s.total() * (1.0 / noise_var)
}

/// The sums of [`Sums`] that do not involve the derivatives in s (Σ L, Σ L², Σ r⁰, Σ L r⁰,
/// Σ (r⁰)² and the count; the others are 0): all that the objective at the best γ and K for
/// the position of θ needs, at about a quarter of [`sums`]' arithmetic. The estimator keeps these
/// sums at its scan points from step to step ([`super::scan`]); the direct evaluation is their
/// yardstick in the tests.
#[cfg(test)]
pub fn linear_sums(pos: &Positions, rss: &[f64], theta: &Vector5<f64>) -> Sums {
    linear_sums_with(Isa::detect(), pos, rss, theta)
}

#[cfg(test)]
/// [`linear_sums`] with the instructions of `isa` (the same bits; see [`crate::isa`]).
#[allow(unsafe_code)]
pub fn linear_sums_with(isa: Isa, pos: &Positions, rss: &[f64], theta: &Vector5<f64>) -> Sums {
    #[cfg(target_arch = "x86_64")]
    if isa.avx2_fma() {
        // SAFETY: an `Isa` chooses AVX2 and FMA only on a CPU that has them.
        return unsafe { linear_sums_avx2(pos, rss, theta) };
    }
    linear_sums_portable(pos, rss, theta)
}

#[cfg(test)]
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(unsafe_code)]
unsafe fn linear_sums_avx2(pos: &Positions, rss: &[f64], theta: &Vector5<f64>) -> Sums {
    linear_sums_body(pos, rss, theta)
}

#[cfg(test)]
#[inline(never)]
fn linear_sums_portable(pos: &Positions, rss: &[f64], theta: &Vector5<f64>) -> Sums {
    linear_sums_body(pos, rss, theta)
}

#[cfg(test)]
#[inline(always)]
fn linear_sums_body(pos: &Positions, rss: &[f64], theta: &Vector5<f64>) -> Sums {
    let (gamma, k) = (V::splat(theta[0]), V::splat(theta[1]));
    let n = pos.len().min(rss.len());
    let mut s = [V::ZERO; 5];
    for_blocks!(pos, Some(&rss[..n]), n, theta, |b| {
        let mut ld = log_distance(theta, b.x, b.y, b.z);
        let mut r = b.rss - (k - gamma * ld);
        if let Some(w) = b.weight {
            (ld, r) = (ld * w, r * w);
        }
        s[0] += ld;
        s[1] += ld * ld;
        s[2] += r;
        s[3] += ld * r;
        s[4] += r * r;
    });
    let t = s.map(V::total);
    Sums {
        theta: *theta,
        n: n as f64,
        l: t[0],
        ll: t[1],
        r: t[2],
        lr: t[3],
        rr: t[4],
        qu: [0.0; 3],
        lqu: [0.0; 3],
        qur: [0.0; 3],
        qquu: [0.0; 6],
    }
}

/// The information Σ g gᵀ / σ² of measurements from `pos` of a node with parameters θ: the
/// same numbers as [`linearise`]'s Gauss–Newton matrix, bit for bit.
pub fn information(pos: &Positions, noise_var: f64, theta: &Vector5<f64>) -> Matrix5<f64> {
    sums(pos, None, theta).gauss_newton(theta[0]) * (1.0 / noise_var)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::NodeParams;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The kernel's logarithm against the standard library's, over the range of d² and beyond.
    #[test]
    fn logarithm_is_within_one_unit_in_the_last_place() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut worst = 0.0f64;
        for i in 0..200_000 {
            let x = if i < 100 {
                MIN_D2 * 2f64.powi(i)
            } else {
                10f64.powf(rng.random_range(-12.0..12.0))
            };
            let (got, want) = (ln(x), x.ln());
            let ulp = f64::from_bits(want.abs().to_bits() + 1) - want.abs();
            worst = worst.max((got - want).abs() / ulp);
        }
        assert!(ln(1.0) == 0.0 && ln(std::f64::consts::E) == 1.0);
        assert!(worst <= 1.0, "{worst} units in the last place");
    }

    /// The sums against the plain per-measurement formulas of the model, for every remainder
    /// of the lane blocks.
    #[test]
    fn sums_match_the_model_measurement_by_measurement() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let p = NodeParams {
            gamma: 6.7,
            k: -21.0,
            position: Vector3::new(10.0, -30.0, 3.0),
        };
        let theta = p.to_vector();
        for n in [0, 1, 2, 3, 4, 5, 7, 8, 13] {
            let xs: Vec<Vector3<f64>> = (0..n)
                .map(|_| {
                    Vector3::new(
                        rng.random_range(-100.0..100.0),
                        rng.random_range(-100.0..100.0),
                        rng.random_range(0.0..60.0),
                    )
                })
                .collect();
            let ys: Vec<f64> = (0..n).map(|_| rng.random_range(-70.0..-20.0)).collect();
            let pos = Positions::from(xs.as_slice());
            let v = 2.7;
            let lin = linearise(&pos, &ys, v, &theta);
            let mut obj = 0.0;
            let mut grad = Vector5::zeros();
            let mut h = Matrix5::zeros();
            for (x, y) in xs.iter().zip(&ys) {
                let r = y - p.mean_rss(x);
                let g = p.gradient(x);
                obj += 0.5 * r * r / v;
                grad -= g * r / v;
                h += g * g.transpose() / v;
            }
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * (1.0 + a.abs().max(b.abs()));
            assert!(close(lin.objective, obj), "n = {n}: objective");
            assert_eq!(
                objective(&pos, &ys, v, &theta),
                lin.objective,
                "n = {n}: objective alone"
            );
            let info = information(&pos, v, &theta);
            for a in 0..5 {
                assert!(close(lin.gradient[a], grad[a]), "n = {n}: gradient {a}");
                for b in 0..5 {
                    assert!(
                        close(lin.gauss_newton[(a, b)], h[(a, b)]),
                        "n = {n}: H {a} {b}"
                    );
                    assert_eq!(
                        lin.gauss_newton[(a, b)],
                        info[(a, b)],
                        "n = {n}: information"
                    );
                }
            }
        }
    }

    /// The sums and the objective compiled for AVX2 and FMA and the baseline copy agree bit
    /// for bit, for block counts with and without a partial last block. Skipped (with a line on
    /// stderr) on a CPU without AVX2 and FMA.
    #[test]
    fn both_instruction_sets_give_the_same_bits() {
        if !Isa::detect().avx2_fma() {
            eprintln!("skipped: this CPU has no AVX2 and FMA, so only the portable copy runs");
            return;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for n in [1, 3, 4, 9, 64, 1001] {
            let xs: Vec<Vector3<f64>> = (0..n)
                .map(|_| {
                    Vector3::new(
                        rng.random_range(-100.0..100.0),
                        rng.random_range(-100.0..100.0),
                        rng.random_range(0.0..60.0),
                    )
                })
                .collect();
            let ys: Vec<f64> = (0..n).map(|_| rng.random_range(-70.0..-20.0)).collect();
            let pos = Positions::from(xs.as_slice());
            let theta = Vector5::new(
                rng.random_range(5.0..10.0),
                rng.random_range(-30.0..-10.0),
                rng.random_range(-100.0..100.0),
                rng.random_range(-100.0..100.0),
                rng.random_range(0.0..10.0),
            );
            for rss in [Some(ys.as_slice()), None] {
                let a = sums_with(Isa::detect(), &pos, rss, &theta);
                let b = sums_with(Isa::PORTABLE, &pos, rss, &theta);
                assert_eq!(format!("{a:?}"), format!("{b:?}"), "n = {n}");
                let bits = |s: &Sums| {
                    [s.l, s.ll, s.r, s.lr, s.rr]
                        .into_iter()
                        .chain(s.qu)
                        .chain(s.lqu)
                        .chain(s.qquu)
                        .chain(s.qur)
                        .map(f64::to_bits)
                        .collect::<Vec<_>>()
                };
                assert_eq!(bits(&a), bits(&b), "n = {n}");
            }
            assert_eq!(
                objective_with(Isa::detect(), &pos, &ys, 2.5, &theta).to_bits(),
                objective_with(Isa::PORTABLE, &pos, &ys, 2.5, &theta).to_bits(),
                "n = {n}"
            );
            let a = linear_sums_with(Isa::detect(), &pos, &ys, &theta);
            let b = linear_sums_with(Isa::PORTABLE, &pos, &ys, &theta);
            assert_eq!(format!("{a:?}"), format!("{b:?}"), "n = {n}");
        }
    }

    #[test]
    fn linear_sums_are_the_full_sums_without_the_derivatives() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        for n in [1, 5, 30, 257] {
            let xs: Vec<Vector3<f64>> = (0..n)
                .map(|_| {
                    Vector3::new(
                        rng.random_range(-100.0..100.0),
                        rng.random_range(-100.0..100.0),
                        rng.random_range(11.0..60.0),
                    )
                })
                .collect();
            let ys: Vec<f64> = (0..n).map(|_| rng.random_range(-70.0..-20.0)).collect();
            let pos = Positions::from(xs.as_slice());
            let theta = Vector5::new(7.0, -20.0, 12.0, -40.0, 3.0);
            let full = sums(&pos, Some(&ys), &theta);
            let lin = linear_sums(&pos, &ys, &theta);
            // The same arithmetic in the same order: the same bits.
            for (a, b) in [
                (full.n, lin.n),
                (full.l, lin.l),
                (full.ll, lin.ll),
                (full.r, lin.r),
                (full.lr, lin.lr),
                (full.rr, lin.rr),
            ] {
                assert_eq!(a.to_bits(), b.to_bits(), "n = {n}");
            }
            // And the objective they give is the model's, measurement by measurement.
            let node = NodeParams::from_vector(&theta);
            let direct: f64 = xs
                .iter()
                .zip(&ys)
                .map(|(x, y)| (y - node.mean_rss(x)).powi(2))
                .sum::<f64>()
                * 0.5
                / 2.5;
            let got = lin.linearisation(theta[0], theta[1], 2.5).objective;
            assert!((got - direct).abs() <= 1e-10 * direct, "{got} vs {direct}");
        }
    }
}
