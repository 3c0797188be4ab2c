//! Paired comparisons for the reports: two arms (methods, or coordination schemes) compared on
//! the same realizations with the Wilcoxon signed-rank test, the p-values of every comparison in
//! a report adjusted together with the Holm–Bonferroni step-down method, beside each test the
//! Hodges–Lehmann estimate of the difference (or of the ratio, for a measure that spans orders
//! of magnitude) with its 95 % confidence interval, and the tables and sentences that say what
//! is significant and how large a difference the data rule out.

use crate::stats::{
    hodges_lehmann, hodges_lehmann_ratio, holm, wilcoxon, Shift, ShiftOptions, StatsError,
    Wilcoxon, WilcoxonMethod, WilcoxonOptions,
};
use fimrh_core::stats::median;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// The family-wise significance level of the reports' statements.
pub(crate) const ALPHA: f64 = 0.05;

/// The confidence level of the effect sizes' intervals (each on its own, not adjusted for the
/// family).
pub(crate) const CONFIDENCE: f64 = 0.95;

/// How a measure's effect size is expressed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Effect {
    /// The Hodges–Lehmann estimate of the difference A − B, in the measure's unit.
    Difference,
    /// The Hodges–Lehmann estimate of the ratio A / B (of the log ratios, exponentiated): for a
    /// positive measure that spans orders of magnitude (tr F⁻¹), where a difference would be
    /// dominated by the realizations with the largest values.
    Ratio,
}

/// A quantity compared between arms, one value per realization; lower is better.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Measure {
    /// As the tables and sentences write it ("location error").
    pub name: &'static str,
    /// Its unit ("m", "dB", or "" for none).
    pub unit: &'static str,
    /// The form of its effect size.
    pub effect: Effect,
}

impl Measure {
    fn label(&self) -> String {
        if self.unit.is_empty() {
            self.name.to_string()
        } else {
            format!("{} ({})", self.name, self.unit)
        }
    }
}

/// One arm's values of one measure: (realization, value).
pub(crate) type PerRealization = Vec<(usize, f64)>;

/// One paired comparison of arm `a` with arm `b` on one measure.
#[derive(Debug)]
pub(crate) struct Comparison {
    /// What the two arms share, written before them in sentences (the team report's budget and
    /// team size), or empty.
    pub context: String,
    /// The first arm's name; the differences are `a` − `b`.
    pub a: String,
    /// The second arm's name.
    pub b: String,
    /// The measure.
    pub measure: Measure,
    /// The realizations both arms have.
    pub pairs: usize,
    /// The median over those realizations of `a` − `b` (NaN for none).
    pub median_difference: f64,
    /// The two-sided signed-rank test with scipy's defaults.
    pub test: Result<Wilcoxon, StatsError>,
    /// The Hodges–Lehmann estimate of A − B (or of A / B, as the measure's [`Effect`] says) and
    /// its [`CONFIDENCE`] interval, from the same differences as the test (the zeros dropped).
    pub shift: Result<Shift, StatsError>,
    /// The Holm-adjusted p over the family ([`adjust`]); `None` where the test failed.
    pub adjusted: Option<f64>,
}

impl Comparison {
    /// Compare `a` with `b`, pairing their values by realization.
    pub(crate) fn new(
        context: &str,
        (a, a_values): (&str, &[(usize, f64)]),
        (b, b_values): (&str, &[(usize, f64)]),
        measure: Measure,
    ) -> Self {
        let b_of: BTreeMap<usize, f64> = b_values.iter().copied().collect();
        let (x, y): (Vec<f64>, Vec<f64>) = a_values
            .iter()
            .filter_map(|(r, v)| b_of.get(r).map(|w| (*v, *w)))
            .unzip();
        let d: Vec<f64> = x.iter().zip(&y).map(|(x, y)| x - y).collect();
        let options = WilcoxonOptions::default();
        let shift_options = ShiftOptions {
            zero_method: options.zero_method,
            confidence: CONFIDENCE,
            method: WilcoxonMethod::Auto,
        };
        let shift = match measure.effect {
            Effect::Difference => hodges_lehmann(&d, shift_options),
            Effect::Ratio => hodges_lehmann_ratio(&x, &y, shift_options),
        };
        Self {
            context: context.to_string(),
            a: a.to_string(),
            b: b.to_string(),
            measure,
            pairs: x.len(),
            median_difference: median(&d),
            test: wilcoxon(&x, &y, options),
            shift,
            adjusted: None,
        }
    }

