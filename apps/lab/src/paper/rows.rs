//! The method sweep's result files, one row type each, and the runs they hold. The report and
//! figures are written from [`Run`]s, which hold exactly what these files hold, so a merge of
//! partial folders (whose rows are read back) writes what one host writes.

use crate::shard::{take_numbered, MergeError};
use fimrh_core::closed_loop::SimResult;
use fimrh_core::plan::Method;
use fimrh_run::dir::{self, DirError, Fields, Record, Row};
use std::collections::HashMap;
use std::path::Path;

/// `runs.csv`: the final errors of every sensor of every run.
pub(crate) const RUNS: &str = "runs.csv";
/// `costs.csv`: tr F⁻¹ at the estimate after every step of every run.
pub(crate) const COSTS: &str = "costs.csv";
/// `timing.csv`: the planning and estimation seconds of every step of every run.
pub(crate) const TIMING: &str = "timing.csv";
/// `crlb.csv`: the final tr F⁻¹ of every run at the truth and at the estimate (with the prior),
/// and at the truth without it.
pub(crate) const CRLB: &str = "crlb.csv";
/// `trajectories.csv`: every run's flown path and its true and final estimated sensor
/// positions.
pub(crate) const TRAJECTORIES: &str = "trajectories.csv";

/// The realization whose trajectories the figure shows.
pub(crate) const SHOWN: usize = 0;

/// One finished run, as the result files hold it. Every table leads with one column per swept
/// key (none without a `[sweep]`), the run's value of it, or empty where its method does not
/// use the key.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Run {
    /// The text of each swept key's value ([`fimrh_core::config::SweepPoint::texts_for`]).
    pub swept: Vec<String>,
    pub realization: usize,
    pub method: Method,
    /// Per sensor: the final location, γ and K errors (`runs.csv`).
    pub errors: Vec<(f64, f64, f64)>,
    /// tr F⁻¹ at the estimate after each step (`costs.csv`).
    pub costs: Vec<f64>,
    /// Planning seconds of each step but the last (`timing.csv`).
    pub plan_seconds: Vec<f64>,
    /// Estimation seconds of each step (`timing.csv`).
    pub estimate_seconds: Vec<f64>,
    /// tr F⁻¹ of the final information at the truth (`crlb.csv`).
    pub trace_crlb_at_truth: f64,
    /// tr F⁻¹ of the final information at the final estimate (`crlb.csv`).
    pub trace_crlb_at_estimate: f64,
    /// tr F⁻¹ at the truth of the measurements' information alone, without the prior: the
    /// Cramér–Rao bound (+∞ where singular; `crlb.csv`; `None` in a folder written before the
    /// column was).
    pub trace_crlb_without_prior: Option<f64>,
    /// Where it measured and the sensors (`trajectories.csv`).
    pub trajectory: Trajectory,
}

/// A run's flown path with the true and the final estimated sensor positions.
#[derive(Debug, Clone, PartialEq, Default)]
pub(crate) struct Trajectory {
    /// Measurement positions, by step then agent.
    pub path: Vec<[f64; 3]>,
    /// True sensor positions.
    pub truth: Vec<[f64; 3]>,
    /// Final estimated sensor positions.
    pub estimate: Vec<[f64; 3]>,
}

impl Run {
    /// The run of `method` on `realization` at the swept values `swept` that gave `r`.
    pub(crate) fn of(
        swept: Vec<String>,
        realization: usize,
        method: Method,
        r: &SimResult,
    ) -> Self {
        let trajectory = Trajectory {
            path: r.trajectory.iter().map(|p| p.position.into()).collect(),
            truth: r.truth.iter().map(|s| s.params.position.into()).collect(),
            estimate: r
                .final_estimate()
                .iter()
                .map(|e| e.position.into())
                .collect(),
        };
        Self {
            swept,
            realization,
            method,
            errors: r.errors(),
            costs: r.costs.clone(),
            plan_seconds: r.plan_seconds.clone(),
            estimate_seconds: r.estimate_seconds.clone(),
            trace_crlb_at_truth: r.trace_crlb_at_truth,
            trace_crlb_at_estimate: r.trace_crlb_at_estimate,
            trace_crlb_without_prior: Some(r.trace_crlb_at_truth_without_prior()),
            trajectory,
        }
    }
}

