//! Pub-sub services paired with event services, opened with the QoS the runtime needs.

mod control;
pub(crate) mod nodes;
mod receiver;
mod sender;

pub use control::{Control, Nudger};
pub use nodes::{
    check_signal, cleanup_dead_nodes, dead_nodes, live_nodes_named, open_node, wait_until,
    LiveNodes,
};
pub use receiver::{Polling, Receiver};
pub use sender::Sender;

use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::service::attribute::{AttributeKey, AttributeValue};
use std::fmt::Debug;
use std::time::Duration;

/// How a receiver waits for its next message (`runtime.wait`): [`WaitMode::Spin`] polls the
/// subscriber, yielding the CPU between polls, so that a process computing on the same core gets
/// it back at once, and blocks like [`WaitMode::Event`] after [`SPIN_WINDOW`] of silence;
/// [`WaitMode::Event`] blocks on the paired event service and uses no CPU while idle.
pub use fimrh_core::config::Wait as WaitMode;

/// Silence after which a spinning receiver stops polling and blocks. Longer than a planning
/// step of the usual configs, so a closed loop keeps polling from step to step, while an idle
/// process stops using the CPU after this long.
///
/// A receiver never busy-waits without yielding: on a machine with more processes than cores, a
/// pure spin right after a send would keep the receiver of that send off the core for the whole
/// spin.
pub const SPIN_WINDOW: Duration = Duration::from_millis(200);
/// A receiver that polls only when nudged ([`Polling::WhenNudged`]) still polls this long after
/// each wait begins: the next job of a search, or the next move of a team, follows at once.
pub const BURST_GAP: Duration = Duration::from_micros(100);
/// The event id of a nudge ([`Nudger`]); a message's own notification has id 0.
pub(crate) const NUDGE: EventId = EventId::new(2);
/// Longest a blocked receiver sleeps before it checks for a termination signal.
const SIGNAL_CHECK: Duration = Duration::from_millis(50);
/// Longest a send waits for a full receiver before it gives up on that receiver.
const SEND_PATIENCE: Duration = Duration::from_secs(10);
/// Most samples a sender loans ahead of its sends ([`Sender::prepare`]): one per agent.
const MAX_SPARE: usize = crate::MAX_AGENTS;
/// Samples a subscriber buffers on a [`Backlog::Every`] channel.
pub(crate) const BUFFER: usize = 1024;
/// Most publishers (and notifiers) per service.
pub(crate) const MAX_PUBLISHERS: usize = 80;
/// Most subscribers (and listeners) per service.
pub(crate) const MAX_SUBSCRIBERS: usize = 80;
/// Most nodes per service. Every process of a run opens the control event; a process that was
/// killed keeps its place until its resources are cleaned up, so there is room for restarts
/// beyond the [`crate::MAX_WORKERS`] workers and the three stages (iceoryx2's default is 20).
pub(crate) const MAX_NODES: usize = 80;

/// Failures of the IPC layer; each names the service or node.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IpcError {
    /// The node could not be created.
    #[error("cannot create node `{name}`: {cause}")]
    Node {
        /// Node name.
        name: String,
        /// Why (iceoryx2's error).
        cause: Cause,
    },
    /// A service or port could not be opened.
    #[error("cannot open service `{service}`: {cause}")]
    Open {
        /// Service name.
        service: String,
        /// Why (iceoryx2's error).
        cause: Cause,
    },
    /// Sending failed.
    #[error("cannot send on `{service}`: {cause}")]
    Send {
        /// Service name.
        service: String,
        /// Why (iceoryx2's error).
        cause: Cause,
    },
    /// Receiving failed.
    #[error("cannot receive on `{service}`: {cause}")]
    Receive {
        /// Service name.
        service: String,
        /// Why (iceoryx2's error).
        cause: Cause,
    },
    /// Nothing arrived in time.
    #[error("nothing arrived on `{service}` within {timeout:?}")]
    Timeout {
        /// Service name.
        service: String,
        /// The deadline.
        timeout: Duration,
    },
    /// A termination signal arrived (SIGINT, SIGTERM, SIGHUP or SIGQUIT).
    #[error("stopped by {signal}")]
    Terminated {
        /// The signal.
        signal: nix::sys::signal::Signal,
    },
}

