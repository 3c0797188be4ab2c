//! The estimator: keeps every measurement, re-estimates θ̂ after each step, and publishes the
//! estimate with the information accumulated at it. It writes estimates.csv and estimator.csv
//! (with the fits that stopped at the iteration cap, per step).
//!
//! A restarted estimator first replays the run's measurement log (written by the world), so it
//! continues with exactly the state an unfaulted one would have, and re-sends its last estimate
//! in case the planner is waiting for it.

use fimrh_core::closed_loop::{EstimatorRole, TrajectoryPoint};
use fimrh_core::config::{limits, Config, RoleHost};
use fimrh_core::fisher;
use fimrh_core::model::NodeParams;
use fimrh_core::nalgebra::Vector3;
use fimrh_ipc::wire;
use fimrh_ipc::{
    clock_ns, latency_s, node, open_node, wait_until, Control, Estimate, IpcError, Measurement,
    Receiver, Sender, MAX_AGENTS,
};
use fimrh_run::dir::{self, measurements::read_steps, EstimateRow, EstimatorRow};
use fimrh_run::{RunContext, ServiceError};
use std::time::{Duration, Instant};

/// What the estimator did.
#[derive(Debug, Clone, Default)]
pub struct EstimatorReport {
    /// Measurements used.
    pub accepted: usize,
    /// Measurements rejected (each with a warning that says why): a value outside the limits
    /// of every measurement (non-finite among them), wrong sensor count, a step other than the
    /// current one, an unknown agent, or a duplicate. A rejected measurement is dropped and the
    /// run goes on: its step waits for a valid one of that agent, up to `runtime.timeout_s`.
    pub rejected: usize,
    /// True if the measurement log had steps before this process subscribed (a restart).
    pub restarted: bool,
    /// Steps rebuilt from the run's measurement log at start.
    pub replayed_steps: usize,
    /// Seconds the replay took.
    pub replay_seconds: f64,
}

/// Run the estimator of `ctx` to the end of its steps.
pub fn run(ctx: &RunContext) -> Result<EstimatorReport, ServiceError> {
    let config = &ctx.config;
    let names = ctx.names();
    ctx.start_pool();
    ctx.pin_pipeline()?;
    let node = open_node(node::ESTIMATOR)?;
    let (agents, sensors) = (config.agents.len(), config.world.sensors);
    // Steps logged before this process subscribed: it is a restart (or a late start).
    let before = read_steps(&ctx.out, &ctx.run_id, agents, sensors)?.len();
    let inbox = Receiver::<Measurement>::open(&node, &names.measurements())?;
    let estimates = Sender::<Estimate>::open(&node, &names.estimates())?;
    let control = Control::open(&node, &names.control())?;
    wait_until(
        &node,
        "the planner to subscribe to estimates",
        ctx.timeout(),
        || estimates.subscribers() >= 1,
    )?;

    let mut report = EstimatorReport {
        restarted: before > 0,
        ..EstimatorReport::default()
    };
    let mut state = State {
        estimator: None,
        positions: [[0.0; 3]; MAX_AGENTS],
        agents: 0,
        information: Vec::new(),
        trace: f64::NAN,
        seconds: 0.0,
        capped: 0,
        history: Vec::with_capacity(config.steps),
        log: Vec::with_capacity(config.steps),
        trajectory: Vec::new(),
    };
    estimates.prepare(1)?;
    // Recovery: the subscriber exists now, so whatever the world sends from now on arrives
    // here, and what it sent before is in its log or about to be (it logs right after sending,
    // before the next step).
    let mut step = 0;
    catch_up(ctx, &mut state, &mut step, &mut report, &estimates)?;
    let mut got: Vec<Option<Measurement>> = vec![None; agents];
    let mut heard = false;
    let started = Instant::now();
    while step < config.steps {
        if got.iter().all(Option::is_some) {
            let ms: Vec<&Measurement> = got.iter().flatten().collect();
            let latency = state.update(config, &ms)?;
            report.accepted += ms.len();
            let done = step;
            step += 1;
            if step == config.steps {
                // Written before the last estimate goes out: once the planner has it, the run
                // may end at any moment.
                state.log_step(done, latency);
                state.write(ctx)?;
            }
            estimates.send_with(|msg| state.fill(done, msg))?;
            got.fill(None);
            if step < config.steps {
                // Off the way to the planner: a planner on this CPU goes first, then the row is
                // logged and the next sample loaned.
                std::thread::yield_now();
                state.log_step(done, latency);
                estimates.prepare(1)?;
            }
            continue;
        }
        // Until the world is heard from, a step it sent before this process subscribed may
        // still be on its way into the log: look again whenever it is silent.
        let slice = if heard { ctx.timeout() } else { LOG_RECHECK };
        let m = match inbox.recv(&node, ctx.wait(), slice) {
            Ok(m) => m,
            Err(IpcError::Timeout { .. }) if !heard && started.elapsed() < ctx.timeout() => {
                catch_up(ctx, &mut state, &mut step, &mut report, &estimates)?;
                continue;
            }
            Err(e) => {
                state.keep_steps_done(ctx);
                return Err(e.into());
            }
        };
        let first = !heard;
        heard = true;
        if first && m.is_valid() && m.step > step as u64 {
            // The steps before it were sent before this process subscribed, and are logged.
            catch_up(ctx, &mut state, &mut step, &mut report, &estimates)?;
            if (step as u64) < m.step {
                return Err(ServiceError::Protocol(format!(
                    "a measurement of step {} arrived, but the measurement log holds only {step} \
                     steps",
                    m.step
                )));
            }
        }
        if m.is_valid() && m.step < step as u64 && report.replayed_steps > 0 {
            // Sent before the restart and replayed from the log already.
            continue;
        }
        if let Err(why) = check(&m, step, sensors, &got) {
            // Dropped: the step waits for a valid measurement of that agent (the world may send
            // one), up to runtime.timeout_s.
            report.rejected += 1;
            tracing::warn!(
                step,
                got_step = m.step,
                agent = m.agent,
                "rejected a measurement: {why}"
            );
            continue;
        }
        got[m.agent as usize] = Some(m);
    }
    control.wait_shutdown(&node, ctx.timeout().max(Duration::from_secs(1)))?;
    Ok(report)
}

