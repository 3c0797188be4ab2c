//! The planner coordinator.

use crate::book::{Answer, JobBook};
use fimrh_core::closed_loop::PlannerRole;
use fimrh_core::config::NoWorkers;
use fimrh_core::fisher::Block;
use fimrh_core::model::NodeParams;
use fimrh_core::nalgebra::Vector3;
use fimrh_core::plan::{
    self, better, Best, Method, Plan, PlanError, PlanProblem, PlannerSettings, SearchStats,
    SearchTree,
};
use fimrh_core::team::{self, TeamSolver};
use fimrh_ipc::wire::nodes_from_wire;
use fimrh_ipc::{
    check_signal, cleanup_dead_nodes, clock_ns, latency_s, node, open_node, wait_until, Backlog,
    Control, Estimate, IpcError, Job, JobResult, LiveNodes, Move, Polling, Problem, Receiver,
    Sender, UniqueNodeId, WirePlan, MAX_AGENTS, MAX_DEPTH, MAX_SENSORS,
};
use fimrh_run::dir::{self, PlannerRow};
use fimrh_run::{say, RunContext, ServiceError};
use rand_chacha::ChaCha8Rng;
use std::time::{Duration, Instant};

/// What the coordinator did.
#[derive(Debug, Clone, Default)]
pub struct CoordinatorReport {
    /// Planning steps.
    pub plans: usize,
    /// Jobs handed out.
    pub jobs: usize,
    /// Messages rejected (estimates or results that break the protocol).
    pub rejected: usize,
    /// Answers ignored as stale: a job answered twice (dealt again after a worker was lost), or
    /// an estimate re-sent by a restarted estimator.
    pub stale: usize,
    /// Times a worker was found dead (or replaced by a restarted process).
    pub worker_losses: usize,
    /// Jobs dealt again because their worker was lost.
    pub reassigned: usize,
    /// Times a live worker sat on a job far longer than the others took (stopped, hung or
    /// starved of CPU), so that its jobs were dealt again.
    pub slow_workers: usize,
    /// Jobs dealt again because their worker was slow.
    pub redealt: usize,
    /// Subtrees the coordinator searched itself, with no worker alive.
    pub searched_in_place: usize,
    /// The longest wait for an estimate after the moves went out (seconds), and its step.
    pub longest_estimate_wait: (f64, usize),
    /// Search counts over the run.
    pub search: SearchStats,
}

struct Pool {
    problems: Sender<Problem>,
    jobs: Vec<Sender<Job>>,
    results: Receiver<JobResult>,
}

