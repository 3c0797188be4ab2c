//! The paired tests the reports compare methods with: the Wilcoxon signed-rank test
//! ([`wilcoxon`]), the Holm–Bonferroni adjustment ([`holm`]), and the effect size beside each test:
//! the Hodges–Lehmann estimate of the paired shift with its distribution-free confidence interval
//! ([`hodges_lehmann`], and [`hodges_lehmann_ratio`] for the ratio of positive quantities that span
//! orders of magnitude). The descriptive statistics (quantiles, median, mean) are
//! `fimrh_core::stats`, which every report, summary and benchmark shares.

/// Why a test cannot be computed from its input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum StatsError {
    /// The two samples of a paired test differ in length.
    #[error("paired samples differ in length: {x} and {y}")]
    LengthMismatch {
        /// Length of the first sample.
        x: usize,
        /// Length of the second sample.
        y: usize,
    },
    /// A paired difference is NaN or infinite.
    #[error("paired difference {index} is not finite: {value}")]
    NonFinite {
        /// Its index.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// The exact distribution was asked for more nonzero differences than it is computed for.
    #[error("the exact signed-rank distribution is computed for at most {max} nonzero differences, not {n}")]
    TooLargeForExact {
        /// The number of nonzero differences.
        n: usize,
        /// [`MAX_EXACT`].
        max: usize,
    },
    /// The confidence level given to [`hodges_lehmann`] is not in (0, 1).
    #[error("confidence level {0} is not in (0, 1)")]
    InvalidConfidence(f64),
    /// [`hodges_lehmann`] was left no difference to estimate from.
    #[error("no nonzero paired difference (all {zeros} are zero)")]
    NoDifferences {
        /// The number of zero differences that were dropped.
        zeros: usize,
    },
    /// A value given to [`hodges_lehmann_ratio`] is not a positive finite number.
    #[error("value {index} of sample {sample} is not positive and finite: {value}")]
    NotPositive {
        /// 0 for the first sample, 1 for the second.
        sample: usize,
        /// Its index.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// A p-value given to [`holm`] is NaN or outside [0, 1].
    #[error("p-value {index} is not in [0, 1]: {value}")]
    InvalidPValue {
        /// Its index.
        index: usize,
        /// Its value.
        value: f64,
    },
}

/// How the signed-rank test treats differences of exactly zero (scipy's `zero_method`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ZeroMethod {
    /// Drop the zeros before ranking (Wilcoxon 1945; scipy's default). Identical results of two
    /// methods in a realization therefore carry no weight.
    #[default]
    Wilcox,
    /// Rank the zeros with the other differences, then leave them out of W+ and W− (Pratt
    /// 1959); the normal approximation's mean and variance lose the zeros' share (Cureton 1967).
    Pratt,
    /// Rank the zeros with the other differences and add half of each zero's rank to W+ and
    /// half to W−.
    Zsplit,
}

/// The alternative hypothesis about the differences d = x − y.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Alternative {
    /// d is not symmetric about 0.
    #[default]
    TwoSided,
    /// d tends to be negative (x below y).
    Less,
    /// d tends to be positive (x above y).
    Greater,
}

/// Where the signed-rank test's p-value comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WilcoxonMethod {
    /// scipy's rule: [`Asymptotic`](Self::Asymptotic) for more than 50 pairs (zeros
    /// included); else [`Exact`](Self::Exact) if the nonzero |d| have no ties and no d is
    /// zero, or if there are at most 13 pairs; else [`Asymptotic`](Self::Asymptotic).
    #[default]
    Auto,
    /// The exact distribution of W+ given the ranks: each of the 2ⁿ sign patterns of the
    /// ranked nonzero differences equally likely. Without ties or zeros this is the classic
    /// exact null distribution (scipy's `method="exact"`); with them it is the distribution of
    /// scipy's sign-flip permutation test over all 2ⁿ patterns (its `PermutationMethod`, which
    /// `auto` picks for at most 13 pairs), not scipy's `"exact"`, which rounds a tied W+.
    Exact,
    /// The normal approximation of W+, with the variance corrected for ties (and for zeros
    /// under [`ZeroMethod::Pratt`]), and the continuity correction if asked for.
    Asymptotic,
}

/// Options of [`wilcoxon`]. The default is scipy 1.17's `wilcoxon(x, y)`: zeros dropped, no
/// continuity correction, two-sided, automatic choice of the distribution.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WilcoxonOptions {
    /// The treatment of zero differences.
    pub zero_method: ZeroMethod,
    /// The continuity correction of the normal approximation: W+ moves ½ toward its mean
    /// under the two-sided alternative (by ½ down under `Greater`, ½ up under `Less`). The
    /// exact distribution ignores it.
    pub correction: bool,
    /// The alternative hypothesis.
    pub alternative: Alternative,
    /// The distribution of the p-value.
    pub method: WilcoxonMethod,
}

/// The result of a signed-rank test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wilcoxon {
    /// The differences that were ranked: all pairs, less the zeros under [`ZeroMethod::Wilcox`].
    pub n: usize,
    /// The differences that are exactly zero.
    pub zeros: usize,
    /// Whether two nonzero differences have the same absolute value.
    pub ties: bool,
    /// The sum of the (mid-)ranks of the positive differences (plus half the zeros' ranks under
    /// [`ZeroMethod::Zsplit`]).
    pub w_plus: f64,
    /// The same sum over the negative differences.
    pub w_minus: f64,
    /// The alternative that `p` is for.
    pub alternative: Alternative,
    /// The distribution `p` comes from: `Exact` or `Asymptotic`, never `Auto`.
    pub method: WilcoxonMethod,
    /// The normal approximation's z = (W+ − mean [∓ ½]) / sd, signed; `None` for `Exact`.
    pub z: Option<f64>,
    /// The p-value.
    pub p: f64,
}

impl Wilcoxon {
    /// scipy's reported statistic: min(W+, W−) for the two-sided alternative, W+ otherwise.
    pub fn statistic(&self) -> f64 {
        match self.alternative {
            Alternative::TwoSided => self.w_plus.min(self.w_minus),
            _ => self.w_plus,
        }
    }
}

/// The most nonzero differences for which [`WilcoxonMethod::Exact`] is computed (its cost grows
/// as n³; `Auto` uses it only up to 50 pairs).
pub const MAX_EXACT: usize = 400;

/// The Wilcoxon signed-rank test of paired samples: is the distribution of d = x − y symmetric
/// about zero?
///
/// The |d| are ranked with mid-ranks for ties (ties and zeros are detected by exact
/// floating-point equality); W+ and W− are the rank sums of the positive and negative d. The
/// p-value follows scipy 1.17's `scipy.stats.wilcoxon`: zero handling, continuity correction,
/// alternative and method as in [`WilcoxonOptions`], whose default is scipy's default call.
/// The two-sided p is min(1, 2·min(P(W+ ≤ w), P(W+ ≥ w))) under the exact distribution and
/// erfc(|z|/√2) under the normal approximation, with
///
/// ```text
/// mean = n(n+1)/4,  var = n(n+1)(2n+1)/24 − Σ_g (t_g³ − t_g)/48
/// ```
///
/// over the tie groups g of the nonzero |d| (of all |d| under [`ZeroMethod::Zsplit`], as
/// scipy), and for [`ZeroMethod::Pratt`] with n_z(n_z+1)/4 and n_z(n_z+1)(2n_z+1)/24 taken off
/// for the n_z zeros.
///
/// Where no nonzero difference is left, the p-value is 1 whatever the method (the exact
/// distribution is a point mass); scipy gives 1 as well for up to 13 pairs, and NaN for more.
pub fn wilcoxon(x: &[f64], y: &[f64], options: WilcoxonOptions) -> Result<Wilcoxon, StatsError> {
    if x.len() != y.len() {
        return Err(StatsError::LengthMismatch {
            x: x.len(),
            y: y.len(),
        });
    }
    let d: Vec<f64> = x.iter().zip(y).map(|(a, b)| a - b).collect();
    signed_rank(&d, options)
}

