//! `fimrh efficiency`: how close the estimator comes to the Cramér–Rao bound along one fixed
//! trajectory.
//!
//! The trajectory is that of `fimrh sim` (the config's method, one realization). The
//! measurement noise along it is drawn anew `draws` times, each draw from its own stream, and
//! each draw is fitted from scratch by the configured estimator (a fresh estimator holding all
//! of the draw's measurements, one update). Per sensor and parameter this gives the RMSE over
//! the draws, beside √CRLB, the square root of the diagonal of the inverse of the accumulated
//! Fisher information at the truth. With `estimator.objective = "mle"` the bound is the plain
//! CRLB, the measurements' information alone; with `"map"` it is the Bayesian (van Trees)
//! bound, the information plus the prior the objective counts. For an efficient estimator
//! N·RMSE²/CRLB follows χ² with N degrees of freedom, so the report gives the 95 % band that
//! the ratio RMSE/√CRLB of such an estimator falls in.

use crate::LabError;
use fimrh_core::closed_loop::{self, SimResult};
use fimrh_core::config::Config;
use fimrh_core::estimate::{Estimator, Objective, Positions};
use fimrh_core::fisher;
use fimrh_core::model::{NodeParams, PARAMS};
use fimrh_core::nalgebra::{Vector3, Vector5};
use fimrh_core::plan::Method;
use fimrh_core::scenario::{self, Stream};
use fimrh_core::settings::estimator_settings;
use fimrh_core::stats::{mean, median};
use fimrh_run::dir::write_atomic;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

/// Names of the parameters, in the order of θ.
pub const PARAMETERS: [&str; PARAMS] = ["gamma", "k", "x", "y", "z"];

/// What to measure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EfficiencyOptions {
    /// Noise draws along the trajectory.
    pub draws: usize,
    /// The method whose trajectory is fixed.
    pub method: Method,
    /// The realization (its sensors and its trajectory).
    pub realization: usize,
}

/// One row of `efficiency.csv`: a sensor's parameter, or its position as a whole.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Sensor index.
    pub sensor: usize,
    /// `gamma`, `k`, `x`, `y`, `z`, or `position` (the three coordinates together).
    pub parameter: &'static str,
    /// The true value (for `position`, 0).
    pub truth: f64,
    /// Mean of the estimates (for `position`, 0).
    pub mean: f64,
    /// √(mean squared error); for `position`, √(mean ‖ŝ − s‖²).
    pub rmse: f64,
    /// √ of the bound's diagonal entry; for `position`, √ of the trace of its position block.
    pub sqrt_crlb: f64,
    /// rmse / sqrt_crlb.
    pub ratio: f64,
    /// Share of the draws whose estimate has this parameter on a bound (for `position`, any of
    /// the three).
    pub on_bound: f64,
    /// Mean |θ̂ − θ| (for `position`, the mean location error ‖ŝ − s‖).
    pub mean_error: f64,
    /// Median of the same.
    pub median_error: f64,
}

/// Everything `fimrh efficiency` measured.
#[derive(Debug, Clone)]
pub struct Efficiency {
    /// One row per sensor and parameter, then the sensor's position row.
    pub rows: Vec<Row>,
    /// Per sensor: share of the draws with any parameter on a bound.
    pub any_on_bound: Vec<f64>,
    /// The band (low, high) a ratio of an efficient estimator falls in, 95 % of the time.
    pub band: (f64, f64),
    /// Draws made.
    pub draws: usize,
    /// Measurements per draw.
    pub measurements: usize,
    /// Whether the bound includes the prior (the MAP objective's).
    pub with_prior: bool,
}

/// The noise stream of draw `draw` of realization `realization`: the run's own noise stream
/// under a seed moved by the draw, so no two draws, and no draw and the run, share a stream.
fn draw_rng(config: &Config, realization: usize, draw: usize) -> ChaCha8Rng {
    let seed = config
        .seed
        .wrapping_add((draw as u64 + 1).wrapping_mul(0xA076_1D64_78BD_642F));
    scenario::rng(seed, realization, Stream::Noise)
}

