//! The method sweep's result files, one row type each, and the runs they hold. The report and
//! figures are written from [`Run`]s, which hold exactly what these files hold, so a merge of
//! partial folders (whose rows are read back) writes what one host writes.

use crate::shard::MergeError;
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
/// `crlb.csv`: the final tr F⁻¹ of every run at the truth and at the estimate.
pub(crate) const CRLB: &str = "crlb.csv";
/// `trajectories.csv`: realization 0's flown paths and sensor positions, per method.
pub(crate) const TRAJECTORIES: &str = "trajectories.csv";

/// The realization whose trajectories the figure shows.
pub(crate) const SHOWN: usize = 0;

/// One finished run, as the result files hold it.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Run {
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
    /// For realization [`SHOWN`]: where it measured and the sensors (`trajectories.csv`).
    pub trajectory: Option<Trajectory>,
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
    /// The run of `method` on `realization` that gave `r`.
    pub(crate) fn of(realization: usize, method: Method, r: &SimResult) -> Self {
        let trajectory = (realization == SHOWN).then(|| Trajectory {
            path: r.trajectory.iter().map(|p| p.position.into()).collect(),
            truth: r.truth.iter().map(|s| s.params.position.into()).collect(),
            estimate: r
                .final_estimate()
                .iter()
                .map(|e| e.position.into())
                .collect(),
        });
        Self {
            realization,
            method,
            errors: r.errors(),
            costs: r.costs.clone(),
            plan_seconds: r.plan_seconds.clone(),
            estimate_seconds: r.estimate_seconds.clone(),
            trace_crlb_at_truth: r.trace_crlb_at_truth,
            trace_crlb_at_estimate: r.trace_crlb_at_estimate,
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

/// A row of `crlb.csv`: `realization,method,trace_crlb_at_truth,trace_crlb_at_estimate`.
#[derive(Debug, Clone, Copy)]
struct CrlbRow {
    realization: usize,
    method: Method,
    at_truth: f64,
    at_estimate: f64,
}

impl Row for CrlbRow {
    const COLUMNS: &'static [&'static str] = &[
        "realization",
        "method",
        "trace_crlb_at_truth",
        "trace_crlb_at_estimate",
    ];

    fn write(&self, f: &mut Fields<'_>) {
        f.push(self.realization)
            .push(self.method)
            .push(self.at_truth)
            .push(self.at_estimate);
    }

    fn read(r: &Record<'_>) -> Result<Self, DirError> {
        Ok(Self {
            realization: r.get(0)?,
            method: method(r, 1)?,
            at_truth: r.get(2)?,
            at_estimate: r.get(3)?,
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

/// Write the result files of `runs` into `out`.
pub(crate) fn write(out: &Path, runs: &[Run]) -> Result<(), DirError> {
    let mut errors = Vec::new();
    let mut costs = Vec::new();
    let mut timing = Vec::new();
    let mut crlb = Vec::new();
    let mut points = Vec::new();
    for r in runs {
        let (realization, method) = (r.realization, r.method);
        for (sensor, &e) in r.errors.iter().enumerate() {
            errors.push(ErrorRow {
                realization,
                method,
                sensor,
                errors: e,
            });
        }
        for (step, &cost) in r.costs.iter().enumerate() {
            costs.push(CostRow {
                realization,
                method,
                step,
                cost,
            });
        }
        for (step, &e) in r.estimate_seconds.iter().enumerate() {
            timing.push(TimingRow {
                realization,
                method,
                step,
                plan_seconds: r.plan_seconds.get(step).copied(),
                estimate_seconds: e,
            });
        }
        crlb.push(CrlbRow {
            realization,
            method,
            at_truth: r.trace_crlb_at_truth,
            at_estimate: r.trace_crlb_at_estimate,
        });
        if let Some(t) = &r.trajectory {
            for (point, list) in [
                (Point::Path, &t.path),
                (Point::Truth, &t.truth),
                (Point::Estimate, &t.estimate),
            ] {
                for (index, &at) in list.iter().enumerate() {
                    points.push(PointRow {
                        realization,
                        method,
                        point,
                        index,
                        at,
                    });
                }
            }
        }
    }
    dir::write_table(out, RUNS, &errors)?;
    dir::write_table(out, COSTS, &costs)?;
    dir::write_table(out, TIMING, &timing)?;
    dir::write_table(out, CRLB, &crlb)?;
    dir::write_table(out, TRAJECTORIES, &points)?;
    Ok(())
}

type Key = (usize, Method);

/// The rows of `file`, grouped by run; each group's rows in file order.
fn grouped<R: Row>(
    folder: &Path,
    file: &str,
    key: impl Fn(&R) -> Key,
) -> Result<HashMap<Key, Vec<R>>, MergeError> {
    let rows: Vec<R> = dir::read(folder, file).map_err(|source| MergeError::Rows {
        dir: folder.to_path_buf(),
        source,
    })?;
    let mut out: HashMap<Key, Vec<R>> = HashMap::new();
    for r in rows {
        out.entry(key(&r)).or_default().push(r);
    }
    Ok(out)
}

/// Take the rows of run `key` from `groups`, checking that their `index` counts 0, 1, 2, …
fn take<R>(
    folder: &Path,
    file: &str,
    groups: &mut HashMap<Key, Vec<R>>,
    key: Key,
    index: impl Fn(&R) -> usize,
) -> Result<Vec<R>, MergeError> {
    let run = format!("realization {}, method {}", key.0, key.1);
    crate::shard::take_numbered(folder, file, groups, &key, &run, index)
}

/// The runs of the result files in `folder`, in the order of `crlb.csv` (one row per run).
pub(crate) fn read(folder: &Path) -> Result<Vec<Run>, MergeError> {
    let finals: Vec<CrlbRow> = dir::read(folder, CRLB).map_err(|source| MergeError::Rows {
        dir: folder.to_path_buf(),
        source,
    })?;
    let mut errors = grouped(folder, RUNS, |r: &ErrorRow| (r.realization, r.method))?;
    let mut costs = grouped(folder, COSTS, |r: &CostRow| (r.realization, r.method))?;
    let mut timing = grouped(folder, TIMING, |r: &TimingRow| (r.realization, r.method))?;
    let mut points = grouped(folder, TRAJECTORIES, |r: &PointRow| {
        (r.realization, r.method)
    })?;
    let mut runs = Vec::with_capacity(finals.len());
    for f in finals {
        let key = (f.realization, f.method);
        let errors = take(folder, RUNS, &mut errors, key, |r| r.sensor)?;
        let costs = take(folder, COSTS, &mut costs, key, |r| r.step)?;
        let timing = take(folder, TIMING, &mut timing, key, |r| r.step)?;
        let mut trajectory = None;
        if let Some(rows) = points.remove(&key) {
            let mut t = Trajectory::default();
            for p in rows {
                let list = match p.point {
                    Point::Path => &mut t.path,
                    Point::Truth => &mut t.truth,
                    Point::Estimate => &mut t.estimate,
                };
                if p.index != list.len() {
                    return Err(MergeError::invalid(
                        folder.join(TRAJECTORIES),
                        format!(
                            "the {} points of realization {}, method {} are not numbered 0, 1, 2, … in order",
                            p.point.name(),
                            key.0,
                            key.1
                        ),
                    ));
                }
                list.push(p.at);
            }
            trajectory = Some(t);
        }
        runs.push(Run {
            realization: f.realization,
            method: f.method,
            errors: errors.iter().map(|r| r.errors).collect(),
            costs: costs.iter().map(|r| r.cost).collect(),
            plan_seconds: timing.iter().filter_map(|r| r.plan_seconds).collect(),
            estimate_seconds: timing.iter().map(|r| r.estimate_seconds).collect(),
            trace_crlb_at_truth: f.at_truth,
            trace_crlb_at_estimate: f.at_estimate,
            trajectory,
        });
    }
    for (file, left) in [
        (RUNS, errors.keys().next().copied()),
        (COSTS, costs.keys().next().copied()),
        (TIMING, timing.keys().next().copied()),
        (TRAJECTORIES, points.keys().next().copied()),
    ] {
        if let Some((r, m)) = left {
            return Err(MergeError::invalid(
                folder.join(file),
                format!("holds rows of realization {r}, method {m}, a run {CRLB} does not list"),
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
            realization: 0,
            method: Method::Dp,
            errors: vec![(0.1 + 0.2, 1e-300, -0.0), (123.456789, 2.5, 1.0 / 3.0)],
            costs: vec![1e6 / 7.0, 99.5, 3.0],
            plan_seconds: vec![1.25e-4, 0.003],
            estimate_seconds: vec![0.1, 0.2, 0.30000000000000004],
            trace_crlb_at_truth: 17.0 / 3.0,
            trace_crlb_at_estimate: f64::INFINITY,
            trajectory: Some(Trajectory {
                path: vec![[100.0, -100.0, 50.0], [110.0, -100.0, 53.0]],
                truth: vec![[1.5, 2.5, 3.5], [-0.1, 0.7, 9.9]],
                estimate: vec![[1.0, 2.0, 3.0], [0.0, 0.0, 1.0 / 7.0]],
            }),
        };
        let b = Run {
            realization: 1,
            method: Method::Random,
            trajectory: None,
            errors: vec![(5.0, 6.0, 7.0), (8.0, 9.0, 10.0)],
            ..a.clone()
        };
        vec![a, b]
    }

    #[test]
    fn runs_read_back_are_the_runs_written() {
        let dir = std::env::temp_dir().join(format!("fimrh-lab-paper-rows-{}", std::process::id()));
        let written = runs();
        write(&dir, &written).expect("write");
        let read_back = read(&dir).expect("read");
        assert_eq!(read_back, written);
        // A run whose rows are out of order is refused, naming the file.
        let text = std::fs::read_to_string(dir.join(COSTS)).expect("costs");
        let swapped = text.replacen("0,dp,0,", "0,dp,9,", 1);
        std::fs::write(dir.join(COSTS), swapped).expect("write costs");
        let e = read(&dir).expect_err("out of order");
        assert!(e.to_string().contains("costs.csv"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