fn method(r: &Record<'_>, k: usize) -> Result<Method, DirError> {
    r.named(k, "a method", Method::from_name)
}

/// A row of `runs.csv`: `realization,method,sensor,loc_error,gamma_error,k_error`.
#[derive(Debug, Clone, Copy)]
struct ErrorRow {
    realization: usize,
    method: Method,
    sensor: usize,
    errors: (f64, f64, f64),
}

impl Row for ErrorRow {
    const COLUMNS: &'static [&'static str] = &[
        "realization",
        "method",
        "sensor",
        "loc_error",
        "gamma_error",
        "k_error",
    ];

    fn write(&self, f: &mut Fields<'_>) {
        let e = self.errors;
        f.push(self.realization)
            .push(self.method)
            .push(self.sensor)
            .push(e.0)
            .push(e.1)
            .push(e.2);
    }

    fn read(r: &Record<'_>) -> Result<Self, DirError> {
        Ok(Self {
            realization: r.get(0)?,
            method: method(r, 1)?,
            sensor: r.get(2)?,
            errors: (r.get(3)?, r.get(4)?, r.get(5)?),
        })
    }
}

/// A row of `costs.csv`: `realization,method,step,cost`.
#[derive(Debug, Clone, Copy)]
struct CostRow {
    realization: usize,
    method: Method,
    step: usize,
    cost: f64,
}

impl Row for CostRow {
    const COLUMNS: &'static [&'static str] = &["realization", "method", "step", "cost"];

    fn write(&self, f: &mut Fields<'_>) {
        f.push(self.realization)
            .push(self.method)
            .push(self.step)
            .push(self.cost);
    }

    fn read(r: &Record<'_>) -> Result<Self, DirError> {
        Ok(Self {
            realization: r.get(0)?,
            method: method(r, 1)?,
            step: r.get(2)?,
            cost: r.get(3)?,
        })
    }
}

/// A row of `timing.csv`: `realization,method,step,plan_seconds,estimate_seconds` (no planning
/// after the last step).
#[derive(Debug, Clone, Copy)]
struct TimingRow {
    realization: usize,
    method: Method,
    step: usize,
    plan_seconds: Option<f64>,
    estimate_seconds: f64,
}

impl Row for TimingRow {
    const COLUMNS: &'static [&'static str] = &[
        "realization",
        "method",
        "step",
        "plan_seconds",
        "estimate_seconds",
    ];

    fn write(&self, f: &mut Fields<'_>) {
        f.push(self.realization)
            .push(self.method)
            .push(self.step)
            .opt(self.plan_seconds)
            .push(self.estimate_seconds);
    }

    fn read(r: &Record<'_>) -> Result<Self, DirError> {
        Ok(Self {
            realization: r.get(0)?,
            method: method(r, 1)?,
            step: r.get(2)?,
            plan_seconds: r.opt(3)?,
            estimate_seconds: r.get(4)?,
        })
    }
}

/// A row of `crlb.csv`: `realization,method,trace_crlb_at_truth,trace_crlb_at_estimate,
/// trace_crlb_at_truth_without_prior` (the first two with the prior).
#[derive(Debug, Clone, Copy)]
struct CrlbRow {
    realization: usize,
    method: Method,
    at_truth: f64,
    at_estimate: f64,
    without_prior: Option<f64>,
}

impl Row for CrlbRow {
    const COLUMNS: &'static [&'static str] = &[
        "realization",
        "method",
        "trace_crlb_at_truth",
        "trace_crlb_at_estimate",
        "trace_crlb_at_truth_without_prior",
    ];
    const OPTIONAL: &'static [&'static str] = &["trace_crlb_at_truth_without_prior"];

    fn write(&self, f: &mut Fields<'_>) {
        f.push(self.realization)
            .push(self.method)
            .push(self.at_truth)
            .push(self.at_estimate)
            .opt(self.without_prior);
    }

    fn read(r: &Record<'_>) -> Result<Self, DirError> {
        Ok(Self {
            realization: r.get(0)?,
            method: method(r, 1)?,
            at_truth: r.get(2)?,
            at_estimate: r.get(3)?,
            without_prior: r.opt(4)?,
        })
    }
}