    /// Whether the difference is significant at [`ALPHA`] after the adjustment.
    pub(crate) fn significant(&self) -> bool {
        self.adjusted.is_some_and(|p| p <= ALPHA)
    }

    /// The arm with the lower values, by the signed ranks (W− above W+: `a`); `None` for a tie.
    fn lower(&self) -> Option<(&str, &str)> {
        let t = self.test.as_ref().ok()?;
        if t.w_minus > t.w_plus {
            Some((&self.a, &self.b))
        } else if t.w_plus > t.w_minus {
            Some((&self.b, &self.a))
        } else {
            None
        }
    }
}

impl Comparison {
    /// The effect size as the table shows it: "-55.7 [-63.2, -48.1]" for a difference,
    /// "ratio 0.381 [0.352, 0.412]" for a ratio, the interval's level added where it is not
    /// 95 % ("at 93.8 %": five or fewer differences, whose range is the widest interval);
    /// "all equal" where no difference is nonzero.
    fn effect_cell(&self) -> String {
        match &self.shift {
            Ok(s) => {
                let lead = match self.measure.effect {
                    Effect::Difference => "",
                    Effect::Ratio => "ratio ",
                };
                let [e, l, h] = aligned([s.estimate, s.low, s.high]);
                format!("{lead}{e} [{l}, {h}]{}", level_note(s))
            }
            Err(StatsError::NoDifferences { .. }) => "all equal".to_string(),
            Err(e) => format!("– ({e})"),
        }
    }

    /// The effect size in a sentence: "`dp` − `greedy` = 11.7 m, 95 % CI [-2.14, 14.3]" (or
    /// "`dp` / `greedy` = 1.15, 95 % CI [0.95, 1.38]"); with `b_first`, of B − A (B / A): the
    /// estimate negated (inverted) and the interval's ends swapped. `None` where there is none.
    fn effect_words(&self, b_first: bool) -> Option<String> {
        let s = self.shift.as_ref().ok()?;
        let (first, second) = if b_first {
            (&self.b, &self.a)
        } else {
            (&self.a, &self.b)
        };
        let (e, l, h) = match (b_first, self.measure.effect) {
            (false, _) => (s.estimate, s.low, s.high),
            (true, Effect::Difference) => (-s.estimate, -s.high, -s.low),
            (true, Effect::Ratio) => (1.0 / s.estimate, 1.0 / s.high, 1.0 / s.low),
        };
        let [e, l, h] = aligned([e, l, h]);
        let (op, unit) = match self.measure.effect {
            Effect::Difference if !self.measure.unit.is_empty() => {
                ("−", format!(" {}", self.measure.unit))
            }
            Effect::Difference => ("−", String::new()),
            Effect::Ratio => ("/", String::new()),
        };
        let level = if s.method == WilcoxonMethod::Exact && s.confidence < CONFIDENCE {
            format!("{:.1} %", 100.0 * s.confidence)
        } else {
            format!("{:.0} %", 100.0 * CONFIDENCE)
        };
        Some(format!(
            "`{first}` {op} `{second}` = {e}{unit}, {level} CI [{l}, {h}]"
        ))
    }
}

/// " at 93.8 %" where an exact interval's confidence is below [`CONFIDENCE`], else nothing.
fn level_note(s: &Shift) -> String {
    if s.method == WilcoxonMethod::Exact && s.confidence < CONFIDENCE {
        format!(" at {:.1} %", 100.0 * s.confidence)
    } else {
        String::new()
    }
}

