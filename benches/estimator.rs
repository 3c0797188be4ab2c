//! One re-estimation of every sensor, as the closed loop does after a step: `n30`, the paper's
//! last step (5 sensors × 30 measurements, 8 starts), on one thread, and `n6000`, the soak's
//! last step (5 sensors × 6,000 measurements, 1 start), on one thread and on two. The cases are
//! in `shared/core/examples/estimator_count/cases.rs`; that example counts instructions.

use criterion::{criterion_group, criterion_main, Criterion};

#[path = "../shared/core/examples/estimator_count/cases.rs"]
mod estimator_cases;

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

criterion_group!(benches, bench_estimate);
criterion_main!(benches);
