//! `fimrh protocol`: the wire protocol, for clients in other languages.

use super::error::CliError;
use clap::Subcommand;

/// `fimrh protocol` commands.
#[derive(Debug, Subcommand)]
pub enum Protocol {
    /// Print the protocol as JSON: version, limits, node names, event ids, every service with
    /// its settings, and every message's type name, size, alignment and field offsets
    /// (docs/protocol.md).
    Layout,
}

impl Protocol {
    /// Print it.
    pub fn execute(self) -> Result<(), CliError> {
        match self {
            Protocol::Layout => {
                let text = serde_json::to_string_pretty(&fimrh_ipc::protocol::describe())
                    .map_err(|e| CliError::Failed(e.into()))?;
                fimrh_run::say::stdout(&format!("{text}\n")).map_err(|e| {
                    CliError::Failed(anyhow::anyhow!("cannot write the layout: {e}"))
                })?;
            }
        }
        Ok(())
    }
}