/// What a point of `trajectories.csv` is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Point {
    /// A measurement position.
    Path,
    /// A true sensor position.
    Truth,
    /// A final estimated sensor position.
    Estimate,
}

impl Point {
    const ALL: [Point; 3] = [Point::Path, Point::Truth, Point::Estimate];

    fn name(self) -> &'static str {
        match self {
            Point::Path => "path",
            Point::Truth => "truth",
            Point::Estimate => "estimate",
        }
    }
}

/// A row of `trajectories.csv`: `realization,method,point,index,x,y,z`.
#[derive(Debug, Clone, Copy)]
struct PointRow {
    realization: usize,
    method: Method,
    point: Point,
    index: usize,
    at: [f64; 3],
}

impl Row for PointRow {
    const COLUMNS: &'static [&'static str] =
        &["realization", "method", "point", "index", "x", "y", "z"];

    fn write(&self, f: &mut Fields<'_>) {
        f.push(self.realization)
            .push(self.method)
            .push(self.point.name())
            .push(self.index)
            .push(self.at[0])
            .push(self.at[1])
            .push(self.at[2]);
    }

    fn read(r: &Record<'_>) -> Result<Self, DirError> {
        Ok(Self {
            realization: r.get(0)?,
            method: method(r, 1)?,
            point: r.named(2, "path, truth or estimate", |v| {
                Point::ALL.into_iter().find(|p| p.name() == v)
            })?,
            index: r.get(3)?,
            at: [r.get(4)?, r.get(5)?, r.get(6)?],
        })
    }
}

/// The result tables [`write`] writes (a partial folder's manifest holds their digests).
pub(crate) const TABLES: [&str; 5] = [RUNS, COSTS, TIMING, CRLB, TRAJECTORIES];

