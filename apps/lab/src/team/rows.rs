//! The team sweep's result files, one row type each, and the runs they hold. The report and
//! figures are written from [`Run`]s, which hold exactly what these files hold, so a merge of
//! partial folders (whose rows are read back) writes what one host writes.

use super::Variant;
use crate::shard::MergeError;
use fimrh_core::config::Layout;
use fimrh_core::fisher::Criterion;
use fimrh_core::team::Coordination;
use fimrh_run::dir::{self, DirError, Fields, Record, Row};
use std::collections::HashMap;
use std::path::Path;

/// `runs.csv`: the final errors of every sensor of every run.
pub(super) const RUNS: &str = "runs.csv";
/// `costs.csv`: per run and step, tr F⁻¹ at the estimate, the planning time and the planning
/// step's team costs.
pub(super) const COSTS: &str = "costs.csv";
/// `crlb.csv`: the final tr F⁻¹ of every run at the truth and at the estimate.
pub(super) const CRLB: &str = "crlb.csv";

/// The team's costs at one planning step, under the run's criterion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct StepCost {
    /// Cost of the shared information before the plans.
    pub base: f64,
    /// Cost of the shared information plus what the scheme's plans add.
    pub planned: f64,
    /// The exact joint optimum at the same state, where measured.
    pub joint: Option<f64>,
}

/// One finished run, as the result files hold it.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Run {
    /// The index of its variant in the sweep.
    pub variant: usize,
    pub realization: usize,
    /// Per sensor: the final location, γ and K errors (`runs.csv`).
    pub errors: Vec<(f64, f64, f64)>,
    /// tr F⁻¹ at the estimate after each step (`costs.csv`).
    pub costs: Vec<f64>,
    /// Planning seconds of each step but the last (`costs.csv`).
    pub plan_seconds: Vec<f64>,
    /// One entry per planning step, after steps 1 ..= steps − 1 (`costs.csv`).
    pub planned: Vec<StepCost>,
    /// tr F⁻¹ of the final information at the truth (`crlb.csv`).
    pub trace_crlb_at_truth: f64,
    /// tr F⁻¹ of the final information at the final estimate (`crlb.csv`).
    pub trace_crlb_at_estimate: f64,
}

const CRITERIA: [Criterion; 3] = [
    Criterion::AOptimal,
    Criterion::DOptimal,
    Criterion::EOptimal,
];

/// The variant of a row from its `agents`, `coordination`, `steps`, `criterion` and `layout`
/// columns (at these indices of the row type's columns).
fn variant(r: &Record<'_>, [a, c, s, k, l]: [usize; 5]) -> Result<Variant, DirError> {
    Ok(Variant {
        agents: r.get(a)?,
        coordination: r.named(c, "a coordination scheme or `single`", |v| match v {
            "single" => Some(None),
            _ => Coordination::ALL
                .into_iter()
                .find(|c| c.name() == v)
                .map(Some),
        })?,
        steps: r.get(s)?,
        criterion: r.named(k, "a criterion", |v| {
            CRITERIA.into_iter().find(|c| c.name() == v)
        })?,
        layout: r.named(l, "a layout", |v| {
            Layout::ALL.into_iter().find(|x| x.name() == v)
        })?,
    })
}

/// A row of `runs.csv`:
/// `realization,agents,coordination,steps,measurements,criterion,sensor,loc_error,gamma_error,k_error,layout`.
#[derive(Debug, Clone, Copy)]
struct ErrorRow {
    realization: usize,
    variant: Variant,
    sensor: usize,
    errors: (f64, f64, f64),
}

impl Row for ErrorRow {
    const COLUMNS: &'static [&'static str] = &[
        "realization",
        "agents",
        "coordination",
        "steps",
        "measurements",
        "criterion",
        "sensor",
        "loc_error",
        "gamma_error",
        "k_error",
        "layout",
    ];

    fn write(&self, f: &mut Fields<'_>) {
        let (v, e) = (&self.variant, self.errors);
        f.push(self.realization)
            .push(v.agents)
            .push(v.scheme())
            .push(v.steps)
            .push(v.measurements())
            .push(v.criterion.name())
            .push(self.sensor)
            .push(e.0)
            .push(e.1)
            .push(e.2)
            .push(v.layout);
    }

    fn read(r: &Record<'_>) -> Result<Self, DirError> {
        Ok(Self {
            realization: r.get(0)?,
            variant: variant(r, [1, 2, 3, 5, 10])?,
            sensor: r.get(6)?,
            errors: (r.get(7)?, r.get(8)?, r.get(9)?),
        })
    }
}

/// A row of `costs.csv`:
/// `realization,agents,coordination,steps,criterion,step,measurements,cost,plan_seconds,base_cost,planned_cost,joint_cost,layout`.
#[derive(Debug, Clone, Copy)]
struct CostRow {
    realization: usize,
    variant: Variant,
    step: usize,
    cost: f64,
    plan_seconds: Option<f64>,
    planned: Option<StepCost>,
}

