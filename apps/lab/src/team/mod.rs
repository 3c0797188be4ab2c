//! `fimrh experiment` with a `[team_experiment]` section: team sizes × coordination schemes ×
//! budgets (× planner criteria × start layouts) over every realization, with the gap of every
//! scheme's plan to the exact joint optimum measured at each planning step where the joint
//! search is feasible. Its cells are (variant, realization), variant by variant.

mod report;
pub(crate) use report::figure_stem;
mod rows;

use crate::shard::{self, MergeError, Shard, ShardSet};
use crate::sweep::{run_all, Finished, Wall};
use crate::LabError;
use fimrh_core::closed_loop::{self, PlannedStep};
use fimrh_core::config::{Budget, Config, Layout, TeamExperimentConfig};
use fimrh_core::fisher::Criterion;
use fimrh_core::plan::PlanError;
use fimrh_core::team::{self, Coordination};
use fimrh_run::dir::write_atomic;
use rows::{Run, StepCost};
use std::path::Path;

/// One distinct run setup of the sweep (a run may serve several budgets: one agent takes the
/// same steps under both; and one agent starts at the first start under either layout).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Variant {
    agents: usize,
    /// Where the agents start; `listed` for one agent.
    layout: Layout,
    /// `None` for one agent, where every scheme is the single-agent planner.
    coordination: Option<Coordination>,
    steps: usize,
    criterion: Criterion,
}

impl Variant {
    fn scheme(&self) -> &'static str {
        self.coordination.map_or("single", |c| c.name())
    }

    fn label(&self) -> String {
        match self.coordination {
            None => format!("{} agent", self.agents),
            Some(c) => format!("{}×{c}", self.agents),
        }
    }

    fn measurements(&self) -> usize {
        self.agents * self.steps
    }

    /// The config this variant runs: n agents placed by its layout, its steps, scheme and
    /// criterion.
    fn config(&self, base: &Config) -> Config {
        let mut c = base.clone();
        c.agents = self.layout.agents(&base.agents, self.agents);
        c.steps = self.steps;
        c.planner.coordination = self.coordination.unwrap_or_default();
        c.planner.criterion = self.criterion;
        c.team_experiment = None;
        c
    }

    /// Whether the gap to the joint optimum is measured in this variant's runs.
    fn measures_gap(&self, horizon: usize) -> bool {
        self.agents > 1
            && self.coordination != Some(Coordination::Joint)
            && team::joint_feasible(self.agents, horizon)
    }
}

/// A variant as one row of a comparison under a budget, criterion and layout.
#[derive(Debug, Clone, Copy)]
struct Cell {
    budget: Budget,
    criterion: Criterion,
    layout: Layout,
    variant: usize,
}

#[derive(Debug, Default)]
struct Sweep {
    variants: Vec<Variant>,
    cells: Vec<Cell>,
    /// Team sizes for which `joint` was not run: agents × horizon is too large.
    skipped: Vec<usize>,
    budgets: Vec<Budget>,
    criteria: Vec<Criterion>,
    layouts: Vec<Layout>,
}

