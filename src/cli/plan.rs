//! `fimrh plan`: one planning step from a JSON problem file (format: `fimrh_core::problem_file`).

use super::error::{user, CliError};
use anyhow::Context;
use clap::Args;
use fimrh_core::plan;
use fimrh_core::problem_file;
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
        if self.threads == Some(0) {
            return Err(user("--threads must be at least 1"));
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
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read problem {}", path.display()))
        .map_err(CliError::User)?;
    let (problem, seed) = problem_file::parse(&text)
        .map_err(|e| user(format!("invalid problem {}: {e}", path.display())))?;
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
        gap: plan.gap,
    };
    if let Some(g) = plan.gap {
        eprintln!("deadline reached: best plan so far, certified gap {g} (the optimum is at most this much lower)");
    }
    println!(
        "{}",
        serde_json::to_string(&answer).context("cannot encode the answer")?
    );
    if stats {
        let st = plan.stats;
        let total = st.leaves + st.leaves_skipped;
        eprintln!(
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
