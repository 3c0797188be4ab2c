//! The team sweep's report, figures and `cost_per_step.csv`, written from the runs as the
//! result files hold them.

use super::rows::Run;
use super::{Cell, Sweep};
use crate::compare::{self, Comparison, Measure, PerRealization};
use crate::figures::{self, CostSeries};
use crate::paper::{figure, stats3};
use crate::sweep::Wall;
use crate::LabError;
use fimrh_core::config::{Budget, Config, Layout};
use fimrh_core::fisher::Criterion;
use fimrh_core::stats::{max, mean, median, min, quantile};
use fimrh_core::team::{self, Coordination};
use fimrh_run::dir::write_atomic;
use std::fmt::Write as _;
use std::path::Path;

fn of_variant(runs: &[Run], v: usize) -> impl Iterator<Item = &Run> + '_ {
    runs.iter().filter(move |r| r.variant == v)
}

/// `cost_per_step.csv`: per cell and step, the median and quartiles of tr F⁻¹ at the estimate.
pub(super) fn write_per_step(out: &Path, s: &Sweep, runs: &[Run]) -> Result<(), LabError> {
    let mut per_step = String::from(
        "criterion,budget,agents,coordination,step,measurements,median,q1,q3,layout\n",
    );
    for c in &s.cells {
        let v = &s.variants[c.variant];
        for step in 0..v.steps {
            let at: Vec<f64> = of_variant(runs, c.variant)
                .filter_map(|r| r.costs.get(step).copied())
                .collect();
            let _ = writeln!(
                per_step,
                "{},{},{},{},{step},{},{},{},{},{}",
                c.criterion.name(),
                c.budget,
                v.agents,
                v.scheme(),
                v.agents * (step + 1),
                median(&at),
                quantile(&at, 0.25),
                quantile(&at, 0.75),
                c.layout
            );
        }
    }
    write_atomic(out, "cost_per_step.csv", &per_step)?;
    Ok(())
}

/// Per-sensor final errors of a variant over all realizations: (location, γ).
fn errors(runs: &[Run], v: usize) -> (Vec<f64>, Vec<f64>) {
    of_variant(runs, v)
        .flat_map(|r| &r.errors)
        .map(|e| (e.0, e.1))
        .unzip()
}

/// `<what>_<budget>_<criterion>` for the `listed` layout (the names from before layouts), and
/// `<what>_<layout>_<budget>_<criterion>` for the others.
pub(crate) fn figure_stem(
    what: &str,
    layout: Layout,
    budget: Budget,
    criterion: Criterion,
) -> String {
    match layout {
        Layout::Listed => format!("{what}_{budget}_{}", criterion.name()),
        _ => format!("{what}_{layout}_{budget}_{}", criterion.name()),
    }
}

fn layout_words(layout: Layout) -> &'static str {
    match layout {
        Layout::Listed => "n agents at the first n `[[agents]]` starts",
        Layout::Together => "all n agents at the first `[[agents]]` start",
    }
}

fn budget_words(budget: Budget) -> &'static str {
    match budget {
        Budget::Steps => "equal steps",
        Budget::Measurements => "equal measurements",
    }
}

fn cells_of(
    s: &Sweep,
    layout: Layout,
    budget: Budget,
    criterion: Criterion,
) -> impl Iterator<Item = &Cell> + '_ {
    s.cells
        .iter()
        .filter(move |c| c.layout == layout && c.budget == budget && c.criterion == criterion)
}

/// The box plots and cost curves of every criterion, layout and budget.
pub(super) fn write_figures(out: &Path, s: &Sweep, runs: &[Run]) -> Result<(), LabError> {
    for &criterion in &s.criteria {
        for &layout in &s.layouts {
            for &budget in &s.budgets {
                let cells: Vec<&Cell> = cells_of(s, layout, budget, criterion).collect();
                let label = |c: &Cell| s.variants[c.variant].label();
                let (loc, gamma): (Vec<_>, Vec<_>) = cells
                    .iter()
                    .map(|c| {
                        let (l, g) = errors(runs, c.variant);
                        ((label(c), l), (label(c), g))
                    })
                    .unzip();
                let words = match layout {
                    Layout::Listed => format!("{}, {}", budget_words(budget), criterion.name()),
                    _ => format!("{}, {}, {layout}", budget_words(budget), criterion.name()),
                };
                let stem = figure_stem("location_error", layout, budget, criterion);
                let title = format!("Location error ‖ŝ − s‖ ({words})");
                figures::boxplots(out, &stem, &title, "m", &loc, true).map_err(figure(&stem))?;
                let stem = figure_stem("gamma_error", layout, budget, criterion);
                let title = format!("γ error |estimate − truth| ({words})");
                figures::boxplots(out, &stem, &title, "", &gamma, true).map_err(figure(&stem))?;
                let series: Vec<CostSeries> = cells
                    .iter()
                    .map(|c| {
                        let v = &s.variants[c.variant];
                        let per_step = |q: f64| {
                            (0..v.steps)
                                .map(|step| {
                                    quantile(
                                        &of_variant(runs, c.variant)
                                            .filter_map(|r| r.costs.get(step).copied())
                                            .collect::<Vec<_>>(),
                                        q,
                                    )
                                })
                                .collect()
                        };
                        CostSeries {
                            method: v.label(),
                            median: per_step(0.5),
                            q1: per_step(0.25),
                            q3: per_step(0.75),
                        }
                    })
                    .collect();
                let stem = figure_stem("costs", layout, budget, criterion);
                figures::cost_curves(out, &stem, &series).map_err(figure(&stem))?;
            }
        }
    }
    Ok(())
}

