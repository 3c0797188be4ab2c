//! The open protocol: `fimrh protocol layout` is the Python client's description; an observer
//! that never reads can neither stall nor change a run; an external role nobody takes ends the
//! run with a clear message.

use crate::common::{fimrh, quick, quick_config, read, root, runtime_lock, scratch, stderr};
use fimrh_ipc::{Estimate, Measurement, Move, Receiver, ServiceNames};
use iceoryx2::prelude::*;
use std::time::{Duration, Instant};

/// The Python client's protocol.json is what this binary prints (regenerate it with
/// `fimrh protocol layout > clients/python/fimrh/client/protocol.json`).
#[test]
fn the_python_clients_description_is_the_layout_this_binary_prints() {
    let o = fimrh(&["protocol", "layout"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let printed = String::from_utf8(o.stdout).expect("utf-8");
    let packaged = read(&root().join("clients/python/fimrh/client/protocol.json"));
    assert_eq!(
        printed, packaged,
        "clients/python/fimrh/client/protocol.json is stale: regenerate it with \
         `fimrh protocol layout > clients/python/fimrh/client/protocol.json`"
    );
    let v: serde_json::Value = serde_json::from_str(&printed).expect("json");
    assert_eq!(v["version"], fimrh_ipc::PROTOCOL_VERSION);
    let m = &v["messages"][0];
    assert_eq!(m["type_name"], "fimrh::Measurement");
    assert_eq!(
        m["size"].as_u64(),
        Some(std::mem::size_of::<Measurement>() as u64)
    );
}

/// Observers (subscribers on nodes whose names do not start with `fimrh-`) that never read,
/// attached to the measurements, estimates and moves of a 2,000-step run: the run still
/// finishes, exit 0, and writes what `fimrh sim` writes, byte for byte.
///
/// The measurements observer is attached before the run starts, so its buffer (1,024 messages,
/// one per step here) is full from step 1,023 on, a thousand steps before the end: it holds
/// exactly the first 1,024 measurements, the ones the run logged, and every send after that
/// went on without it. The estimates and moves observers open the services as iceoryx2's CLI
/// and Python do, with the defaults, once the run has created them; what they hold is a run of
/// consecutive steps.
#[test]
fn an_observer_that_never_reads_neither_stalls_nor_changes_a_run() {
    const STEPS: usize = 2000;
    const BUFFER: usize = 1024;
    let _lock = runtime_lock();
    let dir = scratch("observer");
    let cfg = quick_config(&dir, |c| {
        c.steps = STEPS;
        c.planner.horizon = 1;
        c.planner.method = fimrh_core::plan::Method::Greedy;
        c.estimator.starts = 1;
    });
    assert_eq!(quick().agents.len(), 1, "one measurement per step");
    let cfg = cfg.to_str().expect("utf-8");
    let sim = dir.join("sim");
    let o = fimrh(&["sim", cfg, "--out", sim.to_str().expect("utf-8")]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let out = dir.join("run");
    let run_id = format!("test-observer-{}", std::process::id());
    let names = ServiceNames::new(&run_id);
    let node = NodeBuilder::new()
        .name(&NodeName::new("observer-test").expect("name"))
        .create::<ipc::Service>()
        .expect("node");
    // Created here, before the run, with the run's own settings.
    let early = Receiver::<Measurement>::open(&node, &names.measurements()).expect("measurements");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_fimrh"))
        .args(["run", cfg, "--run-id", &run_id, "--workers", "0"])
        .args(["--timeout-s", "30", "--out"])
        .arg(&out)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("fimrh run starts");
    let start = Instant::now();
    let name = |s: &str| ServiceName::new(s).expect("service name");
    let exists = |s: &str| {
        ipc::Service::does_exist(
            &name(s),
            Config::global_config(),
            MessagingPattern::PublishSubscribe,
        )
        .unwrap_or(false)
    };
    while !(exists(&names.estimates()) && exists(&names.moves())) {
        assert!(start.elapsed() < Duration::from_secs(60), "no services");
        assert!(child.try_wait().expect("wait").is_none(), "the run ended");
        std::thread::sleep(Duration::from_millis(5));
    }
    // iceoryx2's defaults, as its CLI and Python use them: no setter, so nothing is required.
    let e = node
        .service_builder(&name(&names.estimates()))
        .publish_subscribe::<Estimate>()
        .open()
        .expect("estimates");
    let mv = node
        .service_builder(&name(&names.moves()))
        .publish_subscribe::<Move>()
        .open()
        .expect("moves");
    let estimates = e.subscriber_builder().create().expect("subscriber");
    let moves = mv.subscriber_builder().create().expect("subscriber");
    // An iceoryx2 subscriber connects to the publishers there when it is created and when it
    // looks for samples; what a publisher that came later and has gone since sent to a
    // subscriber that never looked cannot be read after the run. So each observer looks once
    // (taking nothing) while its publisher is there.
    while !(early.publishers() > 0
        && e.dynamic_config().number_of_publishers() > 0
        && mv.dynamic_config().number_of_publishers() > 0)
    {
        assert!(start.elapsed() < Duration::from_secs(60), "no publishers");
        assert!(child.try_wait().expect("wait").is_none(), "the run ended");
        std::thread::sleep(Duration::from_millis(5));
    }
    early.pending().expect("look");
    estimates.has_samples().expect("look");
    moves.has_samples().expect("look");
    let status = child.wait_with_output().expect("the run ends");
    assert_eq!(status.status.code(), Some(0), "{}", stderr(&status));
    for f in ["trajectory.csv", "estimates.csv"] {
        assert_eq!(read(&sim.join(f)), read(&out.join(f)), "{f}");
    }
    // The early observer holds the first BUFFER measurements, as the run logged them.
    let log = read(&out.join("measurements.csv"));
    let logged: Vec<Vec<f64>> = log
        .lines()
        .skip(2)
        .map(|l| l.split(',').map(|v| v.parse().expect("number")).collect())
        .collect();
    assert_eq!(logged.len(), STEPS);
    let mut held = Vec::new();
    while let Some(m) = early.try_recv().expect("receive") {
        held.push(m);
    }
    assert_eq!(held.len(), BUFFER, "the observer's buffer is full");
    for (i, (m, row)) in held.iter().zip(&logged).enumerate() {
        let n = m.sensors as usize;
        assert_eq!((m.step, m.agent), (i as u64, 0), "measurement {i}");
        let mut fields = vec![m.step as f64, f64::from(m.agent)];
        fields.extend(m.position);
        fields.extend(&m.rss[..n]);
        fields.extend(&m.noise_var[..n]);
        assert_eq!(&fields, row, "measurement {i}");
    }
    // The late observers hold consecutive steps, however many they had room for.
    let mut steps = Vec::new();
    while let Some(s) = estimates.receive().expect("receive") {
        steps.push(s.payload().step);
    }
    assert!(steps.len() <= BUFFER, "{}", steps.len());
    assert!(steps.windows(2).all(|w| w[1] == w[0] + 1), "{steps:?}");
    let mut steps = Vec::new();
    while let Some(s) = moves.receive().expect("receive") {
        steps.push(s.payload().step);
    }
    assert!(steps.len() <= BUFFER, "{}", steps.len());
    assert!(steps.windows(2).all(|w| w[1] == w[0] + 1), "{steps:?}");
    // The services carry the protocol version and limits, readable without opening a port.
    let version = e
        .attributes()
        .key_value(&"fimrh.protocol".try_into().expect("key"), 0)
        .map(|v| v.to_string());
    assert_eq!(version, Some(fimrh_ipc::PROTOCOL_VERSION.to_string()));
}

/// `--world external` with nobody taking the role: the run ends after the timeout, exit 1,
/// naming the role and the node name it waited for.
#[test]
fn an_external_role_nobody_takes_ends_the_run_with_a_clear_message() {
    let _lock = runtime_lock();
    let dir = scratch("external-missing");
    for (flag, role, node) in [
        ("--world", "world", "fimrh-world"),
        ("--planner", "coordinator", "fimrh-coordinator"),
    ] {
        let o = fimrh(&[
            "run",
            "config/quick.toml",
            "--out",
            dir.to_str().expect("utf-8"),
            flag,
            "external",
            "--timeout-s",
            "2",
            "--workers",
            "0",
        ]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(
            err.contains(&format!(
                "waiting up to 2 s for a program to take the {role} role"
            )),
            "{err}"
        );
        assert!(
            err.contains(&format!("no program took the {role} role within 2 s")),
            "{err}"
        );
        assert!(err.contains(node), "{err}");
    }
    let o = fimrh(&["run", "--out", "x", "--world", "elsewhere"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}