fn sweep(config: &Config, t: &TeamExperimentConfig) -> Sweep {
    let mut agents = t.agents.clone();
    agents.sort_unstable();
    let schemes: Vec<Coordination> = Coordination::ALL
        .into_iter()
        .filter(|c| t.coordination.contains(c))
        .collect();
    let budgets: Vec<Budget> = [Budget::Steps, Budget::Measurements]
        .into_iter()
        .filter(|b| t.budget.contains(b))
        .collect();
    let layouts: Vec<Layout> = Layout::ALL
        .into_iter()
        .filter(|l| t.layouts.contains(l))
        .collect();
    let mut s = Sweep {
        budgets: budgets.clone(),
        criteria: config.team_criteria(),
        layouts: layouts.clone(),
        ..Sweep::default()
    };
    for criterion in s.criteria.clone() {
        for &layout in &layouts {
            for &budget in &budgets {
                for &n in &agents {
                    let options: Vec<Option<Coordination>> = if n == 1 {
                        vec![None]
                    } else {
                        schemes.iter().map(|&c| Some(c)).collect()
                    };
                    for coordination in options {
                        if coordination == Some(Coordination::Joint)
                            && !team::joint_feasible(n, config.planner.horizon)
                        {
                            if !s.skipped.contains(&n) {
                                s.skipped.push(n);
                            }
                            continue;
                        }
                        let v = Variant {
                            agents: n,
                            layout: if n == 1 { Layout::Listed } else { layout },
                            coordination,
                            steps: budget.steps(config.steps, n),
                            criterion,
                        };
                        let variant = match s.variants.iter().position(|x| *x == v) {
                            Some(i) => i,
                            None => {
                                s.variants.push(v);
                                s.variants.len() - 1
                            }
                        };
                        s.cells.push(Cell {
                            budget,
                            criterion,
                            layout,
                            variant,
                        });
                    }
                }
            }
        }
    }
    s
}

fn run_one(
    config: &Config,
    variants: &[Variant],
    variant: usize,
    realization: usize,
) -> Result<Run, PlanError> {
    let v = &variants[variant];
    let cfg = v.config(config);
    let gap = v.measures_gap(cfg.planner.horizon);
    let mut planned = Vec::with_capacity(cfg.steps);
    let result = closed_loop::simulate_observed(
        &cfg,
        cfg.planner.method,
        realization,
        |p: &PlannedStep<'_>| {
            let joint = if gap {
                Some(team::joint_cost(
                    p.problems,
                    &team::joint_search(p.problems)?,
                ))
            } else {
                None
            };
            planned.push(StepCost {
                base: team::base_cost(p.problems),
                planned: team::joint_cost(p.problems, p.plans),
                joint,
            });
            Ok::<(), PlanError>(())
        },
    )?;
    Ok(Run {
        variant,
        realization,
        errors: result.errors(),
        costs: result.costs,
        plan_seconds: result.plan_seconds,
        planned,
        trace_crlb_at_truth: result.trace_crlb_at_truth,
        trace_crlb_at_estimate: result.trace_crlb_at_estimate,
    })
}

/// The cells of the sweep, in its order: (variant, realization), every realization of the
/// first variant first.
fn cells(s: &Sweep, realizations: usize) -> Vec<(usize, usize)> {
    (0..s.variants.len())
        .flat_map(|v| (0..realizations).map(move |r| (v, r)))
        .collect()
}

/// Run `cells` in parallel.
fn run_cells(
    config: &Config,
    s: &Sweep,
    cells: &[(usize, usize)],
    jobs: Option<usize>,
) -> Result<Finished<Run>, LabError> {
    run_all(cells, jobs, |&(variant, realization)| {
        let v = &s.variants[variant];
        run_one(config, &s.variants, variant, realization).map_err(|source| LabError::Run {
            run: format!(
                "realization {realization}, {} agent(s) {}, {}, {} steps, {}",
                v.agents,
                v.layout,
                v.scheme(),
                v.steps,
                v.criterion.name()
            ),
            cause: source,
        })
    })
}

/// Run the sweep and write everything into `out`.
pub fn run(
    config: &Config,
    t: &TeamExperimentConfig,
    out: &Path,
    jobs: Option<usize>,
) -> Result<String, LabError> {
    let s = sweep(config, t);
    let Finished {
        runs,
        wall,
        threads,
    } = run_cells(config, &s, &cells(&s, config.realizations), jobs)?;
    let wall = Wall::Whole {
        seconds: wall,
        threads,
    };
    write_results(config, &s, out, &runs, &wall)
}

