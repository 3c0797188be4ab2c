//! The physical limits of what a run is given, one definition for every way in: a config
//! ([`super::Config::validate`]), a problem file, a flight file for `fimrh estimate`, and a
//! measurement that an external world sends to the estimator. Each bound is the constant of
//! [`super`] it names; together they keep every quantity the estimator and the planners compute
//! from a measurement finite (see the constants' comment there).

use super::{MAX_ABS_RSS, MAX_COORDINATE, MAX_NOISE_VAR, MAX_POSITION, MIN_NOISE_VAR};

/// A closed range a finite value must lie in, and what the value is, in words.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limit {
    /// What the value is, with its unit ("a coordinate (m)").
    pub what: &'static str,
    /// The least value allowed.
    pub low: f64,
    /// The largest value allowed.
    pub high: f64,
}

/// A value outside its [`Limit`] (or not finite).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("{what} must be in [{low:e}, {high:e}], got {value:?}")]
pub struct OutOfLimit {
    /// What the value is ([`Limit::what`]).
    pub what: &'static str,
    /// The value given.
    pub value: f64,
    /// The least value allowed.
    pub low: f64,
    /// The largest value allowed.
    pub high: f64,
}

impl Limit {
    /// True if `value` is finite and in `[low, high]`.
    pub fn contains(&self, value: f64) -> bool {
        value.is_finite() && (self.low..=self.high).contains(&value)
    }

    /// `value`, or why it is outside.
    pub fn check(&self, value: f64) -> Result<f64, OutOfLimit> {
        if self.contains(value) {
            Ok(value)
        } else {
            Err(OutOfLimit {
                what: self.what,
                value,
                low: self.low,
                high: self.high,
            })
        }
    }
}

/// A coordinate of a sensor's range or of an agent's start (m).
pub const COORDINATE: Limit = Limit {
    what: "a coordinate (m)",
    low: -MAX_COORDINATE,
    high: MAX_COORDINATE,
};

/// A coordinate of where an agent measured (m): a start's bound plus the most steps of the
/// longest moves, so every position a run can reach is inside.
pub const POSITION: Limit = Limit {
    what: "a measurement position's coordinate (m)",
    low: -MAX_POSITION,
    high: MAX_POSITION,
};

/// A sensor's noise variance σ² (dB²).
pub const NOISE_VAR: Limit = Limit {
    what: "σ² (dB²)",
    low: MIN_NOISE_VAR,
    high: MAX_NOISE_VAR,
};

/// A received signal strength (dB).
pub const RSS: Limit = Limit {
    what: "an RSS (dB)",
    low: -MAX_ABS_RSS,
    high: MAX_ABS_RSS,
};

/// Which value of a measurement is outside its limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeasurementField {
    /// The position's coordinate 0, 1 or 2 (x, y, z).
    Position(usize),
    /// The RSS of this sensor.
    Rss(usize),
    /// The noise variance of this sensor.
    NoiseVar(usize),
}

impl std::fmt::Display for MeasurementField {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Self::Position(i) => write!(f, "position.{}", ["x", "y", "z"].get(i).unwrap_or(&"?")),
            Self::Rss(j) => write!(f, "rss[{j}]"),
            Self::NoiseVar(j) => write!(f, "noise_var[{j}]"),
        }
    }
}

/// A measurement value outside its limit: which one, and why.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("{field}: {why}")]
pub struct BadMeasurement {
    /// The value.
    pub field: MeasurementField,
    /// Its limit and what it was.
    pub why: OutOfLimit,
}

/// Check one measurement (an agent's position and every sensor's RSS and noise variance)
/// against [`POSITION`], [`RSS`] and [`NOISE_VAR`]; the first value outside is named.
pub fn check_measurement(
    position: &[f64; 3],
    rss: &[f64],
    noise_var: &[f64],
) -> Result<(), BadMeasurement> {
    let fields = position
        .iter()
        .enumerate()
        .map(|(i, &v)| (MeasurementField::Position(i), POSITION, v))
        .chain(
            rss.iter()
                .enumerate()
                .map(|(j, &v)| (MeasurementField::Rss(j), RSS, v)),
        )
        .chain(
            noise_var
                .iter()
                .enumerate()
                .map(|(j, &v)| (MeasurementField::NoiseVar(j), NOISE_VAR, v)),
        );
    for (field, limit, v) in fields {
        limit
            .check(v)
            .map_err(|why| BadMeasurement { field, why })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_take_their_bounds_and_refuse_what_is_beyond_or_not_finite() {
        for l in [COORDINATE, POSITION, NOISE_VAR, RSS] {
            assert!(l.contains(l.low) && l.contains(l.high), "{l:?}");
            for v in [
                l.low - l.low.abs().max(1.0),
                l.high * 2.0,
                f64::NAN,
                f64::INFINITY,
            ] {
                let e = l.check(v).expect_err("outside");
                assert_eq!(e.value.to_bits(), v.to_bits());
                assert!(e.to_string().starts_with(l.what), "{e}");
            }
        }
        // The values the issue found, by hand: 1e300 m, σ² = 1e-310 (subnormal), 1e305 dB.
        assert!(!POSITION.contains(1e300));
        assert!(!NOISE_VAR.contains(1e-310));
        assert!(!RSS.contains(1e305) && !RSS.contains(-1e305));
        assert!(POSITION.contains(MAX_COORDINATE) && COORDINATE.contains(-1e6));
        assert_eq!(
            NOISE_VAR.check(1e-310).expect_err("subnormal").to_string(),
            "σ² (dB²) must be in [1e-6, 1e6], got 1e-310"
        );
    }

    #[test]
    fn a_measurement_names_its_first_value_outside() {
        let ok = check_measurement(&[0.0, -50.0, 40.0], &[-45.0; 3], &[3.0; 3]);
        assert_eq!(ok, Ok(()));
        let e = check_measurement(&[0.0, 1e300, 40.0], &[-45.0; 3], &[3.0; 3]).expect_err("y");
        assert_eq!(e.field, MeasurementField::Position(1));
        assert!(e.to_string().starts_with("position.y: "), "{e}");
        let e = check_measurement(&[0.0; 3], &[-45.0, -45.0, 1e306], &[3.0; 3]).expect_err("rss");
        assert_eq!(e.field, MeasurementField::Rss(2));
        assert_eq!(
            e.to_string(),
            "rss[2]: an RSS (dB) must be in [-1e6, 1e6], got 1e306"
        );
        let e = check_measurement(&[0.0; 3], &[-45.0; 3], &[3.0, 1e-310, 3.0]).expect_err("σ²");
        assert_eq!(e.field, MeasurementField::NoiseVar(1));
    }
}