/// The three numbers with the same decimals: three significant digits of the largest in
/// magnitude (no decimals from 100 up; scientific notation where it is below 1e-4 or from
/// 1e6).
fn aligned(v: [f64; 3]) -> [String; 3] {
    let top = v.iter().map(|x| x.abs()).fold(0.0, f64::max);
    if !top.is_finite() {
        return v.map(|x| format!("{x}"));
    }
    if top != 0.0 && !(1e-4..1e6).contains(&top) {
        return v.map(|x| format!("{x:.2e}"));
    }
    let digits = if top == 0.0 {
        0
    } else {
        (2.0 - top.log10().floor()).max(0.0) as usize
    };
    // A value that rounds to zero is written without its sign.
    v.map(|x| {
        let s = format!("{x:.digits$}");
        match s.strip_prefix('-') {
            Some(rest) if rest.bytes().all(|b| b == b'0' || b == b'.') => rest.to_string(),
            _ => s,
        }
    })
}

/// Set every comparison's Holm-adjusted p over the whole family (the comparisons whose test
/// failed are not in the family).
pub(crate) fn adjust(family: &mut [Comparison]) {
    let tested: Vec<usize> = (0..family.len())
        .filter(|&i| family[i].test.is_ok())
        .collect();
    let p: Vec<f64> = tested
        .iter()
        .filter_map(|&i| family[i].test.as_ref().ok().map(|t| t.p))
        .collect();
    // The p-values come from the tests, so they are in [0, 1]; should one not be, every
    // comparison stays unadjusted and shows as such.
    if let Ok(adjusted) = holm(&p) {
        for (&i, a) in tested.iter().zip(adjusted) {
            family[i].adjusted = Some(a);
        }
    }
}

/// A p-value with three decimals, or two significant digits below 0.001.
pub(crate) fn format_p(p: f64) -> String {
    if p >= 1e-3 {
        format!("{p:.3}")
    } else {
        format!("{p:.1e}")
    }
}

/// A positive number with three significant digits ("0.00125"), in scientific notation below
/// 1e-4.
fn sig3(x: f64) -> String {
    if !(x.is_finite() && x > 0.0) {
        format!("{x}")
    } else if x < 1e-4 {
        format!("{x:.2e}")
    } else {
        let digits = (2.0 - x.log10().floor()).max(0.0) as usize;
        format!("{x:.digits$}")
    }
}

/// The paragraph that says how the section's tests were made, for a family of `m` comparisons.
pub(crate) fn method_words(m: usize, unit_words: &str) -> String {
    format!(
        "{unit_words} The test is the two-sided Wilcoxon signed-rank test of the paired differences A − B, as scipy's `wilcoxon(a, b)` computes it: a realization where both give exactly the same value is left out (the pairs column counts every realization both have, the equal column those left out); the p-value is exact (the distribution of the signed-rank sum given the ranks) up to 50 pairs without ties or zeros and up to 13 pairs otherwise, else the normal approximation with the tie correction and no continuity correction. The p-values of all {m} comparisons in this report are adjusted together with the Holm–Bonferroni step-down method, which keeps the probability of any false finding of a difference at most α = {ALPHA}; only the adjusted p decides what is significant. Beside each test is an effect size with its {conf} % confidence interval, from the same nonzero differences that the test ranks (so it is the typical difference where the two differ; the equal column says how often they do not): the Hodges–Lehmann estimate of the shift A − B, the median of the Walsh averages (dᵢ + dⱼ)/2 over i ≤ j, and the distribution-free interval between the Walsh averages of rank k and M + 1 − k of the M = n(n+1)/2, k from the exact null distribution of the signed-rank statistic up to n = 50 differences and from its normal approximation above (as R's `wilcox.test(…, conf.int = TRUE)`; with ties the level is approximate; at five or fewer differences 95 % cannot be reached and the interval, their range, says its level). For tr F⁻¹, whose values span orders of magnitude, the effect is the ratio A / B: the same estimate and interval of the log ratios ln(A/B), exponentiated (marked \"ratio\"); the other measures' are differences in their units. Each interval is at {conf} % on its own, not adjusted for the family, so an interval can exclude 0 (or 1) where the adjusted p is above α, and with ties or under the normal approximation it need not agree exactly with its test; a difference outside the interval is one the data rule out at that level.",
        conf = 100.0 * CONFIDENCE
    )
}