/// Measure along the trajectory of `run`.
pub fn measure(config: &Config, run: &SimResult, options: &EfficiencyOptions) -> Efficiency {
    let positions: Vec<Vector3<f64>> = run.trajectory.iter().map(|p| p.position).collect();
    let truth: Vec<NodeParams> = run.truth.iter().map(|s| s.params).collect();
    let noise: Vec<f64> = run.truth.iter().map(|s| s.noise_var).collect();
    let settings = estimator_settings(config);
    let with_prior = config.estimator.objective == Objective::Map;
    let fits: Vec<Vec<NodeParams>> = (0..options.draws)
        .into_par_iter()
        .map(|d| {
            let mut rng = draw_rng(config, options.realization, d);
            let mut est = Estimator::new(settings, noise.clone(), config.estimator.prior);
            let mut y = vec![0.0; truth.len()];
            for x in &positions {
                scenario::draw_measurement(&run.truth, x, &mut rng, &mut y);
                est.add(*x, &y);
            }
            est.update();
            est.estimate().to_vec()
        })
        .collect();
    let prior = with_prior.then(|| fisher::uniform_prior(&config.ranges()));
    let info = fisher::accumulated_information(
        prior,
        &Positions::from(positions.as_slice()),
        &truth,
        &noise,
    );
    let bounds = settings.bounds;
    let mut rows = Vec::new();
    let mut any_on_bound = Vec::new();
    for (j, t) in truth.iter().enumerate() {
        let tv = t.to_vector();
        let cov = info[j].try_inverse();
        let est: Vec<Vector5<f64>> = fits.iter().map(|f| f[j].to_vector()).collect();
        let on = |v: &Vector5<f64>, a: usize| v[a] <= bounds.lo[a] || v[a] >= bounds.hi[a];
        let active = |a: usize| bounds.hi[a] > bounds.lo[a];
        for a in 0..PARAMS {
            let errors: Vec<f64> = est.iter().map(|v| v[a] - tv[a]).collect();
            let rmse = mean(&errors.iter().map(|e| e * e).collect::<Vec<_>>()).sqrt();
            let sqrt_crlb = cov.map_or(f64::NAN, |c| c[(a, a)].max(0.0).sqrt());
            let abs: Vec<f64> = errors.iter().map(|e| e.abs()).collect();
            rows.push(Row {
                sensor: j,
                parameter: PARAMETERS[a],
                truth: tv[a],
                mean: mean(&est.iter().map(|v| v[a]).collect::<Vec<_>>()),
                rmse,
                sqrt_crlb,
                ratio: rmse / sqrt_crlb,
                on_bound: share(&est, |v| active(a) && on(v, a)),
                mean_error: mean(&abs),
                median_error: median(&abs),
            });
        }
        let loc: Vec<f64> = est
            .iter()
            .map(|v| (v.fixed_rows::<3>(2) - tv.fixed_rows::<3>(2)).norm())
            .collect();
        let rmse = mean(&loc.iter().map(|e| e * e).collect::<Vec<_>>()).sqrt();
        let sqrt_crlb = cov.map_or(f64::NAN, |c| {
            (c[(2, 2)] + c[(3, 3)] + c[(4, 4)]).max(0.0).sqrt()
        });
        rows.push(Row {
            sensor: j,
            parameter: "position",
            truth: 0.0,
            mean: 0.0,
            rmse,
            sqrt_crlb,
            ratio: rmse / sqrt_crlb,
            on_bound: share(&est, |v| (2..PARAMS).any(|a| active(a) && on(v, a))),
            mean_error: mean(&loc),
            median_error: median(&loc),
        });
        any_on_bound.push(share(&est, |v| (0..PARAMS).any(|a| active(a) && on(v, a))));
    }
    Efficiency {
        rows,
        any_on_bound,
        band: efficient_band(options.draws, 0.95),
        draws: options.draws,
        measurements: positions.len(),
        with_prior,
    }
}