/// [`wilcoxon`] on the paired differences `d` themselves (the one-sample signed-rank test of
/// symmetry about zero).
pub fn signed_rank(d: &[f64], options: WilcoxonOptions) -> Result<Wilcoxon, StatsError> {
    if let Some((index, &value)) = d.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(StatsError::NonFinite { index, value });
    }
    let zeros = d.iter().filter(|v| **v == 0.0).count();
    let ranked: Vec<f64> = match options.zero_method {
        ZeroMethod::Wilcox => d.iter().copied().filter(|v| *v != 0.0).collect(),
        ZeroMethod::Pratt | ZeroMethod::Zsplit => d.to_vec(),
    };
    let n = ranked.len();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| ranked[a].abs().total_cmp(&ranked[b].abs()));
    // Twice the mid-rank, an integer: the group at sorted places i..=j has mid-rank (i+j)/2 + 1.
    let mut rank2 = vec![0usize; n];
    let mut ties = false;
    // Σ (t³ − t) over the tie groups the variance is corrected for.
    let mut tie_term = 0.0;
    let mut i = 0;
    while i < n {
        let a = ranked[order[i]].abs();
        let mut j = i;
        while j + 1 < n && ranked[order[j + 1]].abs() == a {
            j += 1;
        }
        for &k in &order[i..=j] {
            rank2[k] = i + j + 2;
        }
        let t = (j - i + 1) as f64;
        if a != 0.0 {
            ties |= j > i;
            tie_term += t * t * t - t;
        } else if options.zero_method == ZeroMethod::Zsplit {
            tie_term += t * t * t - t;
        }
        i = j + 1;
    }
    let sum2 = |keep: fn(f64) -> bool| -> usize {
        ranked
            .iter()
            .zip(&rank2)
            .filter(|(v, _)| keep(**v))
            .map(|(_, r)| r)
            .sum()
    };
    let (plus2, minus2, zero2) = (sum2(|v| v > 0.0), sum2(|v| v < 0.0), sum2(|v| v == 0.0));
    let half_zero = match options.zero_method {
        ZeroMethod::Zsplit => zero2 as f64 / 4.0,
        _ => 0.0,
    };
    let w_plus = plus2 as f64 / 2.0 + half_zero;
    let w_minus = minus2 as f64 / 2.0 + half_zero;
    let nonzero = d.len() - zeros;
    let method = match options.method {
        _ if nonzero == 0 => WilcoxonMethod::Exact,
        WilcoxonMethod::Auto if d.len() > 50 => WilcoxonMethod::Asymptotic,
        WilcoxonMethod::Auto if (!ties && zeros == 0) || d.len() <= 13 => WilcoxonMethod::Exact,
        WilcoxonMethod::Auto => WilcoxonMethod::Asymptotic,
        m => m,
    };
    let alternative = options.alternative;
    let (z, p) = match method {
        WilcoxonMethod::Exact => {
            if nonzero > MAX_EXACT {
                return Err(StatsError::TooLargeForExact {
                    n: nonzero,
                    max: MAX_EXACT,
                });
            }
            let weights: Vec<usize> = ranked
                .iter()
                .zip(&rank2)
                .filter(|(v, _)| **v != 0.0)
                .map(|(_, r)| *r)
                .collect();
            let pmf = subset_sum_pmf(&weights);
            let lo: f64 = pmf[..=plus2].iter().sum();
            let hi: f64 = pmf[plus2..].iter().sum();
            let p = match alternative {
                Alternative::TwoSided => (2.0 * lo.min(hi)).min(1.0),
                Alternative::Less => lo,
                Alternative::Greater => hi,
            };
            (None, p)
        }
        WilcoxonMethod::Auto | WilcoxonMethod::Asymptotic => {
            let nf = n as f64;
            let mut mean = nf * (nf + 1.0) / 4.0;
            let mut var = nf * (nf + 1.0) * (2.0 * nf + 1.0) / 24.0;
            if options.zero_method == ZeroMethod::Pratt {
                let nz = zeros as f64;
                mean -= nz * (nz + 1.0) / 4.0;
                var -= nz * (nz + 1.0) * (2.0 * nz + 1.0) / 24.0;
            }
            var -= tie_term / 48.0;
            let shift = if options.correction {
                match alternative {
                    Alternative::TwoSided => 0.5 * sign(w_plus - mean),
                    Alternative::Greater => 0.5,
                    Alternative::Less => -0.5,
                }
            } else {
                0.0
            };
            let z = (w_plus - mean - shift) / var.sqrt();
            let p = match alternative {
                Alternative::TwoSided => libm::erfc(z.abs() / std::f64::consts::SQRT_2).min(1.0),
                Alternative::Greater => 0.5 * libm::erfc(z / std::f64::consts::SQRT_2),
                Alternative::Less => 0.5 * libm::erfc(-z / std::f64::consts::SQRT_2),
            };
            (Some(z), p)
        }
    };
    Ok(Wilcoxon {
        n,
        zeros,
        ties,
        w_plus,
        w_minus,
        alternative,
        method,
        z,
        p,
    })
}

/// −1, 0 or 1 (numpy's `sign`; `f64::signum` gives ±1 at zero).
fn sign(v: f64) -> f64 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// P(U = u), u = 0 ..= Σ weights, for U the sum of the weights of a random subset, each weight
/// in it with probability ½ independently. Each value is a multiple of 2⁻ⁿ, exact in f64 while
/// the counts stay below 2⁵³ (for the ranks 1..=n, up to n = 50 at least).
fn subset_sum_pmf(weights: &[usize]) -> Vec<f64> {
    let total: usize = weights.iter().sum();
    let mut pmf = vec![0.0; total + 1];
    pmf[0] = 1.0;
    let mut top = 0;
    for &w in weights {
        top += w;
        for u in (w..=top).rev() {
            pmf[u] = 0.5 * (pmf[u] + pmf[u - w]);
        }
        for v in &mut pmf[..w.min(top + 1)] {
            *v *= 0.5;
        }
    }
    pmf
}

/// Options of [`hodges_lehmann`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShiftOptions {
    /// Which differences the estimate and the interval are computed from, as the signed-rank
    /// test that they stand beside: under [`ZeroMethod::Wilcox`] the zero differences are
    /// dropped (R's `wilcox.test(conf.int = TRUE)` does the same); under
    /// [`ZeroMethod::Pratt`] and [`ZeroMethod::Zsplit`], whose tests rank the zeros, every
    /// difference is kept.
    pub zero_method: ZeroMethod,
    /// The confidence level asked for, in (0, 1).
    pub confidence: f64,
    /// Where the interval's ranks come from: `Auto` is [`Exact`](WilcoxonMethod::Exact) for
    /// at most 50 differences used (R's rule: exact below 50) and
    /// [`Asymptotic`](WilcoxonMethod::Asymptotic) above.
    pub method: WilcoxonMethod,
}

impl Default for ShiftOptions {
    /// Zeros dropped (the default test's treatment), 95 %, automatic choice of the ranks.
    fn default() -> Self {
        Self {
            zero_method: ZeroMethod::Wilcox,
            confidence: 0.95,
            method: WilcoxonMethod::Auto,
        }
    }
}

