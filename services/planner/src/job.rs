//! What every planner worker does with a job, wherever it runs: make a problem ready to search
//! (its tree and the beam incumbent) and search one job's subtree into its answer. The local
//! worker process ([`crate::run_worker`]) and the remote worker of another host (fimrh-remote)
//! both call these, so a subtree's answer is the same whichever searched it.

use fimrh_core::config::Config;
use fimrh_core::plan::{
    better, exact_incumbent, Best, PlanError, SearchStats, SearchTree, N_MOVES,
};
use fimrh_ipc::{Job, JobResult, Problem, WirePlan};
use fimrh_run::ServiceError;
use rayon::prelude::*;
use std::time::{Duration, Instant};

/// A problem made ready to search: its tree and the incumbent every search of it starts from
/// (the same beam search as [`fimrh_core::plan::plan`]'s).
#[derive(Debug)]
pub struct Prepared {
    /// The problem's sequence number.
    pub seq: u64,
    tree: SearchTree,
    incumbent: Option<(Best, SearchStats)>,
}

impl Prepared {
    /// Build the tree and the beam incumbent of problem `p` of a run with `config`.
    pub fn new(config: &Config, p: &Problem) -> Result<Self, ServiceError> {
        let mut team = p.problems(config);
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

    /// The depth of the problem's tree (moves of a whole plan).
    pub fn depth(&self) -> usize {
        self.tree.horizon()
    }

    /// Search `job`'s subtree of this problem and answer it as worker `worker`. With
    /// `threads` > 1 the subtree is split once more over `pool`.
    pub fn answer(
        &self,
        job: &Job,
        worker: u32,
        threads: usize,
        pool: &rayon::ThreadPool,
    ) -> Result<JobResult, ServiceError> {
        let tree = &self.tree;
        let prefix = &job.prefix[..(job.prefix_len as usize).min(job.prefix.len())];
        let own = self.incumbent.map(|i| i.0);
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
            if let Some((_, s)) = self.incumbent {
                stats.merge(&s);
            }
        }
        Ok(JobResult {
            seq: job.seq,
            id: job.id,
            worker,
            best: WirePlan::from_best(best),
            leaves: stats.leaves,
            leaves_skipped: stats.leaves_skipped,
            subtrees_pruned: stats.subtrees_pruned,
            finished: u32::from(open.is_none()),
            lower_bound: open.unwrap_or(f64::NEG_INFINITY),
        })
    }
}