fn share(est: &[Vector5<f64>], f: impl Fn(&Vector5<f64>) -> bool) -> f64 {
    est.iter().filter(|v| f(v)).count() as f64 / est.len().max(1) as f64
}

/// The standard normal quantile, fimrh-core's (Acklam's approximation refined by a Halley
/// step), which the reports' statistics use too.
pub use crate::stats::normal_quantile;

/// The χ² quantile at p with k degrees of freedom (Wilson–Hilferty).
pub fn chi_square_quantile(p: f64, k: usize) -> f64 {
    let k = k as f64;
    let c = 2.0 / (9.0 * k);
    k * (1.0 - c + normal_quantile(p) * c.sqrt()).powi(3)
}

/// The central `level` band of RMSE/σ over `draws` draws when the errors are N(0, σ²):
/// √(χ²_k / k) at the two tail quantiles.
pub fn efficient_band(draws: usize, level: f64) -> (f64, f64) {
    let k = draws.max(1);
    let lo = (1.0 - level) / 2.0;
    (
        (chi_square_quantile(lo, k) / k as f64).sqrt(),
        (chi_square_quantile(1.0 - lo, k) / k as f64).sqrt(),
    )
}

/// Run `fimrh efficiency`: write `efficiency.csv` and `report.md` into `out`; returns the line
/// printed at the end.
pub fn run(config: &Config, out: &Path, options: &EfficiencyOptions) -> Result<String, LabError> {
    let sim =
        closed_loop::simulate(config, options.method, options.realization).map_err(|source| {
            LabError::Run {
                run: format!(
                    "realization {}, method {}",
                    options.realization, options.method
                ),
                cause: source,
            }
        })?;
    let e = measure(config, &sim, options);
    write_atomic(out, "efficiency.csv", &csv(&e))?;
    write_atomic(out, "report.md", &report(config, options, &e))?;
    let ratios: Vec<f64> = e
        .rows
        .iter()
        .filter(|r| r.parameter == "position")
        .map(|r| r.ratio)
        .collect();
    Ok(format!(
        "{} draws of {} measurements; median RMSE/√CRLB of the positions {:.2} (band of an \
         efficient estimator {:.2}–{:.2}); wrote {}",
        e.draws,
        e.measurements,
        median(&ratios),
        e.band.0,
        e.band.1,
        out.join("report.md").display()
    ))
}

/// `efficiency.csv`.
pub fn csv(e: &Efficiency) -> String {
    let mut s = String::from(
        "sensor,parameter,truth,mean,rmse,sqrt_crlb,ratio,on_bound,mean_error,median_error\n",
    );
    for r in &e.rows {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{}",
            r.sensor,
            r.parameter,
            r.truth,
            r.mean,
            r.rmse,
            r.sqrt_crlb,
            r.ratio,
            r.on_bound,
            r.mean_error,
            r.median_error
        );
    }
    s
}

