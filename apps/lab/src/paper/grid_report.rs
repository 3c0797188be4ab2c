//! The report and figures of a method sweep with a `[sweep]`: the methods compared at every
//! point of the grid, and each key's effect on each method with the other keys held, written
//! from the runs as the result files hold them.

use super::report::{compare_arms, figure, measure_values, stats3};
use super::rows::Run;
use crate::compare::{self, Comparison};
use crate::figures;
use crate::sweep::Wall;
use crate::LabError;
use fimrh_core::config::{value_text, Config, SweepPoint};
use fimrh_core::plan::Method;
use fimrh_core::stats::{mean, median};
use std::fmt::Write as _;
use std::path::Path;

/// The figures of a sweep's report, one box per point and method.
pub(crate) const GRID_FIGURES: [&str; 2] = ["location_error", "trace_crlb_at_truth"];

/// The runs of `method` at `point` (a method's run stands for every point that differs from
/// it only in keys the method does not use).
fn at<'a>(
    runs: &'a [Run],
    point: &SweepPoint,
    method: Method,
) -> impl Iterator<Item = &'a Run> + 'a {
    let swept = point.texts_for(method);
    runs.iter()
        .filter(move |r| r.method == method && r.swept == swept)
}

/// `p3`: how tables and figures name point `i` (0-based).
fn name(i: usize) -> String {
    format!("p{}", i + 1)
}

/// The box plots: the median location error over a run's sensors and its final tr F⁻¹ at the
/// truth, one box per point and method.
pub(super) fn write_figures(
    out: &Path,
    points: &[SweepPoint],
    methods: &[Method],
    runs: &[Run],
) -> Result<(), LabError> {
    let boxes = |pick: fn(&Run) -> f64| -> Vec<(String, Vec<f64>)> {
        points
            .iter()
            .enumerate()
            .flat_map(|(i, p)| {
                methods.iter().map(move |&m| {
                    (
                        format!("{} {m}", name(i)),
                        at(runs, p, m).map(pick).collect(),
                    )
                })
            })
            .collect()
    };
    let location = |r: &Run| median(&r.errors.iter().map(|e| e.0).collect::<Vec<_>>());
    for (stem, title, unit, values, log) in [
        (
            GRID_FIGURES[0],
            "Median location error over a run's sensors",
            "m",
            boxes(location),
            true,
        ),
        (
            GRID_FIGURES[1],
            "Final tr F⁻¹ at the truth (with the prior)",
            "",
            boxes(|r| r.trace_crlb_at_truth),
            true,
        ),
    ] {
        figures::boxplots(out, stem, title, unit, &values, log).map_err(figure(stem))?;
    }
    Ok(())
}

/// Every pair of methods at every point, on every measure.
fn methods_at_points(points: &[SweepPoint], methods: &[Method], runs: &[Run]) -> Vec<Comparison> {
    let mut family = Vec::new();
    for (p, point) in points.iter().enumerate() {
        let values: Vec<_> = methods
            .iter()
            .map(|&m| measure_values(at(runs, point, m)))
            .collect();
        for i in 0..methods.len() {
            for j in 0..i {
                compare_arms(
                    &mut family,
                    &name(p),
                    (methods[i].name(), &values[i]),
                    (methods[j].name(), &values[j]),
                );
            }
        }
    }
    compare::adjust(&mut family);
    family
}

/// For every method, every two of its distinct runs' points that differ in one key only: the
/// later value against the earlier, the other keys (those the method uses) held.
fn one_key_changed(points: &[SweepPoint], methods: &[Method], runs: &[Run]) -> Vec<Comparison> {
    let mut family = Vec::new();
    for &m in methods {
        // The method's distinct points, each by its first occurrence.
        let mut own: Vec<&SweepPoint> = Vec::new();
        for p in points {
            if !own.iter().any(|q| q.texts_for(m) == p.texts_for(m)) {
                own.push(p);
            }
        }
        for j in 0..own.len() {
            for i in 0..j {
                let (a, b) = (own[j], own[i]);
                let (ta, tb) = (a.texts_for(m), b.texts_for(m));
                let differ: Vec<usize> = (0..ta.len()).filter(|&k| ta[k] != tb[k]).collect();
                let [k] = differ[..] else {
                    continue;
                };
                let key = &a.values[k].0;
                let held: Vec<String> = a
                    .values
                    .iter()
                    .zip(&ta)
                    .enumerate()
                    .filter(|(n, (_, t))| *n != k && !t.is_empty())
                    .map(|(_, ((key, v), _))| format!("{key} = {}", value_text(v)))
                    .collect();
                let context = if held.is_empty() {
                    m.name().to_string()
                } else {
                    format!("{m}, {}", held.join(", "))
                };
                compare_arms(
                    &mut family,
                    &context,
                    (
                        &format!("{key} = {}", ta[k]),
                        &measure_values(at(runs, a, m)),
                    ),
                    (
                        &format!("{key} = {}", tb[k]),
                        &measure_values(at(runs, b, m)),
                    ),
                );
            }
        }
    }
    compare::adjust(&mut family);
    family
}

/// A family's findings, or why there is none.
fn findings(s: &mut String, family: &[Comparison], none: &str) {
    if family.is_empty() {
        let _ = writeln!(s, "({none})");
        return;
    }
    let refs: Vec<&Comparison> = family.iter().collect();
    let most = family.iter().map(|c| c.pairs).max().unwrap_or(0);
    compare::write_findings(s, &refs, family.len(), most);
}

