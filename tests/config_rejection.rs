//! Every file in tests/fixtures/invalid/ is rejected with exit code 2, no panic, and a message
//! containing the text its first line names (`# expect: <text>`).

use crate::common::{fimrh, read, root, scratch, stderr};

#[test]
fn invalid_configs_are_rejected_naming_their_key() {
    let dir = root().join("tests/fixtures/invalid");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .expect("fixtures")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 25, "only {} fixtures", files.len());
    let out = scratch("invalid-configs");
    for f in &files {
        let text = read(f);
        let expect = text
            .lines()
            .next()
            .and_then(|l| l.strip_prefix("# expect: "))
            .unwrap_or_else(|| panic!("{} lacks its '# expect:' line", f.display()));
        let o = fimrh(&[
            "sim",
            f.to_str().expect("utf-8 path"),
            "--out",
            out.to_str().expect("utf-8"),
        ]);
        let err = stderr(&o);
        assert_eq!(
            o.status.code(),
            Some(2),
            "{}: exit {:?}, stderr {err}",
            f.display(),
            o.status.code()
        );
        assert!(
            err.contains(expect),
            "{}: stderr does not name `{expect}`:\n{err}",
            f.display()
        );
        assert!(
            !err.contains("panicked"),
            "{}: panicked:\n{err}",
            f.display()
        );
    }
}

#[test]
fn bundled_configs_are_valid() {
    for name in ["paper.toml", "quick.toml", "multi-agent.toml"] {
        let text = read(&root().join("config").join(name));
        fimrh_core::config::Config::from_toml(&text).unwrap_or_else(|e| panic!("{name}: {e}"));
    }
}

#[test]
fn bad_command_line_values_exit_with_code_2() {
    let out = scratch("bad-args");
    let o = out.to_str().expect("utf-8");
    for args in [
        vec!["sim", "--out", o, "--method", "astar"],
        vec!["sim", "--out", o, "--realization", "99"],
        vec!["sim", "config/missing.toml", "--out", o],
        vec!["sim", "--out", o, "--seed", "minus-one"],
        vec!["experiment", "--out", o, "--realizations", "0"],
        vec![
            "plan",
            "--problem",
            "tests/fixtures/problem-dp-t3.json",
            "--threads",
            "0",
        ],
        vec!["frobnicate"],
    ] {
        let r = fimrh(&args);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {}", stderr(&r));
        assert!(!stderr(&r).contains("panicked"), "{args:?}");
    }
}