/// The Hodges–Lehmann estimate of a paired shift and its confidence interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shift {
    /// The number n of differences used (all, less the zeros under [`ZeroMethod::Wilcox`]).
    pub n: usize,
    /// The differences that are exactly zero.
    pub zeros: usize,
    /// The median of the n(n+1)/2 Walsh averages (the pseudo-median; R's `(pseudo)median`).
    pub estimate: f64,
    /// The interval's lower end, the Walsh average of rank `ranks.0`.
    pub low: f64,
    /// The interval's upper end, the Walsh average of rank `ranks.1`.
    pub high: f64,
    /// The 1-based ranks, among the ascending Walsh averages, of `low` and `high`:
    /// (k, n(n+1)/2 + 1 − k).
    pub ranks: (usize, usize),
    /// The interval's confidence: under `Exact`, the exact coverage 1 − 2·P(V ≤ k − 1) for the
    /// signed-rank statistic V of n untied differences, at least the level asked for except
    /// where n is too small to reach it (n ≤ 5 at 95 %: the interval is then the range of the
    /// differences); under `Asymptotic`, the normal approximation of that coverage.
    pub confidence: f64,
    /// The distribution the ranks come from: `Exact` or `Asymptotic`, never `Auto`.
    pub method: WilcoxonMethod,
}

/// The Hodges–Lehmann estimate of the centre of symmetry of the paired differences `d`, with
/// the distribution-free confidence interval that inverts the signed-rank test (Hodges &
/// Lehmann 1963; Bauer 1972; Hollander & Wolfe, *Nonparametric Statistical Methods*, §3.2–3.3;
/// R's `wilcox.test(d, conf.int = TRUE)`).
///
/// Of the n differences used (see [`ShiftOptions::zero_method`]), the estimate is the median
/// of the M = n(n+1)/2 Walsh averages (dᵢ + dⱼ)/2, i ≤ j. The interval is
/// [W₍ₖ₎, W₍M+1−k₎] of the ascending Walsh averages W₍₁₎ ≤ … ≤ W₍M₎:
///
/// - `Exact`: k is the smallest q with P(V ≤ q) ≥ α/2 (α = 1 − confidence), at least 1, for V
///   the signed-rank statistic of n untied differences under the null (each of the 2ⁿ sign
///   patterns equally likely); this is R's `qsignrank(α/2, n)` with its `if (qu == 0) qu <- 1`.
///   Since the number of Walsh averages below the true centre is distributed as V, the
///   interval covers the centre of any continuous symmetric distribution with probability
///   exactly 1 − 2·P(V ≤ k − 1) ([`Shift::confidence`]).
/// - `Asymptotic`: V is taken as normal with mean n(n+1)/4 and variance n(n+1)(2n+1)/24, with
///   the continuity correction: k = ⌈n(n+1)/4 − ½ − z₁₋α/₂ · sd⌉, at least 1. (For n > 50 R
///   inverts the normal statistic by root finding instead, which gives an interval between
///   Walsh averages; the order statistics here keep the interval's ends actual Walsh
///   averages, as Hollander & Wolfe's large-sample approximation does.)
///
/// With ties among the |dᵢ| the ranks are those of untied data, so the coverage is then
/// approximate (R switches to its normal approximation with a tie correction); where many
/// differences are equal the interval can be one point.
///
/// The Walsh averages are not formed: the k-th is found by bisection over the doubles, each
/// step counting the averages at most a value in O(n) over the sorted differences, so the
/// cost is O(n log n) whatever n.
pub fn hodges_lehmann(d: &[f64], options: ShiftOptions) -> Result<Shift, StatsError> {
    if let Some((index, &value)) = d.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(StatsError::NonFinite { index, value });
    }
    let confidence = options.confidence;
    if !(confidence > 0.0 && confidence < 1.0) {
        return Err(StatsError::InvalidConfidence(confidence));
    }
    let zeros = d.iter().filter(|v| **v == 0.0).count();
    let mut used: Vec<f64> = match options.zero_method {
        ZeroMethod::Wilcox => d.iter().copied().filter(|v| *v != 0.0).collect(),
        ZeroMethod::Pratt | ZeroMethod::Zsplit => d.to_vec(),
    };
    let n = used.len();
    if n == 0 {
        return Err(StatsError::NoDifferences { zeros });
    }
    used.sort_by(f64::total_cmp);
    let m = n * (n + 1) / 2;
    let estimate = if m % 2 == 1 {
        walsh_order_statistic(&used, m.div_ceil(2))
    } else {
        0.5 * walsh_order_statistic(&used, m / 2) + 0.5 * walsh_order_statistic(&used, m / 2 + 1)
    };
    let method = match options.method {
        WilcoxonMethod::Auto if n <= 50 => WilcoxonMethod::Exact,
        WilcoxonMethod::Auto => WilcoxonMethod::Asymptotic,
        other => other,
    };
    let half_alpha = (1.0 - confidence) / 2.0;
    let (k, achieved) = match method {
        WilcoxonMethod::Exact => {
            if n > MAX_EXACT {
                return Err(StatsError::TooLargeForExact { n, max: MAX_EXACT });
            }
            let ranks: Vec<usize> = (1..=n).collect();
            let pmf = subset_sum_pmf(&ranks);
            // R's qsignrank: the first q whose cumulative probability reaches α/2, with its
            // fuzz of 10 ε against rounding in the sum.
            let mut cdf = 0.0;
            let mut q = 0;
            for (v, p) in pmf.iter().enumerate() {
                cdf += p;
                q = v;
                if cdf >= half_alpha - 10.0 * f64::EPSILON {
                    break;
                }
            }
            let k = q.max(1);
            let below: f64 = pmf[..k].iter().sum();
            (k, 1.0 - 2.0 * below)
        }
        WilcoxonMethod::Auto | WilcoxonMethod::Asymptotic => {
            let nf = n as f64;
            let mean = nf * (nf + 1.0) / 4.0;
            let sd = (nf * (nf + 1.0) * (2.0 * nf + 1.0) / 24.0).sqrt();
            let z = normal_quantile(1.0 - half_alpha);
            let k = (mean - 0.5 - z * sd).ceil().max(1.0) as usize;
            let k = k.min(m.div_ceil(2));
            let below = normal_cdf((k as f64 - 0.5 - mean) / sd);
            (k, 1.0 - 2.0 * below)
        }
    };
    let upper = m + 1 - k;
    Ok(Shift {
        n,
        zeros,
        estimate,
        low: walsh_order_statistic(&used, k),
        high: walsh_order_statistic(&used, upper),
        ranks: (k, upper),
        confidence: achieved,
        method,
    })
}

/// The Hodges–Lehmann estimate of the ratio a/b of paired positive values, with its
/// confidence interval: [`hodges_lehmann`] of the log ratios ln(aᵢ/bᵢ), its estimate and ends
/// exponentiated (so the estimate is the median of the Walsh geometric means of the ratios).
/// This is the form for quantities that span orders of magnitude, where a difference is
/// dominated by the largest realizations. A pair with aᵢ = bᵢ is a zero, as in the test of
/// aᵢ − bᵢ.
pub fn hodges_lehmann_ratio(
    a: &[f64],
    b: &[f64],
    options: ShiftOptions,
) -> Result<Shift, StatsError> {
    if a.len() != b.len() {
        return Err(StatsError::LengthMismatch {
            x: a.len(),
            y: b.len(),
        });
    }
    for (sample, values) in [a, b].into_iter().enumerate() {
        if let Some((index, &value)) = values
            .iter()
            .enumerate()
            .find(|(_, v)| !(v.is_finite() && **v > 0.0))
        {
            return Err(StatsError::NotPositive {
                sample,
                index,
                value,
            });
        }
    }
    let logs: Vec<f64> = a
        .iter()
        .zip(b)
        .map(|(x, y)| if x == y { 0.0 } else { (x / y).ln() })
        .collect();
    let s = hodges_lehmann(&logs, options)?;
    Ok(Shift {
        estimate: s.estimate.exp(),
        low: s.low.exp(),
        high: s.high.exp(),
        ..s
    })
}

