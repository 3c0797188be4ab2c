//! The final fits of closed-loop runs against the 64-start reference ([`super::reference`]):
//! is the estimate after a run's last step at the global optimum of its objective?
//!
//! `final_fits_are_global_optima` checks a few runs. The survey behind the estimator's
//! reported numbers is `global_optimum_survey` (ignored by default):
//!
//! ```sh
//! FIMRH_SURVEY_SEEDS=9001..9041 cargo test --release -p fimrh-core global_optimum_survey \
//!     -- --ignored --nocapture
//! ```
//!
//! runs config/quick.toml with each seed and each of its methods (`FIMRH_SURVEY_OBJECTIVE=map`:
//! with the MAP objective, against the reference with the same prior; `FIMRH_SURVEY_STARTS=N`:
//! with `estimator.starts = N`; `FIMRH_SURVEY_STEPS=N`: missions of N steps instead of 30, for
//! the estimator's long-mission shortcuts (the abandoned descents, the polish at
//! [`super::POLISH_GROWTH`]); `FIMRH_SURVEY_METHODS=greedy,random`: only these methods;
//! `FIMRH_SURVEY_DEBUG=1`: print both points of every miss, and whether the reference's own
//! descent from the estimator's point stays there, i.e. whether it is a local minimum).
//!
//! `long_missions_end_at_global_optima` checks 1,000-step missions of a few seeds.

use super::reference::Problem;
use crate::closed_loop::simulate;
use crate::config::Config;
use crate::plan::Method;
use crate::scenario::World;
use nalgebra::{Vector3, Vector5};

const QUICK_TOML: &str = include_str!("../../../../config/quick.toml");

/// How one final fit compares with the reference.
#[derive(Debug, Clone, Copy)]
struct Gap {
    seed: u64,
    method: Method,
    sensor: usize,
    /// (f(θ̂) − f*) / f*, both by the reference's arithmetic.
    relative: f64,
    /// ‖ŝ − s*‖ (m).
    distance: f64,
    /// The reference's best start is stationary.
    stationary: bool,
}

/// Every final fit of the run of `config` (seed already set) with `method`, realization 0.
fn final_gaps(config: &Config, method: Method) -> Vec<Gap> {
    let run = simulate(config, method, 0).expect("the run");
    // The run's measurements: its trajectory replayed through a fresh world.
    let mut world = World::new(config, 0);
    let sensors = config.world.sensors;
    let positions: Vec<Vector3<f64>> = run.trajectory.iter().map(|p| p.position).collect();
    let mut rss = vec![Vec::with_capacity(positions.len()); sensors];
    let mut y = vec![0.0; sensors];
    for x in &positions {
        world.measure_at(x, &mut y);
        for (r, v) in rss.iter_mut().zip(&y) {
            r.push(*v);
        }
    }
    let ranges = config.ranges();
    let prior = (config.estimator.objective == crate::estimate::Objective::Map).then(|| {
        let p = crate::fisher::uniform_prior(&ranges);
        let c: [f64; 5] = std::array::from_fn(|a| 0.5 * (ranges[a].0 + ranges[a].1));
        (std::array::from_fn(|a| p[(a, a)]), c)
    });
    run.final_estimate()
        .iter()
        .enumerate()
        .map(|(j, est)| {
            let p = Problem {
                positions: &positions,
                rss: &rss[j],
                noise_var: run.truth[j].noise_var,
                lo: ranges.map(|r| r.0),
                hi: ranges.map(|r| r.1),
                prior,
            };
            let best = p.global(0x5EED ^ (config.seed << 8) ^ j as u64);
            let theta: Vector5<f64> = est.to_vector();
            let f = p.value(&theta);
            if std::env::var("FIMRH_SURVEY_DEBUG").is_ok() && f > best.value * (1.0 + 1e-6) {
                let local = p.descend(&theta);
                println!(
                    "  debug seed {} sensor {j}: ours {theta:?} f {f}, ref {:?} f {}, \
                     descent from ours f {} stationary {}",
                    config.seed, best.theta, best.value, local.value, local.stationary
                );
            }
            Gap {
                seed: config.seed,
                method,
                sensor: j,
                relative: (f - best.value) / best.value.abs().max(1e-300),
                distance: (theta.fixed_rows::<3>(2) - best.theta.fixed_rows::<3>(2)).norm(),
                stationary: best.stationary,
            }
        })
        .collect()
}

