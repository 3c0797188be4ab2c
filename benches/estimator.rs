//! One re-estimation of every sensor, as the closed loop does after a step.
//!
//! - `estimate_m5_{n30,n6000}_threads{1,2}`: `n30`, the paper's last step (5 sensors × 30
//!   measurements, 8 starts), on one thread, and `n6000`, the soak's last step (5 sensors ×
//!   6,000 measurements, 1 start), on one thread and on two. The cases are in
//!   `shared/core/examples/estimator_count/cases.rs`; that example counts instructions.
//! - `step_m5_s8/{100,1000,10000}`: the step's cost against the number of measurements
//!   (docs/performance.md, the estimator): config/quick.toml's 5 sensors and default estimator
//!   (8 starts, the prior), one agent walking at random over the region, on one thread; the
//!   estimator has fitted after the last but one measurement, so the timed update adds one
//!   measurement and refits, as a step of the closed loop does. Past 100 measurements that is
//!   mostly a light step (the warm start's descent alone, `estimate::SEARCH_GROWTH`).
//! - `search_m5_s8/{1000,10000}`: the same walk last fitted at the 500th measurement before, so
//!   that the timed update is a full search (every start and the polish), as one step in about
//!   a hundred is at 10,000 measurements.
//! - `window_m5_s8/{10000,100000}`: `step_m5_s8` in the fixed-lag mode with a window of 1,000
//!   measurements (`estimator.window`), fitted after every 500th measurement as well, so that
//!   the window is folded as a mission folds it.
//!
//! `cargo bench --bench estimator -- _m5_s8` runs the last three groups alone.

use criterion::{criterion_group, criterion_main, BatchSize, BenchmarkId, Criterion};
use fimrh_core::config::Config;
use fimrh_core::estimate::{Estimator, EstimatorSettings};
use fimrh_core::scenario::World;
use fimrh_core::settings;
use rand::{Rng, SeedableRng};

#[path = "../shared/core/examples/estimator_count/cases.rs"]
mod estimator_cases;

const QUICK_TOML: &str = include_str!("../config/quick.toml");

fn one_thread() -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool")
}

fn bench_estimate(c: &mut Criterion) {
    for (case, threads) in [("n30", 1), ("n6000", 1), ("n6000", 2)] {
        let est = estimator_cases::case(case);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        let name = format!("estimate_m5_{case}_threads{threads}");
        c.bench_function(&name, |b| {
            b.iter(|| {
                let mut e = est.clone();
                pool.install(|| e.update());
                e
            })
        });
    }
}

/// An estimator of config/quick.toml (with `estimator.window = window`) holding `n`
/// measurements of one agent's random walk (moves drawn from a seeded stream, kept inside the
/// region at 20–80 m), fitted after every 500th before the n-th (so the warm start is a
/// mission's) and, if `last`, after the first n − 1.
fn walk_case(n: usize, last: bool, window: Option<usize>) -> Estimator {
    let config = Config::from_toml(QUICK_TOML).expect("quick.toml");
    let mut world = World::new(&config, 0);
    let noise: Vec<f64> = world.sensors().iter().map(|s| s.noise_var).collect();
    let estimator = EstimatorSettings {
        window,
        ..settings::estimator_settings(&config)
    };
    let mut est = Estimator::new(estimator, noise, true);
    let moves = settings::move_set(&config);
    let mut walk = rand_chacha::ChaCha8Rng::seed_from_u64(28);
    for i in 0..n {
        let y = world.measure(0);
        est.add(world.agents()[0], &y);
        if (last && i + 2 == n) || (i + 1 < n && i % 500 == 499) {
            est.update();
        }
        loop {
            let m = walk.random_range(0..24);
            let p = world.agents()[0] + moves.delta(m);
            if p.x.abs() <= 100.0
                && p.y.abs() <= 100.0
                && (20.0..=80.0).contains(&p.z)
                && world.apply(&[m]).is_ok()
            {
                break;
            }
        }
    }
    est
}

fn bench_step(c: &mut Criterion) {
    let pool = one_thread();
    // `step`: fitted at n − 1 measurements, the timed update takes in the n-th and refits.
    // `search`: last fitted 500 measurements before, so the timed update searches in full.
    // `window`: `step` in the fixed-lag mode.
    for (name, sizes, last, window) in [
        ("step_m5_s8", &[100, 1_000, 10_000][..], true, None),
        ("search_m5_s8", &[1_000, 10_000][..], false, None),
        ("window_m5_s8", &[10_000, 100_000][..], true, Some(1_000)),
    ] {
        let mut group = c.benchmark_group(name);
        group.sample_size(20);
        for &n in sizes {
            let full = walk_case(n, last, window);
            group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
                b.iter_batched(
                    || full.clone(),
                    |mut e| {
                        pool.install(|| e.update());
                        e
                    },
                    BatchSize::LargeInput,
                )
            });
        }
        group.finish();
    }
}

criterion_group!(benches, bench_estimate, bench_step);
criterion_main!(benches);
