//! `fimrh bench ipc`: one-way latency between two processes, and the echo peer it starts.

use crate::{exe, us, BenchError};
use fimrh_core::stats::{median, quantile};
use fimrh_ipc::{
    open_node, wait_until, Estimate, Measurement, Receiver, Sender, WaitMode, ZeroCopySend,
    MAX_SENSORS,
};
use std::fmt::Write as _;
use std::process::Command;
use std::time::{Duration, Instant};

/// The payloads the benchmark sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Payload {
    /// One agent's measurement of every sensor.
    Measurement,
    /// An estimate with its information.
    Estimate,
}

impl Payload {
    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Payload::Measurement => "measurement",
            Payload::Estimate => "estimate",
        }
    }
}

impl std::str::FromStr for Payload {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "measurement" => Ok(Payload::Measurement),
            "estimate" => Ok(Payload::Estimate),
            other => Err(format!(
                "must be `measurement` or `estimate`, got `{other}`"
            )),
        }
    }
}

fn names(run_id: &str) -> (String, String) {
    (
        format!("fimrh/{run_id}/bench/ping"),
        format!("fimrh/{run_id}/bench/pong"),
    )
}

fn measurement() -> Measurement {
    Measurement {
        sensors: 5,
        position: [1.0, 2.0, 3.0],
        rss: [-40.0; MAX_SENSORS],
        noise_var: [3.0; MAX_SENSORS],
        ..Measurement::default()
    }
}

fn estimate() -> Estimate {
    Estimate {
        sensors: 5,
        agents: 1,
        params: [[1.0; 5]; MAX_SENSORS],
        noise_var: [3.0; MAX_SENSORS],
        information: [[0.5; 25]; MAX_SENSORS],
        trace: 1.0,
        ..Estimate::default()
    }
}

fn echo_loop<T: std::fmt::Debug + ZeroCopySend + Copy + 'static>(
    run_id: &str,
    payload: Payload,
    wait: WaitMode,
    count: usize,
) -> Result<(), BenchError> {
    let node = open_node(&format!("fimrh-bench-echo-{}", payload.name()))?;
    let (ping, pong) = names(run_id);
    let rx = Receiver::<T>::open(&node, &ping)?;
    let tx = Sender::<T>::open(&node, &pong)?;
    for _ in 0..count {
        let m = rx.recv(&node, wait, Duration::from_secs(30))?;
        tx.send(&m)?;
    }
    Ok(())
}

/// `fimrh service echo`: echo `count` messages of run `run_id` back.
pub fn echo(
    run_id: &str,
    payload: Payload,
    wait: WaitMode,
    count: usize,
) -> Result<(), BenchError> {
    match payload {
        Payload::Measurement => echo_loop::<Measurement>(run_id, payload, wait, count),
        Payload::Estimate => echo_loop::<Estimate>(run_id, payload, wait, count),
    }
}

fn ping_pong<T: std::fmt::Debug + ZeroCopySend + Copy + 'static>(
    payload: Payload,
    value: T,
    wait: WaitMode,
    samples: usize,
) -> Result<Vec<f64>, BenchError> {
    let run_id = format!("bench-{}-{}", std::process::id(), payload.name());
    let node = open_node(&format!("fimrh-bench-{}", payload.name()))?;
    let (ping, pong) = names(&run_id);
    let tx = Sender::<T>::open(&node, &ping)?;
    let rx = Receiver::<T>::open(&node, &pong)?;
    let warmup = samples / 10 + 10;
    let args = [
        "service".to_string(),
        "echo".into(),
        "--run-id".into(),
        run_id.clone(),
        "--payload".into(),
        payload.name().into(),
        "--wait".into(),
        wait.name().into(),
        "--count".into(),
        (samples + warmup).to_string(),
    ];
    let failed = |why: String| BenchError::Run {
        args: args.join(" "),
        why,
    };
    let mut child = Command::new(exe()?)
        .args(&args)
        .spawn()
        .map_err(|e| failed(e.to_string()))?;
    wait_until(&node, "the echo peer", Duration::from_secs(30), || {
        tx.subscribers() >= 1 && rx.publishers() >= 1
    })?;
    let mut one_way = Vec::with_capacity(samples);
    for i in 0..samples + warmup {
        let t0 = Instant::now();
        tx.send(&value)?;
        rx.recv(&node, wait, Duration::from_secs(30))?;
        if i >= warmup {
            one_way.push(t0.elapsed().as_secs_f64() / 2.0);
        }
    }
    let status = child.wait().map_err(|e| failed(e.to_string()))?;
    if !status.success() {
        return Err(failed(format!("the echo peer failed: {status}")));
    }
    Ok(one_way)
}

/// The latency table, `samples` round trips per case.
pub fn run(samples: usize) -> Result<String, BenchError> {
    if samples == 0 {
        return Err(BenchError::Usage("--samples must be at least 1".into()));
    }
    let mut s = String::from(
        "| payload | bytes | wait | median one-way (µs) | p90 (µs) | p99 (µs) |\n|---|---|---|---|---|---|\n",
    );
    for wait in [WaitMode::Spin, WaitMode::Event] {
        let m = ping_pong(Payload::Measurement, measurement(), wait, samples)?;
        let e = ping_pong(Payload::Estimate, estimate(), wait, samples)?;
        for (name, bytes, v) in [
            ("Measurement", std::mem::size_of::<Measurement>(), m),
            ("Estimate", std::mem::size_of::<Estimate>(), e),
        ] {
            let _ = writeln!(
                s,
                "| {name} | {bytes} | {wait:?} | {} | {} | {} |",
                us(median(&v)),
                us(quantile(&v, 0.9)),
                us(quantile(&v, 0.99))
            );
        }
    }
    Ok(s)
}