/// The gap of a scheme's plans to the joint optimum over all measured planning steps.
#[derive(Debug, Default)]
struct Gaps {
    /// (J_scheme − J_joint) / J_joint, or J_scheme − J_joint for `d_optimal` (−log det F can
    /// have either sign, so only the difference, in nats, is meaningful).
    gap: Vec<f64>,
    /// (J_base − J_scheme) / (J_base − J_joint): the scheme's share of the joint optimum's cost
    /// reduction (the information gain for `d_optimal`).
    share: Vec<f64>,
    /// Planning steps at which the scheme's plan costs the joint optimum (within 1e-9).
    at_optimum: usize,
}

fn gaps(runs: &[Run], v: usize, criterion: Criterion) -> Gaps {
    let mut g = Gaps::default();
    for r in of_variant(runs, v) {
        for p in &r.planned {
            let Some(joint) = p.joint else { continue };
            let gap = match criterion {
                Criterion::DOptimal => p.planned - joint,
                _ => (p.planned - joint) / joint,
            };
            if gap <= 1e-9 {
                g.at_optimum += 1;
            }
            g.gap.push(gap);
            let reduction = p.base - joint;
            if reduction > 0.0 {
                g.share.push((p.base - p.planned) / reduction);
            }
        }
    }
    g
}

/// The steps after which the cost table shows the median: 1, a quarter, half, three quarters
/// and all of the one-agent steps.
fn checkpoints(steps: usize) -> Vec<usize> {
    let mut v: Vec<usize> = [
        1,
        steps.div_ceil(4),
        steps.div_ceil(2),
        (3 * steps).div_ceil(4),
    ]
    .into_iter()
    .chain([steps])
    .filter(|&k| k >= 1)
    .collect();
    v.dedup();
    v
}

/// The measures the paired tests between schemes compare, one value per run.
const MEASURES: [Measure; 3] = [
    Measure {
        name: "location error",
        unit: "m",
        effect: compare::Effect::Difference,
    },
    Measure {
        name: "γ error",
        unit: "",
        effect: compare::Effect::Difference,
    },
    Measure {
        name: "final tr F⁻¹ at the truth",
        unit: "",
        effect: compare::Effect::Ratio,
    },
];

/// A run's value of each of [`MEASURES`]: the median over sensors of the final location and γ
/// errors, and the final tr F⁻¹ at the truth (with the prior).
fn run_measures(r: &Run) -> [f64; 3] {
    let e = &r.errors;
    let med = |pick: fn(&(f64, f64, f64)) -> f64| median(&e.iter().map(pick).collect::<Vec<_>>());
    [med(|e| e.0), med(|e| e.1), r.trace_crlb_at_truth]
}