/// Run the coordinator of `ctx` with a pool of `runtime.workers` worker processes (0: plan in
/// place), and `pool.remote` slots more for workers on other hosts.
///
/// A remote slot is served on this host by the gateway (fimrh-remote), which holds a node with
/// the slot's job channel while a remote worker occupies it: to the coordinator it is a worker
/// like any other, which dies when its remote worker leaves. The coordinator waits at start for
/// the local workers, and for the gateway when there are remote slots; for the remote workers
/// only with `pool.wait`.
pub fn run(ctx: &RunContext) -> Result<CoordinatorReport, ServiceError> {
    let config = &ctx.config;
    let local = config.runtime.workers;
    let remote = config.pool.remote;
    let workers = local + remote;
    // The gateway subscribes to the problems and publishes results like one more worker.
    let peers = local + usize::from(remote > 0);
    let names = ctx.names();
    ctx.start_pool();
    ctx.pin_pipeline()?;
    let node = open_node(node::COORDINATOR)?;
    // With spin, the coordinator polls for an estimate only once the world has nudged it, after
    // its measurements went out (see Polling).
    let estimates =
        Receiver::<Estimate>::open(&node, &names.estimates())?.with_polling(Polling::WhenNudged);
    let moves = Sender::<Move>::open(&node, &names.moves())?;
    let control = Control::open(&node, &names.control())?;
    let pool = Pool {
        // A worker that stopped reading (stopped, hung) must not stall the problem broadcast.
        problems: Sender::open_with(&node, &names.problems(), Backlog::Newest)?,
        jobs: (0..workers)
            .map(|k| Sender::open(&node, &names.jobs(k)))
            .collect::<Result<_, _>>()?,
        results: Receiver::open(&node, &names.results())?,
    };
    let waited_for = if config.pool.wait { workers } else { local };
    wait_until(
        &node,
        if config.pool.wait {
            "the world, every local worker and every remote worker to connect"
        } else {
            "the world and every worker to connect"
        },
        ctx.timeout(),
        || {
            moves.subscribers() >= 1
                && pool.problems.subscribers() >= peers
                && pool.jobs[..waited_for].iter().all(|j| j.subscribers() >= 1)
                && pool.results.publishers() >= peers
        },
    )?;

    let mut report = CoordinatorReport::default();
    let mut planner = PlannerRole::new(config, config.planner.method, ctx.realization);
    let mut seq = 0u64;
    let mut log: Vec<PlannerRow> = Vec::with_capacity(config.steps * config.agents.len());
    let agents = config.agents.len();
    let mut step = 0usize;
    let mut pool_workers = Workers {
        slots: (0..workers).map(|_| Slot::default()).collect(),
        last_scan: None,
    };
    let mut waiting_since = Instant::now();
    moves.prepare(agents)?;
    while step < config.steps {
        let e = estimates.recv_map(&node, ctx.wait(), ctx.timeout(), Received::of)?;
        let latency = latency_s(e.sent_ns);
        if e.step < step as u64 {
            // Re-sent by a restarted estimator.
            report.stale += 1;
            continue;
        }
        let waited = waiting_since.elapsed().as_secs_f64();
        if step > 0 && waited > report.longest_estimate_wait.0 {
            report.longest_estimate_wait = (waited, step);
        }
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
        let t0 = Instant::now();
        let positions: Vec<Vector3<f64>> = e.positions[..agents]
            .iter()
            .map(|&x| Vector3::from(x))
            .collect();
        let problems = planner.problems(step + 1, &positions, &e.params, &e.noise_var, &e.info);
        let plans = planner.plan(
            &problems,
            &mut PoolSolver {
                ctx,
                node: &node,
                pool: &pool,
                workers: &mut pool_workers,
                report: &mut report,
                seq: &mut seq,
                agent_of: 0,
                agents,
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
                sent_ns: clock_ns(),
            })?;
        }
        // Off the way to the world: a world on this CPU goes first, then the step is logged
        // and the next samples loaned.
        std::thread::yield_now();
        moves.prepare(agents)?;
        let costs = planner.costs(&plans);
        for (agent, p) in plans.iter().enumerate() {
            report.plans += 1;
            report.search.merge(&p.stats);
            let st = p.stats;
            // The step's planning time and the estimate's latency are logged once, on agent
            // 0's row.
            let (secs, latency, costs) = if agent == 0 {
                (seconds, latency, costs)
            } else {
                (0.0, None, None)
            };
            log.push(PlannerRow {
                step,
                agent,
                seconds: secs,
                cost: p.cost,
                leaves: st.leaves,
                leaves_skipped: st.leaves_skipped,
                subtrees_pruned: st.subtrees_pruned,
                estimate_latency: latency,
                gap: p.gap,
                cost_at_estimate: costs.map(|c| c.at_estimate),
                cost_at_truth: costs.and_then(|c| c.at_truth),
            });
        }
        step += 1;
        waiting_since = Instant::now();
    }
    dir::write_table(&ctx.out, dir::PLANNER_LOG, &log)?;
    control.shutdown()?;
    Ok(report)
}

/// The coordinator's planners: the exact searches over the worker pool, the rest in place.
struct PoolSolver<'a> {
    ctx: &'a RunContext,
    node: &'a fimrh_ipc::Node,
    pool: &'a Pool,
    workers: &'a mut Workers,
    report: &'a mut CoordinatorReport,
    seq: &'a mut u64,
    /// Problems planned so far in this step (the agent of the next one, modulo `agents`).
    agent_of: usize,
    agents: usize,
}

impl PoolSolver<'_> {
    /// True if the pool searches a tree of depth `depth` with these settings: exact methods,
    /// workers, and a tree deep enough to split (with a deadline too: every job then carries the
    /// time left).
    fn pooled(&self, settings: &PlannerSettings, depth: usize) -> bool {
        matches!(settings.method, Method::Dp | Method::DpS)
            && !self.workers.slots.is_empty()
            && !plan::split_prefixes(depth).is_empty()
    }
}