/// Write the result files of `runs` into `out`, each table led by the columns `keys` (the
/// swept keys, whose values each run's `swept` holds).
pub(crate) fn write(out: &Path, keys: &[String], runs: &[Run]) -> Result<(), DirError> {
    let mut errors = Vec::new();
    let mut costs = Vec::new();
    let mut timing = Vec::new();
    let mut crlb = Vec::new();
    let mut points = Vec::new();
    for r in runs {
        let (swept, realization, method) = (&r.swept[..], r.realization, r.method);
        for (sensor, &e) in r.errors.iter().enumerate() {
            errors.push((
                swept,
                ErrorRow {
                    realization,
                    method,
                    sensor,
                    errors: e,
                },
            ));
        }
        for (step, &cost) in r.costs.iter().enumerate() {
            costs.push((
                swept,
                CostRow {
                    realization,
                    method,
                    step,
                    cost,
                },
            ));
        }
        for (step, &e) in r.estimate_seconds.iter().enumerate() {
            timing.push((
                swept,
                TimingRow {
                    realization,
                    method,
                    step,
                    plan_seconds: r.plan_seconds.get(step).copied(),
                    estimate_seconds: e,
                },
            ));
        }
        crlb.push((
            swept,
            CrlbRow {
                realization,
                method,
                at_truth: r.trace_crlb_at_truth,
                at_estimate: r.trace_crlb_at_estimate,
                without_prior: r.trace_crlb_without_prior,
            },
        ));
        let t = &r.trajectory;
        for (point, list) in [
            (Point::Path, &t.path),
            (Point::Truth, &t.truth),
            (Point::Estimate, &t.estimate),
        ] {
            for (index, &at) in list.iter().enumerate() {
                points.push((
                    swept,
                    PointRow {
                        realization,
                        method,
                        point,
                        index,
                        at,
                    },
                ));
            }
        }
    }
    fn keyed<'a, R>(rows: &'a [(&'a [String], R)]) -> impl Iterator<Item = (&'a [String], &'a R)> {
        rows.iter().map(|(k, r)| (*k, r))
    }
    dir::write_keyed_table(out, RUNS, keys, keyed(&errors))?;
    dir::write_keyed_table(out, COSTS, keys, keyed(&costs))?;
    dir::write_keyed_table(out, TIMING, keys, keyed(&timing))?;
    dir::write_keyed_table(out, CRLB, keys, keyed(&crlb))?;
    dir::write_keyed_table(out, TRAJECTORIES, keys, keyed(&points))?;
    Ok(())
}

/// A run: its swept values, realization and method.
pub(crate) type Key = (Vec<String>, usize, Method);

/// How messages name the run `key`.
pub(crate) fn run_name(keys: &[String], key: &Key) -> String {
    let mut s = format!("realization {}, method {}", key.1, key.2);
    for (k, v) in keys.iter().zip(&key.0) {
        if !v.is_empty() {
            s.push_str(&format!(", {k} = {v}"));
        }
    }
    s
}

/// The rows of `file`, grouped by run; each group's rows in file order.
fn grouped<R: Row>(
    folder: &Path,
    file: &str,
    keys: &[String],
    key: impl Fn(&R) -> (usize, Method),
) -> Result<HashMap<Key, Vec<R>>, MergeError> {
    let rows: Vec<(Vec<String>, R)> =
        dir::read_keyed(folder, file, keys).map_err(|source| MergeError::Rows {
            dir: folder.to_path_buf(),
            cause: source,
        })?;
    let mut out: HashMap<Key, Vec<R>> = HashMap::new();
    for (swept, r) in rows {
        let (realization, method) = key(&r);
        out.entry((swept, realization, method)).or_default().push(r);
    }
    Ok(out)
}

/// The runs of the result files in `folder` (led by the columns `keys`), in the order of
/// `crlb.csv` (one row per run).
pub(crate) fn read(folder: &Path, keys: &[String]) -> Result<Vec<Run>, MergeError> {
    let finals: Vec<(Vec<String>, CrlbRow)> =
        dir::read_keyed(folder, CRLB, keys).map_err(|source| MergeError::Rows {
            dir: folder.to_path_buf(),
            cause: source,
        })?;
    let mut errors = grouped(folder, RUNS, keys, |r: &ErrorRow| (r.realization, r.method))?;
    let mut costs = grouped(folder, COSTS, keys, |r: &CostRow| (r.realization, r.method))?;
    let mut timing = grouped(folder, TIMING, keys, |r: &TimingRow| {
        (r.realization, r.method)
    })?;
    let mut points = grouped(folder, TRAJECTORIES, keys, |r: &PointRow| {
        (r.realization, r.method)
    })?;
    let mut runs = Vec::with_capacity(finals.len());
    for (swept, f) in finals {
        let key: Key = (swept, f.realization, f.method);
        let run = run_name(keys, &key);
        let errors = take_numbered(folder, RUNS, &mut errors, &key, &run, |r| r.sensor)?;
        let costs = take_numbered(folder, COSTS, &mut costs, &key, &run, |r| r.step)?;
        let timing = take_numbered(folder, TIMING, &mut timing, &key, &run, |r| r.step)?;
        let mut trajectory = Trajectory::default();
        for p in points.remove(&key).unwrap_or_default() {
            let list = match p.point {
                Point::Path => &mut trajectory.path,
                Point::Truth => &mut trajectory.truth,
                Point::Estimate => &mut trajectory.estimate,
            };
            if p.index != list.len() {
                return Err(MergeError::invalid(
                    folder.join(TRAJECTORIES),
                    format!(
                        "the {} points of {run} are not numbered 0, 1, 2, … in order",
                        p.point.name(),
                    ),
                ));
            }
            list.push(p.at);
        }
        runs.push(Run {
            swept: key.0,
            realization: f.realization,
            method: f.method,
            errors: errors.iter().map(|r| r.errors).collect(),
            costs: costs.iter().map(|r| r.cost).collect(),
            plan_seconds: timing.iter().filter_map(|r| r.plan_seconds).collect(),
            estimate_seconds: timing.iter().map(|r| r.estimate_seconds).collect(),
            trace_crlb_at_truth: f.at_truth,
            trace_crlb_at_estimate: f.at_estimate,
            trace_crlb_without_prior: f.without_prior,
            trajectory,
        });
    }
    for (file, left) in [
        (RUNS, errors.into_keys().next()),
        (COSTS, costs.into_keys().next()),
        (TIMING, timing.into_keys().next()),
        (TRAJECTORIES, points.into_keys().next()),
    ] {
        if let Some(key) = left {
            return Err(MergeError::invalid(
                folder.join(file),
                format!(
                    "holds rows of {}, a run {CRLB} does not list",
                    run_name(keys, &key)
                ),
            ));
        }
    }
    Ok(runs)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two runs with numbers whose text is long, tiny, negative zero or infinite.
    pub(crate) fn runs() -> Vec<Run> {
        let a = Run {
            swept: vec!["5".into(), "[2.0, 5.0]".into()],
            realization: 0,
            method: Method::Dp,
            errors: vec![(0.1 + 0.2, 1e-300, -0.0), (123.456789, 2.5, 1.0 / 3.0)],
            costs: vec![1e6 / 7.0, 99.5, 3.0],
            plan_seconds: vec![1.25e-4, 0.003],
            estimate_seconds: vec![0.1, 0.2, 0.30000000000000004],
            trace_crlb_at_truth: 17.0 / 3.0,
            trace_crlb_at_estimate: f64::INFINITY,
            trace_crlb_without_prior: Some(1e-300),
            trajectory: Trajectory {
                path: vec![[100.0, -100.0, 50.0], [110.0, -100.0, 53.0]],
                truth: vec![[1.5, 2.5, 3.5], [-0.1, 0.7, 9.9]],
                estimate: vec![[1.0, 2.0, 3.0], [0.0, 0.0, 1.0 / 7.0]],
            },
        };
        let b = Run {
            swept: vec![String::new(), "[2.0, 5.0]".into()],
            realization: 1,
            method: Method::Random,
            trajectory: Trajectory::default(),
            errors: vec![(5.0, 6.0, 7.0), (8.0, 9.0, 10.0)],
            ..a.clone()
        };
        vec![a, b]
    }

    #[test]
    fn runs_read_back_are_the_runs_written() {
        let dir = std::env::temp_dir().join(format!("fimrh-lab-paper-rows-{}", std::process::id()));
        let keys = ["planner.horizon".to_string(), "world.noise_var".to_string()];
        let written = runs();
        write(&dir, &keys, &written).expect("write");
        let read_back = read(&dir, &keys).expect("read");
        assert_eq!(read_back, written);
        let text = std::fs::read_to_string(dir.join(COSTS)).expect("costs");
        assert!(
            text.starts_with("planner.horizon,world.noise_var,realization,method,step,cost\n5,\"[2.0, 5.0]\",0,dp,0,"),
            "{text}"
        );
        // A run whose rows are out of order is refused, naming the file and the run.
        let swapped = text.replacen(",0,dp,0,", ",0,dp,9,", 1);
        std::fs::write(dir.join(COSTS), swapped).expect("write costs");
        let e = read(&dir, &keys).expect_err("out of order");
        assert!(
            e.to_string().contains("costs.csv") && e.to_string().contains("planner.horizon = 5"),
            "{e}"
        );
        // Without a sweep, the tables are the paper's.
        let plain: Vec<Run> = runs()
            .into_iter()
            .map(|r| Run {
                swept: Vec::new(),
                ..r
            })
            .collect();
        write(&dir, &[], &plain).expect("write");
        let text = std::fs::read_to_string(dir.join(COSTS)).expect("costs");
        assert!(
            text.starts_with("realization,method,step,cost\n0,dp,0,"),
            "{text}"
        );
        assert_eq!(read(&dir, &[]).expect("read"), plain);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
