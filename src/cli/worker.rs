//! `fimrh worker --join`: a planner worker on another host, and the gateway that serves such
//! workers (`fimrh service gateway`). Both need the `remote` feature.

use super::args::thread_count;
use super::error::{user, CliError};
use clap::Args;
use fimrh_run::RunContext;
use std::path::PathBuf;

/// `fimrh worker` arguments.
#[derive(Debug, Args)]
pub struct WorkerArgs {
    /// The run's endpoint, `tcp/<ip address>:<port>` (its `pool.listen`).
    #[arg(long, value_name = "tcp/ADDR:PORT")]
    pub join: String,
    /// The run's id (`fimrh run --run-id`).
    #[arg(long)]
    pub run_id: String,
    /// A file whose first line is the run's secret (`pool.secret_file`, or the run folder's
    /// `pool-secret`).
    #[arg(long)]
    pub secret_file: PathBuf,
    /// Threads that search each job.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Seconds to look for the run before giving up.
    #[arg(long, default_value_t = 60.0)]
    pub timeout_s: f64,
    /// The protocol version to claim (tests of the refusal of another version).
    #[arg(long, hide = true)]
    pub protocol_version: Option<u16>,
}

const NO_FEATURE: &str = "this fimrh was built without the `remote` feature (the planner pool \
                          across hosts); build it with `cargo build --release --features remote`";

impl WorkerArgs {
    /// Join the run and work for it until it ends.
    pub fn execute(self) -> Result<(), CliError> {
        thread_count("--threads", self.threads)?;
        let join = fimrh_core::config::parse_endpoint(&self.join)
            .map_err(|e| user(format!("--join {e}")))?;
        fimrh_ipc::ServiceNames::check_run_id(&self.run_id)
            .map_err(|e| user(format!("--run-id {e}")))?;
        if !(self.timeout_s.is_finite()
            && self.timeout_s > 0.0
            && self.timeout_s <= fimrh_core::config::MAX_TIMEOUT_S)
        {
            return Err(user(format!(
                "--timeout-s must be a positive number of seconds up to a year, got {}",
                self.timeout_s
            )));
        }
        #[cfg(feature = "remote")]
        {
            let secret = fimrh_remote::net::read_secret(&self.secret_file)
                .map_err(|e| user(format!("--secret-file: {e}")))?;
            let opts = fimrh_remote::JoinOptions {
                join,
                run_id: self.run_id,
                secret,
                threads: self.threads,
                timeout: std::time::Duration::from_secs_f64(self.timeout_s),
                protocol_version: self.protocol_version.unwrap_or(fimrh_remote::NET_VERSION),
            };
            fimrh_remote::run_worker(&opts).map_err(remote_error)?;
            Ok(())
        }
        #[cfg(not(feature = "remote"))]
        {
            let _ = (join, self.secret_file, self.protocol_version);
            Err(user(NO_FEATURE))
        }
    }
}

#[cfg(feature = "remote")]
fn remote_error(e: fimrh_remote::RemoteError) -> CliError {
    if e.is_usage() {
        user(e)
    } else {
        CliError::Failed(anyhow::Error::new(e))
    }
}

/// `fimrh service gateway`: serve the run's remote slots until it ends.
pub fn gateway(ctx: &RunContext) -> Result<(), CliError> {
    #[cfg(feature = "remote")]
    {
        let r = fimrh_remote::run_gateway(ctx).map_err(remote_error)?;
        if let Some((over, rtt)) = r.median_overhead() {
            fimrh_run::say!(
                "{} job round trip(s): median {:.0} µs, of which {:.0} µs outside the worker \
                 (the link and the forwarding)",
                r.round_trips.len(),
                rtt * 1e6,
                over * 1e6
            );
        }
        fimrh_run::say!(
            "{} join(s), {} refused, {} answer(s) forwarded, {} frame(s) dropped (malformed, \
             not sealed by a joined worker, or replayed); {} bytes out, {} bytes in",
            r.joined,
            r.refused,
            r.results,
            r.garbage,
            r.bytes_out,
            r.bytes_in
        );
        Ok(())
    }
    #[cfg(not(feature = "remote"))]
    {
        let _ = ctx;
        Err(user(NO_FEATURE))
    }
}

/// Err if `ctx` wants remote workers and this build cannot serve them, its secret file cannot
/// be read or holds no secret, or its endpoint cannot be listened on (a port taken, an address
/// not of this host): all before any process starts.
pub fn check_pool(ctx: &RunContext) -> Result<(), CliError> {
    let pool = &ctx.config.pool;
    if pool.remote == 0 {
        return Ok(());
    }
    if !cfg!(feature = "remote") {
        return Err(user(format!("pool.remote = {}: {NO_FEATURE}", pool.remote)));
    }
    #[cfg(feature = "remote")]
    if let Some(path) = &pool.secret_file {
        fimrh_remote::net::read_secret(path)
            .map_err(|e| user(format!("--secret-file (pool.secret_file): {e}")))?;
    }
    let addr = pool
        .listen_addr()
        .map_err(|e| user(format!("--listen (pool.listen): {e}")))?;
    // The gateway listens there once it starts; a port that is taken now would make it fail
    // then, over and over.
    std::net::TcpListener::bind(addr).map_err(|e| {
        let why = match e.kind() {
            std::io::ErrorKind::AddrInUse => "the port is taken".to_string(),
            std::io::ErrorKind::AddrNotAvailable => "the address is not one of this host's".into(),
            _ => e.to_string(),
        };
        user(format!(
            "--listen (pool.listen) tcp/{addr}: cannot listen there: {why}"
        ))
    })?;
    if addr.ip().is_unspecified() {
        fimrh_run::say!(
            "warning: --listen tcp/{addr} takes joins on every interface of this host: any host \
             that reaches port {} may try to join (it needs the secret to join, and every frame \
             after the join is sealed); name one address to listen on one network only",
            addr.port()
        );
    }
    Ok(())
}
