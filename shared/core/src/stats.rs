//! Statistics of samples: the one definition of a quantile, median and mean that every report,
//! figure, summary and benchmark uses. The paired tests that the reports compare methods with
//! live beside their only user, the lab (`fimrh_lab::stats`).

/// Quantile `q` of the finite values of `values`, linearly interpolated between order
/// statistics (the "type 7" rule of R and numpy's default); `q` is clamped to [0, 1]. NaN when
/// no value is finite.
pub fn quantile(values: &[f64], q: f64) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    sorted_quantile(&v, q)
}

/// [`quantile`] of values that are finite and sorted ascending already (NaN if empty).
pub fn sorted_quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

/// The median of the finite values (NaN if none).
pub fn median(values: &[f64]) -> f64 {
    quantile(values, 0.5)
}

/// The arithmetic mean (0 for no values).
pub fn mean(values: &[f64]) -> f64 {
    values.iter().sum::<f64>() / values.len().max(1) as f64
}

/// The population standard deviation (0 for no values).
pub fn std_dev(values: &[f64]) -> f64 {
    let m = mean(values);
    (values.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / values.len().max(1) as f64).sqrt()
}

/// The smallest value (+∞ for none).
pub fn min(values: &[f64]) -> f64 {
    values.iter().copied().fold(f64::INFINITY, f64::min)
}

/// The largest value (−∞ for none).
pub fn max(values: &[f64]) -> f64 {
    values.iter().copied().fold(f64::NEG_INFINITY, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// numpy.quantile([3, 1, 4, 1, 5, 9, 2, 6], q) for q = 0, 0.25, 0.5, 0.9, 1 (linear).
    #[test]
    fn quantiles_match_numpy() {
        let v = [3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0];
        for (q, want) in [(0.0, 1.0), (0.25, 1.75), (0.5, 3.5), (0.9, 6.9), (1.0, 9.0)] {
            assert!((quantile(&v, q) - want).abs() < 1e-12, "q = {q}");
        }
    }

    #[test]
    fn non_finite_values_are_dropped_and_empty_samples_are_nan() {
        assert_eq!(median(&[f64::NAN, 2.0, f64::INFINITY, 4.0]), 3.0);
        assert!(median(&[f64::NAN]).is_nan());
        assert!(quantile(&[], 0.5).is_nan());
        assert_eq!(quantile(&[1.0, 2.0], 7.0), 2.0, "q is clamped");
        assert_eq!(mean(&[]), 0.0);
        assert_eq!(std_dev(&[2.0, 4.0]), 1.0);
    }
}
