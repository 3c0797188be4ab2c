//! `[pool]`: planner workers on other hosts, which join a run over the network.

use super::{invalid, ConfigError, MAX_WORKERS};
use serde::{Deserialize, Serialize};
use std::net::SocketAddr;
use std::path::PathBuf;

/// Where a run listens for remote workers unless told otherwise: this host only.
pub const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

/// `[pool]`: remote planner workers (`fimrh worker --join`). With `remote = 0` (the default)
/// the run accepts none.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PoolConfig {
    /// The endpoint the run listens on for remote workers: `tcp/<ip address>:<port>`.
    pub listen: String,
    /// Most remote workers at once (worker slots beside the `runtime.workers` local ones).
    pub remote: usize,
    /// Wait, before the first step, until every remote slot is taken (up to `runtime.timeout_s`).
    pub wait: bool,
    /// A file whose first line is the secret a remote worker must present; without it the run
    /// makes one and writes it to `pool-secret` in the run folder.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub secret_file: Option<PathBuf>,
}

impl Default for PoolConfig {
    fn default() -> Self {
        Self {
            listen: DEFAULT_LISTEN.to_string(),
            remote: 0,
            wait: false,
            secret_file: None,
        }
    }
}

impl PoolConfig {
    /// The socket address of `listen`, if it is `tcp/<ip>:<port>`.
    pub fn listen_addr(&self) -> Result<SocketAddr, String> {
        parse_endpoint(&self.listen)
    }

    /// Check every value (`local`: the run's local workers, which share the slots).
    pub fn validate(&self, local: usize) -> Result<(), ConfigError> {
        self.listen_addr().map_err(|e| invalid("pool.listen", e))?;
        if local + self.remote > MAX_WORKERS {
            return Err(invalid(
                "pool.remote",
                format!(
                    "local and remote workers together must be at most {MAX_WORKERS} (the \
                     services of a run are sized for that many workers), got {local} + {}",
                    self.remote
                ),
            ));
        }
        if self.wait && self.remote == 0 {
            return Err(invalid(
                "pool.wait",
                "waits for remote workers, but pool.remote is 0",
            ));
        }
        if let Some(p) = &self.secret_file {
            if p.as_os_str().is_empty() {
                return Err(invalid("pool.secret_file", "must not be empty"));
            }
        }
        Ok(())
    }
}

/// `tcp/<ip>:<port>` as a socket address (a port of 0 is refused: workers must know it).
pub fn parse_endpoint(text: &str) -> Result<SocketAddr, String> {
    let Some(addr) = text.strip_prefix("tcp/") else {
        return Err(format!(
            "must be `tcp/<ip address>:<port>` (for example {DEFAULT_LISTEN}), got `{text}`"
        ));
    };
    let a: SocketAddr = addr.parse().map_err(|_| {
        format!(
            "must be `tcp/<ip address>:<port>` with a numeric address (for example \
             {DEFAULT_LISTEN} or tcp/[::1]:7447), got `{text}`"
        )
    })?;
    if a.port() == 0 {
        return Err(format!("needs a port other than 0, got `{text}`"));
    }
    Ok(a)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_checked() {
        assert!(parse_endpoint("tcp/127.0.0.1:7447").is_ok());
        assert!(parse_endpoint("tcp/[::1]:7447").is_ok());
        for bad in [
            "127.0.0.1:7447",
            "udp/1.2.3.4:1",
            "tcp/host:1",
            "tcp/1.2.3.4:0",
            "tcp/1.2.3.4",
        ] {
            assert!(parse_endpoint(bad).is_err(), "{bad}");
        }
        let mut p = PoolConfig {
            remote: 31,
            ..PoolConfig::default()
        };
        assert!(p.validate(1).is_ok());
        assert!(p.validate(2).is_err());
        p.remote = 0;
        p.wait = true;
        assert!(p.validate(1).is_err());
    }
}
