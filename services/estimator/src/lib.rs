//! The estimator: keeps every measurement, re-estimates θ̂ after each step, and publishes the
//! estimate with the information accumulated at it. It writes estimates.csv and estimator.csv.

use fimrh_core::estimate::Estimator;
use fimrh_core::fisher;
use fimrh_core::model::NodeParams;
use fimrh_core::nalgebra::Vector3;
use fimrh_core::sim;
use fimrh_ipc::{
    node, open_node, wait_until, write_out, Control, Estimate, Measurement, Receiver, RunContext,
    Sender, ServiceError, MAX_AGENTS, MAX_SENSORS,
};
use std::fmt::Write as _;
use std::time::{Duration, Instant};

/// What the estimator did.
#[derive(Debug, Clone, Default)]
pub struct EstimatorReport {
    /// Measurements used.
    pub accepted: usize,
    /// Measurements rejected: non-finite values, wrong sensor count, a step other than the
    /// current one, an unknown agent, or a duplicate.
    pub rejected: usize,
}

/// Run the estimator of `ctx` to the end of its steps.
pub fn run(ctx: &RunContext) -> Result<EstimatorReport, ServiceError> {
    let config = &ctx.config;
    let names = ctx.names();
    let node = open_node(node::ESTIMATOR)?;
    let inbox = Receiver::<Measurement>::open(&node, &names.measurements())?;
    let estimates = Sender::<Estimate>::open(&node, &names.estimates())?;
    let control = Control::open(&node, &names.control())?;
    wait_until(
        &node,
        "the planner to subscribe to estimates",
        ctx.timeout,
        || estimates.subscribers() >= 1,
    )?;

    let agents = config.agents.len();
    let sensors = config.world.sensors;
    let mut report = EstimatorReport::default();
    let mut estimator: Option<Estimator> = None;
    let mut history: Vec<Vec<NodeParams>> = Vec::with_capacity(config.steps);
    let mut log = String::from("step,cost,seconds\n");
    for step in 0..config.steps {
        let mut got: Vec<Option<Measurement>> = vec![None; agents];
        while got.iter().any(Option::is_none) {
            let m = inbox.recv(&node, ctx.wait, ctx.timeout)?;
            let a = m.agent as usize;
            let ok = m.is_valid()
                && m.sensors as usize == sensors
                && m.step == step as u64
                && a < agents
                && got[a].is_none();
            if !ok {
                report.rejected += 1;
                tracing::warn!(
                    step,
                    got_step = m.step,
                    agent = m.agent,
                    "rejected a measurement"
                );
                continue;
            }
            got[a] = Some(m);
        }
        let t0 = Instant::now();
        // Measurements enter in agent order, as in the in-process loop.
        let mut positions = [[0.0; 3]; MAX_AGENTS];
        for (a, m) in got.iter().flatten().enumerate() {
            let est = estimator.get_or_insert_with(|| {
                Estimator::new(
                    sim::estimator_settings(config),
                    m.noise_var[..sensors].to_vec(),
                    config.estimator.prior,
                )
            });
            est.add(Vector3::from(m.position), &m.rss[..sensors]);
            positions[a] = m.position;
            report.accepted += 1;
        }
        let est = estimator
            .as_mut()
            .ok_or_else(|| ServiceError::Protocol("no measurement arrived".into()))?;
        est.update();
        let information = est.information();
        let trace = fisher::a_optimal(&information);
        let seconds = t0.elapsed().as_secs_f64();
        let mut msg = Estimate {
            step: step as u64,
            sensors: sensors as u32,
            agents: agents as u32,
            positions,
            params: [[0.0; 5]; MAX_SENSORS],
            noise_var: [0.0; MAX_SENSORS],
            information: [[0.0; 25]; MAX_SENSORS],
            trace,
            seconds,
        };
        for (j, (p, f)) in est.estimate().iter().zip(&information).enumerate() {
            msg.params[j].copy_from_slice(p.to_vector().as_slice());
            msg.noise_var[j] = est.noise_var()[j];
            for a in 0..5 {
                for b in 0..5 {
                    msg.information[j][5 * a + b] = f[(a, b)];
                }
            }
        }
        estimates.send(&msg)?;
        history.push(est.estimate().to_vec());
        let _ = writeln!(log, "{step},{trace},{seconds}");
    }
    write_out(&ctx.out, "estimates.csv", &sim::estimates_csv(&history))?;
    write_out(&ctx.out, "estimator.csv", &log)?;
    control.wait_shutdown(&node, ctx.timeout.max(Duration::from_secs(1)))?;
    Ok(report)
}