/// A key whose unsigned order is the order of the doubles (−0 just below +0).
fn order_key(x: f64) -> u64 {
    let bits = x.to_bits();
    if bits >> 63 == 1 {
        !bits
    } else {
        bits | (1 << 63)
    }
}

/// The double of an [`order_key`].
fn from_order_key(key: u64) -> f64 {
    if key >> 63 == 1 {
        f64::from_bits(key & !(1 << 63))
    } else {
        f64::from_bits(!key)
    }
}

/// The Walsh average of two differences; non-decreasing in each, and never overflowing.
fn walsh(a: f64, b: f64) -> f64 {
    0.5 * a + 0.5 * b
}

/// The number of Walsh averages of the ascending `sorted` (pairs i ≤ j) that are at most `t`.
fn walsh_at_most(sorted: &[f64], t: f64) -> usize {
    let mut count = 0;
    // For each i, the Walsh averages with j in i..end are at most t; end only falls as i grows.
    let mut end = sorted.len();
    for (i, &a) in sorted.iter().enumerate() {
        while end > i && walsh(a, sorted[end - 1]) > t {
            end -= 1;
        }
        if end <= i {
            break;
        }
        count += end - i;
    }
    count
}

/// The k-th smallest (1-based, 1 ≤ k ≤ n(n+1)/2) Walsh average of the finite, ascending,
/// non-empty `sorted`: the least double t with at least k averages at most t, found by
/// bisection over the doubles between the smallest and largest difference (at most 64 steps).
fn walsh_order_statistic(sorted: &[f64], k: usize) -> f64 {
    let (Some(&first), Some(&last)) = (sorted.first(), sorted.last()) else {
        return f64::NAN;
    };
    let (mut lo, mut hi) = (order_key(first), order_key(last));
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if walsh_at_most(sorted, from_order_key(mid)) >= k {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    // + 0.0 turns a −0 into +0.
    from_order_key(lo) + 0.0
}

/// The standard normal distribution function Φ.
fn normal_cdf(x: f64) -> f64 {
    0.5 * libm::erfc(-x / std::f64::consts::SQRT_2)
}

/// The standard normal quantile Φ⁻¹(p) for p in (0, 1): Acklam's rational approximation
/// (relative error below 1.15e-9), refined by one Halley step on Φ, which leaves it at about
/// the precision of `erfc`.
pub fn normal_quantile(p: f64) -> f64 {
    if !(p > 0.0 && p < 1.0) {
        return if p == 0.0 {
            f64::NEG_INFINITY
        } else if p == 1.0 {
            f64::INFINITY
        } else {
            f64::NAN
        };
    }
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    let x = if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    };
    let e = normal_cdf(x) - p;
    let u = e * (2.0 * std::f64::consts::PI).sqrt() * (x * x / 2.0).exp();
    x - u / (1.0 + x * u / 2.0)
}

/// The Holm–Bonferroni step-down adjustment of the p-values of a family of m tests (Holm
/// 1979), in their given order: with p₍₁₎ ≤ … ≤ p₍ₘ₎ sorted,
///
/// ```text
/// adjusted p₍ᵢ₎ = max over j ≤ i of min(1, (m − j + 1) · p₍ⱼ₎)
/// ```
///
/// (statsmodels' `multipletests(p, method="holm")`). Rejecting the hypotheses whose adjusted p
/// is at most α controls the family-wise error rate at α, for any dependence between the tests.
pub fn holm(p: &[f64]) -> Result<Vec<f64>, StatsError> {
    if let Some((index, &value)) = p
        .iter()
        .enumerate()
        .find(|(_, v)| !(0.0..=1.0).contains(*v))
    {
        return Err(StatsError::InvalidPValue { index, value });
    }
    let m = p.len();
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&a, &b| p[a].total_cmp(&p[b]));
    let mut adjusted = vec![0.0; m];
    let mut running = 0.0f64;
    for (k, &i) in order.iter().enumerate() {
        running = running.max(((m - k) as f64 * p[i]).min(1.0));
        adjusted[i] = running;
    }
    Ok(adjusted)
}

/// The signed-rank test and Holm's adjustment against scipy 1.17.1 and statsmodels 0.15.0. Every
/// input is exact in f64 (integers or quarters), so the differences, zeros and ties are exact.
/// The values are `scipy.stats.wilcoxon(x, y, **options)` printed to 13 significant digits (its
/// statistic, its p-value and, for `method="asymptotic"`, its `zstatistic`, which scipy reports
/// as −|z| for the two-sided alternative), and `multipletests(p, method="holm")`.
#[cfg(test)]
mod signed_rank_tests {
    use super::*;

    const XA: [f64; 10] = [12.5, 7.0, 9.25, 14.0, 5.5, 11.0, 8.75, 13.5, 6.0, 10.0];
    const YA: [f64; 10] = [10.0, 7.5, 5.25, 11.0, 6.5, 4.0, 9.0, 7.5, 0.5, 11.5];
    const XB: [f64; 20] = [
        8., 5., 7., 9., 6., 4., 10., 7., 6., 8., 5., 9., 7., 6., 11., 3., 8., 6., 7., 9.,
    ];
    const YB: [f64; 20] = [
        6., 5., 4., 7., 7., 4., 6., 5., 9., 5., 3., 9., 8., 2., 7., 4., 6., 6., 4., 8.,
    ];
    const XC: [f64; 50] = [
        32.75, 20.75, 43.0, 44.25, 7.5, 26.75, 17.0, 50.75, 29.0, 13.5, 18.0, 49.0, 13.0, 39.5,
        45.5, 6.5, 52.25, 48.25, 10.75, 23.75, 48.25, 19.5, 42.75, 38.0, 18.0, 41.0, 36.75, 28.0,
        54.5, 30.75, 1.0, 36.25, -11.75, 18.5, 16.0, 18.5, 19.75, 50.0, 20.0, 14.0, 8.5, 16.25,
        20.5, 38.75, 33.75, 27.25, 29.0, 15.5, 40.75, 23.5,
    ];
    const YC: [f64; 50] = [
        22.5, 11.5, 32.5, 41.25, 2.75, 26.25, 23.25, 45.25, 19.25, 8.25, 14.75, 36.75, 0.5, 45.25,
        49.25, 17.75, 43.5, 40.5, 2.75, 33.25, 41.0, 12.0, 34.25, 39.0, 24.75, 38.75, 35.5, 24.5,
        43.75, 29.25, 12.5, 31.25, 0.0, 25.5, 20.0, 23.0, 19.0, 39.0, 22.75, 15.75, 2.0, 16.5,
        32.5, 30.5, 23.75, 33.25, 38.0, 13.0, 36.5, 21.5,
    ];
    /// d = [2, 0, −1, 3, 2, 4, 1, 3, −1]: one zero, ties.
    const XD: [f64; 9] = [3., 5., 2., 7., 4., 6., 5., 8., 1.];
    const YD: [f64; 9] = [1., 5., 3., 4., 2., 2., 4., 5., 2.];
    /// d = [1, −0.5, 2, −1, 2, 2, 0.5, 2, 3, −1, 2.5, −1]: ties, no zero.
    const XE: [f64; 12] = [1.5, 2.0, 3.5, 0.5, 4.0, 2.5, 1.0, 3.0, 5.5, 2.0, 4.5, 0.0];
    const YE: [f64; 12] = [0.5, 2.5, 1.5, 1.5, 2.0, 0.5, 0.5, 1.0, 2.5, 3.0, 2.0, 1.0];