/// The table of `comparisons`; `context` names the first column, which shows each
/// comparison's context, or `None` for no such column.
pub(crate) fn write_table(out: &mut String, comparisons: &[&Comparison], context: Option<&str>) {
    let (head, rule) = match context {
        Some(c) => (format!("| {c} "), "|---"),
        None => (String::new(), ""),
    };
    let _ = writeln!(
        out,
        "{head}| A | B | measure | pairs | equal | median of A − B | A − B or A / B [95 % CI] | Wilcoxon p | Holm-adjusted p |"
    );
    let _ = writeln!(out, "{rule}|---|---|---|---|---|---|---|---|---|");
    for c in comparisons {
        let lead = if context.is_some() {
            format!("| {} ", c.context)
        } else {
            String::new()
        };
        let (equal, p, adjusted) = match (&c.test, c.adjusted) {
            (Ok(t), Some(a)) => (t.zeros.to_string(), format_p(t.p), format_p(a)),
            (Ok(t), None) => (t.zeros.to_string(), format_p(t.p), "–".to_string()),
            (Err(e), _) => ("–".to_string(), format!("– ({e})"), "–".to_string()),
        };
        let _ = writeln!(
            out,
            "{lead}| {} | {} | {} | {} | {equal} | {:.3} | {} | {p} | {adjusted} |",
            c.a,
            c.b,
            c.measure.label(),
            c.pairs,
            c.median_difference,
            c.effect_cell()
        );
    }
}

/// Join words as "a", "a or b", "a, b or c".
fn or_list(words: &[&str]) -> String {
    match words {
        [] => String::new(),
        [one] => (*one).to_string(),
        [init @ .., last] => format!("{} or {last}", init.join(", ")),
    }
}

