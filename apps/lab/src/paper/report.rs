//! The method sweep's report and figures, written from the runs as the result files hold them.

use super::rows::{Run, SHOWN};
use crate::compare::{self, Comparison, Measure, PerRealization};
use crate::figures::{self, CostSeries, TrajectoryPanel};
use crate::sweep::Wall;
use crate::LabError;
use fimrh_core::config::Config;
use fimrh_core::plan::Method;
use fimrh_core::stats::{mean, median, quantile, std_dev};
use std::fmt::Write as _;
use std::path::Path;

/// The paper's Table I: one-step time relative to RH DP (mean ± std).
const PAPER_TABLE_I: [(Method, f64, f64); 5] = [
    (Method::Random, 0.223, 0.029),
    (Method::Greedy, 0.241, 0.026),
    (Method::Prune, 0.651, 0.012),
    (Method::Dp, 1.000, 0.027),
    (Method::DpS, 2.209, 0.039),
];

fn of_method<'a>(runs: &'a [Run], m: Method) -> impl Iterator<Item = &'a Run> + 'a {
    runs.iter().filter(move |r| r.method == m)
}

/// Per-sensor final errors of one method over all realizations.
#[derive(Debug, Default)]
struct Errors {
    location: Vec<f64>,
    gamma: Vec<f64>,
    k: Vec<f64>,
}

fn errors(runs: &[Run], m: Method) -> Errors {
    let mut out = Errors::default();
    for r in of_method(runs, m) {
        for e in &r.errors {
            out.location.push(e.0);
            out.gamma.push(e.1);
            out.k.push(e.2);
        }
    }
    out
}

/// The figures: realization 0's trajectories, the cost curves and the box plots of the errors.
pub(super) fn write_figures(
    out: &Path,
    config: &Config,
    methods: &[Method],
    runs: &[Run],
) -> Result<(), LabError> {
    let panels: Vec<TrajectoryPanel> = methods
        .iter()
        .filter_map(|&m| {
            of_method(runs, m)
                .find(|r| r.realization == SHOWN)
                .map(|r| (m, &r.trajectory))
        })
        .map(|(m, t)| TrajectoryPanel {
            method: m.name().to_string(),
            path: t.path.clone(),
            truth: t.truth.clone(),
            estimate: t.estimate.clone(),
        })
        .collect();
    let w = &config.world;
    figures::trajectories(out, "trajectories", &panels, [w.x, w.y, w.z])
        .map_err(figure("trajectories"))?;
    let series: Vec<CostSeries> = methods
        .iter()
        .map(|&m| {
            let per_step = |q: f64| {
                (0..config.steps)
                    .map(|s| {
                        quantile(
                            &of_method(runs, m)
                                .filter_map(|r| r.costs.get(s).copied())
                                .collect::<Vec<_>>(),
                            q,
                        )
                    })
                    .collect()
            };
            CostSeries {
                method: m.name().to_string(),
                median: per_step(0.5),
                q1: per_step(0.25),
                q3: per_step(0.75),
            }
        })
        .collect();
    figures::cost_curves(out, "costs", &series).map_err(figure("costs"))?;
    let per = |pick: fn(Errors) -> Vec<f64>| -> Vec<(String, Vec<f64>)> {
        methods
            .iter()
            .map(|&m| (m.name().to_string(), pick(errors(runs, m))))
            .collect()
    };
    for (stem, title, unit, values) in [
        (
            "location_error",
            "Location error ‖ŝ − s‖",
            "m",
            per(|e| e.location),
        ),
        (
            "gamma_error",
            "γ error |estimate − truth|",
            "",
            per(|e| e.gamma),
        ),
        ("k_error", "K error |estimate − truth|", "dB", per(|e| e.k)),
    ] {
        figures::boxplots(out, stem, title, unit, &values, true).map_err(figure(stem))?;
    }
    Ok(())
}

/// Wrap a figure's error with its name.
pub(crate) fn figure(stem: &str) -> impl FnOnce(figures::FigureError) -> LabError + '_ {
    move |source| LabError::Figure {
        stem: stem.to_string(),
        cause: source,
    }
}

/// `median [first quartile, third quartile]` with three decimals.
pub(crate) fn stats3(v: &[f64]) -> String {
    format!(
        "{:.3} [{:.3}, {:.3}]",
        median(v),
        quantile(v, 0.25),
        quantile(v, 0.75)
    )
}

/// The table cells of `runs`' final results, each `median [first quartile, third quartile]`:
/// the location, γ and K errors of every sensor, and tr F⁻¹ at the truth and at the estimate.
pub(super) fn result_cells(runs: &[&Run]) -> String {
    let all = |pick: fn(&(f64, f64, f64)) -> f64| -> Vec<f64> {
        runs.iter()
            .flat_map(|r| r.errors.iter().map(pick))
            .collect()
    };
    let each = |pick: fn(&Run) -> f64| -> Vec<f64> { runs.iter().map(|r| pick(r)).collect() };
    [
        stats3(&all(|e| e.0)),
        stats3(&all(|e| e.1)),
        stats3(&all(|e| e.2)),
        stats3(&each(|r| r.trace_crlb_at_truth)),
        stats3(&each(|r| r.trace_crlb_at_estimate)),
    ]
    .join(" | ")
}