/// Why the estimator at step `step`, with the measurements `got` of that step so far (one slot
/// per agent), does not take `m` from the world: a step other than the current one, an agent
/// beyond the run's, a second measurement of an agent, a sensor count other than the config's,
/// or a value outside the limits of every measurement ([`limits::check_measurement`]: non-finite
/// values among them). The reason names the field, the value and the limit.
fn check(
    m: &Measurement,
    step: usize,
    sensors: usize,
    got: &[Option<Measurement>],
) -> Result<(), String> {
    let a = m.agent as usize;
    if m.step != step as u64 {
        return Err(format!(
            "it is of step {}, but the estimator is at step {step}",
            m.step
        ));
    }
    match got.get(a) {
        None => {
            return Err(format!(
                "agent {a} is not one of the run's {} agents",
                got.len()
            ))
        }
        Some(Some(_)) => return Err(format!("a second measurement of agent {a} at step {step}")),
        Some(None) => {}
    }
    if m.sensors as usize != sensors {
        return Err(format!(
            "it has {} sensors, but the run has {sensors}",
            m.sensors
        ));
    }
    limits::check_measurement(&m.position, &m.rss[..sensors], &m.noise_var[..sensors])
        .map_err(|e| e.to_string())
}

/// How often a starting estimator looks at the measurement log again while the world is silent.
const LOG_RECHECK: Duration = Duration::from_millis(20);

/// Replay the complete steps of the run's measurement log from `step` on, and send the last
/// estimate (the planner may be waiting for it).
fn catch_up(
    ctx: &RunContext,
    state: &mut State,
    step: &mut usize,
    report: &mut EstimatorReport,
    estimates: &Sender<Estimate>,
) -> Result<(), ServiceError> {
    let config = &ctx.config;
    let logged = read_steps(
        &ctx.out,
        &ctx.run_id,
        config.agents.len(),
        config.world.sensors,
    )?;
    let t0 = Instant::now();
    let mut last = None;
    for ms in logged.iter().take(config.steps).skip(*step) {
        let refs: Vec<&Measurement> = ms.iter().collect();
        let latency = state.update(config, &refs)?;
        state.log_step(*step, latency);
        last = Some(*step);
        report.accepted += ms.len();
        report.replayed_steps += 1;
        *step += 1;
    }
    report.replay_seconds += t0.elapsed().as_secs_f64();
    if let Some(done) = last {
        if *step == config.steps {
            state.write(ctx)?;
        }
        estimates.send_with(|msg| state.fill(done, msg))?;
    }
    Ok(())
}