impl TeamSolver for PoolSolver<'_> {
    type Error = ServiceError;

    fn plan(&mut self, problem: &PlanProblem, rng: &mut ChaCha8Rng) -> Result<Plan, ServiceError> {
        let agent = self.agent_of % self.agents.max(1);
        self.agent_of += 1;
        if !self.pooled(&problem.settings, problem.settings.horizon) {
            return Ok(plan::plan(problem, rng)?);
        }
        *self.seq += 1;
        distributed(
            self.ctx,
            self.node,
            self.pool,
            self.workers,
            std::slice::from_ref(problem),
            *self.seq,
            agent,
            self.report,
        )
    }

    fn joint(&mut self, team: &[PlanProblem]) -> Result<Vec<Plan>, ServiceError> {
        let exact = team::exact_team(team);
        let Some(first) = exact.first() else {
            return Ok(Vec::new());
        };
        if !self.pooled(&first.settings, team.len() * first.settings.horizon) {
            return Ok(team::joint_search(team)?);
        }
        *self.seq += 1;
        let found = distributed(
            self.ctx,
            self.node,
            self.pool,
            self.workers,
            &exact,
            *self.seq,
            0,
            self.report,
        )?;
        Ok(team::split_team_plan(team, &found))
    }
}

/// What the coordinator takes from an estimate: the used part only, read in place.
struct Received {
    step: u64,
    agents: u32,
    sensors: u32,
    sent_ns: u64,
    positions: [[f64; 3]; MAX_AGENTS],
    params: Vec<NodeParams>,
    info: Vec<Block>,
    noise_var: Vec<f64>,
}

impl Received {
    fn of(e: &Estimate) -> Self {
        let n = (e.sensors as usize).min(MAX_SENSORS);
        let (params, info) = nodes_from_wire(&e.params, &e.information, n);
        Self {
            step: e.step,
            agents: e.agents,
            sensors: e.sensors,
            sent_ns: e.sent_ns,
            positions: e.positions,
            params,
            info,
            noise_var: e.noise_var[..n].to_vec(),
        }
    }
}

/// Silence from every worker after which the coordinator looks for dead ones.
const SCAN_EVERY: Duration = Duration::from_millis(20);
/// Longest time between two looks for dead workers while answers keep coming.
const FULL_SCAN_EVERY: Duration = Duration::from_millis(200);

/// The pool's workers as the coordinator sees them.
#[derive(Debug)]
struct Workers {
    slots: Vec<Slot>,
    /// When liveness was last looked at.
    last_scan: Option<Instant>,
}

/// One worker's place in the pool, from search to search (what it holds within one search is
/// the [`JobBook`]'s).
#[derive(Debug, Default)]
struct Slot {
    /// The live node serving this worker's job channel at the last scan.
    node: Option<UniqueNodeId>,
    /// The node that has been sent the current problem.
    has_problem: Option<UniqueNodeId>,
    /// It sat on a job far longer than the others took, in the last search, and has not
    /// answered since: it gets no new job until it does.
    slow: bool,
}