/// The measures the paired tests compare, one value per run.
const MEASURES: [Measure; 4] = [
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
        name: "K error",
        unit: "dB",
        effect: compare::Effect::Difference,
    },
    Measure {
        name: "final tr F⁻¹ at the truth",
        unit: "",
        effect: compare::Effect::Ratio,
    },
];

/// A run's value of each of [`MEASURES`]: the median over sensors of the final location, γ and
/// K errors, and the final tr F⁻¹ at the truth.
fn run_measures(r: &Run) -> [f64; 4] {
    let e = &r.errors;
    let med = |pick: fn(&(f64, f64, f64)) -> f64| median(&e.iter().map(pick).collect::<Vec<_>>());
    [
        med(|e| e.0),
        med(|e| e.1),
        med(|e| e.2),
        r.trace_crlb_at_truth,
    ]
}

/// Each of [`MEASURES`] over `runs`, one value per realization.
pub(super) fn measure_values<'a>(runs: impl Iterator<Item = &'a Run>) -> [PerRealization; 4] {
    let mut v: [PerRealization; 4] = Default::default();
    for r in runs {
        for (k, x) in run_measures(r).into_iter().enumerate() {
            v[k].push((r.realization, x));
        }
    }
    v
}

/// The comparisons of arm `a` with arm `b` on every one of [`MEASURES`], pushed onto `family`.
pub(super) fn compare_arms(
    family: &mut Vec<Comparison>,
    context: &str,
    (a, a_values): (&str, &[PerRealization; 4]),
    (b, b_values): (&str, &[PerRealization; 4]),
) {
    for (k, &measure) in MEASURES.iter().enumerate() {
        family.push(Comparison::new(
            context,
            (a, &a_values[k]),
            (b, &b_values[k]),
            measure,
        ));
    }
}

/// Every pair of methods (the later in `methods` first) on every measure, adjusted together.
fn comparisons(methods: &[Method], runs: &[Run]) -> Vec<Comparison> {
    let values: Vec<[PerRealization; 4]> = methods
        .iter()
        .map(|&m| measure_values(of_method(runs, m)))
        .collect();
    let mut family = Vec::new();
    for i in 0..methods.len() {
        for j in 0..i {
            compare_arms(
                &mut family,
                "",
                (methods[i].name(), &values[i]),
                (methods[j].name(), &values[j]),
            );
        }
    }
    compare::adjust(&mut family);
    family
}

/// The report's section of paired tests between methods: what they found, then how they were
/// made, then every test.
fn paired_tests(s: &mut String, methods: &[Method], runs: &[Run]) {
    let family = comparisons(methods, runs);
    let _ = writeln!(s, "\n## Paired tests between methods\n");
    if family.is_empty() {
        let _ = writeln!(s, "(One method only: nothing to compare.)");
        return;
    }
    let refs: Vec<&Comparison> = family.iter().collect();
    let most = family.iter().map(|c| c.pairs).max().unwrap_or(0);
    compare::write_findings(s, &refs, family.len(), most);
    let _ = writeln!(
        s,
        "\n{}\n",
        compare::method_words(
            family.len(),
            "Every pair of methods A, B is compared on the same realizations (the same sensors, start and noise stream). A realization gives one value per method and measure: the median over its sensors of the final location error, γ error and K error, and its final tr F⁻¹ at the truth (with the prior)."
        )
    );
    compare::write_table(s, &refs, None);
}