/// Run shard `shard` of the sweep and write its partial folder into `out`.
pub(crate) fn run_shard(
    config: &Config,
    t: &TeamExperimentConfig,
    out: &Path,
    jobs: Option<usize>,
    shard: Shard,
) -> Result<String, LabError> {
    let s = sweep(config, t);
    let all = cells(&s, config.realizations);
    let mine: Vec<(usize, usize)> = shard.cells(all.len()).iter().map(|&i| all[i]).collect();
    let f = run_cells(config, &s, &mine, jobs)?;
    rows::write(out, &s.variants, &f.runs)?;
    shard::write_partial(
        out,
        config,
        shard,
        all.len(),
        f.wall,
        f.threads,
        &rows::TABLES,
    )?;
    Ok(format!(
        "shard {shard}: {} of {} runs in {:.1} s; wrote {}",
        f.runs.len(),
        all.len(),
        f.wall,
        out.display()
    ))
}

/// Merge the partial folders of `set` into `out`.
pub(crate) fn merge(
    set: &ShardSet,
    t: &TeamExperimentConfig,
    out: &Path,
) -> Result<String, LabError> {
    let config = &set.config;
    let s = sweep(config, t);
    let all = cells(&s, config.realizations);
    set.check_cells(all.len())?;
    let mut slots: Vec<Option<Run>> = vec![None; all.len()];
    for part in &set.parts {
        for run in rows::read(&part.dir, &s.variants)? {
            let here = part.dir.join(rows::CRLB);
            let v = &s.variants[run.variant];
            let what = format!(
                "realization {}, {} agent(s) {}, {}, {} steps, {}",
                run.realization,
                v.agents,
                v.layout,
                v.scheme(),
                v.steps,
                v.criterion.name()
            );
            let Some(i) = all
                .iter()
                .position(|&c| c == (run.variant, run.realization))
            else {
                return Err(MergeError::invalid(
                    here,
                    format!("holds {what}, which the config's sweep does not have"),
                )
                .into());
            };
            if !part.manifest.cells.contains(&i) {
                return Err(MergeError::invalid(
                    here,
                    format!(
                        "holds {what} (cell {i}), not a cell of shard {}/{}",
                        part.manifest.shard, part.manifest.shards
                    ),
                )
                .into());
            }
            if run.errors.len() != config.world.sensors || run.costs.len() != v.steps {
                return Err(MergeError::invalid(
                    part.dir.clone(),
                    format!(
                        "{what} has {} sensors and {} steps, the sweep {} and {}",
                        run.errors.len(),
                        run.costs.len(),
                        config.world.sensors,
                        v.steps
                    ),
                )
                .into());
            }
            slots[i] = Some(run);
        }
        if let Some(&i) = part.manifest.cells.iter().find(|&&i| slots[i].is_none()) {
            let (v, r) = all[i];
            let v = &s.variants[v];
            return Err(MergeError::invalid(
                part.dir.clone(),
                format!(
                    "has no rows of realization {r}, {} agent(s) {}, {}, {} steps, {}, one of its cells",
                    v.agents,
                    v.layout,
                    v.scheme(),
                    v.steps,
                    v.criterion.name()
                ),
            )
            .into());
        }
    }
    let runs: Vec<Run> = slots.into_iter().flatten().collect();
    write_results(config, &s, out, &runs, &Wall::Shards(set.walls()))
}

/// Write the result files, figures and report of the whole sweep's `runs` into `out`.
fn write_results(
    config: &Config,
    s: &Sweep,
    out: &Path,
    runs: &[Run],
    wall: &Wall,
) -> Result<String, LabError> {
    rows::write(out, &s.variants, runs)?;
    report::write_per_step(out, s, runs)?;
    report::write_figures(out, s, runs)?;
    let report = report::report(config, s, runs, wall);
    write_atomic(out, "report.md", &report)?;
    Ok(format!(
        "{} runs of {} variants in {:.1} s; wrote {}",
        runs.len(),
        s.variants.len(),
        wall.seconds(),
        out.join("report.md").display()
    ))
}
