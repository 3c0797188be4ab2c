//! `summary.json`, and the files of a finished run (`sim`'s output, and what `run` writes
//! after its processes are done).

use super::measurements::MeasurementLog;
use super::{
    write_atomic, write_table, DirError, EstimateRow, TruthRow, ESTIMATES, SUMMARY, TRAJECTORY,
    TRUTH,
};
use fimrh_core::closed_loop::SimResult;
use fimrh_core::config::{Config, RoleHost};
use fimrh_core::stats::median;
use fimrh_ipc::{Measurement, MAX_SENSORS};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// `summary.json`: the final errors per sensor, tr F⁻¹ of the final information at the estimate
/// and at the truth, timings, search counts, and the fits stopped at the iteration cap. A run with
/// an external world has no truth: it has no errors nor tr F⁻¹ at the truth, and says so in
/// `note`.
///
/// JSON has no NaN or infinity (serde_json would write `null` for both): a number that is not
/// finite is written as the string `"inf"`, `"-inf"` or `"nan"`, so it is neither lost nor
/// silent; [`Summary::non_finite`] names such fields. (tr F⁻¹ is +∞ when the information is
/// singular, which `estimator.prior = false` allows.)
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// The planner method (`external` for an external planner).
    pub method: String,
    /// What the planner planned on (`planner.plan_at`): `estimate` or `truth`.
    #[serde(default = "plan_at_estimate")]
    pub plan_at: String,
    /// The master seed.
    pub seed: u64,
    /// The realization of the seed.
    pub realization: usize,
    /// Steps per agent.
    pub steps: usize,
    /// Agents.
    pub agents: usize,
    /// Sensors.
    pub sensors: usize,
    /// ‖ŝ − s‖ per sensor (none without the truth).
    #[serde(default, skip_serializing_if = "Option::is_none", with = "opt_numbers")]
    pub loc_error: Option<Vec<f64>>,
    /// |γ̂ − γ| per sensor (none without the truth).
    #[serde(default, skip_serializing_if = "Option::is_none", with = "opt_numbers")]
    pub gamma_error: Option<Vec<f64>>,
    /// |K̂ − K| per sensor (none without the truth).
    #[serde(default, skip_serializing_if = "Option::is_none", with = "opt_numbers")]
    pub k_error: Option<Vec<f64>>,
    /// The final estimate per sensor: [γ, K, x, y, z] (only without the truth; with it,
    /// estimates.csv and the errors say it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_estimate: Option<Vec<[f64; 5]>>,
    /// tr F⁻¹ of the final information at the final estimate.
    #[serde(with = "number")]
    pub trace_crlb_at_estimate: f64,
    /// tr F⁻¹ of the final information at the truth, with the prior the information starts
    /// from (none without the truth).
    #[serde(default, skip_serializing_if = "Option::is_none", with = "opt_number")]
    pub trace_crlb_at_truth: Option<f64>,
    /// The Cramér–Rao bound of the measurements alone: tr F⁻¹ at the truth of the final
    /// information without the prior (none without the truth, or where that information is
    /// singular).
    #[serde(default, skip_serializing_if = "Option::is_none", with = "opt_number")]
    pub trace_crlb_at_truth_without_prior: Option<f64>,
    /// What the summary cannot say, and why (a run without the truth).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    /// Seconds spent planning and estimating.
    pub timings: Timings,
    /// Search counts over the run.
    pub search: Search,
    /// Fits that stopped at the estimator's iteration cap over the run (sensors × steps).
    #[serde(default)]
    pub fits_capped: usize,
}

fn plan_at_estimate() -> String {
    "estimate".into()
}

/// The `timings` of [`Summary`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Timings {
    /// Planning seconds over the run.
    #[serde(with = "number")]
    pub plan_seconds_total: f64,
    /// Median planning seconds of a step.
    #[serde(with = "number")]
    pub plan_seconds_median: f64,
    /// Estimation seconds over the run.
    #[serde(with = "number")]
    pub estimate_seconds_total: f64,
    /// Median estimation seconds of a step.
    #[serde(with = "number")]
    pub estimate_seconds_median: f64,
}