impl Row for CostRow {
    const COLUMNS: &'static [&'static str] = &[
        "realization",
        "agents",
        "coordination",
        "steps",
        "criterion",
        "step",
        "measurements",
        "cost",
        "plan_seconds",
        "base_cost",
        "planned_cost",
        "joint_cost",
        "layout",
    ];

    fn write(&self, f: &mut Fields<'_>) {
        let (v, p) = (&self.variant, self.planned);
        f.push(self.realization)
            .push(v.agents)
            .push(v.scheme())
            .push(v.steps)
            .push(v.criterion.name())
            .push(self.step)
            .push(v.agents * (self.step + 1))
            .push(self.cost)
            .opt(self.plan_seconds)
            .opt(p.map(|p| p.base))
            .opt(p.map(|p| p.planned))
            .opt(p.and_then(|p| p.joint))
            .push(v.layout);
    }

    fn read(r: &Record<'_>) -> Result<Self, DirError> {
        let base: Option<f64> = r.opt(9)?;
        let planned = match base {
            Some(base) => Some(StepCost {
                base,
                planned: r.get(10)?,
                joint: r.opt(11)?,
            }),
            None => None,
        };
        Ok(Self {
            realization: r.get(0)?,
            variant: variant(r, [1, 2, 3, 4, 12])?,
            step: r.get(5)?,
            cost: r.get(7)?,
            plan_seconds: r.opt(8)?,
            planned,
        })
    }
}

/// A row of `crlb.csv`:
/// `realization,agents,coordination,steps,criterion,layout,trace_crlb_at_truth,trace_crlb_at_estimate`.
#[derive(Debug, Clone, Copy)]
struct CrlbRow {
    realization: usize,
    variant: Variant,
    at_truth: f64,
    at_estimate: f64,
}

impl Row for CrlbRow {
    const COLUMNS: &'static [&'static str] = &[
        "realization",
        "agents",
        "coordination",
        "steps",
        "criterion",
        "layout",
        "trace_crlb_at_truth",
        "trace_crlb_at_estimate",
    ];

    fn write(&self, f: &mut Fields<'_>) {
        let v = &self.variant;
        f.push(self.realization)
            .push(v.agents)
            .push(v.scheme())
            .push(v.steps)
            .push(v.criterion.name())
            .push(v.layout)
            .push(self.at_truth)
            .push(self.at_estimate);
    }

    fn read(r: &Record<'_>) -> Result<Self, DirError> {
        Ok(Self {
            realization: r.get(0)?,
            variant: variant(r, [1, 2, 3, 4, 5])?,
            at_truth: r.get(6)?,
            at_estimate: r.get(7)?,
        })
    }
}

/// The result tables [`write`] writes (a partial folder's manifest holds their digests).
pub(super) const TABLES: [&str; 3] = [RUNS, COSTS, CRLB];

/// Write the result files of `runs` (of the sweep's `variants`) into `out`.
pub(super) fn write(out: &Path, variants: &[Variant], runs: &[Run]) -> Result<(), DirError> {
    let mut errors = Vec::new();
    let mut costs = Vec::new();
    let mut crlb = Vec::new();
    for r in runs {
        let (realization, variant) = (r.realization, variants[r.variant]);
        for (sensor, &e) in r.errors.iter().enumerate() {
            errors.push(ErrorRow {
                realization,
                variant,
                sensor,
                errors: e,
            });
        }
        for (step, &cost) in r.costs.iter().enumerate() {
            costs.push(CostRow {
                realization,
                variant,
                step,
                cost,
                plan_seconds: r.plan_seconds.get(step).copied(),
                planned: r.planned.get(step).copied(),
            });
        }
        crlb.push(CrlbRow {
            realization,
            variant,
            at_truth: r.trace_crlb_at_truth,
            at_estimate: r.trace_crlb_at_estimate,
        });
    }
    dir::write_table(out, RUNS, &errors)?;
    dir::write_table(out, COSTS, &costs)?;
    dir::write_table(out, CRLB, &crlb)?;
    Ok(())
}

/// A run of `file` whose variant the config's sweep does not have.
fn unknown(folder: &Path, file: &str, v: &Variant) -> MergeError {
    MergeError::invalid(
        folder.join(file),
        format!(
            "holds a run ({} agent(s) {}, {}, {} steps, {}) that the config's sweep does not have",
            v.agents,
            v.layout,
            v.scheme(),
            v.steps,
            v.criterion.name()
        ),
    )
}

/// (realization, variant index).
type Key = (usize, usize);