/// The iceoryx2 error behind an [`IpcError`].
pub type Cause = Box<dyn std::error::Error + Send + Sync>;

fn open_err(service: &str, e: impl std::error::Error + Send + Sync + 'static) -> IpcError {
    IpcError::Open {
        service: service.to_string(),
        cause: Box::new(e),
    }
}

fn send_err(service: &str, e: impl std::error::Error + Send + Sync + 'static) -> IpcError {
    IpcError::Send {
        service: service.to_string(),
        cause: Box::new(e),
    }
}

/// Notify the listeners of `notifier`'s event (service `name`) with event `id`.
fn notify_id(notifier: &Notifier<ipc::Service>, id: EventId, name: &str) -> Result<(), IpcError> {
    notifier
        .notify_with_custom_event_id(id)
        .map(|_| ())
        .map_err(|e| send_err(name, e))
}

fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(|e| open_err(name, e))
}

/// What a receiver that falls behind is left with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backlog {
    /// Every message, in order, to every participant (a subscriber whose node name starts with
    /// [`crate::PARTICIPANT_PREFIX`]): a send to a participant that holds `BUFFER` (1024)
    /// unread messages waits for it, for at most `SEND_PATIENCE` (10 s), and then fails. A send
    /// never waits for an observer (any other subscriber): a message its full buffer has no
    /// room for does not reach it.
    Every,
    /// Only the newest message: a send replaces a message its receiver has not read, and never
    /// waits. For a channel where only the latest message matters (the planner's problems), so
    /// that a receiver that stopped reading cannot stall its sender.
    Newest,
}

type PubSub<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;
type EventService = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

/// Open (or create) the pub-sub service `name` and its event service. Both sides of a channel
/// must ask for the same `backlog` (iceoryx2 refuses to open it otherwise).
fn open_pair<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
    backlog: Backlog,
) -> Result<(PubSub<T>, EventService), IpcError> {
    let sn = service_name(name)?;
    let (buffer, overflow) = match backlog {
        Backlog::Every => (BUFFER, false),
        Backlog::Newest => (1, true),
    };
    let pubsub = node
        .service_builder(&sn)
        .publish_subscribe::<T>()
        .max_publishers(MAX_PUBLISHERS)
        .max_subscribers(MAX_SUBSCRIBERS)
        .max_nodes(MAX_NODES)
        .subscriber_max_buffer_size(buffer)
        .history_size(0)
        .enable_safe_overflow(overflow)
        .open_or_create_with_attributes(&protocol_attributes(name)?)
        .map_err(|e| open_err(name, e))?;
    Ok((pubsub, open_event(node, name)?))
}

/// Open (or create) the event service `name` with the runtime's port limits.
fn open_event(node: &Node<ipc::Service>, name: &str) -> Result<EventService, IpcError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(MAX_PUBLISHERS)
        .max_listeners(MAX_SUBSCRIBERS)
        .max_nodes(MAX_NODES)
        .open_or_create_with_attributes(&protocol_attributes(name)?)
        .map_err(|e| open_err(name, e))
}

/// The protocol's attributes (version and limits, [`crate::protocol::attributes`]) as what an
/// opener requires: a service created by this opener gets them, and one that lacks them or
/// holds other values (another protocol version) cannot be opened.
fn protocol_attributes(name: &str) -> Result<AttributeVerifier, IpcError> {
    let mut v = AttributeVerifier::new();
    for (key, value) in crate::protocol::attributes() {
        let key = AttributeKey::try_from(key).map_err(|e| open_err(name, e))?;
        let value = AttributeValue::try_from(value.as_str()).map_err(|e| open_err(name, e))?;
        v = v.require(&key, &value).map_err(|e| open_err(name, e))?;
    }
    Ok(v)
}

#[cfg(test)]
mod tests;
