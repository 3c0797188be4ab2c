//! fimrh-remote: the planner pool across hosts, over Zenoh.
//!
//! On the coordinator's host the [`gateway`] (a process of `fimrh run`, started when
//! `pool.remote` > 0) serves the remote worker slots as ordinary iceoryx2 worker slots. On another
//! host a [`worker`] (`fimrh worker --join`) joins the run by its endpoint, run id and secret, and
//! searches the jobs of its slot with the same code as a local worker
//! ([`fimrh_planner::job::Prepared`]). Frames between hosts are checked before use ([`frame`]);
//! liveness across hosts is Zenoh's liveliness tokens, with a short lease ([`net::LEASE`]).
//! No latency is ever computed from two hosts' clocks.

pub mod frame;
pub mod gateway;
pub mod net;
pub mod seal;
pub mod worker;

/// The Zenoh this pool speaks, for programs and tests that talk to a run's pool directly.
pub use zenoh;

pub use frame::NET_VERSION;
pub use gateway::{run as run_gateway, GatewayReport};
pub use worker::{run as run_worker, JoinOptions, WorkerReport};

/// Failures of the pool across hosts.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RemoteError {
    /// The user's input is wrong (a secret file, an endpoint), or the run refused this worker
    /// (a wrong secret, another version): exit code 2.
    #[error("{0}")]
    Usage(String),
    /// The network side failed.
    #[error(transparent)]
    Net(#[from] net::NetError),
    /// The local side failed.
    #[error(transparent)]
    Service(#[from] fimrh_run::ServiceError),
    /// A remote worker lost its run.
    #[error("{0}")]
    Lost(String),
}

impl From<fimrh_ipc::IpcError> for RemoteError {
    fn from(e: fimrh_ipc::IpcError) -> Self {
        RemoteError::Service(e.into())
    }
}

impl RemoteError {
    /// True if the user's input is at fault (exit code 2).
    pub fn is_usage(&self) -> bool {
        matches!(self, RemoteError::Usage(_))
    }
}
