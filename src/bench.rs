//! `fimrh bench ipc` and `fimrh bench runtime`: the runtime's measured costs.
//!
//! - `ipc`: one-way latency of a Measurement and of an Estimate between two processes (this one
//!   and an echo peer it starts), with spin and with event waiting: half the round trip.
//! - `runtime`: the closed-loop step of `fimrh run` against `fimrh sim` for `prune` and `dp`
//!   (T = 4), with spin and event waiting, where the multi-process overhead of a step is the
//!   world's step time minus the estimator's and the planner's compute, next to the median
//!   latency of each hop (from the send to the receiver having the message, on the host's
//!   monotonic clock); and the planner step of `dp` at T = 5 with 1 and 2 worker processes.

use crate::cli::{user, CliError};
use crate::output::{median, quantile};
use anyhow::{anyhow, Context, Result};
use clap::{Args, Subcommand};
use fimrh_core::config::Config;
use fimrh_core::plan::Method;
use fimrh_ipc::{open_node, Estimate, Measurement, Receiver, Sender, WaitMode, MAX_SENSORS};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// `fimrh bench` commands.
#[derive(Debug, Subcommand)]
pub enum Bench {
    /// One-way latency of a Measurement and an Estimate between two processes.
    Ipc {
        /// Round trips per case.
        #[arg(long, default_value_t = 20_000)]
        samples: usize,
    },
    /// Closed-loop step of `run` against `sim`, and the pool's speedup.
    Runtime {
        /// Scratch directory for the runs.
        #[arg(long)]
        out: PathBuf,
        /// Steps per closed-loop run.
        #[arg(long, default_value_t = 100)]
        steps: usize,
    },
}

/// The echo peer of `bench ipc` (started by it).
#[derive(Debug, Args)]
pub struct EchoArgs {
    /// Run id of the benchmark.
    #[arg(long)]
    run_id: String,
    /// `measurement` or `estimate`.
    #[arg(long)]
    payload: String,
    /// `spin` or `event`.
    #[arg(long)]
    wait: WaitMode,
    /// Messages to echo before exiting.
    #[arg(long)]
    count: usize,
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

fn echo_loop<T: std::fmt::Debug + fimrh_ipc::ZeroCopySend + Copy + 'static>(
    a: &EchoArgs,
) -> Result<()> {
    let node = open_node(&format!("fimrh-bench-echo-{}", a.payload))?;
    let (ping, pong) = names(&a.run_id);
    let rx = Receiver::<T>::open(&node, &ping)?;
    let tx = Sender::<T>::open(&node, &pong)?;
    for _ in 0..a.count {
        let m = rx.recv(&node, a.wait, Duration::from_secs(30))?;
        tx.send(&m)?;
    }
    Ok(())
}

/// `fimrh service echo`: echo `count` messages back.
pub fn echo(a: EchoArgs) -> Result<(), CliError> {
    match a.payload.as_str() {
        "measurement" => echo_loop::<Measurement>(&a)?,
        "estimate" => echo_loop::<Estimate>(&a)?,
        other => {
            return Err(user(anyhow!(
                "--payload must be `measurement` or `estimate`, got `{other}`"
            )))
        }
    }
    Ok(())
}

