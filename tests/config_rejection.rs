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

/// One set of limits for every way in: a config, a flight file for `fimrh estimate` and its
/// `--noise-var` refuse a subnormal σ² with the same words (exit 2), and a config's sensor
/// coordinate and a flight's position beyond theirs.
#[test]
fn a_config_and_a_flight_file_are_held_to_the_same_limits() {
    let dir = scratch("same-limits");
    let mut c = crate::common::quick();
    c.world.noise_var = [1e-310, 1e-310];
    let cfg = dir.join("subnormal.toml");
    std::fs::write(&cfg, toml::to_string(&c).expect("encode")).expect("write");
    let mut c = crate::common::quick();
    c.world.x = [-1e300, 0.0];
    let far = dir.join("far.toml");
    std::fs::write(&far, toml::to_string(&c).expect("encode")).expect("write");
    let head = "time,agent,x,y,z,sensor,rss,noise_var\n";
    let rows = |x: &str, nv: &str| -> String {
        (0..5)
            .map(|j| format!("0,0,{x},2,30,{j},-40,{nv}\n"))
            .collect()
    };
    let subnormal_flight = dir.join("subnormal.csv");
    std::fs::write(&subnormal_flight, format!("{head}{}", rows("1", "1e-310"))).expect("write");
    let far_flight = dir.join("far.csv");
    std::fs::write(&far_flight, format!("{head}{}", rows("1e300", "2"))).expect("write");
    let plain = dir.join("plain.csv");
    let no_noise: String = (0..5).map(|j| format!("0,0,1,2,30,{j},-40\n")).collect();
    std::fs::write(&plain, format!("time,agent,x,y,z,sensor,rss\n{no_noise}")).expect("write");
    let out = dir.join("out");
    let o = out.to_str().expect("utf-8");
    let path = |p: &std::path::Path| p.to_str().expect("utf-8").to_string();
    let sigma = "σ² (dB²) must be in [1e-6, 1e6], got 1e-310";
    for (args, what) in [
        (
            vec!["sim".into(), path(&cfg), "--out".into(), o.into()],
            sigma,
        ),
        (
            vec![
                "estimate".into(),
                "config/quick.toml".into(),
                "--measurements".into(),
                path(&subnormal_flight),
                "--out".into(),
                o.into(),
            ],
            sigma,
        ),
        (
            vec![
                "estimate".into(),
                "config/quick.toml".into(),
                "--measurements".into(),
                path(&plain),
                "--noise-var".into(),
                "1e-310".into(),
                "--out".into(),
                o.into(),
            ],
            sigma,
        ),
        (
            vec!["sim".into(), path(&far), "--out".into(), o.into()],
            "world.x: a coordinate (m) must be in [-1e6, 1e6], got -1e300",
        ),
        (
            vec![
                "estimate".into(),
                "config/quick.toml".into(),
                "--measurements".into(),
                path(&far_flight),
                "--out".into(),
                o.into(),
            ],
            "x: a measurement position's coordinate (m) must be in [-1.0001e10, 1.0001e10], \
             got 1e300",
        ),
    ] {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let r = fimrh(&args);
        let err = stderr(&r);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(what), "{args:?}: {err}");
    }
}
