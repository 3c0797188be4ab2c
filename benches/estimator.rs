//! One re-estimation of all M = 5 sensors from 30 measurements of the paper's scenario
//! (8 starts per sensor, warm-started at the previous estimate), as the closed loop does at its
//! last step.

use criterion::{criterion_group, criterion_main, Criterion};
use fimrh_core::config::Config;
use fimrh_core::estimate::Estimator;
use fimrh_core::scenario::World;
use fimrh_core::settings;

fn bench_estimate(c: &mut Criterion) {
    let config = Config::paper();
    let mut world = World::new(&config, 0);
    let noise: Vec<f64> = world.sensors().iter().map(|s| s.noise_var).collect();
    let mut est = Estimator::new(settings::estimator_settings(&config), noise, true);
    for i in 0..30 {
        let y = world.measure(0);
        est.add(world.agents()[0], &y);
        world
            .apply(&[[4, 10, 12, 19][i % 4]])
            .expect("a move inside the envelope");
        if i == 28 {
            est.update();
        }
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    c.bench_function("estimate_m5_n30_one_thread", |b| {
        b.iter(|| {
            let mut e = est.clone();
            pool.install(|| e.update());
            e
        })
    });
}

criterion_group!(benches, bench_estimate);
criterion_main!(benches);