fn ping_pong<T: std::fmt::Debug + fimrh_ipc::ZeroCopySend + Copy + 'static>(
    payload: &str,
    value: T,
    wait: WaitMode,
    samples: usize,
) -> Result<Vec<f64>> {
    let run_id = format!("bench-{}-{payload}", std::process::id());
    let node = open_node(&format!("fimrh-bench-{payload}"))?;
    let (ping, pong) = names(&run_id);
    let tx = Sender::<T>::open(&node, &ping)?;
    let rx = Receiver::<T>::open(&node, &pong)?;
    let warmup = samples / 10 + 10;
    let exe = std::env::current_exe().context("cannot find the fimrh binary")?;
    let mut child = Command::new(exe)
        .args([
            "service",
            "echo",
            "--run-id",
            &run_id,
            "--payload",
            payload,
            "--wait",
        ])
        .arg(if wait == WaitMode::Spin {
            "spin"
        } else {
            "event"
        })
        .args(["--count", &(samples + warmup).to_string()])
        .spawn()
        .context("cannot start the echo peer")?;
    fimrh_ipc::wait_until(&node, "the echo peer", Duration::from_secs(30), || {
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
    let status = child.wait().context("echo peer")?;
    if !status.success() {
        return Err(anyhow!("the echo peer failed: {status}"));
    }
    Ok(one_way)
}

fn us(v: f64) -> String {
    format!("{:.1}", v * 1e6)
}

/// Run a benchmark and print its table.
pub fn run(b: Bench) -> Result<(), CliError> {
    match b {
        Bench::Ipc { samples } => {
            if samples == 0 {
                return Err(user(anyhow!("--samples must be at least 1")));
            }
            let mut s = String::from("| payload | bytes | wait | median one-way (µs) | p90 (µs) | p99 (µs) |\n|---|---|---|---|---|---|\n");
            for wait in [WaitMode::Spin, WaitMode::Event] {
                let m = ping_pong("measurement", measurement(), wait, samples)?;
                let e = ping_pong("estimate", estimate(), wait, samples)?;
                for (name, bytes, v) in [
                    ("Measurement", std::mem::size_of::<Measurement>(), m),
                    ("Estimate", std::mem::size_of::<Estimate>(), e),
                ] {
                    let _ = writeln!(
                        s,
                        "| {name} | {bytes} | {wait:?} | {} | {} | {} |",
                        us(median(v.clone())),
                        us(quantile(v.clone(), 0.9)),
                        us(quantile(v, 0.99))
                    );
                }
            }
            print!("{s}");
        }
        Bench::Runtime { out, steps } => {
            if steps < 2 {
                return Err(user(anyhow!("--steps must be at least 2")));
            }
            print!("{}", runtime(&out, steps)?);
        }
    }
    Ok(())
}

/// Column `col` of a CSV file with a header line: None for an empty field (a value that was
/// not measured), an error for a missing or unreadable one.
fn fields(path: &Path, col: usize) -> Result<Vec<Option<f64>>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    text.lines()
        .skip(1)
        .map(|l| match l.split(',').nth(col) {
            Some("") => Ok(None),
            v => v
                .and_then(|v| v.parse().ok())
                .map(Some)
                .ok_or_else(|| anyhow!("bad row `{l}` in {}", path.display())),
        })
        .collect()
}

/// The non-empty values of column `col`.
fn measured(path: &Path, col: usize) -> Result<Vec<f64>> {
    Ok(fields(path, col)?.into_iter().flatten().collect())
}

/// Median one-way latency (µs) of the measurement, estimate and move hops of a run directory.
fn hops(dir: &Path) -> Result<String> {
    let m = measured(&dir.join("estimator.csv"), 3)?;
    let e = measured(&dir.join("planner.csv"), 7)?;
    let w = measured(&dir.join("world.csv"), 2)?;
    Ok(format!(
        "{} / {} / {}",
        us(median(m)),
        us(median(e)),
        us(median(w))
    ))
}

/// Column `col`, every row of which must hold a number.
fn column(path: &Path, col: usize) -> Result<Vec<f64>> {
    fields(path, col)?
        .into_iter()
        .collect::<Option<Vec<f64>>>()
        .ok_or_else(|| anyhow!("an empty field in column {col} of {}", path.display()))
}

fn fimrh(args: &[String]) -> Result<()> {
    let exe = std::env::current_exe().context("cannot find the fimrh binary")?;
    let o = Command::new(exe)
        .args(args)
        .output()
        .context("cannot run fimrh")?;
    if !o.status.success() {
        return Err(anyhow!(
            "fimrh {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&o.stderr)
        ));
    }
    Ok(())
}

fn config_file(dir: &Path, steps: usize, horizon: usize) -> Result<PathBuf> {
    let mut c = Config::paper();
    c.steps = steps;
    c.planner.horizon = horizon;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let p = dir.join(format!("bench-t{horizon}-s{steps}.toml"));
    std::fs::write(&p, toml::to_string(&c).context("encode config")?)
        .with_context(|| format!("cannot write {}", p.display()))?;
    Ok(p)
}

/// Per-step (compute, wall) of a run directory: compute = estimator + planner seconds,
/// wall = the world's step.
fn steps_of(dir: &Path) -> Result<(Vec<f64>, Vec<f64>)> {
    let world = column(&dir.join("world.csv"), 1)?;
    let est = column(&dir.join("estimator.csv"), 2)?;
    let plan = column(&dir.join("planner.csv"), 2)?;
    let compute: Vec<f64> = world
        .iter()
        .enumerate()
        .map(|(i, _)| est[i] + plan.get(i).copied().unwrap_or(0.0))
        .collect();
    Ok((compute, world))
}

fn runtime(out: &Path, steps: usize) -> Result<String> {
    let mut s = String::from("| method | wait | sim step (ms) | run step (ms) | overhead per step (µs, median) | p90 (µs) | hops: measurement / estimate / move (µs, median) |\n|---|---|---|---|---|---|---|\n");
    for (method, horizon) in [(Method::Prune, 5), (Method::Dp, 4)] {
        let cfg = config_file(out, steps, horizon)?;
        let sim_dir = out.join(format!("sim-{method}"));
        let c = cfg.display().to_string();
        fimrh(&[
            "sim".into(),
            c.clone(),
            "--out".into(),
            sim_dir.display().to_string(),
            "--method".into(),
            method.name().into(),
        ])?;
        let sim_json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(sim_dir.join("summary.json"))?)?;
        let sim_step = (sim_json["timings"]["plan_seconds_median"]
            .as_f64()
            .unwrap_or(f64::NAN)
            + sim_json["timings"]["estimate_seconds_median"]
                .as_f64()
                .unwrap_or(f64::NAN))
            * 1e3;
        for wait in ["spin", "event"] {
            let dir = out.join(format!("run-{method}-{wait}"));
            fimrh(&[
                "run".into(),
                c.clone(),
                "--out".into(),
                dir.display().to_string(),
                "--method".into(),
                method.name().into(),
                "--wait".into(),
                wait.into(),
                "--workers".into(),
                "2".into(),
            ])?;
            let (compute, wall) = steps_of(&dir)?;
            let overhead: Vec<f64> = wall.iter().zip(&compute).map(|(w, c)| w - c).collect();
            let _ = writeln!(
                s,
                "| {method} (T = {horizon}) | {wait} | {sim_step:.3} | {:.3} | {} | {} | {} |",
                median(wall.clone()) * 1e3,
                us(median(overhead.clone())),
                us(quantile(overhead, 0.9)),
                hops(&dir)?
            );
        }
    }
    let cfg = config_file(out, 6, 5)?;
    let mut per = Vec::new();
    for workers in [1, 2] {
        let dir = out.join(format!("pool-{workers}"));
        fimrh(&[
            "run".into(),
            cfg.display().to_string(),
            "--out".into(),
            dir.display().to_string(),
            "--method".into(),
            "dp".into(),
            "--workers".into(),
            workers.to_string(),
        ])?;
        per.push(median(column(&dir.join("planner.csv"), 2)?));
    }
    let _ = writeln!(
        s,
        "\n| dp, T = 5 | 1 worker | 2 workers | speedup |\n|---|---|---|---|\n| planner step (ms, median of 5) | {:.1} | {:.1} | {:.2}× |",
        per[0] * 1e3,
        per[1] * 1e3,
        per[0] / per[1]
    );
    Ok(s)
}
