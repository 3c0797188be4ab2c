//! Random worlds as the paper's §V draws them, and the world's truth: sensors, agents, noise.

use crate::config::Config;
use crate::model::{NodeParams, Sensor};
use crate::plan::{Envelope, MoveSet, N_MOVES};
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
    /// The draws of `planner.belief = "samples"`.
    Belief = 3,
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

/// One measurement of every sensor from `x`, y_j = μ_j(x) + ξ_j with ξ_j ~ N(0, σ_j²) drawn
/// from `noise` in sensor order, into `out`.
pub fn draw_measurement(
    sensors: &[Sensor],
    x: &Vector3<f64>,
    noise: &mut ChaCha8Rng,
    out: &mut [f64],
) {
    for (o, s) in out.iter_mut().zip(sensors) {
        let xi = Normal::new(0.0, s.noise_var.sqrt()).map_or(0.0, |n| n.sample(noise));
        *o = s.params.mean_rss(x) + xi;
    }
}

/// The truth and the agents: applies moves and draws noisy measurements from its seeded stream.
/// It is the only place that knows the sensors' true parameters.
#[derive(Debug, Clone)]
pub struct World {
    sensors: Vec<Sensor>,
    agents: Vec<Vector3<f64>>,
    moves: MoveSet,
    envelope: Envelope,
    noise: ChaCha8Rng,
}

/// A move the world refuses: it would leave the flight envelope or bring two agents closer
/// than the separation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the world refuses the moves of this step: {0}")]
pub struct Refused(pub String);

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
            envelope: config.envelope(),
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
        self.measure_at(&x, out);
    }

    /// One measurement of every sensor from `x`, the next draws of the world's noise stream
    /// (what an agent at `x` would measure now), into `out`. Replaying a run's trajectory
    /// through a fresh world gives the run's measurements.
    pub fn measure_at(&mut self, x: &Vector3<f64>, out: &mut [f64]) {
        draw_measurement(&self.sensors, x, &mut self.noise, out);
    }

    /// One measurement by `agent` of every sensor.
    pub fn measure(&mut self, agent: usize) -> Vec<f64> {
        let mut v = vec![0.0; self.sensors.len()];
        self.measure_into(agent, &mut v);
        v
    }

    /// The flight envelope the world keeps the agents in.
    pub fn envelope(&self) -> &Envelope {
        &self.envelope
    }

    /// Apply one move per agent (`moves[a]` to agent a), or refuse them all if one is not a move,
    /// leaves the envelope, or brings two agents closer than the separation.
    pub fn apply(&mut self, moves: &[usize]) -> Result<(), Refused> {
        if moves.len() != self.agents.len() {
            return Err(Refused(format!(
                "{} moves for {} agents",
                moves.len(),
                self.agents.len()
            )));
        }
        let mut next = self.agents.clone();
        for (a, (x, &m)) in next.iter_mut().zip(moves).enumerate() {
            if m >= N_MOVES {
                return Err(Refused(format!("agent {a}: move {m} is not one of the 24")));
            }
            *x += self.moves.delta(m);
            if let Some(why) = self.envelope.violation(x) {
                return Err(Refused(format!(
                    "agent {a}: move {m} leaves the flight envelope ({why})"
                )));
            }
        }
        for (a, x) in next.iter().enumerate() {
            for (b, y) in next.iter().enumerate().take(a) {
                if !self.envelope.apart(x, y) {
                    return Err(Refused(format!(
                        "agents {b} and {a} would be {:.3} m apart, closer than the separation {}",
                        (x - y).norm(),
                        self.envelope.separation
                    )));
                }
            }
        }
        self.agents = next;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_agents(separation: f64) -> Config {
        let mut c = Config::paper();
        c.agents = vec![
            crate::config::AgentConfig {
                start: [0.0, 0.0, 12.0],
            },
            crate::config::AgentConfig {
                start: [30.0, 0.0, 12.0],
            },
        ];
        c.envelope.separation = separation;
        c.validate().expect("config");
        c
    }

    /// Move 3a + v: a = 0 east, a = 4 west; v = 0 down, 1 level, 2 up.
    #[test]
    fn the_world_refuses_moves_that_leave_the_envelope_or_crowd_the_agents() {
        let mut w = World::new(&two_agents(15.0), 0);
        let before = w.agents().to_vec();
        // Agent 0 at z = 12 cannot go down 3 m below the floor of 11 m.
        let e = w.apply(&[0, 13]).expect_err("below the floor");
        assert!(e.0.contains("agent 0") && e.0.contains("floor"), "{e}");
        assert_eq!(w.agents(), &before[..], "a refused step moves no agent");
        // East and west: 30 → 10 m apart, closer than 15.
        let e = w.apply(&[1, 13]).expect_err("too close");
        assert!(e.0.contains("closer than the separation"), "{e}");
        assert!(w.apply(&[25]).is_err(), "a move for one of two agents");
        w.apply(&[13, 1])
            .expect("west and east: 50 m apart, inside");
        assert_eq!(w.agents()[0], before[0] + Vector3::new(-10.0, 0.0, 0.0));
        assert_eq!(w.agents()[1], before[1] + Vector3::new(10.0, 0.0, 0.0));
    }
}
