//! The estimator's benchmark cases, shared by the counted driver for instruction counts (this
//! example) and the criterion bench (`benches/estimator.rs`).
//!
//! - `n30`: one re-estimation of all M = 5 sensors from 30 measurements of the paper's scenario,
//!   8 starts per sensor, warm-started at the estimate after 29, as the closed loop does at its
//!   last step;
//! - `n6000`: the soak's last step (config/soak.toml: 3 agents × 2,000 steps) with one start,
//!   so no scan: the cost of the sums over 6,000 measurements; warm started at the estimate
//!   after 1,999 steps. The agents walk at random over the region
//!   (moves drawn from a seeded stream, kept inside 200 m × 200 m at 20–80 m), so the data
//!   spread as a planner's would without running one.

use fimrh_core::config::{Config, PAPER_TOML};
use fimrh_core::estimate::Estimator;
use fimrh_core::scenario::World;
use fimrh_core::settings;
use rand::{Rng, SeedableRng};

/// The soak config, as shipped.
const SOAK_TOML: &str = include_str!("../../../../config/soak.toml");

/// An estimator holding the case's measurements, its last update still to do.
pub fn case(name: &str) -> Estimator {
    match name {
        "n30" => n30(),
        "n6000" => n6000(),
        other => panic!("unknown case `{other}`: n30 or n6000"),
    }
}

fn n30() -> Estimator {
    let config = Config::from_toml(PAPER_TOML).expect("paper.toml");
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
    est
}

fn n6000() -> Estimator {
    let mut config = Config::from_toml(SOAK_TOML).expect("soak.toml");
    config.estimator.starts = 1;
    let mut world = World::new(&config, 0);
    let noise: Vec<f64> = world.sensors().iter().map(|s| s.noise_var).collect();
    let mut est = Estimator::new(settings::estimator_settings(&config), noise, true);
    let moves = settings::move_set(&config);
    let mut walk = rand_chacha::ChaCha8Rng::seed_from_u64(2000);
    let agents = config.agents.len();
    for step in 0..config.steps {
        for a in 0..agents {
            let y = world.measure(a);
            est.add(world.agents()[a], &y);
        }
        // The warm start of the last update: the estimate after every 100th step and after
        // the last but one.
        if step + 1 < config.steps && (step % 100 == 99 || step + 2 == config.steps) {
            est.update();
        }
        // Each agent's move drawn until it stays in the region; the world refuses a step that
        // leaves the config's envelope or crowds the agents, and the step is drawn again.
        loop {
            let step_moves: Vec<usize> = (0..agents)
                .map(|a| loop {
                    let m = walk.random_range(0..24);
                    let p = world.agents()[a] + moves.delta(m);
                    if p.x.abs() <= 100.0 && p.y.abs() <= 100.0 && (20.0..=80.0).contains(&p.z) {
                        break m;
                    }
                })
                .collect();
            if world.apply(&step_moves).is_ok() {
                break;
            }
        }
    }
    est
}