/// The `search` of [`Summary`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Search {
    /// Leaves evaluated.
    pub leaves_evaluated: u64,
    /// Leaves skipped by branch and bound.
    pub leaves_skipped: u64,
    /// Subtrees pruned.
    pub subtrees_pruned: u64,
}

impl Summary {
    /// The summary of run `r` of realization `realization` of `config`. A run whose truth is
    /// unknown (`r.truth` empty: an external world) gets the final estimate instead of errors.
    pub fn of(config: &Config, realization: usize, r: &SimResult) -> Self {
        let errors = r.errors();
        let known = !r.truth.is_empty();
        let per = |f: fn(&(f64, f64, f64)) -> f64| known.then(|| errors.iter().map(f).collect());
        let external_planner = config.runtime.planner == RoleHost::External;
        Self {
            method: if external_planner {
                RoleHost::External.name().to_string()
            } else {
                r.method.name().to_string()
            },
            plan_at: config.planner.plan_at.as_str().to_string(),
            seed: config.seed,
            realization,
            steps: config.steps,
            agents: config.agents.len(),
            sensors: if known {
                r.truth.len()
            } else {
                r.final_estimate().len()
            },
            loc_error: per(|e| e.0),
            gamma_error: per(|e| e.1),
            k_error: per(|e| e.2),
            final_estimate: (!known).then(|| {
                r.final_estimate()
                    .iter()
                    .map(|p| [p.gamma, p.k, p.position.x, p.position.y, p.position.z])
                    .collect()
            }),
            trace_crlb_at_estimate: r.trace_crlb_at_estimate,
            trace_crlb_at_truth: known.then_some(r.trace_crlb_at_truth),
            trace_crlb_at_truth_without_prior: known
                .then(|| r.trace_crlb_at_truth_without_prior())
                .filter(|v| v.is_finite()),
            note: (!known).then(|| {
                "the world was external, so the truth is unknown: the errors and tr F⁻¹ at the \
                 truth need it; the final estimate and tr F⁻¹ at it are what can be known"
                    .to_string()
            }),
            timings: Timings {
                plan_seconds_total: r.plan_seconds.iter().sum(),
                // A run of one step plans nothing.
                plan_seconds_median: median_or_zero(&r.plan_seconds),
                estimate_seconds_total: r.estimate_seconds.iter().sum(),
                estimate_seconds_median: median_or_zero(&r.estimate_seconds),
            },
            search: Search {
                leaves_evaluated: r.search.leaves,
                leaves_skipped: r.search.leaves_skipped,
                subtrees_pruned: r.search.subtrees_pruned,
            },
            fits_capped: r.fits_capped(),
        }
    }

    /// The fields that hold a number that is not finite (written as a string).
    pub fn non_finite(&self) -> Vec<String> {
        let mut out = Vec::new();
        for (name, v) in [
            ("loc_error", &self.loc_error),
            ("gamma_error", &self.gamma_error),
            ("k_error", &self.k_error),
        ] {
            let Some(v) = v else { continue };
            if let Some(j) = v.iter().position(|x| !x.is_finite()) {
                out.push(format!("{name}[{j}] = {}", v[j]));
            }
        }
        let t = &self.timings;
        for (name, v) in [
            ("trace_crlb_at_estimate", self.trace_crlb_at_estimate),
            (
                "trace_crlb_at_truth",
                self.trace_crlb_at_truth.unwrap_or(0.0),
            ),
            ("timings.plan_seconds_total", t.plan_seconds_total),
            ("timings.plan_seconds_median", t.plan_seconds_median),
            ("timings.estimate_seconds_total", t.estimate_seconds_total),
            ("timings.estimate_seconds_median", t.estimate_seconds_median),
        ] {
            if !v.is_finite() {
                out.push(format!("{name} = {v}"));
            }
        }
        out
    }