/// The estimator's state across steps.
struct State {
    estimator: Option<EstimatorRole>,
    /// Where each agent measured at the last step.
    positions: [[f64; 3]; MAX_AGENTS],
    /// Agents of the last step.
    agents: usize,
    /// Information per sensor at the last step's θ̂.
    information: Vec<fisher::Block>,
    /// tr(F⁻¹) at the last step's θ̂.
    trace: f64,
    /// Seconds the last update took.
    seconds: f64,
    /// Sensors whose fit stopped at the iteration cap in the last update.
    capped: usize,
    /// θ̂ after each step.
    history: Vec<Vec<NodeParams>>,
    /// estimator.csv.
    log: Vec<EstimatorRow>,
    /// Where every measurement was taken (trajectory.csv, which the estimator writes when the
    /// world is an external program).
    trajectory: Vec<TrajectoryPoint>,
}

impl State {
    /// Write estimates.csv and estimator.csv (and trajectory.csv, if the world is external). A
    /// failure is [`ServiceError::FinalWrite`]: the launcher does not restart the estimator for
    /// it (a restart would replay the run and fail the same way).
    fn write(&self, ctx: &RunContext) -> Result<(), ServiceError> {
        let write = || -> Result<(), dir::DirError> {
            dir::write_table(&ctx.out, dir::ESTIMATES, &EstimateRow::of(&self.history))?;
            dir::write_table(&ctx.out, dir::ESTIMATOR_LOG, &self.log)?;
            if ctx.config.runtime.world == RoleHost::External {
                dir::write_table(&ctx.out, dir::TRAJECTORY, &self.trajectory)?;
            }
            Ok(())
        };
        write().map_err(ServiceError::FinalWrite)
    }

    /// In a run with an external role, write the files of the steps done when the run ends
    /// early (the launcher stopped it because that role died, or its peer went silent): they
    /// are the only record of those steps (an external world writes no measurement log). A
    /// failure to write them is said, not returned: the error that ended the run is the news.
    fn keep_steps_done(&self, ctx: &RunContext) {
        let r = &ctx.config.runtime;
        let external = r.world == RoleHost::External || r.planner == RoleHost::External;
        if external && !self.history.is_empty() {
            if let Err(e) = self.write(ctx) {
                fimrh_run::say!("{e}");
            }
        }
    }

    /// Add one step's measurements (in agent order, as the in-process loop does) and
    /// re-estimate. Returns the latency of the measurement that completed the step (none if
    /// replayed).
    fn update(
        &mut self,
        config: &Config,
        ms: &[&Measurement],
    ) -> Result<Option<f64>, ServiceError> {
        let sensors = config.world.sensors;
        let latency = ms
            .iter()
            .filter_map(|m| latency_s(m.sent_ns))
            .reduce(f64::min);
        let t0 = Instant::now();
        let first = ms
            .first()
            .ok_or_else(|| ServiceError::Protocol("no measurement arrived".into()))?;
        let role = self
            .estimator
            .get_or_insert_with(|| EstimatorRole::new(config, first.noise_var[..sensors].to_vec()));
        let step = self.history.len();
        for (a, m) in ms.iter().enumerate() {
            self.positions[a] = m.position;
            if config.runtime.world == RoleHost::External {
                self.trajectory.push(TrajectoryPoint {
                    step,
                    agent: a,
                    position: Vector3::from(m.position),
                });
            }
        }
        self.agents = ms.len();
        let e = role.step(
            ms.iter()
                .map(|m| (Vector3::from(m.position), &m.rss[..sensors])),
        );
        self.information = e.information;
        self.trace = e.cost;
        self.capped = e.capped;
        self.seconds = t0.elapsed().as_secs_f64();
        self.history.push(e.params);
        Ok(latency)
    }

