//! The method sweep of `fimrh experiment`: every method over every realization, the paper's §V
//! figures and a report. Its cells are (realization, method), realization by realization.

mod report;
mod rows;

pub(crate) use report::{figure, stats3};

use crate::shard::{self, MergeError, Shard, ShardSet};
use crate::sweep::{run_all, Finished, Wall};
use crate::LabError;
use fimrh_core::closed_loop;
use fimrh_core::config::Config;
use fimrh_core::plan::Method;
use fimrh_run::dir::write_atomic;
use rows::Run;
use std::path::Path;

/// The cells of the sweep, in its order: every method of every realization.
fn cells(config: &Config) -> Vec<(usize, Method)> {
    let methods = &config.planner.methods;
    (0..config.realizations)
        .flat_map(|r| methods.iter().map(move |&m| (r, m)))
        .collect()
}

/// Run `cells` in parallel.
fn run_cells(
    config: &Config,
    cells: &[(usize, Method)],
    jobs: Option<usize>,
) -> Result<Finished<Run>, LabError> {
    run_all(cells, jobs, |&(realization, method)| {
        let result =
            closed_loop::simulate(config, method, realization).map_err(|source| LabError::Run {
                run: format!("realization {realization}, method {method}"),
                source,
            })?;
        Ok(Run::of(realization, method, &result))
    })
}

/// Run the method sweep and write everything into `out`; returns a line that says what was done.
pub fn run(config: &Config, out: &Path, jobs: Option<usize>) -> Result<String, LabError> {
    let Finished {
        runs,
        wall,
        threads,
    } = run_cells(config, &cells(config), jobs)?;
    let wall = Wall::Whole {
        seconds: wall,
        threads,
    };
    write_results(config, out, &runs, &wall)
}

/// Run shard `shard` of the sweep and write its partial folder into `out`.
pub(crate) fn run_shard(
    config: &Config,
    out: &Path,
    jobs: Option<usize>,
    shard: Shard,
) -> Result<String, LabError> {
    let all = cells(config);
    let mine: Vec<(usize, Method)> = shard.cells(all.len()).iter().map(|&i| all[i]).collect();
    let f = run_cells(config, &mine, jobs)?;
    rows::write(out, &f.runs)?;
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
pub(crate) fn merge(set: &ShardSet, out: &Path) -> Result<String, LabError> {
    let config = &set.config;
    let all = cells(config);
    set.check_cells(all.len())?;
    let mut slots: Vec<Option<Run>> = vec![None; all.len()];
    for part in &set.parts {
        for run in rows::read(&part.dir)? {
            let key = (run.realization, run.method);
            let here = part.dir.join(rows::CRLB);
            let Some(i) = all.iter().position(|c| *c == key) else {
                return Err(MergeError::invalid(
                    here,
                    format!(
                        "holds realization {}, method {}, which the config's sweep does not have",
                        key.0, key.1
                    ),
                )
                .into());
            };
            if !part.manifest.cells.contains(&i) {
                return Err(MergeError::invalid(
                    here,
                    format!(
                        "holds realization {}, method {} (cell {i}), not a cell of shard {}/{}",
                        key.0, key.1, part.manifest.shard, part.manifest.shards
                    ),
                )
                .into());
            }
            if run.errors.len() != config.world.sensors || run.costs.len() != config.steps {
                return Err(MergeError::invalid(
                    part.dir.clone(),
                    format!(
                        "realization {}, method {} has {} sensors and {} steps, the config {} and {}",
                        key.0,
                        key.1,
                        run.errors.len(),
                        run.costs.len(),
                        config.world.sensors,
                        config.steps
                    ),
                )
                .into());
            }
            slots[i] = Some(run);
        }
        if let Some(&i) = part.manifest.cells.iter().find(|&&i| slots[i].is_none()) {
            let (r, m) = all[i];
            return Err(MergeError::invalid(
                part.dir.clone(),
                format!("has no rows of realization {r}, method {m}, one of its cells"),
            )
            .into());
        }
    }
    let runs: Vec<Run> = slots.into_iter().flatten().collect();
    write_results(config, out, &runs, &Wall::Shards(set.walls()))
}

/// Write the result files, figures and report of the whole sweep's `runs` into `out`.
fn write_results(
    config: &Config,
    out: &Path,
    runs: &[Run],
    wall: &Wall,
) -> Result<String, LabError> {
    let methods = &config.planner.methods;
    rows::write(out, runs)?;
    report::write_figures(out, config, methods, runs)?;
    let report = report::report(config, methods, runs, wall);
    write_atomic(out, "report.md", &report)?;
    Ok(format!(
        "{} runs in {:.1} s; wrote {}",
        runs.len(),
        wall.seconds(),
        out.join("report.md").display()
    ))
}