    /// The JSON text (pretty, with a final line end).
    pub fn to_json(&self) -> Result<String, DirError> {
        let mut text = serde_json::to_string_pretty(self).map_err(|e| DirError::Encode {
            file: SUMMARY.to_string(),
            what: e.to_string(),
        })?;
        text.push('\n');
        Ok(text)
    }

    /// Write `summary.json` into `dir` (atomically).
    pub fn write(&self, dir: &Path) -> Result<(), DirError> {
        write_atomic(dir, SUMMARY, &self.to_json()?)
    }

    /// Read `summary.json` from `dir`.
    pub fn read(dir: &Path) -> Result<Self, DirError> {
        let path = dir.join(SUMMARY);
        let text = std::fs::read_to_string(&path).map_err(|source| DirError::Io {
            path: path.clone(),
            cause: source,
        })?;
        serde_json::from_str(&text).map_err(|e| DirError::Parse {
            file: SUMMARY.to_string(),
            line: e.line(),
            what: e.to_string(),
        })
    }
}

fn median_or_zero(v: &[f64]) -> f64 {
    if v.is_empty() {
        0.0
    } else {
        median(v)
    }
}

/// How a number of [`Summary`] is written: as a JSON number when finite, else as `"inf"`,
/// `"-inf"` or `"nan"`.
mod number {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            s.serialize_f64(*v)
        } else if v.is_nan() {
            s.serialize_str("nan")
        } else if *v > 0.0 {
            s.serialize_str("inf")
        } else {
            s.serialize_str("-inf")
        }
    }

    #[derive(Deserialize)]
    #[serde(untagged)]
    pub enum Number {
        Plain(f64),
        Word(String),
    }

    impl Number {
        pub fn value<E: serde::de::Error>(self) -> Result<f64, E> {
            match self {
                Number::Plain(v) => Ok(v),
                Number::Word(w) => match w.as_str() {
                    "inf" => Ok(f64::INFINITY),
                    "-inf" => Ok(f64::NEG_INFINITY),
                    "nan" => Ok(f64::NAN),
                    other => Err(E::custom(format!(
                        "expected a number, \"inf\", \"-inf\" or \"nan\", got \"{other}\""
                    ))),
                },
            }
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Number::deserialize(d)?.value()
    }
}

/// [`number`] for each element of a list.
mod numbers {
    use serde::ser::SerializeSeq;
    use serde::Serializer;

    struct One(f64);

    impl serde::Serialize for One {
        fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            super::number::serialize(&self.0, s)
        }
    }

    pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(Some(v.len()))?;
        for x in v {
            seq.serialize_element(&One(*x))?;
        }
        seq.end()
    }
}

/// [`number`] for an optional number (a field left out when `None`).
mod opt_number {
    use super::number::Number;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
        match v {
            Some(v) => super::number::serialize(v, s),
            None => s.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
        Option::<Number>::deserialize(d)?
            .map(Number::value)
            .transpose()
    }
}

