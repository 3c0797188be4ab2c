//! Axis ranges, ticks and the box-plot summary shared by the figures.

use super::*;
use fimrh_core::stats::sorted_quantile;

/// Smallest interval containing all finite `values`, or `None` if there are none.
pub(super) fn extent(values: impl IntoIterator<Item = f64>) -> Option<[f64; 2]> {
    values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some([v, v]),
            Some([lo, hi]) => Some([lo.min(v), hi.max(v)]),
        })
}

/// Largest magnitude of an axis bound, so that spans and logarithms stay finite.
pub(super) const MAX_BOUND: f64 = 1e300;

/// Linear axis range: `extent` widened by `margin` of its span on each side,
/// padded if degenerate, `0..1` if absent.
pub(super) fn linear_range(extent: Option<[f64; 2]>, margin: f64) -> Range<f64> {
    let Some([lo, hi]) = extent else {
        return 0.0..1.0;
    };
    let [lo, hi] = [lo, hi].map(|v| v.clamp(-MAX_BOUND, MAX_BOUND));
    let span = hi - lo;
    let (lo, hi) = if span > 1e-9 * lo.abs().max(hi.abs()) {
        (lo - margin * span, hi + margin * span)
    } else {
        let pad = if lo == 0.0 { 1.0 } else { 0.1 * lo.abs() };
        (lo - pad, hi + pad)
    };
    lo.max(-MAX_BOUND)..hi.min(MAX_BOUND)
}

/// Log axis range for positive `extent`: widened by `margin` of its span in
/// decades, at least 0.6 decades (a factor 4) wide, `0.1..10` if absent.
pub(super) fn log_range(extent: Option<[f64; 2]>, margin: f64) -> Range<f64> {
    let Some([lo, hi]) = extent else {
        return 0.1..10.0;
    };
    let max_exp = MAX_BOUND.log10();
    let r = linear_range(Some([lo.log10(), hi.log10()]), margin);
    let (a, b) = if r.end - r.start < 0.6 {
        let mid = 0.5 * (r.start + r.end);
        (mid - 0.3, mid + 0.3)
    } else {
        (r.start, r.end)
    };
    10f64.powf(a.clamp(-max_exp, max_exp))..10f64.powf(b.clamp(-max_exp, max_exp))
}

/// Splits a sequence into maximal runs of `Some` values.
pub(super) fn runs<T>(items: impl IntoIterator<Item = Option<T>>) -> Vec<Vec<T>> {
    let mut out = Vec::new();
    let mut current = Vec::new();
    for item in items {
        match item {
            Some(v) => current.push(v),
            None if !current.is_empty() => out.push(std::mem::take(&mut current)),
            None => {}
        }
    }
    if !current.is_empty() {
        out.push(current);
    }
    out
}

/// Box-plot summary of one sample.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct BoxStats {
    pub(super) q1: f64,
    pub(super) median: f64,
    pub(super) q3: f64,
    /// Most extreme values within 1.5 IQR of the box.
    pub(super) whiskers: [f64; 2],
    /// Values beyond the whiskers.
    pub(super) outliers: Vec<f64>,
}

impl BoxStats {
    /// Summarises the finite values of `values`; `None` if there are none.
    pub(super) fn new(values: &[f64]) -> Option<Self> {
        let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let q = |p| sorted_quantile(&v, p);
        let (q1, median, q3) = (q(0.25), q(0.5), q(0.75));
        let iqr = q3 - q1;
        let (lo_fence, hi_fence) = (q1 - 1.5 * iqr, q3 + 1.5 * iqr);
        let inside = || {
            v.iter()
                .copied()
                .filter(|x| (lo_fence..=hi_fence).contains(x))
        };
        let whiskers = [inside().fold(q1, f64::min), inside().fold(q3, f64::max)];
        let outliers = v
            .iter()
            .copied()
            .filter(|x| !(lo_fence..=hi_fence).contains(x))
            .collect();
        Some(Self {
            q1,
            median,
            q3,
            whiskers,
            outliers,
        })
    }
}

/// Log axis over `range` with readable ticks: decades when it spans several,
/// else the 1-2-5 (or 1…9) multiples of each decade.
pub(super) fn log_axis(range: Range<f64>) -> WithKeyPoints<LogCoord<f64>> {
    let multiples = |ms: &[f64]| -> Vec<f64> {
        let (lo, hi) = (
            range.start.log10().floor() as i32,
            range.end.log10().ceil() as i32,
        );
        (lo..=hi)
            .flat_map(|e| ms.iter().map(move |m| m * 10f64.powi(e)))
            .filter(|v| range.contains(v))
            .collect()
    };
    let all: Vec<f64> = (1..10).map(f64::from).collect();
    let decades = multiples(&[1.0]);
    let bold = if decades.len() >= 3 {
        // At most about eight labels.
        let step = decades.len().div_ceil(8);
        decades.into_iter().step_by(step).collect()
    } else {
        let one_two_five = multiples(&[1.0, 2.0, 5.0]);
        if one_two_five.len() >= 3 {
            one_two_five
        } else {
            multiples(&all)
        }
    };
    range
        .clone()
        .log_scale()
        .with_key_points(bold)
        .with_light_points(multiples(&all))
}

/// Tick label for a log axis: plain numbers for moderate magnitudes, else `1e-3` style.
pub(super) fn log_tick(v: &f64) -> String {
    let a = v.abs();
    if (1e-2..1e4).contains(&a) {
        format!("{}", (v * 1000.0).round() / 1000.0)
    } else {
        format!("{v:.0e}")
    }
}

/// The tick labels of a log axis over `range`, all in one form: plain numbers where every tick
/// is in [0.01, 10⁴), else every tick as a power of ten (`5e3`, `1e4`, `2e4`).
pub(super) fn log_ticks_over(range: &Range<f64>) -> impl Fn(&f64) -> String {
    let plain = range.start >= 1e-2 && range.end < 1e4;
    move |v: &f64| {
        if plain {
            log_tick(v)
        } else {
            format!("{v:.0e}")
        }
    }
}

/// Tick label of a linear axis, without trailing zeros or rounding noise.
pub(super) fn tick(v: &f64) -> String {
    format!("{}", (v * 1e6).round() / 1e6)
}
