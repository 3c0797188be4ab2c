//! The planner: a coordinator that turns each estimate into moves, and a pool of workers that
//! search subtrees of the exact planners for it.
//!
//! For `dp` and `dp_s` the coordinator publishes the problem once, splits the search tree into
//! move prefixes ([`fimrh_core::plan::split_prefixes`]) and deals them out at once: every worker
//! holds up to [`JOBS_IN_FLIGHT`] jobs, and gets its next one as soon as it answers, so no worker
//! idles while another has a queue. Each worker builds the tree and the beam incumbent of the
//! problem itself (the same one everywhere) and answers with the better of it and its subtree's
//! best; each job carries the best plan known so far, which sharpens the workers' branch and
//! bound. The coordinator folds the answers with design.md's tie-break, so the moves do not
//! depend on the pool size. The other methods are cheap and planned in place.

mod coordinator;
mod worker;

pub use coordinator::{run as run_coordinator, CoordinatorReport};
pub use worker::{run as run_worker, WorkerReport};

use fimrh_core::config::Config;
use fimrh_core::fisher::Block;
use fimrh_core::model::NodeParams;
use fimrh_core::nalgebra::{Vector3, Vector5};
use fimrh_core::plan::PlanProblem;
use fimrh_core::sim;
use fimrh_ipc::{Problem, MAX_SENSORS};

/// Jobs each worker holds at once (one running, one queued).
pub const JOBS_IN_FLIGHT: usize = 2;

/// The wire form of a planning problem.
pub fn problem_message(seq: u64, agent: usize, p: &PlanProblem) -> Problem {
    let mut m = Problem {
        seq,
        step: p.step as u64,
        agent: agent as u32,
        sensors: p.nodes.len() as u32,
        position: [p.position.x, p.position.y, p.position.z],
        params: [[0.0; 5]; MAX_SENSORS],
        noise_var: [0.0; MAX_SENSORS],
        information: [[0.0; 25]; MAX_SENSORS],
    };
    for (j, n) in p.nodes.iter().enumerate() {
        m.params[j].copy_from_slice(n.params.to_vector().as_slice());
        m.noise_var[j] = n.noise_var;
        m.information[j] = block_to_row_major(&n.information);
    }
    m
}

/// The estimates and information blocks of the first `n` sensors of a wire message.
pub fn nodes_from_wire(
    params: &[[f64; 5]],
    information: &[[f64; 25]],
    n: usize,
) -> (Vec<NodeParams>, Vec<Block>) {
    let n = n.min(params.len()).min(information.len());
    let params = params[..n]
        .iter()
        .map(|p| NodeParams::from_vector(&Vector5::from_column_slice(p)))
        .collect();
    let info = information[..n].iter().map(block_from_row_major).collect();
    (params, info)
}

/// The planning problem of a wire problem under the run's config.
pub fn plan_problem_of(config: &Config, m: &Problem) -> PlanProblem {
    let n = (m.sensors as usize).min(MAX_SENSORS);
    let (params, info) = nodes_from_wire(&m.params, &m.information, n);
    sim::plan_problem(
        config,
        config.planner.method,
        m.step as usize,
        Vector3::from(m.position),
        &params,
        &m.noise_var[..n],
        &info,
    )
}

/// A 5×5 block as 25 numbers, row by row.
pub fn block_to_row_major(b: &Block) -> [f64; 25] {
    std::array::from_fn(|i| b[(i / 5, i % 5)])
}

/// Inverse of [`block_to_row_major`].
pub fn block_from_row_major(v: &[f64; 25]) -> Block {
    Block::from_fn(|a, b| v[5 * a + b])
}