    fn opts(
        zero_method: ZeroMethod,
        correction: bool,
        alternative: Alternative,
        method: WilcoxonMethod,
    ) -> WilcoxonOptions {
        WilcoxonOptions {
            zero_method,
            correction,
            alternative,
            method,
        }
    }

    fn asymptotic(zero_method: ZeroMethod, correction: bool) -> WilcoxonOptions {
        opts(
            zero_method,
            correction,
            Alternative::TwoSided,
            WilcoxonMethod::Asymptotic,
        )
    }

    fn close(got: f64, want: f64) -> bool {
        (got - want).abs() <= 1e-11 * want.abs()
    }

    /// Checks the statistic, p and, where given, |z| of one call.
    #[track_caller]
    fn check(x: &[f64], y: &[f64], o: WilcoxonOptions, w: f64, p: f64, z: Option<f64>) {
        let r = wilcoxon(x, y, o).expect("valid input");
        assert_eq!(r.statistic(), w, "{o:?}: {r:?}");
        assert!(close(r.p, p), "{o:?}: p = {:.15e}, scipy {p:.12e}", r.p);
        match (z, r.z) {
            (Some(want), Some(got)) => assert!(close(got, want), "{o:?}: z = {got}, scipy {want}"),
            (None, _) => {}
            (Some(_), None) => panic!("{o:?}: no z"),
        }
    }

    /// scipy's `_get_wilcoxon_distr(n) · 2ⁿ` for n = 3, 4, 5, at W+ = 0, 1, …
    #[test]
    fn exact_null_counts_match_scipy() {
        for (n, want) in [
            (3, vec![1, 1, 1, 2, 1, 1, 1]),
            (4, vec![1, 1, 1, 2, 2, 2, 2, 2, 1, 1, 1]),
            (5, vec![1, 1, 1, 2, 2, 3, 3, 3, 3, 3, 3, 2, 2, 1, 1, 1]),
        ] {
            // Doubled ranks 2, 4, …, 2n: W+ = w sits at index 2w, and odd indices are empty.
            let weights: Vec<usize> = (1..=n).map(|r| 2 * r).collect();
            let pmf = subset_sum_pmf(&weights);
            let scale = f64::from(1u32 << n);
            let got: Vec<f64> = pmf.iter().step_by(2).map(|v| v * scale).collect();
            let want: Vec<f64> = want.into_iter().map(f64::from).collect();
            assert_eq!(got, want, "n = {n}");
            assert!(pmf.iter().skip(1).step_by(2).all(|v| *v == 0.0));
        }
    }

    /// (a) n = 10, no ties, no zeros: W+ = 45, W− = 10.
    #[test]
    fn untied_sample_matches_scipy() {
        let d = WilcoxonOptions::default();
        check(&XA, &YA, d, 10.0, 8.3984375e-2, None); // = 86/1024
        let r = wilcoxon(&XA, &YA, d).expect("valid");
        assert_eq!(
            (r.w_plus, r.w_minus, r.n, r.zeros, r.ties),
            (45.0, 10.0, 10, 0, false)
        );
        assert_eq!((r.method, r.p), (WilcoxonMethod::Exact, 86.0 / 1024.0));
        check(&YA, &XA, d, 10.0, 8.3984375e-2, None); // the order of the samples does not matter
        let exact = |alternative| {
            opts(
                ZeroMethod::Wilcox,
                false,
                alternative,
                WilcoxonMethod::Exact,
            )
        };
        check(
            &XA,
            &YA,
            exact(Alternative::TwoSided),
            10.0,
            8.3984375e-2,
            None,
        );
        check(
            &XA,
            &YA,
            exact(Alternative::Greater),
            45.0,
            4.19921875e-2,
            None,
        );
        let auto_less = opts(
            ZeroMethod::Wilcox,
            false,
            Alternative::Less,
            WilcoxonMethod::Auto,
        );
        check(&XA, &YA, auto_less, 45.0, 9.677734375e-1, None);
        let w = ZeroMethod::Wilcox;
        check(
            &XA,
            &YA,
            asymptotic(w, false),
            10.0,
            7.446183141741e-2,
            Some(1.783765170032),
        );
        check(
            &XA,
            &YA,
            asymptotic(w, true),
            10.0,
            8.313114270080e-2,
            Some(1.732800450888),
        );
    }

    /// (b) n = 20 with 4 zeros and ties: every zero method, with and without the correction.
    #[test]
    fn zeros_and_ties_match_scipy() {
        use ZeroMethod::{Pratt, Wilcox, Zsplit};
        let cases = [
            (Wilcox, false, 19.0, 1.069320094998e-2, 2.552568079246),
            (Wilcox, true, 19.0, 1.151983481582e-2, 2.526521466193),
            (Pratt, false, 35.0, 1.432891722464e-2, 2.448910187648),
            (Pratt, true, 35.0, 1.509580628989e-2, 2.430072416974),
            (Zsplit, false, 40.0, 1.476390750204e-2, 2.438119132297),
            (Zsplit, true, 40.0, 1.554765758400e-2, 2.419364369741),
        ];
        for (zm, corr, w, p, z) in cases {
            check(&XB, &YB, asymptotic(zm, corr), w, p, Some(z));
        }
        // The default call: ties and more than 13 pairs, so the normal approximation.
        let r = wilcoxon(&XB, &YB, WilcoxonOptions::default()).expect("valid");
        assert_eq!(
            (r.method, r.n, r.zeros, r.ties),
            (WilcoxonMethod::Asymptotic, 16, 4, true)
        );
        check(
            &XB,
            &YB,
            WilcoxonOptions::default(),
            19.0,
            1.069320094998e-2,
            None,
        );
        // One-sided: the statistic is W+, and z is signed.
        for (alternative, corr, p, z) in [
            (
                Alternative::Greater,
                false,
                5.346600474990e-3,
                2.552568079246,
            ),
            (
                Alternative::Greater,
                true,
                5.759917407911e-3,
                2.526521466193,
            ),
            (Alternative::Less, false, 9.946533995250e-1, 2.552568079246),
            (Alternative::Less, true, 9.950401318148e-1, 2.578614692300),
        ] {
            let o = opts(Wilcox, corr, alternative, WilcoxonMethod::Asymptotic);
            check(&XB, &YB, o, 117.0, p, Some(z));
        }
    }

    /// (c) n = 50 untied: `auto` is exact up to 50 pairs and asymptotic from 51.
    #[test]
    fn fifty_pairs_are_exact_and_fifty_one_asymptotic() {
        let r = wilcoxon(&XC, &YC, WilcoxonOptions::default()).expect("valid");
        assert_eq!(
            (r.w_plus, r.w_minus, r.method),
            (816.0, 459.0, WilcoxonMethod::Exact)
        );
        check(
            &XC,
            &YC,
            WilcoxonOptions::default(),
            459.0,
            8.579341378870e-2,
            None,
        );
        let w = ZeroMethod::Wilcox;
        check(
            &XC,
            &YC,
            asymptotic(w, false),
            459.0,
            8.486859077878e-2,
            Some(1.723110243395),
        );
        check(
            &XC,
            &YC,
            asymptotic(w, true),
            459.0,
            8.574489850430e-2,
            Some(1.718283604057),
        );
        let (mut x, mut y) = (XC.to_vec(), YC.to_vec());
        x.push(30.0);
        y.push(17.25);
        let r = wilcoxon(&x, &y, WilcoxonOptions::default()).expect("valid");
        assert_eq!(r.method, WilcoxonMethod::Asymptotic);
        check(
            &x,
            &y,
            WilcoxonOptions::default(),
            459.0,
            5.585218203558e-2,
            None,
        );
    }

