//! The planner coordinator.

use crate::{nodes_from_wire, problem_message, JOBS_IN_FLIGHT};
use fimrh_core::nalgebra::Vector3;
use fimrh_core::plan::{self, better, Best, Method, Plan, PlanProblem, SearchStats, SearchTree};
use fimrh_core::scenario::{self, Stream};
use fimrh_core::sim;
use fimrh_core::team;
use fimrh_ipc::{
    node, open_node, wait_until, write_out, Control, Estimate, Job, JobResult, Move, Problem,
    Receiver, RunContext, Sender, ServiceError, WirePlan, MAX_HORIZON,
};
use std::fmt::Write as _;
use std::time::Instant;

/// What the coordinator did.
#[derive(Debug, Clone, Default)]
pub struct CoordinatorReport {
    /// Planning steps.
    pub plans: usize,
    /// Jobs handed out.
    pub jobs: usize,
    /// Messages rejected (estimates or results that break the protocol).
    pub rejected: usize,
    /// Search counts over the run.
    pub search: SearchStats,
}

struct Pool {
    problems: Sender<Problem>,
    jobs: Vec<Sender<Job>>,
    results: Receiver<JobResult>,
}

/// Run the coordinator of `ctx` with a pool of `workers` worker processes (0: plan in place).
pub fn run(ctx: &RunContext, workers: usize) -> Result<CoordinatorReport, ServiceError> {
    let config = &ctx.config;
    let names = ctx.names();
    let node = open_node(node::COORDINATOR)?;
    let estimates = Receiver::<Estimate>::open(&node, &names.estimates())?;
    let moves = Sender::<Move>::open(&node, &names.moves())?;
    let control = Control::open(&node, &names.control())?;
    let pool = Pool {
        problems: Sender::open(&node, &names.problems())?,
        jobs: (0..workers)
            .map(|k| Sender::open(&node, &names.jobs(k)))
            .collect::<Result<_, _>>()?,
        results: Receiver::open(&node, &names.results())?,
    };
    wait_until(
        &node,
        "the world and every worker to connect",
        ctx.timeout,
        || {
            moves.subscribers() >= 1
                && pool.problems.subscribers() >= workers
                && pool.jobs.iter().all(|j| j.subscribers() >= 1)
                && pool.results.publishers() >= workers
        },
    )?;

    let mut report = CoordinatorReport::default();
    let mut rng = scenario::rng(config.seed, ctx.realization, Stream::Planner);
    let mut seq = 0u64;
    let mut log = String::from("step,agent,seconds,cost,leaves,leaves_skipped,subtrees_pruned\n");
    let agents = config.agents.len();
    let mut step = 0usize;
    while step < config.steps {
        let e = estimates.recv(&node, ctx.wait, ctx.timeout)?;
        if e.step != step as u64
            || e.agents as usize != agents
            || e.sensors as usize != config.world.sensors
        {
            report.rejected += 1;
            tracing::warn!(step, got = e.step, "rejected an estimate");
            continue;
        }
        if step + 1 == config.steps {
            break;
        }
        let n = e.sensors as usize;
        let (params, info) = nodes_from_wire(&e.params, &e.information, n);
        let t0 = Instant::now();
        let problems: Vec<PlanProblem> = (0..agents)
            .map(|a| {
                sim::plan_problem(
                    config,
                    config.planner.method,
                    step + 1,
                    Vector3::from(e.positions[a]),
                    &params,
                    &e.noise_var[..n],
                    &info,
                )
            })
            .collect();
        let mut agent_of = 0usize;
        let plans = team::plan_team(
            &problems,
            config.planner.coordination,
            config.planner.rounds,
            |problem| {
                let pooled = matches!(problem.settings.method, Method::Dp | Method::DpS)
                    && workers > 0
                    && problem.settings.deadline.is_none()
                    && !plan::split_prefixes(problem.settings.horizon).is_empty();
                let agent = agent_of % agents;
                agent_of += 1;
                if pooled {
                    seq += 1;
                    distributed(ctx, &node, &pool, problem, seq, agent, &mut report)
                } else {
                    plan::plan(problem, &mut rng).map_err(ServiceError::from)
                }
            },
        )?;
        let seconds = t0.elapsed().as_secs_f64();
        for (agent, p) in plans.iter().enumerate() {
            let index = p.moves[0];
            let u = problems[agent].moves.delta(index);
            moves.send(&Move {
                step: step as u64,
                agent: agent as u32,
                index: index as u32,
                u: [u.x, u.y, u.z],
                cost: p.cost,
            })?;
            report.plans += 1;
            report.search.merge(&p.stats);
            let st = p.stats;
            // The step's planning time is logged once, on agent 0's row.
            let secs = if agent == 0 { seconds } else { 0.0 };
            let _ = writeln!(
                log,
                "{step},{agent},{secs},{},{},{},{}",
                p.cost, st.leaves, st.leaves_skipped, st.subtrees_pruned
            );
        }
        step += 1;
    }
    write_out(&ctx.out, "planner.csv", &log)?;
    control.shutdown()?;
    Ok(report)
}