/// [`numbers`] for an optional list (a field left out when `None`).
mod opt_numbers {
    use super::number::Number;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &Option<Vec<f64>>, s: S) -> Result<S::Ok, S::Error> {
        match v {
            Some(v) => super::numbers::serialize(v, s),
            None => s.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Vec<f64>>, D::Error> {
        Option::<Vec<Number>>::deserialize(d)?
            .map(|v| v.into_iter().map(Number::value).collect())
            .transpose()
    }
}

/// Write the files of a finished run into `dir`: trajectory.csv, estimates.csv, truth.csv,
/// measurements.csv and summary.json (last: it is there only if the others are). Returns the
/// summary.
pub fn write_sim(
    dir: &Path,
    config: &Config,
    realization: usize,
    r: &SimResult,
) -> Result<Summary, DirError> {
    write_table(dir, TRAJECTORY, &r.trajectory)?;
    write_table(dir, ESTIMATES, &EstimateRow::of(&r.estimates))?;
    write_table(dir, TRUTH, &TruthRow::of(&r.truth))?;
    write_measurements(dir, r)?;
    let summary = Summary::of(config, realization, r);
    summary.write(dir)?;
    Ok(summary)
}

/// The run id that `sim`'s measurements.csv names in its first line: no run's estimator replays
/// it, and every other line is what `run`'s world writes.
pub const SIM_LOG_RUN: &str = "sim";

/// `r`'s measurements as measurements.csv, the file `run`'s world writes.
fn write_measurements(dir: &Path, r: &SimResult) -> Result<(), DirError> {
    let sensors = r.truth.len();
    let mut log = MeasurementLog::create(dir, SIM_LOG_RUN, sensors)?;
    let mut noise_var = [0.0; MAX_SENSORS];
    for (n, s) in noise_var.iter_mut().zip(&r.truth) {
        *n = s.noise_var;
    }
    let per_point = r.rss.chunks_exact(sensors.max(1));
    let mut step: Vec<Measurement> = Vec::new();
    for (p, rss) in r.trajectory.iter().zip(per_point) {
        if step.first().is_some_and(|m| m.step != p.step as u64) {
            log.append_step(&step)?;
            step.clear();
        }
        let mut m = Measurement {
            step: p.step as u64,
            agent: p.agent as u32,
            sensors: sensors as u32,
            position: [p.position.x, p.position.y, p.position.z],
            rss: [0.0; MAX_SENSORS],
            noise_var,
            sent_ns: 0,
        };
        m.rss[..sensors].copy_from_slice(rss);
        step.push(m);
    }
    if !step.is_empty() {
        log.append_step(&step)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ±∞ and NaN are written as words, read back as themselves, and named; finite numbers stay
    /// numbers.
    #[test]
    fn non_finite_numbers_are_written_as_words_and_read_back() {
        let mut s = Summary {
            method: "dp".into(),
            plan_at: "estimate".into(),
            seed: 1,
            realization: 0,
            steps: 1,
            agents: 1,
            sensors: 2,
            loc_error: Some(vec![1.5, f64::NAN]),
            gamma_error: Some(vec![0.0, 1.0]),
            k_error: Some(vec![2.0, 3.0]),
            final_estimate: None,
            trace_crlb_at_estimate: f64::INFINITY,
            trace_crlb_at_truth: Some(4.25),
            trace_crlb_at_truth_without_prior: None,
            note: None,
            timings: Timings {
                plan_seconds_total: 0.0,
                plan_seconds_median: 0.0,
                estimate_seconds_total: 0.5,
                estimate_seconds_median: f64::NEG_INFINITY,
            },
            search: Search {
                leaves_evaluated: 0,
                leaves_skipped: 0,
                subtrees_pruned: 0,
            },
            fits_capped: 0,
        };
        let text = s.to_json().expect("json");
        let v: serde_json::Value = serde_json::from_str(&text).expect("valid JSON");
        assert_eq!(v["trace_crlb_at_estimate"], "inf");
        assert_eq!(v["loc_error"][1], "nan");
        assert_eq!(v["loc_error"][0], 1.5);
        assert_eq!(v["timings"]["estimate_seconds_median"], "-inf");
        assert_eq!(v["trace_crlb_at_truth"], 4.25);
        assert!(!text.contains("null"), "{text}");
        let back: Summary = serde_json::from_str(&text).expect("read back");
        assert!(back.loc_error.as_ref().expect("errors")[1].is_nan());
        assert_eq!(back.trace_crlb_at_estimate, f64::INFINITY);
        assert_eq!(
            s.non_finite().len(),
            3,
            "loc_error, tr F⁻¹ at the estimate, a median: {:?}",
            s.non_finite()
        );
        s.loc_error = Some(vec![1.5, 0.25]);
        s.trace_crlb_at_estimate = 1.0;
        s.timings.estimate_seconds_median = 0.5;
        assert!(s.non_finite().is_empty());
    }
}
