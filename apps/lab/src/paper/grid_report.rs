//! The report and figures of a method sweep with a `[sweep]`: the methods compared at every
//! point of the grid, and each key's effect on each method with the other keys held, written
//! from the runs as the result files hold them.

use super::report::{compare_arms, figure, measure_values, result_cells};
use super::rows::Run;
use crate::compare::{self, Comparison};
use crate::figures;
use crate::sweep::Wall;
use crate::LabError;
use fimrh_core::config::{value_text, Config, SweepPoint};
use fimrh_core::plan::Method;
use fimrh_core::stats::{mean, median};
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

/// The measures of a sweep's figures: a stem and a title each.
const GRID_MEASURES: [(&str, &str); 2] = [
    (
        "location_error",
        "Median location error over a run's sensors",
    ),
    (
        "trace_crlb_at_truth",
        "Final tr F⁻¹ at the truth (with the prior)",
    ),
];

/// The figures of a sweep's report: per measure and method, one box per point.
pub(crate) fn grid_figures(methods: &[Method]) -> Vec<String> {
    GRID_MEASURES
        .iter()
        .flat_map(|(stem, _)| methods.iter().map(move |m| format!("{stem}_{m}")))
        .collect()
}

/// The runs of the sweep by what they stand for: their swept values and method.
struct Arms<'a>(HashMap<(Vec<String>, Method), Vec<&'a Run>>);

impl<'a> Arms<'a> {
    fn of(runs: &'a [Run]) -> Self {
        let mut map: HashMap<(Vec<String>, Method), Vec<&Run>> = HashMap::new();
        for r in runs {
            map.entry((r.swept.clone(), r.method)).or_default().push(r);
        }
        Self(map)
    }

    /// The runs of `method` at `point` (a method's run stands for every point that differs
    /// from it only in keys the method does not use).
    fn at(&self, point: &SweepPoint, method: Method) -> &[&'a Run] {
        self.0
            .get(&(point.texts_for(method), method))
            .map_or(&[], Vec::as_slice)
    }
}

/// `p3`: how tables and figures name point `i` (0-based).
fn name(i: usize) -> String {
    format!("p{}", i + 1)
}

/// The box plots: per method, the median location error over a run's sensors and its final
/// tr F⁻¹ at the truth, one box per distinct run of the method over the points (labelled with
/// the points it stands for, `p1=p2` where the method does not use the key between them).
pub(super) fn write_figures(
    out: &Path,
    points: &[SweepPoint],
    methods: &[Method],
    runs: &[Run],
) -> Result<(), LabError> {
    let arms = Arms::of(runs);
    let location = |r: &Run| median(&r.errors.iter().map(|e| e.0).collect::<Vec<_>>());
    let picks: [fn(&Run) -> f64; 2] = [location, |r| r.trace_crlb_at_truth];
    for &m in methods {
        // The method's distinct runs' points, each with the names of the points it stands for.
        let mut own: Vec<(Vec<String>, &SweepPoint, Vec<String>)> = Vec::new();
        for (i, p) in points.iter().enumerate() {
            let t = p.texts_for(m);
            match own.iter_mut().find(|o| o.0 == t) {
                Some(o) => o.2.push(name(i)),
                None => own.push((t, p, vec![name(i)])),
            }
        }
        for ((stem, title), pick) in GRID_MEASURES.iter().zip(picks) {
            let boxes: Vec<(String, Vec<f64>)> = own
                .iter()
                .map(|(_, p, names)| {
                    let values = arms.at(p, m).iter().map(|r| pick(r)).collect();
                    (names.join("="), values)
                })
                .collect();
            let unit = if *stem == "location_error" { "m" } else { "" };
            let stem = format!("{stem}_{m}");
            figures::boxplots(out, &stem, &format!("{title}: {m}"), unit, &boxes, true)
                .map_err(figure(&stem))?;
        }
    }
    Ok(())
}

/// Every pair of methods at every point, on every measure.
fn methods_at_points(points: &[SweepPoint], methods: &[Method], arms: &Arms) -> Vec<Comparison> {
    let mut family = Vec::new();
    for (p, point) in points.iter().enumerate() {
        let values: Vec<_> = methods
            .iter()
            .map(|&m| measure_values(arms.at(point, m).iter().copied()))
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
/// later value (in the key's list) against the earlier, the other keys (those the method uses)
/// held as written beside them.
fn one_key_changed(points: &[SweepPoint], methods: &[Method], arms: &Arms) -> Vec<Comparison> {
    let mut family = Vec::new();
    let Some(first) = points.first() else {
        return family;
    };
    // Each key's values as the tables write them, in the order of its list.
    let mut lists: Vec<Vec<String>> = vec![Vec::new(); first.values.len()];
    for p in points {
        for (list, (_, v)) in lists.iter_mut().zip(&p.values) {
            let t = value_text(v);
            if !list.contains(&t) {
                list.push(t);
            }
        }
    }
    for &m in methods {
        // The method's distinct points, each by its first occurrence.
        let mut own: Vec<(Vec<String>, &SweepPoint)> = Vec::new();
        let mut seen: HashMap<Vec<String>, usize> = HashMap::new();
        for p in points {
            let t = p.texts_for(m);
            if !seen.contains_key(&t) {
                seen.insert(t.clone(), own.len());
                own.push((t, p));
            }
        }
        for (ta, a) in &own {
            for (k, list) in lists.iter().enumerate() {
                if ta[k].is_empty() {
                    continue;
                }
                let later = list.iter().position(|v| *v == ta[k]).unwrap_or(0);
                for earlier in &list[..later] {
                    let mut tb = ta.clone();
                    tb[k] = earlier.clone();
                    let Some(&ib) = seen.get(&tb) else {
                        continue;
                    };
                    let key = &a.values[k].0;
                    let held: Vec<String> = a
                        .values
                        .iter()
                        .zip(ta)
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
                            &measure_values(arms.at(a, m).iter().copied()),
                        ),
                        (
                            &format!("{key} = {earlier}"),
                            &measure_values(arms.at(own[ib].1, m).iter().copied()),
                        ),
                    );
                }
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
    let arms = Arms::of(runs);
    let within = methods_at_points(points, methods, &arms);
    let across = one_key_changed(points, methods, &arms);
    let _ = writeln!(s, "## Methods at each point\n");
    let _ = writeln!(
        s,
        "{}\n",
        compare::method_words(
            within.len(),
            "At every point each pair of methods A, B is compared on the same realizations (the same sensors, start and noise stream). A realization gives one value per method and measure: the median over its sensors of the final location error, γ error and K error, and its final tr F⁻¹ at the truth (with the prior). The points are named in the table of points below."
        )
        .replace(" in this report are adjusted", " of this section are adjusted")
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
            let mine = arms.at(p, m);
            let plan: Vec<f64> = mine
                .iter()
                .flat_map(|r| r.plan_seconds.iter().copied())
                .collect();
            let _ = writeln!(
                s,
                "| {} | {m} | {} | {:.3} |",
                name(i),
                result_cells(mine),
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
        "Per method, one box per point over the realizations (`p1=p2`: one run of the method stands for both points, which differ only in a key it does not use): the box spans the quartiles with a line at the median, the whiskers reach the most extreme values within 1.5 interquartile ranges, and the circles are the values beyond.\n"
    );
    for (stem, title) in GRID_MEASURES {
        for &m in methods {
            let _ = writeln!(s, "![{title}: {m}]({stem}_{m}.png)\n");
        }
    }
    s
}