/// The paired tests of the report: under each criterion, layout and budget, every pair of
/// schemes of one team size (the later scheme first) on every measure, adjusted together; each
/// with its criterion and layout.
fn scheme_comparisons(s: &Sweep, runs: &[Run]) -> Vec<(Criterion, Layout, Comparison)> {
    let values: Vec<[PerRealization; 3]> = (0..s.variants.len())
        .map(|v| {
            let mut out: [PerRealization; 3] = Default::default();
            for r in of_variant(runs, v) {
                for (k, x) in run_measures(r).into_iter().enumerate() {
                    out[k].push((r.realization, x));
                }
            }
            out
        })
        .collect();
    let mut sections = Vec::new();
    let mut family = Vec::new();
    // A pair of variants that two budgets share (the same steps under both) is tested once.
    let mut seen: Vec<(usize, usize)> = Vec::new();
    for &criterion in &s.criteria {
        for &layout in &s.layouts {
            for &budget in &s.budgets {
                let cells: Vec<&Cell> = cells_of(s, layout, budget, criterion).collect();
                for (i, a) in cells.iter().enumerate() {
                    for b in &cells[..i] {
                        let (va, vb) = (&s.variants[a.variant], &s.variants[b.variant]);
                        if va.agents != vb.agents
                            || va.coordination.is_none()
                            || seen.contains(&(a.variant, b.variant))
                        {
                            continue;
                        }
                        seen.push((a.variant, b.variant));
                        let context = format!("{}, {} agents", budget_words(budget), va.agents);
                        for (k, &measure) in MEASURES.iter().enumerate() {
                            sections.push((criterion, layout));
                            family.push(Comparison::new(
                                &context,
                                (va.scheme(), &values[a.variant][k]),
                                (vb.scheme(), &values[b.variant][k]),
                                measure,
                            ));
                        }
                    }
                }
            }
        }
    }
    compare::adjust(&mut family);
    sections
        .into_iter()
        .zip(family)
        .map(|((c, l), x)| (c, l, x))
        .collect()
}

/// The section of paired tests between schemes under `criterion` and `layout`.
fn paired_tests(
    out: &mut String,
    s: &Sweep,
    family: &[(Criterion, Layout, Comparison)],
    (criterion, layout): (Criterion, Layout),
) {
    let _ = writeln!(out, "\n### Paired tests between schemes\n");
    let these: Vec<&Comparison> = family
        .iter()
        .filter(|(c, l, _)| *c == criterion && *l == layout)
        .map(|(_, _, c)| c)
        .collect();
    if these.is_empty() {
        let _ = writeln!(
            out,
            "No team size has two schemes here, so there is nothing to compare."
        );
        return;
    }
    let _ = writeln!(
        out,
        "{}\n",
        compare::method_words(
            family.len(),
            &format!(
                "Every pair of schemes A, B of the same team size under the same budget and start layout is compared on the same realizations (the same sensors, starts and noise stream); the report's criteria ({}) and layouts ({}) are in one family. A realization gives one value per scheme and measure: the median over its sensors of the final location error and γ error, and its final tr F⁻¹ at the truth (with the prior).",
                quoted(&s.criteria, |c| c.name()),
                quoted(&s.layouts, |l| l.name())
            )
        )
    );
    compare::write_table(out, &these, Some("budget, agents"));
    let _ = writeln!(out);
    let most = family.iter().map(|(_, _, c)| c.pairs).max().unwrap_or(0);
    compare::write_findings(out, &these, family.len(), most);
}

/// `` `a`, `b` `` of the names of `items`.
fn quoted<T>(items: &[T], name: impl Fn(&T) -> &'static str) -> String {
    items
        .iter()
        .map(|x| format!("`{}`", name(x)))
        .collect::<Vec<_>>()
        .join(", ")
}

