//! The method sweep of `fimrh experiment`: every method over every realization, the paper's §V
//! figures and a report; with a `[sweep]`, over every point of its grid too, with a report of
//! the methods at each point and of each key's effect. Its cells are (realization, point,
//! method), realization by realization, a method once over the values of keys it does not use.

mod grid_report;
mod report;
mod rows;

pub(crate) use grid_report::grid_figures;
pub(crate) use report::{figure, stats3};

use crate::shard::{self, MergeError, Shard, ShardSet};
use crate::sweep::{run_all, Finished, Wall};
use crate::LabError;
use fimrh_core::closed_loop;
use fimrh_core::config::{Config, SweepPoint};
use fimrh_core::plan::Method;
use fimrh_run::dir::write_atomic;
use rows::{run_name, Key, Run};
use std::collections::HashSet;
use std::path::Path;

/// One run of the sweep: a method on a realization at a point.
#[derive(Debug, Clone, PartialEq)]
struct Cell {
    /// The point whose config it runs (the first of the points it stands for).
    point: usize,
    /// What it stands for: the point's values of the keys its method uses
    /// ([`SweepPoint::texts_for`]).
    swept: Vec<String>,
    realization: usize,
    method: Method,
}

impl Cell {
    fn key(&self) -> Key {
        (self.swept.clone(), self.realization, self.method)
    }
}

/// The sweep: its points and cells.
struct Grid {
    points: Vec<SweepPoint>,
    /// The swept keys, in the `[sweep]` table's order (none without one).
    keys: Vec<String>,
    /// Every run, in the sweep's order: realization by realization, point by point, every
    /// method, each method once over the values of the keys it does not use.
    cells: Vec<Cell>,
}

impl Grid {
    fn of(config: &Config) -> Result<Self, LabError> {
        let points = config.sweep_points()?;
        let keys = points[0].values.iter().map(|(k, _)| k.clone()).collect();
        // Each method's distinct runs over the points, in point order, found once.
        let mut seen = HashSet::new();
        let mut runs = Vec::new();
        for (point, p) in points.iter().enumerate() {
            for &method in &config.planner.methods {
                let swept = p.texts_for(method);
                if seen.insert((swept.clone(), method)) {
                    runs.push((point, swept, method));
                }
            }
        }
        let cells = (0..config.realizations)
            .flat_map(|realization| {
                runs.iter().map(move |(point, swept, method)| Cell {
                    point: *point,
                    swept: swept.clone(),
                    realization,
                    method: *method,
                })
            })
            .collect();
        Ok(Self {
            points,
            keys,
            cells,
        })
    }

    /// Run `cells` in parallel.
    fn run(&self, cells: &[Cell], jobs: Option<usize>) -> Result<Finished<Run>, LabError> {
        run_all(cells, jobs, |c| {
            let config = &self.points[c.point].config;
            let result =
                closed_loop::simulate(config, c.method, c.realization).map_err(|source| {
                    LabError::Run {
                        run: run_name(&self.keys, &c.key()),
                        cause: source,
                    }
                })?;
            Ok(Run::of(c.swept.clone(), c.realization, c.method, &result))
        })
    }
}

/// Run the method sweep and write everything into `out`; returns a line that says what was done.
pub fn run(config: &Config, out: &Path, jobs: Option<usize>) -> Result<String, LabError> {
    let grid = Grid::of(config)?;
    let Finished {
        runs,
        wall,
        threads,
    } = grid.run(&grid.cells, jobs)?;
    let wall = Wall::Whole {
        seconds: wall,
        threads,
    };
    write_results(config, &grid, out, &runs, &wall)
}

/// Run shard `shard` of the sweep and write its partial folder into `out`.
pub(crate) fn run_shard(
    config: &Config,
    out: &Path,
    jobs: Option<usize>,
    shard: Shard,
) -> Result<String, LabError> {
    let grid = Grid::of(config)?;
    let total = grid.cells.len();
    let mine: Vec<Cell> = shard
        .cells(total)
        .iter()
        .map(|&i| grid.cells[i].clone())
        .collect();
    let f = grid.run(&mine, jobs)?;
    rows::write(out, &grid.keys, &f.runs)?;
    shard::write_partial(out, config, shard, total, f.wall, f.threads, &rows::TABLES)?;
    Ok(format!(
        "shard {shard}: {} of {total} runs in {:.1} s; wrote {}",
        f.runs.len(),
        f.wall,
        out.display()
    ))
}

/// Merge the partial folders of `set` into `out`.
pub(crate) fn merge(set: &ShardSet, out: &Path) -> Result<String, LabError> {
    let config = &set.config;
    let grid = Grid::of(config)?;
    let all: Vec<Key> = grid.cells.iter().map(Cell::key).collect();
    set.check_cells(all.len())?;
    let mut slots: Vec<Option<Run>> = vec![None; all.len()];
    for part in &set.parts {
        for run in rows::read(&part.dir, &grid.keys)? {
            let key: Key = (run.swept.clone(), run.realization, run.method);
            let name = run_name(&grid.keys, &key);
            let here = part.dir.join(rows::CRLB);
            let Some(i) = all.iter().position(|c| *c == key) else {
                return Err(MergeError::invalid(
                    here,
                    format!("holds {name}, which the config's sweep does not have"),
                )
                .into());
            };
            if !part.manifest.cells.contains(&i) {
                return Err(MergeError::invalid(
                    here,
                    format!(
                        "holds {name} (cell {i}), not a cell of shard {}/{}",
                        part.manifest.shard, part.manifest.shards
                    ),
                )
                .into());
            }
            let c = &grid.points[grid.cells[i].point].config;
            if run.errors.len() != c.world.sensors || run.costs.len() != c.steps {
                return Err(MergeError::invalid(
                    part.dir.clone(),
                    format!(
                        "{name} has {} sensors and {} steps, the config {} and {}",
                        run.errors.len(),
                        run.costs.len(),
                        c.world.sensors,
                        c.steps
                    ),
                )
                .into());
            }
            slots[i] = Some(run);
        }
        if let Some(&i) = part.manifest.cells.iter().find(|&&i| slots[i].is_none()) {
            return Err(MergeError::invalid(
                part.dir.clone(),
                format!(
                    "has no rows of {}, one of its cells",
                    run_name(&grid.keys, &all[i])
                ),
            )
            .into());
        }
    }
    let runs: Vec<Run> = slots.into_iter().flatten().collect();
    write_results(config, &grid, out, &runs, &Wall::Shards(set.walls()))
}

/// Write the result files, figures and report of the whole sweep's `runs` into `out`.
fn write_results(
    config: &Config,
    grid: &Grid,
    out: &Path,
    runs: &[Run],
    wall: &Wall,
) -> Result<String, LabError> {
    let methods = &config.planner.methods;
    rows::write(out, &grid.keys, runs)?;
    let report = if grid.keys.is_empty() {
        report::write_figures(out, config, methods, runs)?;
        report::report(config, methods, runs, wall)
    } else {
        grid_report::write_figures(out, &grid.points, methods, runs)?;
        grid_report::report(config, &grid.points, methods, runs, wall)
    };
    write_atomic(out, "report.md", &report)?;
    Ok(format!(
        "{} runs in {:.1} s; wrote {}",
        runs.len(),
        wall.seconds(),
        out.join("report.md").display()
    ))
}