/// report.md of a sweep.
pub(super) fn report(
    config: &Config,
    points: &[SweepPoint],
    methods: &[Method],
    runs: &[Run],
    wall: &Wall,
) -> String {
    let mut s = String::new();
    let keys: Vec<&str> = points[0].values.iter().map(|(k, _)| k.as_str()).collect();
    let _ = writeln!(
        s,
        "# fimrh experiment: a sweep of {} points\n",
        points.len()
    );
    let axes: Vec<String> = keys
        .iter()
        .enumerate()
        .map(|(k, key)| {
            let mut values: Vec<String> = Vec::new();
            for p in points {
                let v = value_text(&p.values[k].1);
                if !values.contains(&v) {
                    values.push(v);
                }
            }
            format!("`{key}` ∈ {{{}}}", values.join("; "))
        })
        .collect();
    let _ = writeln!(
        s,
        "Swept: {}, crossed with the methods {} and {} realizations (seed {}, {} sensors, {} agent(s), {} steps; every other key as the config has it). A method runs once over the values of a key it does not use (a horizon for `greedy`), so the sweep made {} runs.",
        axes.join(", "),
        methods.iter().map(|m| format!("`{m}`")).collect::<Vec<_>>().join(", "),
        config.realizations,
        config.seed,
        config.world.sensors,
        config.agents.len(),
        config.steps,
        runs.len()
    );
    let _ = writeln!(s, "{}\n", wall.sentence());
    let within = methods_at_points(points, methods, runs);
    let across = one_key_changed(points, methods, runs);
    let _ = writeln!(s, "## Methods at each point\n");
    let _ = writeln!(
        s,
        "{}\n",
        compare::method_words(
            within.len(),
            "At every point each pair of methods A, B is compared on the same realizations (the same sensors, start and noise stream). A realization gives one value per method and measure: the median over its sensors of the final location error, γ error and K error, and its final tr F⁻¹ at the truth (with the prior). The points are named in the table of points below."
        )
    );
    findings(&mut s, &within, "One method only: nothing to compare.");
    let _ = writeln!(s, "\n## One key changed\n");
    let _ = writeln!(
        s,
        "For each method, every two points that differ in one key only (among the keys the method uses) are compared the same way, the later value as A, the other keys held as written beside them. These {} comparisons are adjusted together as a family of their own, apart from the methods' comparisons above.\n",
        across.len()
    );
    findings(
        &mut s,
        &across,
        "No two points differ in one key only for any method.",
    );
    let _ = writeln!(s, "\n## Points\n");
    let _ = writeln!(s, "| point | {} |", keys.join(" | "));
    let _ = writeln!(s, "|---|{}", "---|".repeat(keys.len()));
    for (i, p) in points.iter().enumerate() {
        let values: Vec<String> = p.values.iter().map(|(_, v)| value_text(v)).collect();
        let _ = writeln!(s, "| {} | {} |", name(i), values.join(" | "));
    }
    let _ = writeln!(
        s,
        "\n## Final estimation error per point and method (median [first quartile, third quartile])\n"
    );
    let _ = writeln!(
        s,
        "| point | method | location error (m) | γ error | K error (dB) | final tr(F⁻¹) at the truth (with the prior) | final tr(F⁻¹) at the estimate | mean planning step (ms) |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
    for (i, p) in points.iter().enumerate() {
        for &m in methods {
            let mine: Vec<&Run> = at(runs, p, m).collect();
            let all = |pick: fn(&(f64, f64, f64)) -> f64| -> Vec<f64> {
                mine.iter()
                    .flat_map(|r| r.errors.iter().map(pick))
                    .collect()
            };
            let each =
                |pick: fn(&Run) -> f64| -> Vec<f64> { mine.iter().map(|r| pick(r)).collect() };
            let plan: Vec<f64> = mine
                .iter()
                .flat_map(|r| r.plan_seconds.iter().copied())
                .collect();
            let _ = writeln!(
                s,
                "| {} | {m} | {} | {} | {} | {} | {} | {:.3} |",
                name(i),
                stats3(&all(|e| e.0)),
                stats3(&all(|e| e.1)),
                stats3(&all(|e| e.2)),
                stats3(&each(|r| r.trace_crlb_at_truth)),
                stats3(&each(|r| r.trace_crlb_at_estimate)),
                mean(&plan) * 1e3
            );
        }
    }
    for (title, family, column) in [
        ("Methods at each point", &within, "point"),
        ("One key changed", &across, "method, keys held"),
    ] {
        if family.is_empty() {
            continue;
        }
        let _ = writeln!(
            s,
            "\n## The paired tests in full: {}\n",
            title.to_lowercase()
        );
        let refs: Vec<&Comparison> = family.iter().collect();
        compare::write_table(&mut s, &refs, Some(column));
    }
    let _ = writeln!(s, "\n## Figures\n");
    let _ = writeln!(
        s,
        "Each box is one method at one point (`p3 dp`: `dp` at point p3), over the realizations: the box spans the quartiles with a line at the median, the whiskers reach the most extreme values within 1.5 interquartile ranges, and the circles are the values beyond.\n"
    );
    let _ = writeln!(
        s,
        "![Median location error per run]({}.png)\n",
        GRID_FIGURES[0]
    );
    let _ = writeln!(
        s,
        "![Final tr F⁻¹ at the truth (with the prior)]({}.png)",
        GRID_FIGURES[1]
    );
    s
}
