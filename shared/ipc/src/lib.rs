//! fimrh-ipc: every message the fimrh processes exchange, the names of their services, and
//! the iceoryx2 plumbing that opens them.
//!
//! Payloads are `#[repr(C)]`, heap-free and `ZeroCopySend`, with a `#[type_name]` so that every
//! process agrees on the type whatever it was compiled as. Arrays are sized for the largest run a
//! config may describe ([`MAX_SENSORS`], [`MAX_AGENTS`], [`MAX_HORIZON`]); the `sensors` and
//! `agents` fields say how much of them is used.
//!
//! Every pub-sub service has an event service of the same name beside it: the sender notifies
//! after each send, so a receiver can block on the event (no CPU while idle) or poll the
//! subscriber (lowest latency), see [`WaitMode`]. A polling receiver can also be told to poll
//! only once a stage upstream nudges it ([`Polling`], [`Nudger`]).
//!
//! A sender can loan its next sample ahead of time ([`Sender::prepare`]) and build a large
//! message in place ([`Sender::send_with`]), so that a send right after a long compute only
//! writes and publishes.

mod channel;
mod messages;
mod names;
pub mod protocol;
pub mod repair;
pub mod signals;
pub mod wire;

pub use channel::{
    check_signal, cleanup_dead_nodes, dead_nodes, live_nodes_named, open_node, wait_until, Backlog,
    Cause, Control, IpcError, LiveNodes, Nudger, Polling, Receiver, Sender, WaitMode, BURST_GAP,
    SPIN_WINDOW,
};
pub use iceoryx2::identifiers::UniqueNodeId;
pub use iceoryx2::prelude::ZeroCopySend;
pub use messages::*;
pub use names::{node, services_held_of_run, services_of_run, ServiceNames, SHUTDOWN_EVENT};
pub use protocol::{PARTICIPANT_PREFIX, PROTOCOL_VERSION};
pub use repair::{repair_leftovers, Repair};
pub use signals::Patience;

/// The iceoryx2 node type every fimrh process uses.
pub type Node = iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>;