/// The rows of `file`, grouped by run; each group's rows in file order.
fn grouped<R: Row>(
    folder: &Path,
    file: &str,
    variants: &[Variant],
    key: impl Fn(&R) -> (usize, Variant),
) -> Result<HashMap<Key, Vec<R>>, MergeError> {
    let rows: Vec<R> = dir::read(folder, file).map_err(|source| MergeError::Rows {
        dir: folder.to_path_buf(),
        cause: source,
    })?;
    let mut out: HashMap<Key, Vec<R>> = HashMap::new();
    for r in rows {
        let (realization, v) = key(&r);
        let Some(i) = variants.iter().position(|x| *x == v) else {
            return Err(unknown(folder, file, &v));
        };
        out.entry((realization, i)).or_default().push(r);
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
    let run = format!("realization {} of one run", key.0);
    crate::shard::take_numbered(folder, file, groups, &key, &run, index)
}

/// The runs of the result files in `folder` (of a sweep of `variants`), in the order of
/// `crlb.csv` (one row per run).
pub(super) fn read(folder: &Path, variants: &[Variant]) -> Result<Vec<Run>, MergeError> {
    let finals: Vec<CrlbRow> = dir::read(folder, CRLB).map_err(|source| MergeError::Rows {
        dir: folder.to_path_buf(),
        cause: source,
    })?;
    let mut indices = Vec::with_capacity(finals.len());
    for f in &finals {
        let Some(i) = variants.iter().position(|x| *x == f.variant) else {
            return Err(unknown(folder, CRLB, &f.variant));
        };
        indices.push(i);
    }
    let mut errors = grouped(folder, RUNS, variants, |r: &ErrorRow| {
        (r.realization, r.variant)
    })?;
    let mut costs = grouped(folder, COSTS, variants, |r: &CostRow| {
        (r.realization, r.variant)
    })?;
    let mut runs = Vec::with_capacity(finals.len());
    for (f, variant) in finals.into_iter().zip(indices) {
        let key = (f.realization, variant);
        let errors = take(folder, RUNS, &mut errors, key, |r| r.sensor)?;
        let costs = take(folder, COSTS, &mut costs, key, |r| r.step)?;
        let planned: Vec<StepCost> = costs.iter().filter_map(|r| r.planned).collect();
        if costs
            .iter()
            .take(planned.len())
            .any(|r| r.planned.is_none())
        {
            return Err(MergeError::invalid(
                folder.join(COSTS),
                format!(
                    "a run of realization {} has a planning step without its costs before one with them",
                    f.realization
                ),
            ));
        }
        runs.push(Run {
            variant,
            realization: f.realization,
            errors: errors.iter().map(|r| r.errors).collect(),
            costs: costs.iter().map(|r| r.cost).collect(),
            plan_seconds: costs.iter().filter_map(|r| r.plan_seconds).collect(),
            planned,
            trace_crlb_at_truth: f.at_truth,
            trace_crlb_at_estimate: f.at_estimate,
        });
    }
    for (file, left) in [
        (RUNS, errors.keys().next().copied()),
        (COSTS, costs.keys().next().copied()),
    ] {
        if let Some((r, _)) = left {
            return Err(MergeError::invalid(
                folder.join(file),
                format!("holds rows of a run of realization {r} that {CRLB} does not list"),
            ));
        }
    }
    Ok(runs)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn variants() -> Vec<Variant> {
        vec![
            Variant {
                agents: 1,
                layout: Layout::Listed,
                coordination: None,
                steps: 3,
                criterion: Criterion::AOptimal,
            },
            Variant {
                agents: 2,
                layout: Layout::Together,
                coordination: Some(Coordination::Rounds),
                steps: 3,
                criterion: Criterion::DOptimal,
            },
        ]
    }

    #[test]
    fn runs_read_back_are_the_runs_written() {
        let dir = std::env::temp_dir().join(format!("fimrh-lab-team-rows-{}", std::process::id()));
        let a = Run {
            variant: 1,
            realization: 4,
            errors: vec![(0.1 + 0.2, 1e-12, -0.0), (7.25, 1.0 / 3.0, 2.0)],
            costs: vec![1e6 / 7.0, 42.0, 3.5],
            plan_seconds: vec![2e-4, 0.0031],
            planned: vec![
                StepCost {
                    base: 10.0,
                    planned: 9.0,
                    joint: Some(8.999999999999998),
                },
                StepCost {
                    base: -3.25,
                    planned: -4.0,
                    joint: None,
                },
            ],
            trace_crlb_at_truth: 12.0 / 7.0,
            trace_crlb_at_estimate: f64::INFINITY,
        };
        let b = Run {
            variant: 0,
            realization: 0,
            planned: vec![],
            ..a.clone()
        };
        let written = vec![a, b];
        write(&dir, &variants(), &written).expect("write");
        assert_eq!(read(&dir, &variants()).expect("read"), written);
        // Rows of a variant the sweep does not have are refused, naming the file.
        let e = read(&dir, &variants()[..1]).expect_err("unknown variant");
        assert!(e.to_string().contains("crlb.csv"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
