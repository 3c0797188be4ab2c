//! Random garbage never panics the parsers: configs (TOML) and problem files (JSON), whether
//! random text or valid files with one value replaced by something wrong. Whatever a parser
//! accepts is then used, and must not panic either.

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
