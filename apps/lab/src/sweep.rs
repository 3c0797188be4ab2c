//! Running the setups of a sweep: in parallel on a thread pool, with a progress bar on a
//! terminal, results in the order of the setups.

use crate::LabError;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use std::time::Instant;

/// The finished runs of a sweep, in the order of its setups.
#[derive(Debug)]
pub struct Finished<R> {
    /// One result per setup.
    pub runs: Vec<R>,
    /// Wall-clock seconds of the whole sweep.
    pub wall: f64,
    /// Threads the runs shared.
    pub threads: usize,
}

/// A progress bar over `len` runs (hidden when stderr is no terminal).
fn progress_bar(len: usize) -> ProgressBar {
    let bar = ProgressBar::new(len as u64);
    if let Ok(style) =
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} runs, eta {eta}")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

/// `run` on every setup, in parallel on `jobs` threads (one per core by default), with a
/// progress bar; the first failure (in setup order) is the error.
pub fn run_all<S: Sync, R: Send>(
    setups: &[S],
    jobs: Option<usize>,
    run: impl Fn(&S) -> Result<R, LabError> + Sync,
) -> Result<Finished<R>, LabError> {
    let bar = progress_bar(setups.len());
    let mut builder = rayon::ThreadPoolBuilder::new();
    if let Some(n) = jobs {
        builder = builder.num_threads(n);
    }
    let pool = builder
        .build()
        .map_err(|e| LabError::ThreadPool(e.to_string()))?;
    let t0 = Instant::now();
    let results: Vec<Result<R, LabError>> = pool.install(|| {
        setups
            .par_iter()
            .map(|s| {
                let r = run(s);
                bar.inc(1);
                r
            })
            .collect()
    });
    bar.finish_and_clear();
    Ok(Finished {
        runs: results.into_iter().collect::<Result<_, _>>()?,
        wall: t0.elapsed().as_secs_f64(),
        threads: pool.current_num_threads(),
    })
}

/// The wall time of a sweep: one host's, or each shard's of a merged one.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Wall {
    /// One run of the whole sweep.
    Whole {
        /// Wall-clock seconds.
        seconds: f64,
        /// Threads the runs shared.
        threads: usize,
    },
    /// The shards `fimrh merge` joined, in shard order: (seconds, threads) of each.
    Shards(Vec<(f64, usize)>),
}

impl Wall {
    /// The reports' wall-time sentence.
    pub(crate) fn sentence(&self) -> String {
        match self {
            Wall::Whole { seconds, threads } => {
                format!("Wall time {seconds:.1} s with {threads} worker thread(s).")
            }
            Wall::Shards(shards) => {
                let seconds: Vec<String> = shards.iter().map(|(s, _)| format!("{s:.1}")).collect();
                let threads: Vec<String> = shards.iter().map(|(_, t)| t.to_string()).collect();
                format!(
                    "Wall time {} s on {} shards (merged by `fimrh merge`) with {} worker thread(s).",
                    seconds.join(" + "),
                    shards.len(),
                    threads.join(", ")
                )
            }
        }
    }

    /// Seconds in all.
    pub(crate) fn seconds(&self) -> f64 {
        match self {
            Wall::Whole { seconds, .. } => *seconds,
            Wall::Shards(shards) => shards.iter().map(|(s, _)| s).sum(),
        }
    }
}