/// The sentences: every significant difference, then for each pair of arms the measures on
/// which they do not differ significantly. `family` is the number of comparisons adjusted
/// together, and `most_pairs` the most realizations any comparison has.
pub(crate) fn write_findings(
    out: &mut String,
    comparisons: &[&Comparison],
    family: usize,
    most_pairs: usize,
) {
    let _ = writeln!(
        out,
        "Significant at α = {ALPHA} after the Holm correction:\n"
    );
    let mut any = false;
    for c in comparisons.iter().filter(|c| c.significant()) {
        let Some((lower, higher)) = c.lower() else {
            continue;
        };
        let lead = if c.context.is_empty() {
            String::new()
        } else {
            format!("{}: ", c.context)
        };
        let effect = c
            .effect_words(lower == c.b.as_str())
            .map(|e| format!("; {e}"))
            .unwrap_or_default();
        let _ = writeln!(
            out,
            "- {lead}`{lower}` has a lower {} than `{higher}` (Holm-adjusted p = {}{effect}).",
            c.measure.name,
            format_p(c.adjusted.unwrap_or(f64::NAN))
        );
        any = true;
    }
    if !any {
        let _ = writeln!(out, "- none.");
    }
    let _ = writeln!(
        out,
        "\nNo significant difference at α = {ALPHA} after the correction:\n"
    );
    // Group by (context, a, b), in the order of first appearance.
    let mut groups: Vec<(&str, &str, &str, Vec<String>)> = Vec::new();
    let mut untested = Vec::new();
    for c in comparisons {
        if c.test.is_err() || c.adjusted.is_none() {
            untested.push(c);
            continue;
        }
        if c.significant() && c.lower().is_some() {
            continue;
        }
        let key = (c.context.as_str(), c.a.as_str(), c.b.as_str());
        let words = match (c.effect_words(false), &c.shift) {
            (Some(e), _) => format!("{} ({e})", c.measure.name),
            (None, Err(StatsError::NoDifferences { .. })) => {
                format!("{} (equal in every realization)", c.measure.name)
            }
            (None, _) => c.measure.name.to_string(),
        };
        match groups.iter_mut().find(|g| (g.0, g.1, g.2) == key) {
            Some(g) => g.3.push(words),
            None => groups.push((key.0, key.1, key.2, vec![words])),
        }
    }
    if groups.is_empty() {
        let _ = writeln!(out, "- none.");
    }
    for (context, a, b, measures) in &groups {
        let lead = if context.is_empty() {
            String::new()
        } else {
            format!("{context}: ")
        };
        let words: Vec<&str> = measures.iter().map(String::as_str).collect();
        let _ = writeln!(
            out,
            "- {lead}no significant difference between `{a}` and `{b}` on {}.",
            or_list(&words)
        );
    }
    for c in untested {
        let why = match &c.test {
            Err(e) => e.to_string(),
            Ok(_) => "no adjusted p".to_string(),
        };
        let _ = writeln!(
            out,
            "- `{}` and `{}` on {} were not tested: {why}.",
            c.a, c.b, c.measure.name
        );
    }
    // With n pairs no two-sided p is below 2/2ⁿ, the p of n differences of one sign.
    let smallest = 2f64.powi(1 - most_pairs.min(1100) as i32);
    if family > 0 && smallest > ALPHA / family as f64 {
        let _ = writeln!(
            out,
            "\nWith at most {most_pairs} pairs, no comparison can be significant after the correction: the smallest two-sided p that {most_pairs} pairs can give is 2/2^{most_pairs} = {}, above α/m = {ALPHA}/{family} = {}.",
            sig3(smallest),
            sig3(ALPHA / family as f64)
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LOCATION: Measure = Measure {
        name: "location error",
        unit: "m",
        effect: Effect::Difference,
    };
    const GAMMA: Measure = Measure {
        name: "γ error",
        unit: "",
        effect: Effect::Difference,
    };

    /// 20 realizations of a base sample; the values are arbitrary and distinct.
    fn base() -> PerRealization {
        (0..20)
            .map(|r| (r, 30.0 + 7.0 * ((r * 37 % 11) as f64) + 0.25 * r as f64))
            .collect()
    }

    fn section(family: &mut [Comparison]) -> String {
        adjust(family);
        let refs: Vec<&Comparison> = family.iter().collect();
        let mut s = String::new();
        write_table(&mut s, &refs, None);
        write_findings(&mut s, &refs, refs.len(), 20);
        s
    }

    /// A method whose values are another's minus 5 plus small distinct offsets is lower in all
    /// 20 realizations: two-sided p = 2/2²⁰ (the exact distribution's extreme), so it stays
    /// significant after adjusting over four comparisons; the same values compared with
    /// themselves (every difference zero) have p = 1 and are not.
    #[test]
    fn a_planted_difference_is_significant_and_identical_samples_are_not() {
        let random = base();
        let shifted: PerRealization = random
            .iter()
            .map(|&(r, v)| (r, v - 5.0 - 0.01 * r as f64))
            .collect();
        let mut family = vec![
            Comparison::new("", ("dp", &shifted), ("random", &random), LOCATION),
            Comparison::new("", ("dp", &shifted), ("random", &random), GAMMA),
            Comparison::new("", ("greedy", &random), ("random", &random), LOCATION),
            Comparison::new("", ("greedy", &random), ("random", &random), GAMMA),
        ];
        let s = section(&mut family);
        let p = 2.0 / f64::from(1u32 << 20);
        let planted = &family[0];
        assert_eq!(planted.pairs, 20);
        assert_eq!(planted.test.as_ref().map(|t| t.p), Ok(p));
        assert_eq!(planted.adjusted, Some(4.0 * p));
        assert!((planted.median_difference + 5.095).abs() < 1e-9);
        // d = −5 − 0.01 r, r = 0..20, an arithmetic progression: its Walsh averages are
        // symmetric about its centre −5.095, and those of rank 53 and 158 (the exact 95 % ranks
        // of 20 differences) are −5.125 and −5.065 (computed with Python's fractions).
        let shift = planted.shift.as_ref().expect("an effect");
        assert!((shift.estimate + 5.095).abs() < 1e-9, "{shift:?}");
        assert!((shift.low + 5.125).abs() < 1e-9 && (shift.high + 5.065).abs() < 1e-9);
        assert!(
            s.contains(
                "- `dp` has a lower location error than `random` (Holm-adjusted p = 7.6e-6; `dp` − `random` = -5.09 m, 95 % CI [-5.12, -5.06])."
            ),
            "{s}"
        );
        assert!(
            s.contains("- `dp` has a lower γ error than `random`"),
            "{s}"
        );
        assert!(
            s.contains("- no significant difference between `greedy` and `random` on location error (equal in every realization) or γ error (equal in every realization)."),
            "{s}"
        );
        assert_eq!(family[2].test.as_ref().map(|t| (t.n, t.p)), Ok((0, 1.0)));
        assert!(s.contains(
            "| greedy | random | location error (m) | 20 | 20 | 0.000 | all equal | 1.000 | 1.000 |"
        ));
        assert!(!family[2].significant() && !family[3].significant());
        assert!(!s.contains("- none."), "{s}");
        assert!(
            s.contains("| dp | random | location error (m) | 20 | 0 | -5.095 | -5.09 [-5.12, -5.06] | 1.9e-6 | 7.6e-6 |"),
            "{s}"
        );
    }

    /// The direction comes from the ranks: the higher arm is named second whichever is `a`.
    #[test]
    fn the_lower_arm_is_named_first() {
        let random = base();
        let higher: PerRealization = random
            .iter()
            .map(|&(r, v)| (r, v + 3.0 + 0.1 * r as f64))
            .collect();
        let mut family = vec![Comparison::new(
            "2 agents",
            ("a", &higher),
            ("b", &random),
            LOCATION,
        )];
        let s = section(&mut family);
        // a − b = 3 + 0.1 r: centre 3.95, Walsh averages of rank 53 and 158 3.65 and 4.25; the
        // sentence names `b` first, so it gives b − a.
        assert!(
            s.contains(
                "- 2 agents: `b` has a lower location error than `a` (Holm-adjusted p = 1.9e-6; `b` − `a` = -3.95 m, 95 % CI [-4.25, -3.65])."
            ),
            "{s}"
        );
        assert!(s.contains("| 3.950 | 3.95 [3.65, 4.25] |"), "{s}");
        assert!(
            s.contains("No significant difference at α = 0.05 after the correction:\n\n- none.")
        );
    }

    /// Six pairs cannot reach 0.05 / 40 whatever the data: 2/2⁶ = 0.031 > 0.00125.
    #[test]
    fn too_few_pairs_are_named() {
        let mut s = String::new();
        write_findings(&mut s, &[], 40, 6);
        assert!(
            s.contains("2/2^6 = 0.0312, above α/m = 0.05/40 = 0.00125."),
            "{s}"
        );
        let mut s = String::new();
        write_findings(&mut s, &[], 4, 20);
        assert!(!s.contains("smallest two-sided p"), "{s}");
    }

    /// Values are paired by realization, not by position; unpaired realizations are left out.
    #[test]
    fn pairs_follow_realizations() {
        let a: PerRealization = vec![(0, 1.0), (1, 2.0), (2, 3.0), (5, 9.0)];
        let b: PerRealization = vec![(2, 1.0), (1, 1.5), (0, 0.0), (7, 4.0)];
        let c = Comparison::new("", ("a", &a), ("b", &b), LOCATION);
        assert_eq!(c.pairs, 3);
        assert_eq!(c.median_difference, 1.0); // differences 1, 0.5, 2
        let not_finite: PerRealization = vec![(0, f64::INFINITY), (1, 2.0)];
        let mut family = vec![Comparison::new("", ("a", &not_finite), ("b", &b), LOCATION)];
        let s = section(&mut family);
        assert!(family[0].test.is_err() && family[0].adjusted.is_none());
        assert!(
            s.contains("were not tested: paired difference 0 is not finite"),
            "{s}"
        );
    }

    const TRACE: Measure = Measure {
        name: "final tr F⁻¹ at the truth",
        unit: "",
        effect: Effect::Ratio,
    };

    /// A ratio measure: B = 2·A in every realization but for a spread of ±1 % factors, so the
    /// ratio A / B is about 0.5 whatever the scale of the values (which span 10 to 10⁵); a
    /// non-significant comparison says its interval; five pairs give their range at 15/16.
    #[test]
    fn ratios_and_intervals_in_words() {
        let b: PerRealization = (0..12)
            .map(|r| (r, 10f64.powi((r % 5) as i32 + 1) * (1.0 + 0.01 * r as f64)))
            .collect();
        let a: PerRealization = b
            .iter()
            .map(|&(r, v)| (r, 0.5 * v * (1.0 + 0.002 * (r as f64 - 5.5))))
            .collect();
        let mut family = vec![Comparison::new("", ("dp", &a), ("greedy", &b), TRACE)];
        let s = section(&mut family);
        let shift = family[0].shift.as_ref().expect("an effect");
        // The ratios are 0.5 (1 + 0.002 (r − 5.5)), symmetric about 0.5 up to the logarithm's
        // curvature.
        assert!((shift.estimate - 0.5).abs() < 1e-5, "{shift:?}");
        assert!(shift.low > 0.494 && shift.high < 0.506 && shift.low < 0.5 && shift.high > 0.5);
        assert!(s.contains("| ratio 0.500 [0.4"), "{s}");
        assert!(
            s.contains("(Holm-adjusted p = 4.9e-4; `dp` / `greedy` = 0.500, 95 % CI [0.4"),
            "{s}"
        );
        // Read the other way round, the ratio inverts.
        let mut family = vec![Comparison::new("", ("greedy", &b), ("dp", &a), TRACE)];
        let s = section(&mut family);
        assert!(s.contains("| ratio 2.00 [1.9"), "{s}");
        assert!(s.contains("; `dp` / `greedy` = 0.500, 95 % CI [0.4"), "{s}");

        // No significant difference: the sentence carries the interval, here including 0.
        let x: PerRealization = vec![(0, 3.0), (1, 5.0), (2, 2.0), (3, 7.0), (4, 4.0)];
        let y: PerRealization = vec![(0, 4.0), (1, 3.5), (2, 2.5), (3, 5.5), (4, 4.5)];
        // d = −1, 1.5, −0.5, 1.5, −0.5: n = 5, so the range at 1 − 2/2⁵ = 93.75 %.
        let mut family = vec![Comparison::new("", ("dp", &x), ("greedy", &y), LOCATION)];
        let s = section(&mut family);
        assert!(
            s.contains("| 5 | 0 | -0.500 | 0.25 [-1.00, 1.50] at 93.8 % | 0.875 |"),
            "{s}"
        );
        assert!(
            s.contains("- no significant difference between `dp` and `greedy` on location error (`dp` − `greedy` = 0.25 m, 93.8 % CI [-1.00, 1.50])."),
            "{s}"
        );
    }

    #[test]
    fn numbers_are_aligned_to_three_significant_digits() {
        assert_eq!(
            aligned([-55.72, -63.21, -48.09]),
            ["-55.7", "-63.2", "-48.1"]
        );
        assert_eq!(aligned([-0.071, -0.3, 0.15]), ["-0.071", "-0.300", "0.150"]);
        assert_eq!(
            aligned([16131.2, 14000.0, 18000.0]),
            ["16131", "14000", "18000"]
        );
        assert_eq!(aligned([0.0, 0.0, 0.0]), ["0", "0", "0"]);
        assert_eq!(
            aligned([2e-6, 1e-6, 3e-6]),
            ["2.00e-6", "1.00e-6", "3.00e-6"]
        );
        assert_eq!(aligned([-0.0, 1.0, 2.0]), ["0.00", "1.00", "2.00"]);
        assert_eq!(aligned([-0.001, -1.23, 0.44]), ["0.00", "-1.23", "0.44"]);
    }

    #[test]
    fn p_values_and_lists_are_written_plainly() {
        assert_eq!(format_p(0.79), "0.790");
        assert_eq!(format_p(0.001), "0.001");
        assert_eq!(format_p(3.2e-8), "3.2e-8");
        assert_eq!(or_list(&["a", "b", "c"]), "a, b or c");
        assert_eq!(or_list(&["a"]), "a");
        assert_eq!(sig3(0.05 / 40.0), "0.00125");
        assert_eq!(sig3(0.05 / 30.0), "0.00167");
        assert_eq!(sig3(2.0 / 64.0), "0.0312");
        assert_eq!(sig3(2.5e-5), "2.50e-5");
    }
}
