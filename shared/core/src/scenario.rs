//! Random worlds as the paper's §V draws them, and the world's truth: sensors, agents, noise.

use crate::config::Config;
use crate::model::{NodeParams, Sensor};
use crate::plan::MoveSet;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Independent random streams of one realization.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// Drawing the sensors.
    Scenario = 0,
    /// Measurement noise.
    Noise = 1,
    /// The `random` planner.
    Planner = 2,
}

/// A ChaCha8 generator for one stream of realization `realization` under master seed `seed`.
pub fn rng(seed: u64, realization: usize, stream: Stream) -> ChaCha8Rng {
    let mut r =
        ChaCha8Rng::seed_from_u64(seed ^ (realization as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    r.set_stream(stream as u64);
    r
}

fn uniform(rng: &mut ChaCha8Rng, r: [f64; 2]) -> f64 {
    if r[0] < r[1] {
        rng.random_range(r[0]..r[1])
    } else {
        r[0]
    }
}

/// Draw the sensors of realization `realization`: every parameter uniform in its range.
pub fn draw_sensors(config: &Config, realization: usize) -> Vec<Sensor> {
    let w = &config.world;
    let mut r = rng(config.seed, realization, Stream::Scenario);
    (0..w.sensors)
        .map(|_| {
            let position = Vector3::new(
                uniform(&mut r, w.x),
                uniform(&mut r, w.y),
                uniform(&mut r, w.z),
            );
            let gamma = uniform(&mut r, w.gamma);
            let k = uniform(&mut r, w.k);
            let noise_var = uniform(&mut r, w.noise_var);
            Sensor {
                params: NodeParams { gamma, k, position },
                noise_var,
            }
        })
        .collect()
}

/// The truth and the agents: applies moves and draws noisy measurements from its seeded stream.
/// It is the only place that knows the sensors' true parameters.
#[derive(Debug, Clone)]
pub struct World {
    sensors: Vec<Sensor>,
    agents: Vec<Vector3<f64>>,
    moves: MoveSet,
    noise: ChaCha8Rng,
}

impl World {
    /// The world of realization `realization`.
    pub fn new(config: &Config, realization: usize) -> Self {
        Self {
            sensors: draw_sensors(config, realization),
            agents: config
                .agents
                .iter()
                .map(|a| Vector3::from(a.start))
                .collect(),
            moves: MoveSet {
                step_length: config.moves.step_length,
                climb: config.moves.climb,
            },
            noise: rng(config.seed, realization, Stream::Noise),
        }
    }

    /// The true sensors.
    pub fn sensors(&self) -> &[Sensor] {
        &self.sensors
    }

    /// Current agent positions.
    pub fn agents(&self) -> &[Vector3<f64>] {
        &self.agents
    }

    /// One measurement by `agent` of every sensor: y_j = μ_j(x) + ξ_j, into `out`.
    pub fn measure_into(&mut self, agent: usize, out: &mut [f64]) {
        let x = self.agents[agent];
        for (o, s) in out.iter_mut().zip(&self.sensors) {
            let xi =
                Normal::new(0.0, s.noise_var.sqrt()).map_or(0.0, |n| n.sample(&mut self.noise));
            *o = s.params.mean_rss(&x) + xi;
        }
    }

    /// One measurement by `agent` of every sensor.
    pub fn measure(&mut self, agent: usize) -> Vec<f64> {
        let mut v = vec![0.0; self.sensors.len()];
        self.measure_into(agent, &mut v);
        v
    }

    /// Apply move `m` to `agent`.
    pub fn apply(&mut self, agent: usize, m: usize) {
        self.agents[agent] += self.moves.delta(m);
    }
}