fn quick(seed: u64) -> Config {
    let mut c = Config::from_toml(QUICK_TOML).expect("quick.toml");
    c.seed = seed;
    if let Ok(n) = std::env::var("FIMRH_SURVEY_STARTS") {
        c.estimator.starts = n.parse().expect("FIMRH_SURVEY_STARTS");
    }
    if let Ok(n) = std::env::var("FIMRH_SURVEY_STEPS") {
        c.steps = n.parse().expect("FIMRH_SURVEY_STEPS");
    }
    if let Ok(m) = std::env::var("FIMRH_SURVEY_METHODS") {
        c.planner.methods = m
            .split(',')
            .map(|name| Method::from_name(name.trim()).expect("FIMRH_SURVEY_METHODS"))
            .collect();
    }
    c
}

/// The long missions: 1,000 steps of greedy and random flights (the estimator's step there
/// skips most of what a short mission's does), every final fit at the reference's optimum.
#[test]
fn long_missions_end_at_global_optima() {
    for (seed, method) in [(111, Method::Greedy), (112, Method::Random)] {
        let mut config = quick(seed);
        config.steps = 1_000;
        for g in final_gaps(&config, method) {
            assert!(g.stationary, "{g:?}: the reference did not converge");
            assert!(g.relative <= 1e-6, "{g:?}");
        }
    }
}

#[test]
fn final_fits_are_global_optima() {
    for (seed, method) in [
        (101, Method::Dp),
        (102, Method::Random),
        (103, Method::Greedy),
    ] {
        for g in final_gaps(&quick(seed), method) {
            assert!(g.stationary, "{g:?}: the reference did not converge");
            assert!(g.relative <= 1e-6, "{g:?}");
        }
    }
}

/// The seeds of `FIMRH_SURVEY_SEEDS` (`a..b`), 1..21 by default.
fn survey_seeds() -> std::ops::Range<u64> {
    let text = std::env::var("FIMRH_SURVEY_SEEDS").unwrap_or_else(|_| "1..21".into());
    let (a, b) = text.split_once("..").expect("FIMRH_SURVEY_SEEDS=a..b");
    a.trim().parse().expect("a")..b.trim().parse().expect("b")
}

#[test]
#[ignore = "a survey over many runs; see the module's documentation"]
fn global_optimum_survey() {
    let seeds = survey_seeds();
    let map = std::env::var("FIMRH_SURVEY_OBJECTIVE").is_ok_and(|o| o == "map");
    let mut gaps = Vec::new();
    for seed in seeds.clone() {
        let mut config = quick(seed);
        if map {
            config.estimator.objective = crate::estimate::Objective::Map;
        }
        for &method in &config.planner.methods {
            gaps.extend(final_gaps(&config, method));
        }
    }
    let n = gaps.len();
    let within = gaps.iter().filter(|g| g.relative <= 1e-6).count();
    let better = gaps.iter().filter(|g| g.relative < -1e-6).count();
    let unconverged = gaps.iter().filter(|g| !g.stationary).count();
    println!(
        "seeds {seeds:?}: {n} final fits, {within} within 1e-6 of the reference ({:.2} %), \
         {better} better than it, reference not stationary on {unconverged}",
        100.0 * within as f64 / n as f64
    );
    for g in gaps.iter().filter(|g| g.relative < -1e-6) {
        println!(
            "  seed {} {} sensor {}: better than the reference by {:.3e}, {:.1} m from it",
            g.seed, g.method, g.sensor, -g.relative, g.distance
        );
    }
    let mut worst: Vec<&Gap> = gaps.iter().filter(|g| g.relative > 1e-6).collect();
    worst.sort_by(|a, b| b.relative.total_cmp(&a.relative));
    for g in worst.iter().take(20) {
        println!(
            "  seed {} {} sensor {}: relative {:.3e}, {:.1} m from the reference",
            g.seed, g.method, g.sensor, g.relative, g.distance
        );
    }
}
