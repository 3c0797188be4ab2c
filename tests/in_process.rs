//! The runtime's roles as threads of one process: the world, the estimator, the coordinator and
//! two workers, each with its own iceoryx2 node, on a fresh run id. Their files give the same
//! trajectory and estimates as the in-process closed loop, and the run folder's readers rebuild
//! the same result.

use crate::common::{quick, runtime_lock, scratch};
use fimrh_core::closed_loop;
use fimrh_run::RunContext;

#[test]
fn the_services_as_threads_compute_what_the_closed_loop_computes() {
    let _lock = runtime_lock();
    let out = scratch("in-process");
    let mut config = quick();
    config.steps = 8;
    config.planner.horizon = 3;
    config.runtime.workers = 2;
    let ctx = RunContext {
        run_id: format!("test-in-process-{}", std::process::id()),
        config: config.clone(),
        realization: 2,
        out: out.clone(),
    };
    let want = closed_loop::simulate(&config, config.planner.method, 2).expect("sim");
    std::thread::scope(|s| {
        let workers: Vec<_> = (0..2)
            .map(|k| {
                let ctx = &ctx;
                s.spawn(move || fimrh_planner::run_worker(ctx, k, None).map(|_| ()))
            })
            .collect();
        let coordinator = s.spawn(|| fimrh_planner::run_coordinator(&ctx).map(|r| r.plans));
        let estimator = s.spawn(|| fimrh_estimator::run(&ctx).map(|r| r.accepted));
        let world = s.spawn(|| fimrh_world::run(&ctx).map(|r| r.measurements));
        assert_eq!(world.join().expect("world").expect("world runs"), 8);
        assert_eq!(
            estimator
                .join()
                .expect("estimator")
                .expect("estimator runs"),
            8
        );
        assert_eq!(
            coordinator
                .join()
                .expect("coordinator")
                .expect("coordinator runs"),
            7
        );
        for w in workers {
            w.join().expect("worker").expect("worker runs");
        }
    });
    let got = fimrh_run::dir::load(&config, &out).expect("the run folder");
    assert_eq!(got.trajectory, want.trajectory);
    assert_eq!(got.estimates, want.estimates);
    assert_eq!(got.truth, want.truth);
    assert_eq!(got.costs, want.costs);
    assert_eq!(
        got.trace_crlb_at_truth.to_bits(),
        want.trace_crlb_at_truth.to_bits()
    );
    assert_eq!(
        got.trace_crlb_at_estimate.to_bits(),
        want.trace_crlb_at_estimate.to_bits()
    );
}
