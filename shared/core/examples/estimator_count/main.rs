//! The estimator's bench cases (`cases.rs`) run a fixed number of times on one thread, for
//! instruction counts, which stay repeatable on a loaded machine. Valgrind does not decode
//! AVX-512, so build for AVX2 into a target folder of its own:
//!
//! ```sh
//! RUSTFLAGS="-C target-cpu=x86-64-v3" CARGO_TARGET_DIR=target/callgrind \
//!     cargo build --release -p fimrh-core --example estimator_count
//! valgrind --tool=callgrind target/callgrind/release/examples/estimator_count n30 0
//! valgrind --tool=callgrind target/callgrind/release/examples/estimator_count n30 20
//! ```
//!
//! The instructions of one update are the difference of the two totals over the count
//! (`n30` or `n6000`).

mod cases;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let case = args.first().map_or("n30", String::as_str);
    let reps: usize = args.get(1).map_or(1, |r| r.parse().expect("a count"));
    let est = cases::case(case);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    let mut evaluations = 0;
    for _ in 0..reps {
        let mut e = est.clone();
        pool.install(|| e.update());
        evaluations += e.evaluations();
    }
    println!("{case}: {reps} updates, {evaluations} evaluations");
}