    /// (d), (e): ties or zeros with at most 13 pairs, where scipy's `auto` runs the sign-flip
    /// permutation test over all 2ⁿ patterns, which is the exact distribution given the ranks.
    #[test]
    fn small_tied_samples_match_scipys_permutation_test() {
        use Alternative::{Greater, Less, TwoSided};
        use ZeroMethod::{Pratt, Wilcox, Zsplit};
        let cases = [
            (Wilcox, TwoSided, 4.0, 5.46875e-2),
            (Wilcox, Greater, 32.0, 2.734375e-2),
            (Wilcox, Less, 32.0, 9.84375e-1),
            (Pratt, TwoSided, 6.0, 7.03125e-2),
            (Pratt, Greater, 38.0, 3.515625e-2),
            (Pratt, Less, 38.0, 9.765625e-1),
            (Zsplit, TwoSided, 6.5, 7.03125e-2),
            (Zsplit, Greater, 38.5, 3.515625e-2),
            (Zsplit, Less, 38.5, 9.765625e-1),
        ];
        for (zm, alternative, w, p) in cases {
            let o = opts(zm, false, alternative, WilcoxonMethod::Auto);
            check(&XD, &YD, o, w, p, None);
            let r = wilcoxon(&XD, &YD, o).expect("valid");
            assert_eq!(r.method, WilcoxonMethod::Exact);
        }
        check(&XE, &YE, WilcoxonOptions::default(), 15.0, 6.25e-2, None);
        let w = ZeroMethod::Wilcox;
        check(
            &XE,
            &YE,
            asymptotic(w, false),
            15.0,
            5.768183158300e-2,
            Some(1.898108189483),
        );
    }

    /// Six pairs of one sign give the smallest two-sided p of six pairs, 2/2⁶; no nonzero
    /// difference gives p = 1 (scipy: 1 for up to 13 pairs).
    #[test]
    fn extreme_and_empty_samples() {
        let x = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let y = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0];
        check(&x, &y, WilcoxonOptions::default(), 0.0, 3.125e-2, None);
        for zm in [ZeroMethod::Wilcox, ZeroMethod::Pratt, ZeroMethod::Zsplit] {
            for method in [WilcoxonMethod::Auto, WilcoxonMethod::Asymptotic] {
                let o = opts(zm, true, Alternative::TwoSided, method);
                let r = wilcoxon(&x, &x, o).expect("valid");
                assert_eq!(
                    (r.p, r.zeros, r.method),
                    (1.0, 6, WilcoxonMethod::Exact),
                    "{o:?}"
                );
            }
        }
        let r = wilcoxon(&[], &[], WilcoxonOptions::default()).expect("valid");
        assert_eq!((r.n, r.p), (0, 1.0));
    }

    #[test]
    fn invalid_input_is_an_error() {
        let d = WilcoxonOptions::default();
        assert_eq!(
            wilcoxon(&[1.0, 2.0], &[1.0], d),
            Err(StatsError::LengthMismatch { x: 2, y: 1 })
        );
        assert!(matches!(
            wilcoxon(&[1.0, f64::INFINITY], &[0.0, f64::INFINITY], d),
            Err(StatsError::NonFinite { index: 1, .. })
        ));
        let many: Vec<f64> = (1..=MAX_EXACT + 1).map(|i| i as f64).collect();
        let exact = opts(
            ZeroMethod::Wilcox,
            false,
            Alternative::TwoSided,
            WilcoxonMethod::Exact,
        );
        assert_eq!(
            signed_rank(&many, exact),
            Err(StatsError::TooLargeForExact {
                n: MAX_EXACT + 1,
                max: MAX_EXACT
            })
        );
        assert!(matches!(
            holm(&[0.1, f64::NAN]),
            Err(StatsError::InvalidPValue { index: 1, .. })
        ));
        assert!(matches!(
            holm(&[1.5]),
            Err(StatsError::InvalidPValue { index: 0, .. })
        ));
    }

    #[test]
    fn holm_matches_statsmodels() {
        for (p, want) in [
            (vec![0.01, 0.04, 0.03, 0.005], vec![0.03, 0.06, 0.06, 0.02]),
            (
                vec![0.02, 0.5, 0.001, 0.04, 0.0105],
                vec![0.06, 0.5, 0.005, 0.08, 0.042],
            ),
        ] {
            let got = holm(&p).expect("valid");
            assert_eq!(got.len(), want.len());
            for (g, w) in got.iter().zip(&want) {
                assert!((g - w).abs() < 1e-15, "{got:?} vs {want:?}");
            }
        }
        assert_eq!(holm(&[0.3, 0.6]).expect("valid"), vec![0.6, 0.6]);
        assert_eq!(
            holm(&[0.7, 0.9]).expect("valid"),
            vec![1.0, 1.0],
            "capped at 1"
        );
        assert!(holm(&[]).expect("valid").is_empty());
    }
}

