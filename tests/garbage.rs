//! Random garbage never panics the parsers: configs (TOML) and problem files (JSON), whether
//! random text or valid files with one value replaced by something wrong. Whatever a parser
//! accepts is then used, and must not panic either.
//!
//! Numbers aimed at the edges of f64 (huge, tiny, subnormal, ranges whose width overflows) are
//! either refused or give finite results: an accepted config is simulated and an accepted
//! problem planned, and every number that comes out must be finite.

use fimrh_core::closed_loop;
use fimrh_core::config::{Config, PAPER_TOML};
use fimrh_core::plan;
use fimrh_core::problem_file;
use proptest::prelude::*;
use rand::SeedableRng;

const PROBLEM: &str = include_str!("fixtures/problem-dp-t3.json");

/// Values that are wrong in some place of a config or problem file.
fn bad_value() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("0".to_string()),
        Just("-1".to_string()),
        Just("1e308".to_string()),
        Just("-1e308".to_string()),
        Just("1e-320".to_string()),
        Just("nan".to_string()),
        Just("inf".to_string()),
        Just("\"\"".to_string()),
        Just("\"dp\"".to_string()),
        Just("[]".to_string()),
        Just("[1.0, 2.0]".to_string()),
        Just("[[1.0]]".to_string()),
        Just("true".to_string()),
        Just("{}".to_string()),
        Just("18446744073709551616".to_string()),
        Just("9223372036854775807".to_string()),
        any::<i64>().prop_map(|v| v.to_string()),
        any::<f64>().prop_map(|v| format!("{v:?}")),
        "[a-z_]{0,8}",
    ]
}

/// Numbers at the edges of f64 and of the config's limits.
fn edge_number() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::MAX),
        Just(-f64::MAX),
        Just(1e308),
        Just(-1e308),
        Just(1.7e308),
        Just(1e300),
        Just(1e154),
        Just(1e7),
        Just(1e-300),
        Just(5e-324),
        Just(f64::MIN_POSITIVE),
        Just(f64::MIN_POSITIVE / 2.0),
        Just(1e-7),
        Just(0.0),
        Just(-0.0),
        (-1e6f64..1e6).boxed(),
        any::<f64>().prop_filter("a number", |v| v.is_finite()),
    ]
}

/// A number as TOML and JSON write it (never `inf`/`nan`, which other tests cover).
fn number(v: f64) -> String {
    format!("{v:?}")
}

/// The paper's config, small (few steps, short horizon, one realization), with the numbers of
/// `edits` (key, value) written in.
fn small_config(edits: &[(String, String)]) -> String {
    let mut text = PAPER_TOML
        .replace("steps = 30", "steps = 3")
        .replace("realizations = 50", "realizations = 1")
        .replace("horizon = 5", "horizon = 2")
        .replace("starts = 8", "starts = 2");
    for (key, value) in edits {
        let line = text
            .lines()
            .find(|l| l.split('=').next().is_some_and(|k| k.trim() == key))
            .map(str::to_string);
        if let Some(line) = line {
            text = text.replace(&line, &format!("{key} = {value}"));
        }
    }
    text
}

/// Keys of the paper's config that hold one number or a range of two.
const NUMBER_KEYS: [&str; 7] = [
    "step_length",
    "climb",
    "discount",
    "beta",
    "x",
    "y",
    "gamma",
];
const RANGE_KEYS: [&str; 6] = ["x", "y", "z", "gamma", "k", "noise_var"];

/// Every number a simulated run gives out is finite.
fn all_finite(r: &closed_loop::SimResult) -> Result<(), String> {
    let mut bad = Vec::new();
    for p in &r.trajectory {
        if !p.position.iter().all(|v| v.is_finite()) {
            bad.push(format!("trajectory step {}", p.step));
        }
    }
    for (k, e) in r.estimates.iter().enumerate() {
        if !e
            .iter()
            .all(|p| p.to_vector().iter().all(|v| v.is_finite()))
        {
            bad.push(format!("estimate of step {k}"));
        }
    }
    if !r.costs.iter().all(|c| c.is_finite()) {
        bad.push("a cost".into());
    }
    for (name, v) in [
        ("tr F⁻¹ at the estimate", r.trace_crlb_at_estimate),
        ("tr F⁻¹ at the truth", r.trace_crlb_at_truth),
    ] {
        if !v.is_finite() {
            bad.push(format!("{name} = {v}"));
        }
    }
    if bad.is_empty() {
        Ok(())
    } else {
        Err(bad.join(", "))
    }
}

