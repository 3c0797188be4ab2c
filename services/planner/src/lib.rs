//! The planner: a coordinator that turns each estimate into moves, and a pool of workers that
//! search subtrees of the exact planners for it.
//!
//! For `dp` and `dp_s` the coordinator publishes the problem once, splits the search tree into
//! move prefixes ([`fimrh_core::plan::split_prefixes`]) and deals them out at once: every worker
//! holds up to [`JOBS_IN_FLIGHT`] jobs, and gets its next one as soon as it answers, so no worker
//! idles while another has a queue. Each worker builds the tree and the beam incumbent of the
//! problem itself (the same one everywhere) and answers with the better of it and its subtree's
//! best; each job carries the best plan known so far, which sharpens the workers' branch and
//! bound. The coordinator folds the answers with the tie-break rule (docs/architecture.md), so the moves do not
//! depend on the pool size. The other methods are cheap and planned in place.

mod book;
mod coordinator;
pub mod job;
mod worker;

pub use coordinator::{run as run_coordinator, CoordinatorReport};
pub use worker::{run as run_worker, WorkerReport};

/// Jobs each worker holds at once (one running, one queued).
pub const JOBS_IN_FLIGHT: usize = 2;