/// The Hodges–Lehmann estimate and interval against references computed without this code:
/// the Walsh averages enumerated and sorted, the null distribution of the signed-rank
/// statistic by enumerating every sign pattern, values computed in exact rational arithmetic by
/// a Python script (standard library only: `fractions`, `statistics.NormalDist`), the duality
/// with the scipy-checked test above, and the interval's coverage by Monte Carlo.
#[cfg(test)]
mod shift_tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The Walsh averages (dᵢ + dⱼ)/2, i ≤ j, of the nonzero `d`, ascending.
    fn brute_walsh(d: &[f64]) -> Vec<f64> {
        let d: Vec<f64> = d.iter().copied().filter(|v| *v != 0.0).collect();
        let mut w = Vec::new();
        for i in 0..d.len() {
            for j in i..d.len() {
                w.push((d[i] + d[j]) / 2.0);
            }
        }
        w.sort_by(f64::total_cmp);
        w
    }

    /// The smallest q with P(V ≤ q) ≥ α/2, at least 1, and 1 − 2·P(V ≤ k − 1), from the
    /// counts of the signed-rank statistic over all 2ⁿ sign patterns of the ranks 1..=n.
    fn brute_rank(n: usize, confidence: f64) -> (usize, f64) {
        let top = n * (n + 1) / 2;
        let mut count = vec![0u64; top + 1];
        for pattern in 0u64..(1 << n) {
            let v: usize = (0..n)
                .filter(|r| pattern >> r & 1 == 1)
                .map(|r| r + 1)
                .sum();
            count[v] += 1;
        }
        let total = (1u64 << n) as f64;
        let half_alpha = (1.0 - confidence) / 2.0;
        let mut cum = 0;
        let mut q = 0;
        for (v, c) in count.iter().enumerate() {
            cum += c;
            q = v;
            if cum as f64 / total >= half_alpha {
                break;
            }
        }
        let k = q.max(1);
        let below: u64 = count[..k].iter().sum();
        (k, 1.0 - 2.0 * below as f64 / total)
    }

    fn median_of_sorted(w: &[f64]) -> f64 {
        let m = w.len();
        if m % 2 == 1 {
            w[m / 2]
        } else {
            (w[m / 2 - 1] + w[m / 2]) / 2.0
        }
    }

    fn hl(d: &[f64]) -> Shift {
        hodges_lehmann(d, ShiftOptions::default()).expect("valid")
    }

    /// Exact rational results of the Python reference (R's rule: k = qsignrank(α/2, n)).
    #[test]
    #[allow(clippy::approx_constant)] // 3.14 is a measurement of the data set, not π.
    fn small_samples_match_an_exact_rational_reference() {
        let d: Vec<f64> = [12.5, 7.0, 9.25, 14.0, 5.5, 11.0, 8.75, 13.5, 6.0, 10.0]
            .iter()
            .zip([10.0, 7.5, 5.25, 11.0, 6.5, 4.0, 9.0, 7.5, 0.5, 11.5])
            .map(|(x, y)| x - y)
            .collect();
        let s = hl(&d);
        assert_eq!((s.n, s.zeros, s.method), (10, 0, WilcoxonMethod::Exact));
        assert_eq!(
            (s.estimate, s.low, s.high, s.ranks),
            (2.5, -0.375, 5.0, (9, 47))
        );
        assert_eq!(s.confidence, 487.0 / 512.0);
        // One zero, dropped as the default test drops it: 8 differences, ties among them.
        let s = hl(&[2.0, 0.0, -1.0, 3.0, 2.0, 4.0, 1.0, 3.0, -1.0]);
        assert_eq!((s.n, s.zeros), (8, 1));
        assert_eq!(
            (s.estimate, s.low, s.high, s.ranks),
            (1.75, 0.0, 3.0, (4, 33))
        );
        assert_eq!(s.confidence, 123.0 / 128.0);
        // Six differences: the interval is their range, at confidence 1 − 2/2⁶.
        let s = hl(&[0.5, 1.0, 1.5, 2.0, 2.5, 3.0]);
        assert_eq!(
            (s.estimate, s.low, s.high, s.ranks),
            (1.75, 0.5, 3.0, (1, 21))
        );
        assert_eq!(s.confidence, 31.0 / 32.0);
        // Five cannot reach 95 %: the range, at 1 − 2/2⁵.
        let s = hl(&[3.0, -1.0, 4.0, 1.5, -0.5]);
        assert_eq!(
            (s.estimate, s.low, s.high, s.ranks),
            (1.5, -1.0, 4.0, (1, 15))
        );
        assert_eq!(s.confidence, 15.0 / 16.0);
        // Hollander & Wolfe's depression data (R's `?wilcox.test` example), x − y: the
        // pseudo-median 0.46 of the textbook, [W₍₆₎, W₍₄₀₎] at 1 − 20/512.
        let x = [1.83, 0.50, 1.62, 2.48, 1.68, 1.88, 1.55, 3.06, 1.30];
        let y = [0.878, 0.647, 0.598, 2.05, 1.06, 1.29, 1.06, 3.14, 1.29];
        let d: Vec<f64> = x.iter().zip(y).map(|(a, b)| a - b).collect();
        let s = hl(&d);
        assert_eq!(s.ranks, (6, 40));
        assert_eq!(s.confidence, 1.0 - 20.0 / 512.0);
        for (got, want) in [(s.estimate, 0.46), (s.low, 0.01), (s.high, 0.786)] {
            assert!((got - want).abs() < 1e-12, "{s:?}");
        }
    }

    /// The lower rank k of the exact 95 % interval for n = 1 ..= 50 (Python, exact counts), and
    /// at 90 % and 99 % for n = 20.
    #[test]
    fn exact_ranks_match_the_reference_table() {
        const K: [usize; 50] = [
            1, 1, 1, 1, 1, 1, 3, 4, 6, 9, 11, 14, 18, 22, 26, 30, 35, 41, 47, 53, 59, 66, 74, 82,
            90, 99, 108, 117, 127, 138, 148, 160, 171, 183, 196, 209, 222, 236, 250, 265, 280, 295,
            311, 328, 344, 362, 379, 397, 416, 435,
        ];
        for (n, &k) in (1..=50).zip(&K) {
            let d: Vec<f64> = (1..=n).map(f64::from).collect();
            let s = hl(&d);
            let m = (n * (n + 1) / 2) as usize;
            assert_eq!(s.ranks, (k, m + 1 - k), "n = {n}");
            assert_eq!(s.method, WilcoxonMethod::Exact);
            if n >= 6 {
                assert!(s.confidence >= 0.95, "n = {n}: {}", s.confidence);
            }
        }
        let d: Vec<f64> = (1..=20).map(f64::from).collect();
        for (confidence, k, achieved) in [
            (0.90, 61, 0.9026927947998047),
            (0.99, 38, 0.9905643463134766),
        ] {
            let o = ShiftOptions {
                confidence,
                ..ShiftOptions::default()
            };
            let s = hodges_lehmann(&d, o).expect("valid");
            assert_eq!(s.ranks.0, k, "{confidence}");
            assert!(
                (s.confidence - achieved).abs() < 1e-15,
                "{confidence}: {s:?}"
            );
        }
    }

    /// Python's `statistics.NormalDist().inv_cdf` (Wichura's AS 241).
    #[test]
    fn normal_quantiles_match_python() {
        for (p, want) in [
            (0.975, 1.9599639845400536),
            (0.995, 2.5758293035489),
            (1e-10, -6.361340902404056),
            (0.5, 0.0),
        ] {
            let got = normal_quantile(p);
            assert!(
                (got - want).abs() <= 1e-14 * want.abs().max(1.0),
                "{p}: {got}"
            );
        }
        assert_eq!(normal_quantile(0.0), f64::NEG_INFINITY);
        assert!(normal_quantile(1.5).is_nan());
    }

    /// Random samples (integers, so ties and zeros, and continuous values) against the sorted
    /// Walsh averages and the ranks from all 2ⁿ sign patterns.
    #[test]
    fn estimate_and_interval_match_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(1972);
        let mut exact_ranks = vec![(0, 0.0); 17];
        for (n, slot) in exact_ranks.iter_mut().enumerate().skip(1) {
            *slot = brute_rank(n, 0.95);
        }
        for trial in 0..400 {
            let n = rng.random_range(1..=16usize);
            let d: Vec<f64> = (0..n)
                .map(|_| {
                    if trial % 2 == 0 {
                        f64::from(rng.random_range(-6..=6i32)) * 0.5
                    } else {
                        rng.random::<f64>() * 200.0 - 80.0
                    }
                })
                .collect();
            let w = brute_walsh(&d);
            let Ok(s) = hodges_lehmann(&d, ShiftOptions::default()) else {
                assert!(w.is_empty(), "{d:?}");
                continue;
            };
            let nz = d.iter().filter(|v| **v != 0.0).count();
            let (k, confidence) = exact_ranks[nz];
            assert_eq!(s.n, nz);
            assert_eq!(s.ranks, (k, w.len() + 1 - k), "{d:?}");
            assert_eq!(s.estimate, median_of_sorted(&w), "{d:?}");
            assert_eq!((s.low, s.high), (w[k - 1], w[w.len() - k]), "{d:?}");
            assert_eq!(s.confidence, confidence);
            // Every order statistic, not only the ones the interval uses.
            let mut sorted: Vec<f64> = d.iter().copied().filter(|v| *v != 0.0).collect();
            sorted.sort_by(f64::total_cmp);
            for (i, want) in w.iter().enumerate() {
                assert_eq!(
                    walsh_order_statistic(&sorted, i + 1),
                    *want,
                    "{d:?}, rank {}",
                    i + 1
                );
            }
        }
    }

    /// The exact interval excludes 0 exactly when the exact test rejects at its level: for
    /// untied differences without zeros, W+ is the number of positive Walsh averages.
    #[test]
    fn the_exact_interval_is_the_exact_tests_acceptance_region() {
        let mut rng = ChaCha8Rng::seed_from_u64(45);
        let (mut inside, mut outside) = (0, 0);
        for _ in 0..300 {
            let n = rng.random_range(6..=50usize);
            let shift = rng.random::<f64>() * 1.5;
            let d: Vec<f64> = (0..n)
                .map(|_| rng.random::<f64>() * 2.0 - 1.0 + shift)
                .collect();
            let s = hl(&d);
            let t = signed_rank(&d, WilcoxonOptions::default()).expect("valid");
            assert!(!t.ties && t.zeros == 0 && t.method == WilcoxonMethod::Exact);
            let excludes = s.low > 0.0 || s.high < 0.0;
            let rejects = t.p <= 1.0 - s.confidence + 1e-12;
            assert_eq!(excludes, rejects, "n = {n}, p = {}, {s:?}", t.p);
            if excludes {
                outside += 1;
            } else {
                inside += 1;
            }
        }
        assert!(inside > 30 && outside > 30, "{inside} {outside}");
    }

    /// A draw from the Laplace distribution (symmetric, heavy-tailed) centred at `centre`.
    fn laplace(rng: &mut ChaCha8Rng, centre: f64) -> f64 {
        let u: f64 = rng.random::<f64>() - 0.5;
        centre - 3.0 * u.signum() * (1.0 - 2.0 * u.abs()).ln()
    }

    /// Over 20,000 samples of 10 from a symmetric distribution shifted by θ, the exact
    /// interval covers θ with its exact probability 487/512 = 0.951; over 4,000 samples of 60
    /// the normal approximation covers it at about 95 %. The tolerance is 4 binomial standard
    /// deviations, √(c(1 − c)/N): 0.0061 and 0.014.
    #[test]
    fn the_interval_covers_a_symmetric_shift_as_it_says() {
        let theta = 3.7;
        let mut rng = ChaCha8Rng::seed_from_u64(20261222);
        for (n, draws, method) in [
            (10, 20_000, WilcoxonMethod::Exact),
            (60, 4_000, WilcoxonMethod::Asymptotic),
        ] {
            let mut covered = 0;
            let mut confidence = 0.0;
            for _ in 0..draws {
                let d: Vec<f64> = (0..n).map(|_| laplace(&mut rng, theta)).collect();
                let s = hl(&d);
                assert_eq!(s.method, method);
                confidence = s.confidence;
                covered += usize::from(s.low <= theta && theta <= s.high);
            }
            let rate = covered as f64 / draws as f64;
            let sd = (confidence * (1.0 - confidence) / draws as f64).sqrt();
            assert!(confidence >= 0.95 - 1e-3, "n = {n}: {confidence}");
            assert!(
                (rate - confidence).abs() <= 4.0 * sd,
                "n = {n}: covered {rate}, said {confidence} ± {sd}"
            );
            assert!(rate >= 0.95 - 4.0 * sd, "n = {n}: {rate}");
        }
    }

    /// The normal approximation's rank is within one of the exact rank from n = 20 to 50.
    #[test]
    fn normal_ranks_follow_the_exact_ones() {
        for n in 20..=50 {
            let d: Vec<f64> = (1..=n).map(f64::from).collect();
            let exact = hl(&d);
            let o = ShiftOptions {
                method: WilcoxonMethod::Asymptotic,
                ..ShiftOptions::default()
            };
            let normal = hodges_lehmann(&d, o).expect("valid");
            assert!(
                exact.ranks.0.abs_diff(normal.ranks.0) <= 1,
                "n = {n}: {exact:?} {normal:?}"
            );
            assert!(
                (exact.confidence - normal.confidence).abs() < 0.01,
                "n = {n}"
            );
        }
        let d: Vec<f64> = (1..=51).map(f64::from).collect();
        assert_eq!(hl(&d).method, WilcoxonMethod::Asymptotic);
    }

    /// The estimate moves with a shift of the data and the ratio scales with it; zeros are
    /// dropped or kept as the test's zero method says.
    #[test]
    fn equivariance_zeros_and_ratios() {
        let d = [0.25, -1.5, 2.0, 3.25, 0.75, -0.5, 1.0, 4.5, 2.75];
        let s = hl(&d);
        let moved: Vec<f64> = d.iter().map(|v| v + 8.0).collect();
        let t = hl(&moved);
        assert_eq!(
            (t.estimate, t.low, t.high),
            (s.estimate + 8.0, s.low + 8.0, s.high + 8.0)
        );
        let all_zero = [0.0; 7];
        assert_eq!(
            hodges_lehmann(&all_zero, ShiftOptions::default()),
            Err(StatsError::NoDifferences { zeros: 7 })
        );
        let pratt = ShiftOptions {
            zero_method: ZeroMethod::Pratt,
            ..ShiftOptions::default()
        };
        let p = hodges_lehmann(&all_zero, pratt).expect("valid");
        assert_eq!(
            (p.n, p.zeros, p.estimate, p.low, p.high),
            (7, 7, 0.0, 0.0, 0.0)
        );
        let with_zeros = [0.0, 0.0, 0.0, 1.0, 2.0, 3.0, -1.0, 4.0];
        let w = hl(&with_zeros);
        assert_eq!((w.n, w.zeros, w.estimate), (5, 3, 2.0));
        let p = hodges_lehmann(&with_zeros, pratt).expect("valid");
        assert_eq!(
            (p.n, p.zeros, p.estimate),
            (
                8,
                3,
                median_of_sorted(&{
                    let mut v = Vec::new();
                    for i in 0..8 {
                        for j in i..8 {
                            v.push((with_zeros[i] + with_zeros[j]) / 2.0);
                        }
                    }
                    v.sort_by(f64::total_cmp);
                    v
                })
            )
        );
        // a = 2.5 b everywhere: the ratio is 2.5 with a one-point interval.
        let b = [1200.0, 35000.0, 8.0, 410.0, 9100.0, 77.0, 5600.0];
        let a: Vec<f64> = b.iter().map(|v| v * 2.5).collect();
        let r = hodges_lehmann_ratio(&a, &b, ShiftOptions::default()).expect("valid");
        for v in [r.estimate, r.low, r.high] {
            assert!((v - 2.5).abs() < 1e-12, "{r:?}");
        }
        // Against the brute-force Walsh averages of the log ratios.
        let a = [1300.0, 30000.0, 9.5, 400.0, 12000.0, 60.0, 5600.0];
        let logs: Vec<f64> = a.iter().zip(&b).map(|(x, y)| (x / y).ln()).collect();
        let w = brute_walsh(&logs);
        let r = hodges_lehmann_ratio(&a, &b, ShiftOptions::default()).expect("valid");
        // The last pair is equal, so six log ratios are used: the interval is their range.
        assert_eq!((r.n, r.zeros, r.ranks), (6, 1, (1, 21)));
        for (got, want) in [
            (r.estimate, median_of_sorted(&w)),
            (r.low, w[0]),
            (r.high, w[20]),
        ] {
            assert!((got.ln() - want).abs() < 1e-12, "{r:?}");
        }
        // Equal pairs are the zeros, dropped as the test drops them.
        let r = hodges_lehmann_ratio(&[5.0, 6.0, 7.0], &[5.0, 3.0, 3.5], ShiftOptions::default())
            .expect("valid");
        assert_eq!((r.n, r.zeros), (2, 1));
        assert!((r.estimate - 2.0).abs() < 1e-12);
        assert!(matches!(
            hodges_lehmann_ratio(&[1.0, 0.0], &[1.0, 2.0], ShiftOptions::default()),
            Err(StatsError::NotPositive {
                sample: 0,
                index: 1,
                ..
            })
        ));
        assert!(matches!(
            hodges_lehmann_ratio(&[1.0], &[1.0, 2.0], ShiftOptions::default()),
            Err(StatsError::LengthMismatch { .. })
        ));
        assert!(matches!(
            hodges_lehmann(&[1.0, f64::NAN], ShiftOptions::default()),
            Err(StatsError::NonFinite { index: 1, .. })
        ));
        let bad = ShiftOptions {
            confidence: 1.0,
            ..ShiftOptions::default()
        };
        assert_eq!(
            hodges_lehmann(&[1.0], bad),
            Err(StatsError::InvalidConfidence(1.0))
        );
    }
}
