//! `fimrh plan`: one planning step from a JSON problem file (format: `fimrh_core::problem_file`).

use super::args::thread_count;
use super::error::{user, CliError};
use anyhow::Context;
use clap::Args;
use fimrh_core::plan;
use fimrh_core::problem_file;
use fimrh_run::say;
use rand::SeedableRng;
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

/// `fimrh plan` arguments.
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// The problem file (JSON).
    #[arg(long)]
    problem: PathBuf,
    /// Threads for the exhaustive search (default: one per core).
    #[arg(long)]
    threads: Option<usize>,
    /// Print search statistics (leaves, time, leaves per second) to stderr.
    #[arg(long)]
    stats: bool,
}

impl PlanArgs {
    /// Read, plan, print.
    pub fn execute(self) -> Result<(), CliError> {
        if let Some(t) = self.threads {
            thread_count("--threads", t)?;
        }
        run(&self.problem, self.threads, self.stats)
    }
}

#[derive(Serialize)]
struct Answer {
    cost: f64,
    moves: Vec<[f64; 3]>,
    /// Only when a deadline stopped the search: the certified gap.
    #[serde(skip_serializing_if = "Option::is_none")]
    gap: Option<f64>,
}

fn run(path: &std::path::Path, threads: Option<usize>, stats: bool) -> Result<(), CliError> {
    let size = std::fs::metadata(path)
        .with_context(|| format!("cannot read problem {}", path.display()))
        .map_err(CliError::User)?
        .len();
    if size > problem_file::MAX_FILE_BYTES {
        return Err(user(format!(
            "invalid problem {}: the file has {size} bytes, at most {} are read (a problem of \
             the most sensors takes far fewer)",
            path.display(),
            problem_file::MAX_FILE_BYTES
        )));
    }
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read problem {}", path.display()))
        .map_err(CliError::User)?;
    let (problem, seed) = problem_file::parse(&text)
        .map_err(|e| user(format!("invalid problem {}: {e}", path.display())))?;
    let s = &problem.settings;
    if matches!(s.method, plan::Method::Dp | plan::Method::DpS) && s.deadline.is_none() {
        let leaves = (plan::N_MOVES as f64).powi(s.horizon as i32);
        if leaves > fimrh_core::config::PLAN_LEAVES_WARNING {
            say!(
                "warning: planner.horizon = {} searches up to 24^{} = {leaves:.1e} leaves \
                 without a deadline: this may run for hours; planner.deadline_ms bounds it",
                s.horizon,
                s.horizon
            );
        }
    }
    let mut builder = rayon::ThreadPoolBuilder::new();
    if let Some(n) = threads {
        builder = builder.num_threads(n);
    }
    let pool = builder.build().context("cannot start the thread pool")?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let t0 = Instant::now();
    let plan = pool
        .install(|| plan::plan(&problem, &mut rng))
        .map_err(|e| CliError::User(anyhow::Error::new(e)))?;
    let seconds = t0.elapsed().as_secs_f64();
    if !plan.cost.is_finite() {
        return Err(user(format!(
            "invalid problem {}: its numbers give a cost of {} (too large or too small \
             information for f64)",
            path.display(),
            plan.cost
        )));
    }
    let answer = Answer {
        cost: plan.cost,
        moves: plan
            .moves
            .iter()
            .map(|&m| {
                let d = problem.moves.delta(m);
                [d.x, d.y, d.z]
            })
            .collect(),
        // A gap that is not a number (no bound was reached) is said, not written as null.
        gap: plan.gap.filter(|g| g.is_finite()),
    };
    if plan.gap.is_some_and(|g| !g.is_finite()) {
        say!("deadline reached before any subtree was bounded: no certified gap");
    }
    if let Some(g) = plan.gap {
        say!("deadline reached: best plan so far, certified gap {g} (the optimum is at most this much lower)");
    }
    let mut line = serde_json::to_string(&answer).context("cannot encode the answer")?;
    line.push('\n');
    fimrh_run::say::stdout(&line).context("cannot write the answer")?;
    if stats {
        let st = plan.stats;
        let total = st.leaves + st.leaves_skipped;
        say!(
            "method {} T {}: {seconds:.6} s, {} leaves evaluated, {} skipped in {} pruned subtrees, {:.3e} leaves/s (evaluated + skipped)",
            problem.settings.method,
            plan.moves.len(),
            st.leaves,
            st.leaves_skipped,
            st.subtrees_pruned,
            total as f64 / seconds
        );
    }
    Ok(())
}
