//! A planner worker: searches the subtrees the coordinator hands it.

use fimrh_core::plan::{
    better, exact_incumbent, Best, PlanError, SearchStats, SearchTree, N_MOVES,
};
use fimrh_ipc::{
    node, open_node, Backlog, Control, IpcError, Job, JobResult, Polling, Problem, Receiver,
    Sender, WirePlan,
};
use fimrh_run::{pin_main_thread, RunContext, ServiceError};
use rayon::prelude::*;
use std::time::{Duration, Instant};

/// A problem made ready to search: its tree and the incumbent every search of it starts from
/// (the same beam search as [`fimrh_core::plan::plan`]'s).
struct Prepared {
    seq: u64,
    tree: SearchTree,
    incumbent: Option<(Best, SearchStats)>,
}

impl Prepared {
    fn new(ctx: &RunContext, p: &Problem) -> Result<Self, ServiceError> {
        let mut team = p.problems(&ctx.config);
        if team.len() > 1 {
            team = fimrh_core::team::exact_team(&team);
        }
        let first = team
            .first()
            .ok_or_else(|| ServiceError::Protocol(format!("problem {} has no agent", p.seq)))?;
        let tree = SearchTree::team(&team, first.settings.horizon)?;
        // With no feasible plan there is no incumbent: every job then answers "none", and the
        // coordinator reports the problem infeasible.
        let incumbent = match exact_incumbent(&tree, &first.settings) {
            Err(PlanError::Infeasible(_)) => None,
            other => other?,
        };
        Ok(Self {
            seq: p.seq,
            tree,
            incumbent,
        })
    }
}

/// What a worker did.
#[derive(Debug, Clone, Default)]
pub struct WorkerReport {
    /// Jobs answered.
    pub jobs: usize,
}

