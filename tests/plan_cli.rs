//! `fimrh plan`: answers for valid problems, exit code 2 with a named reason for invalid ones.

use crate::common::{fimrh, read, root, stderr};

fn answer(args: &[&str]) -> serde_json::Value {
    let o = fimrh(args);
    assert_eq!(o.status.code(), Some(0), "{args:?}: {}", stderr(&o));
    serde_json::from_slice(&o.stdout).expect("JSON answer")
}

#[test]
fn plans_have_the_horizon_many_moves_of_the_move_set() {
    for t in [3, 4] {
        let file = format!("tests/fixtures/problem-dp-t{t}.json");
        let a = answer(&["plan", "--problem", &file, "--threads", "1"]);
        let moves = a["moves"].as_array().expect("moves");
        assert_eq!(moves.len(), t);
        for m in moves {
            let v: Vec<f64> = m
                .as_array()
                .expect("move")
                .iter()
                .map(|x| x.as_f64().expect("number"))
                .collect();
            let horizontal = (v[0] * v[0] + v[1] * v[1]).sqrt();
            assert!((horizontal - 10.0).abs() < 1e-9, "{v:?}");
            assert!(
                [-3.0, 0.0, 3.0].iter().any(|z| (v[2] - z).abs() < 1e-12),
                "{v:?}"
            );
        }
        assert!(a["cost"].as_f64().expect("cost") > 0.0);
    }
}

#[test]
fn thread_count_does_not_change_the_answer() {
    let f = "tests/fixtures/problem-dp-t4.json";
    let one = answer(&["plan", "--problem", f, "--threads", "1"]);
    let two = answer(&["plan", "--problem", f, "--threads", "2"]);
    let three = answer(&["plan", "--problem", f, "--threads", "3"]);
    assert_eq!(one, two);
    assert_eq!(one, three);
}

#[test]
fn every_method_answers_and_greedy_moves_once() {
    let text = read(&root().join("tests/fixtures/problem-dp-t3.json"));
    let dir = crate::common::scratch("plan-methods");
    let mut costs = std::collections::HashMap::new();
    for m in ["random", "greedy", "prune", "dp", "dp_s"] {
        let p = dir.join(format!("{m}.json"));
        std::fs::write(
            &p,
            text.replace("\"method\": \"dp\"", &format!("\"method\": \"{m}\"")),
        )
        .expect("write");
        let a = answer(&["plan", "--problem", p.to_str().expect("utf-8")]);
        let n = a["moves"].as_array().expect("moves").len();
        assert_eq!(n, if m == "greedy" || m == "random" { 1 } else { 3 }, "{m}");
        costs.insert(m, a["cost"].as_f64().expect("cost"));
    }
    // The beam of 24 cannot beat the exact search.
    assert!(costs["prune"] >= costs["dp"]);
}

#[test]
fn invalid_problems_exit_with_code_2_and_say_why() {
    let dir = root().join("tests/fixtures/invalid-problems");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .expect("fixtures")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    files.sort();
    assert!(files.len() >= 12);
    for f in files {
        let expect = read(&f.with_extension("expect")).trim().to_string();
        let o = fimrh(&["plan", "--problem", f.to_str().expect("utf-8")]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{}: {err}", f.display());
        assert!(
            err.contains(&expect),
            "{}: stderr does not contain `{expect}`:\n{err}",
            f.display()
        );
        assert!(!err.contains("panicked"), "{}", f.display());
    }
}

/// A problem file may carry a flight envelope: every planned position stays inside it, and the
/// plan differs from the unconstrained one where that one leaves it.
#[test]
fn a_problem_with_an_envelope_plans_inside_it() {
    let text = read(&root().join("tests/fixtures/problem-dp-t3.json"));
    let mut file: serde_json::Value = serde_json::from_str(&text).expect("json");
    let start = file["position"].as_array().expect("position").clone();
    let z0 = start[2].as_f64().expect("z");
    let dir = crate::common::scratch("plan-envelope");
    let free = answer(&["plan", "--problem", "tests/fixtures/problem-dp-t3.json"]);
    // No descent at all, and no climb above one step.
    file["envelope"] = serde_json::json!({"floor": z0 - 1.0, "ceiling": z0 + 4.0});
    let p = dir.join("envelope.json");
    std::fs::write(&p, file.to_string()).expect("write");
    let got = answer(&["plan", "--problem", p.to_str().expect("utf-8")]);
    let mut z = z0;
    for m in got["moves"].as_array().expect("moves") {
        z += m[2].as_f64().expect("dz");
        assert!((z0 - 1.0..=z0 + 4.0).contains(&z), "z = {z} outside: {got}");
    }
    let free_z: Vec<f64> = free["moves"]
        .as_array()
        .expect("moves")
        .iter()
        .scan(z0, |z, m| {
            *z += m[2].as_f64().expect("dz");
            Some(*z)
        })
        .collect();
    if free_z.iter().any(|z| !(z0 - 1.0..=z0 + 4.0).contains(z)) {
        assert_ne!(got["moves"], free["moves"]);
        assert!(
            got["cost"].as_f64() >= free["cost"].as_f64(),
            "{got} vs {free}"
        );
    }
}
