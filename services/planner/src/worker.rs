//! A planner worker: searches the subtrees the coordinator hands it.

use crate::job::Prepared;
use fimrh_ipc::{
    node, open_node, Backlog, Control, IpcError, Job, JobResult, Polling, Problem, Receiver, Sender,
};
use fimrh_run::{pin_main_thread, RunContext, ServiceError};
use std::time::{Duration, Instant};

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
                    // Idle is normal while the coordinator lives: between searches that take
                    // long to come (a long estimator step), or in a run whose planner deals no
                    // jobs (greedy, random). A worker that outlives it has nothing to wait for.
                    if !fimrh_ipc::live_nodes_named(node::COORDINATOR).is_empty() {
                        idle.reset();
                        continue;
                    }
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
            current = Some(Prepared::new(&ctx.config, &p)?);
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
            current = Some(Prepared::new(&ctx.config, &p)?);
            if p.seq > job.seq {
                // Its problem was replaced while this worker was not reading: that search
                // has ended.
                continue;
            }
        }
        let Some(prepared) = &current else {
            continue;
        };
        results.send(&prepared.answer(&job, index as u32, threads, &pool)?)?;
        report.jobs += 1;
    }
}