/// The exact search of `team` over the pool — one agent's problem, or the joint search of a team
/// (every agent's moves in one tree, agent 0's first) — with the same result as the search in
/// place ([`plan::plan`], [`team::joint_search`]), whichever workers answer, die or come back
/// during the search; the plan holds every agent's moves. A worker that dies has its unanswered
/// jobs dealt again; with no worker left, the coordinator searches the rest itself or stops
/// (`on_no_workers`).
///
/// The problem goes out first and the jobs right after it. Each worker builds the tree and works
/// out the beam incumbent itself (the same one everywhere), so nothing serial is left here: the
/// coordinator building the tree and the incumbent before dealing was a large part of a short
/// step.
#[allow(clippy::too_many_arguments)]
fn distributed(
    ctx: &RunContext,
    node: &fimrh_ipc::Node,
    pool: &Pool,
    workers: &mut Workers,
    team: &[PlanProblem],
    seq: u64,
    agent: usize,
    report: &mut CoordinatorReport,
) -> Result<Plan, ServiceError> {
    let problem = team
        .first()
        .ok_or_else(|| ServiceError::Protocol("a search with no problem".into()))?;
    let steps = problem.settings.horizon;
    let prefixes = plan::split_prefixes(team.len() * steps);
    let message = Problem::of(seq, agent, team);
    for slot in workers.slots.iter_mut() {
        slot.has_problem = None;
    }
    let alive: Vec<bool> = workers.slots.iter().map(|s| s.node.is_some()).collect();
    let slow: Vec<bool> = workers.slots.iter().map(|s| s.slow).collect();
    let mut book = JobBook::new(prefixes.len(), &alive, &slow);
    let mut stats = SearchStats::default();
    let mut best: Option<Best> = None;
    // Built only if the coordinator has to search itself (or bound what nobody searched).
    let mut tree: Option<SearchTree> = None;
    // With a deadline: when the search stops, and the least lower bound of the subtrees left
    // unfinished (the certified gap is the best cost minus it).
    let deadline = problem.settings.deadline.map(|d| Instant::now() + d);
    let mut open_bound = f64::INFINITY;
    let mut unfinished = false;
    let job = |id: usize, best: &Option<Best>| {
        let mut prefix = [0u8; MAX_DEPTH];
        prefix[..prefixes[id].len()].copy_from_slice(&prefixes[id]);
        let budget_ns = deadline.map_or(0, |t| {
            let left = t.saturating_duration_since(Instant::now()).as_nanos();
            u64::try_from(left).unwrap_or(u64::MAX).max(1)
        });
        Job {
            seq,
            id: id as u32,
            prefix_len: prefixes[id].len() as u32,
            prefix,
            incumbent: WirePlan::from_best(*best),
            budget_ns,
        }
    };
    let mut silent = false;
    let mut patience = fimrh_ipc::Patience::new(ctx.timeout());
    let result = loop {
        // A run that is told to stop stops searching (its workers leave too, and are not
        // lost workers to work around).
        check_signal(node)?;
        // Liveness is looked at when no answer came for SCAN_EVERY, and at least every
        // FULL_SCAN_EVERY (a scan lists every node on the host, which is not cheap).
        if silent
            || workers
                .last_scan
                .is_none_or(|t| t.elapsed() >= FULL_SCAN_EVERY)
        {
            scan(node, pool, &mut workers.slots, &mut book, report);
            workers.last_scan = Some(Instant::now());
            silent = false;
        }
        let slots = &mut workers.slots;
        if deadline.is_some_and(|t| Instant::now() >= t) {
            // Past the deadline nothing more is dealt: what is left stays unsearched.
            book.abandon_pending();
        }
        // A worker that sits on a job far longer than the others took (stopped, hung, starved)
        // has its jobs dealt again once nothing else is left; the first answer counts, and it
        // gets no new job until it answers.
        let limit = book.late_after();
        for late in book.deal_late_again(Instant::now()) {
            if late.newly_slow {
                report.slow_workers += 1;
                say!(
                    "planner worker {} has not answered for {:.0} ms; dealing its {} job(s) \
                     again",
                    late.worker,
                    limit.as_secs_f64() * 1e3,
                    late.jobs
                );
            }
            report.redealt += late.jobs;
        }
        // Deal: every live, answering worker holds up to JOBS_IN_FLIGHT jobs.
        for k in 0..slots.len() {
            while let Some(id) = book.deal(k, Instant::now()) {
                if slots[k].has_problem != slots[k].node {
                    // New (or restarted) workers get the problem first; the others ignore a
                    // copy of one they have.
                    pool.problems.send(&message)?;
                    for s in slots.iter_mut() {
                        s.has_problem = s.node;
                    }
                }
                pool.jobs[k].send(&job(id, &best))?;
            }
        }
        if book.all_done() {
            break Ok(());
        }
        if book.stranded() {
            match ctx.on_no_workers() {
                NoWorkers::Stop => {
                    break Err(ServiceError::NoWorkers {
                        workers: slots.len(),
                        pending: book.pending(),
                        jobs: prefixes.len(),
                        step: problem.step,
                    })
                }
                NoWorkers::Search => {
                    tracing::warn!(step = problem.step, "no worker alive: searching in place");
                    let tree = match &mut tree {
                        Some(t) => t,
                        None => {
                            let t = SearchTree::team(team, steps)?;
                            if let Some((b, s)) = plan::exact_incumbent(&t, &problem.settings)? {
                                best = better(best, Some(b));
                                // A worker that answered job 0 has counted this search.
                                if !book.is_done(0) {
                                    stats.merge(&s);
                                }
                            }
                            tree.insert(t)
                        }
                    };
                    while let Some(id) = book.take() {
                        check_signal(node)?;
                        let o = tree.search_until(&prefixes[id], best, deadline)?;
                        if !o.finished {
                            unfinished = true;
                            open_bound = open_bound.min(tree.lower_bound(&prefixes[id])?);
                        }
                        best = better(best, o.best);
                        stats.merge(&o.stats);
                        report.searched_in_place += 1;
                    }
                    continue;
                }
            }
        }
        let r = match pool.results.recv(node, ctx.wait(), SCAN_EVERY) {
            Ok(r) => r,
            Err(IpcError::Timeout { .. }) => {
                silent = true;
                if patience.exhausted() {
                    break Err(IpcError::Timeout {
                        service: pool.results.name().to_string(),
                        timeout: ctx.timeout(),
                    }
                    .into());
                }
                continue;
            }
            Err(e) => break Err(e.into()),
        };
        if book.heard(r.worker as usize) {
            say!("planner worker {} answers again", r.worker);
        }
        if r.seq != seq {
            // An answer to an earlier problem, from a job dealt twice.
            report.stale += 1;
            continue;
        }
        match book.answer(r.worker as usize, r.id as usize, Instant::now()) {
            Answer::Unknown => {
                report.rejected += 1;
                tracing::warn!(seq, id = r.id, worker = r.worker, "rejected a job result");
                continue;
            }
            Answer::Again => {
                report.stale += 1;
                continue;
            }
            Answer::First => {}
        }
        patience.reset();
        if r.finished == 0 {
            unfinished = true;
            open_bound = open_bound.min(r.lower_bound);
        }
        best = better(best, r.best.to_best());
        stats.merge(&SearchStats {
            leaves: r.leaves,
            leaves_skipped: r.leaves_skipped,
            subtrees_pruned: r.subtrees_pruned,
        });
    };
    // What the book learnt of the workers' slowness carries over to the next search.
    for (k, slot) in workers.slots.iter_mut().enumerate() {
        slot.slow = book.slow(k);
    }
    result?;
    let abandoned = book.abandoned();
    report.jobs += prefixes.len() - abandoned.len();
    if !abandoned.is_empty() || (deadline.is_some() && best.is_none()) {
        let tree = match &mut tree {
            Some(t) => t,
            None => tree.insert(SearchTree::team(team, steps)?),
        };
        for &id in abandoned {
            open_bound = open_bound.min(tree.lower_bound(&prefixes[id])?);
        }
        if best.is_none() {
            // Nothing was answered in time: the beam plan stands in.
            let (b, s) = tree.beam_search(plan::N_MOVES)?;
            best = Some(b);
            stats.merge(&s);
        }
    }
    let b = best.ok_or_else(|| {
        PlanError::Infeasible("every sequence of moves leaves the flight envelope".into())
    })?;
    let gap = (unfinished || !abandoned.is_empty()).then(|| (b.cost - open_bound).max(0.0));
    Ok(Plan {
        moves: b.moves().iter().map(|&m| m as usize).collect(),
        cost: b.cost,
        stats,
        gap,
    })
}