/// Run worker `index` of `ctx` until the coordinator announces the end of the run. With
/// `runtime.worker_threads` > 1 each job's subtree is split once more over a thread pool.
///
/// With `cpu`, the main thread runs on that CPU only (the thread pool is started before and is
/// not pinned).
pub fn run(
    ctx: &RunContext,
    index: usize,
    cpu: Option<usize>,
) -> Result<WorkerReport, ServiceError> {
    let names = ctx.names();
    let threads = ctx.config.runtime.worker_threads;
    let node = open_node(&node::worker(index))?;
    // First: the coordinator starts once every worker's channels are open, and a run that ends
    // before this worker listens for its end would leave it waiting (it was, with 16 workers).
    let control = Control::open(&node, &names.control())?;
    // Only the newest problem is kept: one that replaced another while this worker was not
    // reading (stopped, hung) ended that problem's search.
    let problems = Receiver::<Problem>::open_with(&node, &names.problems(), Backlog::Newest)?;
    // With spin, a worker polls for a while after each answer (the next job follows at once
    // during a search) and blocks between searches, off the cores of the closed loop.
    let jobs = Receiver::<Job>::open(&node, &names.jobs(index))?.with_polling(Polling::WhenNudged);
    let results = Sender::<JobResult>::open(&node, &names.results())?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()
        .map_err(|e| ServiceError::ThreadPool(e.to_string()))?;
    if let Some(c) = cpu {
        pin_main_thread(c)?;
    }
    let mut report = WorkerReport::default();
    let mut current: Option<Prepared> = None;
    let mut latest: Option<Problem> = None;
    let mut idle = fimrh_ipc::Patience::new(ctx.timeout());
    loop {
        if control.shutdown_requested() {
            return Ok(report);
        }
        // A new problem is made ready as soon as it is seen (it comes just before its jobs).
        let woken = jobs.wait(&node, ctx.wait(), Duration::from_millis(100), || {
            Ok(jobs.pending()? || problems.pending()?)
        });
        match woken {
            Ok(()) => {}
            Err(IpcError::Timeout { .. }) => {
                if idle.exhausted() {
                    return Err(IpcError::Timeout {
                        service: jobs.name().to_string(),
                        timeout: ctx.timeout(),
                    }
                    .into());
                }
                continue;
            }
            Err(e) => return Err(e.into()),
        }
        idle.reset();
        while let Some(p) = problems.try_recv()? {
            latest = Some(p);
        }
        problems.drain_events();
        if let Some(p) = latest.filter(|p| current.as_ref().is_none_or(|c| c.seq < p.seq)) {
            current = Some(Prepared::new(ctx, &p)?);
        }
        let Some(job) = jobs.try_recv()? else {
            continue;
        };
        if current.as_ref().is_some_and(|c| job.seq < c.seq) {
            // Dealt for a search that has ended (its answer would be ignored as stale).
            continue;
        }
        if current.as_ref().is_none_or(|c| c.seq != job.seq) {
            // The problem is published before its jobs; read up to it.
            let start = Instant::now();
            while latest.is_none_or(|p| p.seq < job.seq) {
                match problems.try_recv()? {
                    Some(p) => latest = Some(p),
                    None if start.elapsed() > ctx.timeout() => {
                        return Err(ServiceError::Protocol(format!(
                            "problem {} never arrived",
                            job.seq
                        )))
                    }
                    None => std::thread::yield_now(),
                }
            }
            problems.drain_events();
            let Some(p) = latest else { continue };
            current = Some(Prepared::new(ctx, &p)?);
            if p.seq > job.seq {
                // Its problem was replaced while this worker was not reading: that search
                // has ended.
                continue;
            }
        }
        let Some(Prepared {
            tree, incumbent, ..
        }) = &current
        else {
            continue;
        };
        let prefix = &job.prefix[..(job.prefix_len as usize).min(job.prefix.len())];
        let own = incumbent.map(|i| i.0);
        let incumbent = better(own, job.incumbent.to_best());
        // A budget counts from the job's receipt: no other host's clock is involved.
        let deadline =
            (job.budget_ns > 0).then(|| Instant::now() + Duration::from_nanos(job.budget_ns));
        let search = |p: &[u8]| -> Result<(Option<Best>, SearchStats, Option<f64>), ServiceError> {
            let o = tree.search_until(p, incumbent, deadline)?;
            let open = if o.finished {
                None
            } else {
                Some(tree.lower_bound(p)?)
            };
            Ok((o.best, o.stats, open))
        };
        let (found, mut stats, open) = if threads > 1 && prefix.len() + 1 < tree.horizon() {
            let parts: Vec<_> = pool.install(|| {
                (0..N_MOVES as u8)
                    .into_par_iter()
                    .map(|m| {
                        let mut p = prefix.to_vec();
                        p.push(m);
                        search(&p)
                    })
                    .collect()
            });
            let mut best = None;
            let mut stats = SearchStats::default();
            let mut open: Option<f64> = None;
            for part in parts {
                let (b, s, o) = part?;
                best = better(best, b);
                stats.merge(&s);
                open = match (open, o) {
                    (Some(a), Some(b)) => Some(a.min(b)),
                    (a, b) => a.or(b),
                };
            }
            (best, stats, open)
        } else {
            search(prefix)?
        };
        // The beam incumbent is a candidate too (the coordinator starts with none), and its
        // search is counted once, with job 0.
        let best = better(own, found);
        if job.id == 0 {
            if let Some((_, s)) = current.as_ref().and_then(|c| c.incumbent) {
                stats.merge(&s);
            }
        }
        results.send(&JobResult {
            seq: job.seq,
            id: job.id,
            worker: index as u32,
            best: WirePlan::from_best(best),
            leaves: stats.leaves,
            leaves_skipped: stats.leaves_skipped,
            subtrees_pruned: stats.subtrees_pruned,
            finished: u32::from(open.is_none()),
            lower_bound: open.unwrap_or(f64::NEG_INFINITY),
        })?;
        report.jobs += 1;
    }
}