    /// Write the estimate of the last [`State::update`] into `msg`, which holds zeros (the
    /// rows of unused sensors and agents stay so), and stamp it.
    fn fill(&self, step: usize, msg: &mut Estimate) {
        msg.step = step as u64;
        msg.agents = self.agents as u32;
        msg.positions = self.positions;
        msg.trace = self.trace;
        msg.seconds = self.seconds;
        if let (Some(est), Some(theta)) = (&self.estimator, self.history.last()) {
            msg.sensors = theta.len() as u32;
            let rows = theta.iter().zip(&self.information).zip(est.noise_var());
            for (j, ((p, f), nv)) in rows.enumerate() {
                wire::fill_node(msg, j, p, *nv, f);
            }
        }
        msg.sent_ns = clock_ns();
    }

    /// The estimator.csv row of the last update, as step `step`.
    fn log_step(&mut self, step: usize, latency: Option<f64>) {
        self.log.push(EstimatorRow {
            step,
            cost: self.trace,
            seconds: self.seconds,
            measurement_latency: latency,
            capped: self.capped,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fimrh_ipc::MAX_SENSORS;

    /// A measurement of 5 sensors at step 3 by agent 1, inside every limit.
    fn good() -> Measurement {
        Measurement {
            step: 3,
            agent: 1,
            sensors: 5,
            position: [10.0, -50.0, 40.0],
            rss: [-45.0; MAX_SENSORS],
            noise_var: [3.0; MAX_SENSORS],
            sent_ns: 0,
        }
    }

    fn why(m: &Measurement, got: &[Option<Measurement>]) -> String {
        check(m, 3, 5, got).expect_err("rejected")
    }

    #[test]
    fn a_measurement_is_taken_only_at_its_step_once_per_agent_and_inside_the_limits() {
        let none = [None, None];
        assert_eq!(check(&good(), 3, 5, &none), Ok(()));
        // At the edges of the limits it is taken.
        let mut edge = good();
        edge.position = [-1e10, 1e10, 1e6];
        edge.rss[..5].copy_from_slice(&[-1e6, 1e6, 0.0, -45.0, -45.0]);
        edge.noise_var[..5].copy_from_slice(&[1e-6, 1e6, 3.0, 3.0, 3.0]);
        assert_eq!(check(&edge, 3, 5, &none), Ok(()));
        // Unused slots beyond the run's sensors are not looked at.
        let mut tail = good();
        tail.rss[5] = f64::NAN;
        tail.noise_var[5] = 0.0;
        assert_eq!(check(&tail, 3, 5, &none), Ok(()));

        let mut m = good();
        m.step = 2;
        assert_eq!(
            why(&m, &none),
            "it is of step 2, but the estimator is at step 3"
        );
        let mut m = good();
        m.agent = 2;
        assert_eq!(why(&m, &none), "agent 2 is not one of the run's 2 agents");
        assert_eq!(
            why(&good(), &[None, Some(good())]),
            "a second measurement of agent 1 at step 3"
        );
        let mut m = good();
        m.sensors = 4;
        assert_eq!(why(&m, &none), "it has 4 sensors, but the run has 5");
        m.sensors = 0;
        assert_eq!(why(&m, &none), "it has 0 sensors, but the run has 5");
    }

    #[test]
    fn a_value_beyond_its_limit_is_named_with_the_limit() {
        let none = [None, None];
        let mut m = good();
        m.rss[3] = 1e306;
        assert_eq!(
            why(&m, &none),
            "rss[3]: an RSS (dB) must be in [-1e6, 1e6], got 1e306"
        );
        let mut m = good();
        m.rss[0] = f64::NAN;
        assert_eq!(
            why(&m, &none),
            "rss[0]: an RSS (dB) must be in [-1e6, 1e6], got NaN"
        );
        let mut m = good();
        m.noise_var[4] = 1e-310;
        assert_eq!(
            why(&m, &none),
            "noise_var[4]: σ² (dB²) must be in [1e-6, 1e6], got 1e-310"
        );
        let mut m = good();
        m.position[0] = 1e300;
        let w = why(&m, &none);
        assert!(
            w.starts_with("position.x: a measurement position's coordinate (m) must be in [")
                && w.ends_with("got 1e300"),
            "{w}"
        );
        let mut m = good();
        m.position[2] = f64::INFINITY;
        assert!(why(&m, &none).starts_with("position.z: "));
    }
}