/// `text` with the value after its `nth` occurrence of `sep` (mod the count) replaced.
fn replace_value(text: &str, sep: char, nth: usize, value: &str) -> String {
    let seps: Vec<usize> = text.match_indices(sep).map(|(i, _)| i).collect();
    if seps.is_empty() {
        return text.to_string();
    }
    let at = seps[nth % seps.len()] + 1;
    let rest = &text[at..];
    let end = rest
        .find(|c: char| c == '\n' || c == ',' || (sep == ':' && c == '}'))
        .unwrap_or(rest.len());
    format!("{} {value}{}", &text[..at], &rest[end..])
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn config_parser_never_panics_on_random_text(text in "\\PC{0,400}") {
        let _ = Config::from_toml(&text);
    }

    #[test]
    fn config_parser_never_panics_on_random_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let _ = Config::from_toml(&String::from_utf8_lossy(&bytes));
    }

    #[test]
    fn config_with_one_bad_value_is_refused_or_valid(nth in 0usize..200, value in bad_value()) {
        let text = replace_value(PAPER_TOML, '=', nth, &value);
        if let Ok(c) = Config::from_toml(&text) {
            // Accepted means it passed validation: its numbers are usable.
            prop_assert!(c.steps >= 1 && c.planner.horizon >= 1);
            prop_assert!(c.planner.discount > 0.0 && c.planner.discount <= 1.0);
            prop_assert!(c.world.sensors >= 1 && !c.agents.is_empty());
        }
    }

    #[test]
    fn problem_parser_never_panics_on_random_text(text in "\\PC{0,400}") {
        let _ = problem_file::parse(&text);
    }

    #[test]
    fn problem_with_one_bad_value_is_refused_or_planned(nth in 0usize..400, value in bad_value()) {
        let text = replace_value(PROBLEM, ':', nth, &value)
            // Keep the accepted ones cheap to plan.
            .replace("\"horizon\": 3", "\"horizon\": 2");
        if let Ok((problem, seed)) = problem_file::parse(&text) {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let p = plan::plan(&problem, &mut rng);
            if let Ok(p) = p {
                prop_assert_eq!(p.moves.len(), problem.settings.horizon);
                prop_assert!(!p.cost.is_nan());
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// A config with numbers at the edges of f64 is refused, or its run gives finite numbers
    /// only (no panic, no NaN, no ∞).
    #[test]
    fn config_with_edge_numbers_is_refused_or_runs_finitely(
        ranges in proptest::collection::vec((0usize..RANGE_KEYS.len(), edge_number(), edge_number()), 0..3),
        numbers in proptest::collection::vec((0usize..NUMBER_KEYS.len(), edge_number()), 0..3),
        start in proptest::option::of((edge_number(), edge_number())),
    ) {
        let mut edits: Vec<(String, String)> = ranges
            .iter()
            .map(|&(k, a, b)| (RANGE_KEYS[k].to_string(), format!("[{}, {}]", number(a), number(b))))
            .collect();
        edits.extend(numbers.iter().map(|&(k, v)| (NUMBER_KEYS[k].to_string(), number(v))));
        if let Some((x, z)) = start {
            edits.push(("start".into(), format!("[{}, -100.0, {}]", number(x), number(z))));
        }
        let text = small_config(&edits);
        if let Ok(c) = Config::from_toml(&text) {
            // dp_s too, where its penalty is in range (an experiment checks it so).
            let mut methods = vec![c.planner.method];
            if c.check_penalty().is_ok() {
                methods.push(fimrh_core::plan::Method::DpS);
            }
            for method in methods {
                let r = closed_loop::simulate(&c, method, 0);
                let r = r.map_err(|e| TestCaseError::fail(format!("{method}: {e}\n{text}")))?;
                all_finite(&r).map_err(|e| TestCaseError::fail(format!("{method}: {e}\n{text}")))?;
            }
        }
    }

    /// A problem file with a number at the edges of f64 is refused, or planned to a finite
    /// cost.
    #[test]
    fn problem_with_edge_numbers_is_refused_or_planned_finitely(nth in 0usize..400, v in edge_number()) {
        let text = replace_value(PROBLEM, ':', nth, &number(v))
            .replace("\"horizon\": 3", "\"horizon\": 2");
        if let Ok((problem, seed)) = problem_file::parse(&text) {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            if let Ok(p) = plan::plan(&problem, &mut rng) {
                prop_assert!(p.cost.is_finite(), "cost {} of\n{}", p.cost, text);
            }
        }
    }
}

/// The edge generators are not vacuous: some edge configs are accepted and run, some refused.
#[test]
fn edge_configs_are_sometimes_accepted_and_sometimes_refused() {
    let wide = small_config(&[("x".into(), "[-1e308, 1e308]".into())]);
    assert!(Config::from_toml(&wide).is_err());
    let tiny_gamma = small_config(&[("gamma".into(), "[1e-300, 1e-300]".into())]);
    let c = Config::from_toml(&tiny_gamma).expect("a one-value γ range, tiny but positive");
    let r = closed_loop::simulate(&c, c.planner.method, 0).expect("runs");
    all_finite(&r).expect("finite");
    assert!(Config::from_toml(&small_config(&[])).is_ok());
}

#[test]
fn the_mutation_helper_really_replaces_values() {
    let t = replace_value("a = 1\nb = 2\n", '=', 1, "x");
    assert_eq!(t, "a = 1\nb = x\n");
    let t = replace_value("{\"a\": 1, \"b\": [2, 3]}", ':', 0, "7");
    assert_eq!(t, "{\"a\": 7, \"b\": [2, 3]}");
}

/// The mutation tests are not vacuous: over every position, some mutated files are accepted
/// (and planned) and some refused.
#[test]
fn mutations_are_sometimes_accepted_and_sometimes_refused() {
    for value in ["0", "-1", "1e-320", "[]"] {
        let (mut ok, mut refused) = (0, 0);
        for nth in 0..300 {
            let text = replace_value(PROBLEM, ':', nth, value);
            match problem_file::parse(&text) {
                Ok(_) => ok += 1,
                Err(_) => refused += 1,
            }
        }
        assert!(ok > 0 || value == "[]", "{value}: none accepted");
        assert!(refused > 0, "{value}: none refused");
        let (mut ok, mut refused) = (0, 0);
        for nth in 0..60 {
            match Config::from_toml(&replace_value(PAPER_TOML, '=', nth, value)) {
                Ok(_) => ok += 1,
                Err(_) => refused += 1,
            }
        }
        assert!(ok > 0 || value != "0", "config {value}: none accepted");
        assert!(refused > 0, "config {value}: none refused");
    }
}
