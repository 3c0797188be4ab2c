//! `fimrh bench`: the runtime's measured costs (see the fimrh-bench crate).

use super::error::CliError;
use clap::Subcommand;
use std::path::PathBuf;

/// `fimrh bench` commands.
#[derive(Debug, Subcommand)]
pub enum Bench {
    /// One-way latency of a Measurement and an Estimate between two processes.
    Ipc {
        /// Round trips per case.
        #[arg(long, default_value_t = 20_000)]
        samples: usize,
    },
    /// Closed-loop step of `run` against `sim`, and the pool's speedup.
    Runtime {
        /// Scratch directory for the runs.
        #[arg(long)]
        out: PathBuf,
        /// Steps per closed-loop run.
        #[arg(long, default_value_t = 100)]
        steps: usize,
    },
}

impl Bench {
    /// Run the benchmark and print its table.
    pub fn execute(self) -> Result<(), CliError> {
        let table = match self {
            Bench::Ipc { samples } => fimrh_bench::ipc::run(samples)?,
            Bench::Runtime { out, steps } => fimrh_bench::runtime::run(&out, steps)?,
        };
        print!("{table}");
        Ok(())
    }
}
