//! Numbers at the edges of f64 put into a config's ranges, agent start and moves (each 8 input
//! bytes are one f64, taken bit for bit, so huge, tiny, subnormal and wide ranges all occur): a
//! config that validates must run a short simulation to finite results only.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let v: Vec<f64> = data
        .chunks_exact(8)
        .map(|c| {
            let mut b = [0u8; 8];
            b.copy_from_slice(c);
            f64::from_le_bytes(b)
        })
        .collect();
    let mut c = fimrh_core::config::Config::paper();
    c.steps = 2;
    c.realizations = 1;
    c.planner.horizon = 2;
    c.estimator.starts = 2;
    let w = &mut c.world;
    let slots: [&mut [f64; 2]; 6] = [
        &mut w.x,
        &mut w.y,
        &mut w.z,
        &mut w.gamma,
        &mut w.k,
        &mut w.noise_var,
    ];
    let mut it = v.iter().copied();
    for r in slots {
        if let (Some(a), Some(b)) = (it.next(), it.next()) {
            *r = [a, b];
        }
    }
    if let Some(x) = it.next() {
        c.agents[0].start[0] = x;
    }
    if let Some(s) = it.next() {
        c.moves.step_length = s;
    }
    if let Some(beta) = it.next() {
        c.planner.beta = beta;
    }
    if c.validate().is_ok() {
        let mut methods = vec![c.planner.method];
        if c.check_penalty().is_ok() {
            methods.push(fimrh_core::plan::Method::DpS);
        }
        for method in methods {
            let r = fimrh_core::closed_loop::simulate(&c, method, 0).expect("a valid config runs");
            assert!(r.costs.iter().all(|x| x.is_finite()), "{c:?}");
            assert!(r.trace_crlb_at_estimate.is_finite() && r.trace_crlb_at_truth.is_finite());
            for e in &r.estimates {
                assert!(e.iter().all(|p| p.to_vector().iter().all(|x| x.is_finite())));
            }
        }
    }
});
