//! Any bytes given to the problem-file parser: a problem or an error, never a panic; an
//! accepted problem with a short horizon is planned, which must not panic either.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rand::SeedableRng;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok((problem, seed)) = fimrh_core::problem_file::parse(text) {
            if problem.settings.horizon <= 2 && problem.nodes.len() <= 8 {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                // An accepted problem gives a finite cost.
                if let Ok(p) = fimrh_core::plan::plan(&problem, &mut rng) {
                    assert!(p.cost.is_finite(), "cost {}", p.cost);
                }
            }
        }
    }
});
