//! One planning step of `dp` (T = 3, 4, 5 with and without branch and bound, T = 6 with it),
//! `dp_s` and `prune`, M = 5 sensors, on a mid-run problem of the paper's scenario (12
//! measurements taken). Criterion's throughput is leaves per second: 24^T / the step time
//! (leaves evaluated or skipped by the exact bound). Before each benchmark the leaves evaluated
//! and skipped are printed to stderr.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use fimrh_core::config::Config;
use fimrh_core::estimate::Estimator;
use fimrh_core::fisher::Criterion as Cost;
use fimrh_core::nalgebra::Vector3;
use fimrh_core::plan::{self, Method, PlanProblem};
use fimrh_core::scenario::World;
use fimrh_core::settings;
use fimrh_core::team;
use rand::SeedableRng;
use std::time::Duration;

/// The paper's world, 12 measurements along the first moves, planned at the true parameters.
fn problem(method: Method, horizon: usize, branch_and_bound: bool) -> PlanProblem {
    let mut config = Config::paper();
    config.planner.horizon = horizon;
    config.planner.branch_and_bound = branch_and_bound;
    let mut world = World::new(&config, 0);
    let noise: Vec<f64> = world.sensors().iter().map(|s| s.noise_var).collect();
    let mut est = Estimator::new(settings::estimator_settings(&config), noise.clone(), true);
    for i in 0..12 {
        let y = world.measure(0);
        est.add(world.agents()[0], &y);
        world
            .apply(&[[4, 10, 12][i % 3]])
            .expect("a move inside the envelope");
    }
    let truth: Vec<_> = world.sensors().iter().map(|s| s.params).collect();
    let info = est.information_at(&truth);
    settings::plan_problem(
        &config,
        method,
        12,
        world.agents()[0],
        &truth,
        &noise,
        &info,
    )
}

fn bench_dp(c: &mut Criterion) {
    let mut g = c.benchmark_group("dp_step_one_thread");
    g.sample_size(10).measurement_time(Duration::from_secs(8));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    for t in [3usize, 4, 5, 6] {
        for bb in [true, false] {
            if t == 6 && !bb {
                // 24^6 leaves without the bound take seconds per step.
                continue;
            }
            let p = problem(Method::Dp, t, bb);
            let once = pool.install(|| {
                plan::plan(&p, &mut rand_chacha::ChaCha8Rng::seed_from_u64(0)).expect("plan")
            });
            eprintln!(
                "dp T {t} branch_and_bound {bb}: {} leaves evaluated, {} skipped",
                once.stats.leaves, once.stats.leaves_skipped
            );
            g.throughput(Throughput::Elements(24u64.pow(t as u32)));
            let id = BenchmarkId::new(if bb { "bb" } else { "no_bb" }, format!("T{t}"));
            g.bench_with_input(id, &p, |b, p| {
                b.iter(|| {
                    pool.install(|| {
                        plan::plan(p, &mut rand_chacha::ChaCha8Rng::seed_from_u64(0)).expect("plan")
                    })
                })
            });
        }
    }
    let p = problem(Method::DpS, 4, true);
    g.throughput(Throughput::Elements(24u64.pow(4)));
    g.bench_with_input(BenchmarkId::new("dp_s", "T4"), &p, |b, p| {
        b.iter(|| {
            pool.install(|| {
                plan::plan(p, &mut rand_chacha::ChaCha8Rng::seed_from_u64(0)).expect("plan")
            })
        })
    });
    g.finish();
}

/// A team of `agents` on the paper's world at its mid-run problem: agent 0 where the single-agent
/// problem is, the others at the world's other corners, each planning `horizon` moves.
fn team(agents: usize, horizon: usize) -> Vec<PlanProblem> {
    let one = problem(Method::Dp, horizon, true);
    let corners = [
        one.position,
        Vector3::new(-100.0, 100.0, 50.0),
        Vector3::new(-100.0, -100.0, 50.0),
    ];
    corners[..agents]
        .iter()
        .map(|&x| PlanProblem {
            position: x,
            ..one.clone()
        })
        .collect()
}

fn bench_joint(c: &mut Criterion) {
    let mut g = c.benchmark_group("joint_step_one_thread");
    g.sample_size(10).measurement_time(Duration::from_secs(8));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    for (agents, t, criterion) in [
        (2usize, 2usize, Cost::AOptimal),
        (2, 3, Cost::AOptimal),
        (3, 2, Cost::AOptimal),
        (2, 2, Cost::DOptimal),
        (3, 2, Cost::DOptimal),
    ] {
        let mut problems = team(agents, t);
        for p in &mut problems {
            p.settings.criterion = criterion;
        }
        let once = pool.install(|| team::joint_search(&problems).expect("joint"));
        eprintln!(
            "joint {agents} agents × T {t} {}: {} leaves evaluated, {} skipped",
            criterion.name(),
            once[0].stats.leaves,
            once[0].stats.leaves_skipped
        );
        g.throughput(Throughput::Elements(24u64.pow((agents * t) as u32)));
        let id = BenchmarkId::new(
            format!("joint_{}", criterion.name()),
            format!("{agents}x{t}"),
        );
        g.bench_with_input(id, &problems, |b, p| {
            b.iter(|| pool.install(|| team::joint_search(p).expect("joint")))
        });
    }
    g.finish();
}

fn bench_prune(c: &mut Criterion) {
    let mut g = c.benchmark_group("prune_step");
    for t in [3usize, 5] {
        let p = problem(Method::Prune, t, true);
        g.bench_with_input(BenchmarkId::new("beam24", format!("T{t}")), &p, |b, p| {
            b.iter(|| plan::plan(p, &mut rand_chacha::ChaCha8Rng::seed_from_u64(0)).expect("plan"))
        });
    }
    g.finish();
}

/// One `fimrh plan` step as the CLI makes it, on the problem files of tests/fixtures: parse
/// the file and plan on a one-thread pool (made once, as a process makes its one).
/// clients/python/benchmarks/plan_step.py times the same from Python
/// (`fimrh.plan_problem(text, threads=1)`) to set beside it.
fn bench_problem_file(c: &mut Criterion) {
    let mut g = c.benchmark_group("problem_file_step_one_thread");
    g.sample_size(20).measurement_time(Duration::from_secs(8));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    for t in [4usize, 5] {
        let path = format!(
            "{}/tests/fixtures/problem-dp-t{t}.json",
            env!("CARGO_MANIFEST_DIR")
        );
        let text = std::fs::read_to_string(&path).expect("fixture");
        g.bench_with_input(BenchmarkId::new("dp", format!("T{t}")), &text, |b, text| {
            b.iter(|| {
                let (p, seed) = fimrh_core::problem_file::parse(text).expect("problem");
                pool.install(|| {
                    plan::plan(&p, &mut rand_chacha::ChaCha8Rng::seed_from_u64(seed)).expect("plan")
                })
            })
        });
    }
    g.finish();
}

criterion_group!(
    benches,
    bench_dp,
    bench_joint,
    bench_prune,
    bench_problem_file
);
criterion_main!(benches);