/// report.md.
pub(super) fn report(config: &Config, methods: &[Method], runs: &[Run], wall: &Wall) -> String {
    let mut s = String::new();
    let p = &config.planner;
    let _ = writeln!(s, "# fimrh experiment\n");
    let _ = writeln!(
        s,
        "{} realizations × {} methods, {} sensors, {} agent(s), {} steps, T = {}, beam = {}, λ = {}, β = {}, seed = {}, criterion {}, branch and bound {}.",
        config.realizations,
        methods.len(),
        config.world.sensors,
        config.agents.len(),
        config.steps,
        p.horizon,
        p.beam,
        p.discount,
        p.beta,
        config.seed,
        p.criterion.name(),
        if p.branch_and_bound { "on" } else { "off" }
    );
    let _ = writeln!(s, "{}\n", wall.sentence());
    let _ = writeln!(
        s,
        "Each realization draws a world from the seed (the sensors' positions, γ, K and noise variances, uniformly in the config's ranges), and every method flies it from the same start with the same noise stream, re-estimating every sensor by maximum likelihood after each measurement and planning at {} on {}. The errors are the final estimate's against the truth. tr F⁻¹ is the trace of the inverse Fisher information of all sensors, with the prior: the information starts at the uniform prior's, as the estimator's does; beside it is the Cramér–Rao bound of the measurements alone (without the prior, ∞ where their information is singular).",
        match p.plan_at {
            fimrh_core::config::PlanAt::Estimate => "the current estimate",
            fimrh_core::config::PlanAt::Truth => "the true parameters (an oracle arm)",
        },
        match p.belief {
            fimrh_core::config::Belief::Point => "that point".to_string(),
            fimrh_core::config::Belief::Samples => format!(
                "{} draws per sensor from the estimate's uncertainty",
                p.belief_samples
            ),
        }
    );
    paired_tests(&mut s, methods, runs);
    let _ = writeln!(
        s,
        "\n## Final estimation error per sensor (median [first quartile, third quartile])\n"
    );
    let _ = writeln!(
        s,
        "| method | location error (m) | γ error | K error (dB) | final tr(F⁻¹) at the truth (with the prior) | final tr(F⁻¹) at the estimate (with the prior) | Cramér–Rao bound at the truth (without the prior) |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|");
    for &m in methods {
        let mine: Vec<&Run> = of_method(runs, m).collect();
        let without_prior: Vec<f64> = mine
            .iter()
            .filter_map(|r| r.trace_crlb_without_prior)
            .collect();
        let _ = writeln!(
            s,
            "| {m} | {} | {} |",
            result_cells(&mine),
            stats3(&without_prior)
        );
    }
    let _ = writeln!(s, "\n## One-step planning time relative to `dp`\n");
    let step_times = |m: Method| -> Vec<Vec<f64>> {
        of_method(runs, m).map(|r| r.plan_seconds.clone()).collect()
    };
    let dp_means: Vec<f64> = step_times(Method::Dp).iter().map(|v| mean(v)).collect();
    if dp_means.is_empty() {
        let _ = writeln!(
            s,
            "(`dp` is not among the methods, so there is no reference.)"
        );
    } else {
        let dp_mean = mean(&dp_means);
        let _ = writeln!(s, "Ratio of mean one-step planning time to `dp`'s (± std over realizations of the per-realization ratio), beside the paper's Table I. `dp` here takes {:.3} ms per step on average.\n", dp_mean * 1e3);
        let _ = writeln!(s, "The last column adds each step's estimation to its planning (the paper does not say which it timed).\n");
        let _ = writeln!(s, "| method | mean planning step (ms) | median (ms) | planning relative to dp | paper's Table I | planning + estimation relative to dp |");
        let _ = writeln!(s, "|---|---|---|---|---|---|");
        let with_estimation = |m: Method| -> f64 {
            let v: Vec<f64> = of_method(runs, m)
                .flat_map(|r| {
                    r.plan_seconds
                        .iter()
                        .zip(&r.estimate_seconds)
                        .map(|(p, e)| p + e)
                })
                .collect();
            mean(&v)
        };
        let dp_total = with_estimation(Method::Dp);
        for &m in methods {
            let per_real = step_times(m);
            let all: Vec<f64> = per_real.iter().flatten().copied().collect();
            let ratios: Vec<f64> = per_real
                .iter()
                .zip(&dp_means)
                .map(|(v, d)| mean(v) / d)
                .collect();
            let paper = PAPER_TABLE_I
                .iter()
                .find(|(pm, _, _)| *pm == m)
                .map_or("–".to_string(), |(_, a, b)| format!("{a:.3} ± {b:.3}"));
            let _ = writeln!(
                s,
                "| {m} | {:.3} | {:.3} | {:.3} ± {:.3} | {paper} | {:.3} |",
                mean(&all) * 1e3,
                median(&all) * 1e3,
                mean(&all) / dp_mean,
                std_dev(&ratios),
                with_estimation(m) / dp_total
            );
        }
    }
    if !dp_means.is_empty() {
        let _ = writeln!(
            s,
            "\nThe order of the methods can be compared with the paper's Table I; the ratios need not agree: the paper's `dp` evaluates all 24^T move sequences one by one, while fimrh's shares the sums down the search tree and prunes with exact bounds, so its `dp` costs a small fraction of theirs and the cheap methods' ratios fall towards 0 (docs/performance.md)."
        );
    }
    let _ = writeln!(s, "\n## Figures\n");
    let _ = writeln!(
        s,
        "![Flights of realization {SHOWN}](trajectories.png)\n\nRealization {SHOWN}'s flights, one panel per method: the measurement positions in order, with their projections on the floor and two walls, the true sensors (filled) and the final estimates (open).\n"
    );
    let _ = writeln!(
        s,
        "![tr F⁻¹ at the estimate per step](costs.png)\n\ntr F⁻¹ at the estimate (with the prior) after each step: per method the median over the realizations, and shaded between the first and third quartiles.\n"
    );
    let _ = writeln!(
        s,
        "![Location error](location_error.png)\n\n![γ error](gamma_error.png)\n\n![K error](k_error.png)\n\nThe final errors of every sensor of every realization, per method: the box spans the quartiles with a line at the median, the whiskers reach the most extreme values within 1.5 interquartile ranges, and the circles are the values beyond."
    );
    s
}