/// The exact search of `problem` over the pool: the same result as [`plan::plan`].
fn distributed(
    ctx: &RunContext,
    node: &fimrh_ipc::Node,
    pool: &Pool,
    problem: &PlanProblem,
    seq: u64,
    agent: usize,
    report: &mut CoordinatorReport,
) -> Result<Plan, ServiceError> {
    let tree = SearchTree::new(problem, problem.settings.horizon)?;
    let incumbent = plan::exact_incumbent(&tree, &problem.settings)?;
    let mut stats = incumbent.map(|i| i.1).unwrap_or_default();
    let mut best: Option<Best> = incumbent.map(|i| i.0);
    let prefixes = plan::split_prefixes(tree.horizon());
    pool.problems.send(&problem_message(seq, agent, problem))?;
    let mut next = 0usize;
    let mut done = vec![false; prefixes.len()];
    let mut outstanding = 0usize;
    let job = |id: usize, best: &Option<Best>| {
        let mut prefix = [0u8; MAX_HORIZON];
        prefix[..prefixes[id].len()].copy_from_slice(&prefixes[id]);
        Job {
            seq,
            id: id as u32,
            prefix_len: prefixes[id].len() as u32,
            prefix,
            incumbent: WirePlan::from_best(*best),
        }
    };
    for _ in 0..JOBS_IN_FLIGHT {
        for sender in &pool.jobs {
            if next < prefixes.len() {
                sender.send(&job(next, &best))?;
                next += 1;
                outstanding += 1;
            }
        }
    }
    while outstanding > 0 {
        let r = pool.results.recv(node, ctx.wait, ctx.timeout)?;
        let id = r.id as usize;
        if r.seq != seq || id >= prefixes.len() || done[id] || r.worker as usize >= pool.jobs.len()
        {
            report.rejected += 1;
            tracing::warn!(seq, got_seq = r.seq, id, "rejected a job result");
            continue;
        }
        done[id] = true;
        outstanding -= 1;
        best = better(best, r.best.to_best());
        stats.merge(&SearchStats {
            leaves: r.leaves,
            leaves_skipped: r.leaves_skipped,
            subtrees_pruned: r.subtrees_pruned,
        });
        if next < prefixes.len() {
            pool.jobs[r.worker as usize].send(&job(next, &best))?;
            next += 1;
            outstanding += 1;
        }
    }
    report.jobs += prefixes.len();
    let b = best.ok_or_else(|| ServiceError::Protocol("the pool found no plan".into()))?;
    Ok(Plan {
        moves: b.moves().iter().map(|&m| m as usize).collect(),
        cost: b.cost,
        stats,
        gap: None,
    })
}
