//! The world: holds the truth (sensors, agents), applies moves, and draws noisy measurements
//! from its seeded stream. It is the only process that knows the truth; it writes
//! trajectory.csv and truth.csv, and the run's measurement log (measurements.csv: every
//! measurement, flushed right after it is sent and before the next step, from which a restarted
//! estimator recovers).

use fimrh_core::closed_loop::TrajectoryPoint;
use fimrh_core::scenario::World;
use fimrh_ipc::{
    clock_ns, latency_s, node, open_node, wait_until, Control, Measurement, Move, Nudger, Receiver,
    Sender, WaitMode, MAX_SENSORS,
};
use fimrh_run::dir::{self, measurements::MeasurementLog, TruthRow, WorldRow};
use fimrh_run::{RunContext, ServiceError};
use std::time::Duration;

/// What the world did.
#[derive(Debug, Clone, Default)]
pub struct WorldReport {
    /// Measurements sent.
    pub measurements: usize,
    /// Move messages rejected (wrong step, agent or index; duplicates).
    pub rejected_moves: usize,
}

/// Run the world of `ctx` to the end of its steps.
pub fn run(ctx: &RunContext) -> Result<WorldReport, ServiceError> {
    let config = &ctx.config;
    let names = ctx.names();
    ctx.pin_pipeline()?;
    let node = open_node(node::WORLD)?;
    let measurements = Sender::<Measurement>::open(&node, &names.measurements())?;
    // With spin, the world polls for its moves from its send on: it is woken by nothing else.
    // (Polling only once nudged by the estimator after its send made the overhead per step
    // higher.) It nudges the coordinator once its measurements are out, so that the
    // coordinator polls for the next estimate.
    let moves = Receiver::<Move>::open(&node, &names.moves())?;
    let nudge_planner = match ctx.wait() {
        WaitMode::Spin => Some(Nudger::open(&node, &names.estimates())?),
        // `ctx.wait()` is never `Auto` (it resolves it).
        WaitMode::Auto | WaitMode::Event => None,
    };
    let control = Control::open(&node, &names.control())?;
    wait_until(
        &node,
        "the estimator and the planner to connect",
        ctx.timeout(),
        || measurements.subscribers() >= 1 && moves.publishers() >= 1,
    )?;

    let mut world = World::new(config, ctx.realization);
    let agents = config.agents.len();
    measurements.prepare(agents)?;
    let mut measurement_log = MeasurementLog::create(&ctx.out, &ctx.run_id, config.world.sensors)?;
    let mut sent: Vec<Measurement> = Vec::with_capacity(agents);
    let mut report = WorldReport::default();
    let mut trajectory = Vec::with_capacity(config.steps * agents);
    let mut rss = vec![0.0; config.world.sensors];
    let mut noise_var = [0.0; MAX_SENSORS];
    for (n, s) in noise_var.iter_mut().zip(world.sensors()) {
        *n = s.noise_var;
    }
    // Per step: seconds from the first measurement sent to the last move received. Minus the
    // estimator's and the planner's compute time, this is what running as processes costs.
    let mut log: Vec<WorldRow> = Vec::with_capacity(config.steps);
    for step in 0..config.steps {
        let t0 = std::time::Instant::now();
        sent.clear();
        for agent in 0..agents {
            world.measure_into(agent, &mut rss);
            let x = world.agents()[agent];
            let mut m = Measurement {
                step: step as u64,
                agent: agent as u32,
                sensors: rss.len() as u32,
                position: [x.x, x.y, x.z],
                rss: [0.0; MAX_SENSORS],
                noise_var,
                sent_ns: 0,
            };
            m.rss[..rss.len()].copy_from_slice(&rss);
            sent.push(m);
            trajectory.push(TrajectoryPoint {
                step,
                agent,
                position: x,
            });
        }
        for m in &mut sent {
            m.sent_ns = clock_ns();
            measurements.send(m)?;
            report.measurements += 1;
        }
        // The coordinator starts polling for the estimate now: a yield can keep this process
        // off the CPU for a scheduler tick while the estimator computes beside it.
        if let Some(n) = &nudge_planner {
            n.nudge()?;
        }
        // Logged after the send, while the estimator computes, and before anything of the next
        // step is sent (see fimrh_run::dir::measurements for why that is enough for recovery).
        // The yield first lets an estimator that shares this CPU take its measurements at once.
        std::thread::yield_now();
        measurement_log.append_step(&sent)?;
        if step + 1 == config.steps {
            break;
        }
        measurements.prepare(agents)?;
        let mut chosen = Chosen::new(step, agents);
        let mut latency = None;
        let moves = loop {
            if let Some(all) = chosen.moves() {
                break all;
            }
            let mv = moves.recv(&node, ctx.wait(), ctx.timeout())?;
            if chosen.take(&mv) {
                latency = latency_s(mv.sent_ns);
            } else {
                report.rejected_moves += 1;
                tracing::warn!(
                    step,
                    agent = mv.agent,
                    index = mv.index,
                    got_step = mv.step,
                    "rejected a move"
                );
            }
        };
        log.push(WorldRow {
            step,
            seconds: t0.elapsed().as_secs_f64(),
            move_latency: latency,
        });
        // An infeasible move is a broken protocol: the planner plans feasible moves only.
        world
            .apply(&moves)
            .map_err(|r| ServiceError::Protocol(format!("step {step}: {r}")))?;
    }
    // A failure here is final (exit 3): nothing a restart could mend.
    let files = || -> Result<(), dir::DirError> {
        dir::write_table(&ctx.out, dir::TRAJECTORY, &trajectory)?;
        dir::write_table(&ctx.out, dir::TRUTH, &TruthRow::of(world.sensors()))?;
        dir::write_table(&ctx.out, dir::WORLD_LOG, &log)
    };
    files().map_err(ServiceError::FinalWrite)?;
    // Stay until the run is over, so that the last measurement outlives its publisher.
    control.wait_shutdown(&node, ctx.timeout().max(Duration::from_secs(1)))?;
    Ok(report)
}