/// Look at which workers are alive. A worker whose node died (or was replaced by a restarted
/// process) loses its unanswered jobs: they go back to the front of the book's queue.
fn scan(
    node: &fimrh_ipc::Node,
    pool: &Pool,
    slots: &mut [Slot],
    book: &mut JobBook,
    report: &mut CoordinatorReport,
) {
    let live = LiveNodes::scan();
    let mut died = false;
    for (k, slot) in slots.iter_mut().enumerate() {
        let now = pool.jobs[k].live_subscribers(&live).first().copied();
        if now == slot.node {
            continue;
        }
        // A new process (a restarted worker, a remote worker that joined or came back) has not
        // been slow yet: it gets jobs (the book clears its slowness; the search writes it back
        // to the slot when it ends).
        let held = book.replaced(k, now.is_some());
        if slot.node.is_some() {
            died = true;
            report.worker_losses += 1;
            report.reassigned += held;
            let how = if now.is_some() {
                " and was replaced"
            } else {
                ""
            };
            say!("planner worker {k} died{how}; dealing its {held} job(s) again");
        } else if report.worker_losses > 0 {
            say!("planner worker {k} is back");
        }
        slot.node = now;
    }
    if died {
        // Its subscribers would otherwise keep receiving (and fill up) until someone cleans.
        cleanup_dead_nodes(node);
    }
}
