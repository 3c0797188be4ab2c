//! `fimrh merge`: the partial folders of a sweep's shards into one result folder.

use super::error::CliError;
use clap::Args;
use std::path::PathBuf;

/// `fimrh merge` arguments.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// Output folder: the result files, figures and report of the whole sweep (not one of
    /// the partial folders).
    #[arg(long)]
    out: PathBuf,
    /// The partial folders, one per shard (`fimrh experiment --shard K/N`), in any order.
    #[arg(required = true, value_name = "DIR")]
    dirs: Vec<PathBuf>,
}

impl MergeArgs {
    /// Check the partial folders and write the merged results.
    pub fn execute(self) -> Result<(), CliError> {
        let done = fimrh_lab::merge(&self.out, &self.dirs)?;
        fimrh_run::say!("{done}");
        Ok(())
    }
}