/// The moves of one step as they come: one per agent, for this step, an index among the
/// [`fimrh_core::plan::N_MOVES`] moves; anything else is refused.
#[derive(Debug, Clone, PartialEq)]
struct Chosen {
    step: u64,
    moves: Vec<Option<usize>>,
}

impl Chosen {
    /// None chosen yet of step `step`'s `agents` moves.
    fn new(step: usize, agents: usize) -> Self {
        Self {
            step: step as u64,
            moves: vec![None; agents],
        }
    }

    /// Take `mv` if it is a move of this step for an agent that has none yet; false if refused.
    fn take(&mut self, mv: &Move) -> bool {
        let index = mv.index as usize;
        match self.moves.get_mut(mv.agent as usize) {
            Some(slot @ None) if mv.step == self.step && index < fimrh_core::plan::N_MOVES => {
                *slot = Some(index);
                true
            }
            _ => false,
        }
    }

    /// Every agent's move, in agent order, once all have one.
    fn moves(&self) -> Option<Vec<usize>> {
        self.moves.iter().copied().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mv(step: u64, agent: u32, index: u32) -> Move {
        Move {
            step,
            agent,
            index,
            u: [0.0; 3],
            cost: 0.0,
            sent_ns: 0,
        }
    }

    #[test]
    fn a_step_takes_one_valid_move_per_agent_in_any_order() {
        let mut c = Chosen::new(4, 3);
        assert_eq!(c.moves(), None);
        assert!(c.take(&mv(4, 2, 23)));
        assert!(c.take(&mv(4, 0, 0)));
        assert_eq!(c.moves(), None, "agent 1 has not moved");
        assert!(c.take(&mv(4, 1, 7)));
        assert_eq!(c.moves(), Some(vec![0, 7, 23]));
    }

    #[test]
    fn moves_of_another_step_agent_or_index_and_repeats_are_refused() {
        let mut c = Chosen::new(4, 2);
        for bad in [
            mv(3, 0, 1),
            mv(5, 0, 1),
            mv(4, 2, 1),
            mv(4, 0, 24),
            mv(4, u32::MAX, 0),
        ] {
            assert!(!c.take(&bad), "{bad:?}");
        }
        assert!(c.take(&mv(4, 0, 5)));
        assert!(!c.take(&mv(4, 0, 6)), "a second move of agent 0");
        assert!(c.take(&mv(4, 1, 6)));
        assert_eq!(c.moves(), Some(vec![5, 6]));
    }
}