fn report(config: &Config, options: &EfficiencyOptions, e: &Efficiency) -> String {
    let mut s = String::from("# Estimator efficiency\n\n");
    let bound = if e.with_prior {
        "the Bayesian bound: the inverse of the information at the truth plus the prior \
         (`estimator.objective = \"map\"`)"
    } else {
        "the CRLB: the inverse of the measurements' information at the truth, without the prior \
         (`estimator.objective = \"mle\"`)"
    };
    let _ = writeln!(
        s,
        "Seed {}, realization {}: the trajectory of `{}` ({} measurements), its noise drawn {} \
         times, each draw fitted from scratch by `{}` with {} starts. The bound is {}.\n\nFor an \
         efficient estimator, RMSE/√bound falls in {:.3}–{:.3} in 95 % of such measurements (χ² \
         with {} degrees of freedom).\n",
        config.seed,
        options.realization,
        options.method,
        e.measurements,
        e.draws,
        config.estimator.method.name(),
        config.estimator.starts,
        bound,
        e.band.0,
        e.band.1,
        e.draws
    );
    s.push_str(
        "| sensor | parameter | RMSE | √bound | ratio | on a bound | mean error | median error |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    for r in &e.rows {
        let _ = writeln!(
            s,
            "| {} | {} | {:.4} | {:.4} | {:.3} | {:.1} % | {:.4} | {:.4} |",
            r.sensor,
            r.parameter,
            r.rmse,
            r.sqrt_crlb,
            r.ratio,
            100.0 * r.on_bound,
            r.mean_error,
            r.median_error
        );
    }
    s.push_str("\nShare of the draws with any parameter on a bound, per sensor: ");
    let shares: Vec<String> = e
        .any_on_bound
        .iter()
        .enumerate()
        .map(|(j, v)| format!("{j}: {:.1} %", 100.0 * v))
        .collect();
    s.push_str(&shares.join(", "));
    s.push_str(
        ".\n\nThe position rows: RMSE is √(mean ‖ŝ − s‖²) against √ of the trace of the bound's \
         position block; the errors are the location errors ‖ŝ − s‖.\n",
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use fimrh_core::config::PAPER_TOML;

    #[test]
    fn quantiles_match_the_tables() {
        for (p, z) in [(0.975, 1.959_964), (0.999, 3.090_232), (0.025, -1.959_964)] {
            assert!((normal_quantile(p) - z).abs() < 1e-6, "z at {p}");
        }
        // χ² tables: (p, k, quantile).
        for (p, k, q) in [
            (0.975, 10, 20.483),
            (0.025, 10, 3.247),
            (0.975, 100, 129.561),
            (0.025, 100, 74.222),
        ] {
            let got = chi_square_quantile(p, k);
            assert!(
                (got - q).abs() < 0.01 * q,
                "χ² at {p}, {k}: {got} against {q}"
            );
        }
    }

    /// Low noise and many measurements from a node far inside the box: the MLE is efficient, so
    /// every parameter's RMSE/√CRLB falls in the band of an efficient estimator (99.9 %, for
    /// five parameters at once), and no fit touches a bound.
    #[test]
    fn the_mle_is_efficient_with_low_noise_and_many_measurements() {
        let mut config = Config::from_toml(PAPER_TOML).expect("paper.toml");
        config.world.sensors = 1;
        config.world.noise_var = [1e-4, 1e-4];
        config.steps = 60;
        config.planner.horizon = 1;
        // The first seed whose node is at least a tenth of every range inside the box.
        let inside = |c: &Config| {
            let s = scenario::draw_sensors(c, 0)[0].params.to_vector();
            c.ranges()
                .iter()
                .enumerate()
                .all(|(a, (lo, hi))| s[a] - lo > 0.1 * (hi - lo) && hi - s[a] > 0.1 * (hi - lo))
        };
        config.seed = (1..)
            .find(|&seed| {
                let mut c = config.clone();
                c.seed = seed;
                inside(&c)
            })
            .expect("a seed");
        let options = EfficiencyOptions {
            draws: 400,
            method: Method::Greedy,
            realization: 0,
        };
        let sim = closed_loop::simulate(&config, options.method, 0).expect("sim");
        let e = measure(&config, &sim, &options);
        assert!(!e.with_prior);
        let band = efficient_band(options.draws, 0.999);
        for r in e.rows.iter().filter(|r| r.parameter != "position") {
            assert!(
                r.ratio > band.0 && r.ratio < band.1,
                "{}: ratio {} outside {band:?} (RMSE {}, √CRLB {})",
                r.parameter,
                r.ratio,
                r.rmse,
                r.sqrt_crlb
            );
        }
        assert!(e.rows.iter().all(|r| r.on_bound == 0.0), "{:?}", e.rows);
        assert_eq!(e.any_on_bound, vec![0.0]);
    }
}