/// report.md.
pub(super) fn report(config: &Config, s: &Sweep, runs: &[Run], wall: &Wall) -> String {
    let mut out = String::new();
    let p = &config.planner;
    let team_sizes: Vec<usize> = {
        let mut a: Vec<usize> = s.variants.iter().map(|v| v.agents).collect();
        a.sort_unstable();
        a.dedup();
        a
    };
    let _ = writeln!(out, "# fimrh team experiment\n");
    let _ = writeln!(
        out,
        "{} realizations of {} sensors; teams of {} agent(s); planner `{}`, T = {}, λ = {}, beam = {}, seed = {}, criterion {}; one agent takes S = {} steps.",
        config.realizations,
        config.world.sensors,
        team_sizes
            .iter()
            .map(|n| n.to_string())
            .collect::<Vec<_>>()
            .join(", "),
        p.method,
        p.horizon,
        p.discount,
        p.beam,
        config.seed,
        quoted(&s.criteria, |c| c.name()),
        config.steps
    );
    let _ = writeln!(out);
    let first = config.agents.first().map_or([f64::NAN; 3], |a| a.start);
    for &l in &s.layouts {
        let at = match l {
            Layout::Listed => String::new(),
            Layout::Together => format!(", {first:?}"),
        };
        let _ = writeln!(out, "- layout `{l}`: {}{at}.", layout_words(l));
    }
    for &b in &s.budgets {
        let per: Vec<String> = team_sizes
            .iter()
            .map(|&n| {
                let k = b.steps(config.steps, n);
                format!("{n} agent(s) {k} steps = {} measurements", n * k)
            })
            .collect();
        let rule = match b {
            Budget::Steps => "every team takes S steps, one measurement per agent per step",
            Budget::Measurements => {
                "n agents take ⌊S/n + ½⌋ steps (at least 1), so n × steps is the one-agent measurement count when n divides S"
            }
        };
        let _ = writeln!(out, "- {}: {rule}: {}.", budget_words(b), per.join("; "));
    }
    let _ = writeln!(
        out,
        "\n{} runs ({} distinct variants × {} realizations).\n{}\n",
        runs.len(),
        s.variants.len(),
        config.realizations,
        wall.sentence()
    );
    for &n in &s.skipped {
        let _ = writeln!(
            out,
            "`joint` was skipped for {n} agents: agents × T = {n} × {} = {} > {} (it enumerates 24^(agents × T) team plans).\n",
            p.horizon,
            n * p.horizon,
            team::MAX_JOINT_MOVES
        );
    }
    let family = scheme_comparisons(s, runs);
    for (criterion, layout) in s
        .criteria
        .iter()
        .flat_map(|&c| s.layouts.iter().map(move |&l| (c, l)))
    {
        let _ = writeln!(
            out,
            "## Criterion `{}`, layout `{layout}`\n",
            criterion.name()
        );
        let _ = writeln!(
            out,
            "### Final error per sensor (median [first quartile, third quartile] over sensors × realizations)\n"
        );
        let _ = writeln!(
            out,
            "| budget | agents | scheme | steps | measurements | location error (m) | γ error | final tr F⁻¹ at the truth (with the prior) | planning per step (ms, mean) |"
        );
        let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|");
        for &budget in &s.budgets {
            for c in cells_of(s, layout, budget, criterion) {
                let v = &s.variants[c.variant];
                let (l, g) = errors(runs, c.variant);
                let crlb: Vec<f64> = of_variant(runs, c.variant)
                    .map(|r| r.trace_crlb_at_truth)
                    .collect();
                let plan_ms: Vec<f64> = of_variant(runs, c.variant)
                    .flat_map(|r| r.plan_seconds.iter().map(|x| x * 1e3))
                    .collect();
                let _ = writeln!(
                    out,
                    "| {budget} | {} | {} | {} | {} | {} | {} | {:.1} | {:.2} |",
                    v.agents,
                    v.scheme(),
                    v.steps,
                    v.measurements(),
                    stats3(&l),
                    stats3(&g),
                    median(&crlb),
                    mean(&plan_ms)
                );
            }
        }
        paired_tests(&mut out, s, &family, (criterion, layout));
        let marks = checkpoints(config.steps);
        let _ = writeln!(
            out,
            "\n### Median tr F⁻¹ at the estimate after step k (all budgets; `cost_per_step.csv` has every step and the quartiles)\n"
        );
        let head: Vec<String> = marks.iter().map(|k| format!("k = {k}")).collect();
        let _ = writeln!(out, "| budget | agents | scheme | {} |", head.join(" | "));
        let _ = writeln!(out, "|---|---|---|{}", "---|".repeat(marks.len()));
        for &budget in &s.budgets {
            for c in cells_of(s, layout, budget, criterion) {
                let v = &s.variants[c.variant];
                let vals: Vec<String> = marks
                    .iter()
                    .map(|&k| {
                        if k > v.steps {
                            "–".to_string()
                        } else {
                            let at: Vec<f64> = of_variant(runs, c.variant)
                                .filter_map(|r| r.costs.get(k - 1).copied())
                                .collect();
                            format!("{:.1}", median(&at))
                        }
                    })
                    .collect();
                let _ = writeln!(
                    out,
                    "| {budget} | {} | {} | {} |",
                    v.agents,
                    v.scheme(),
                    vals.join(" | ")
                );
            }
        }
        let measured: Vec<&Cell> = s
            .budgets
            .iter()
            .flat_map(|&b| cells_of(s, layout, b, criterion))
            .filter(|c| s.variants[c.variant].measures_gap(p.horizon))
            .collect();
        let _ = writeln!(out, "\n### Gap to the joint optimum\n");
        if measured.is_empty() {
            let _ = writeln!(
                out,
                "Not measured: no team of two or more agents has agents × T ≤ {}.",
                team::MAX_JOINT_MOVES
            );
            continue;
        }
        let (gap_words, gap_unit) = match criterion {
            Criterion::DOptimal => (
                "J_scheme − J_joint in nats (J = −log det F, whose sign carries no meaning, so the gap is a difference: log det F_joint − log det F_scheme)",
                "",
            ),
            _ => ("(J_scheme − J_joint) / J_joint", " %"),
        };
        let _ = writeln!(
            out,
            "At every planning step of every run of these schemes, the exact joint search ran on the same state (the same estimate, information and positions). J is the team planner's cost of the shared information plus everything the team's T-step plans add. Gap = {gap_words}; it is ≥ 0 because the joint search is exact. Share = (J_base − J_scheme) / (J_base − J_joint), J_base the cost before the plans: the part of the joint optimum's cost reduction the scheme achieves.\n"
        );
        if criterion == Criterion::DOptimal {
            let _ = writeln!(
                out,
                "For −log det the reduction is the information gain log det(F + Σ plans) − log det F, a monotone submodular function of the planned measurements; planning in turn with an exact planner is the locally greedy rule over one sequence per agent, which keeps at least ½ of the optimal gain (Fisher, Nemhauser & Wolsey 1978). So the share of `sequential`, and of `rounds`, which starts from it and never raises the cost, must be ≥ 0.5.\n"
            );
        }
        let _ = writeln!(
            out,
            "| budget | agents | scheme | planning steps | at the joint optimum | mean gap | median gap | max gap | min gap | median share | min share |"
        );
        let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|");
        let scale = if criterion == Criterion::DOptimal {
            1.0
        } else {
            100.0
        };
        for c in &measured {
            let v = &s.variants[c.variant];
            let g = gaps(runs, c.variant, criterion);
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} | {:.1} % | {:.4}{gap_unit} | {:.4}{gap_unit} | {:.4}{gap_unit} | {:.3e} | {:.4} | {:.4} |",
                c.budget,
                v.agents,
                v.scheme(),
                g.gap.len(),
                100.0 * g.at_optimum as f64 / g.gap.len().max(1) as f64,
                mean(&g.gap) * scale,
                median(&g.gap) * scale,
                max(&g.gap) * scale,
                min(&g.gap),
                median(&g.share),
                min(&g.share)
            );
        }
        let _ = writeln!(
            out,
            "\n\"At the joint optimum\": the planning steps whose gap is at most 1e-9. The min gap column is the raw smallest gap (relative, or nats), printed in full so that rounding below zero would show. Each scheme is measured along its own trajectory, so the rows are different sets of states."
        );
        if criterion == Criterion::DOptimal {
            let worst = measured
                .iter()
                .filter(|c| {
                    matches!(
                        s.variants[c.variant].coordination,
                        Some(Coordination::Sequential | Coordination::Rounds)
                    )
                })
                .map(|c| min(&gaps(runs, c.variant, criterion).share))
                .fold(f64::INFINITY, f64::min);
            if worst.is_finite() {
                let verdict = if worst >= 0.5 - 1e-9 {
                    "holds"
                } else {
                    "does NOT hold"
                };
                let _ = writeln!(
                    out,
                    "\nThe ½ guarantee {verdict} here: the smallest share of `sequential` and `rounds` is {worst:.4}."
                );
            }
        }
        let _ = writeln!(out);
    }
    let _ = writeln!(out, "## Files\n");
    let _ = writeln!(
        out,
        "- `runs.csv`: final per-sensor errors of every run; `costs.csv`: per run and step, tr F⁻¹ at the estimate, the planning time, and the planning step's base, planned and joint costs; `cost_per_step.csv`: median and quartiles of tr F⁻¹ per step, per budget, team, scheme and layout; `crlb.csv`: the final tr F⁻¹ of every run at the truth and at the estimate, both with the prior. Each has a `layout` column (a one-agent run's is `listed`: it starts at the first start under either layout)."
    );
    for &criterion in &s.criteria {
        for &layout in &s.layouts {
            for &budget in &s.budgets {
                let stems: Vec<String> = ["location_error", "gamma_error", "costs"]
                    .iter()
                    .map(|w| format!("`{}`", figure_stem(w, layout, budget, criterion)))
                    .collect();
                let _ = writeln!(
                    out,
                    "- {}, `{}`, layout `{layout}`: {} (.svg and .png).",
                    budget_words(budget),
                    criterion.name(),
                    stems.join(", ")
                );
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn listed_figures_keep_their_names() {
        let (b, c) = (Budget::Steps, Criterion::AOptimal);
        assert_eq!(
            figure_stem("costs", Layout::Listed, b, c),
            "costs_steps_a_optimal"
        );
        assert_eq!(
            figure_stem("costs", Layout::Together, b, c),
            "costs_together_steps_a_optimal"
        );
    }

    #[test]
    fn checkpoints_cover_the_run() {
        assert_eq!(checkpoints(30), vec![1, 8, 15, 23, 30]);
        assert_eq!(checkpoints(2), vec![1, 2]);
        assert_eq!(checkpoints(1), vec![1]);
    }
}
