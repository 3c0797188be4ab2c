//! The iceoryx2 nodes of this host: creating a role's node, termination signals, which nodes
//! are alive or dead, cleaning up after dead ones, and waiting on a condition.

use super::IpcError;
use crate::signals::{self, Patience};
use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::node::{NodeState, NodeView, NodeWaitFailure};
use iceoryx2::prelude::*;
use nix::sys::signal::Signal;
use std::collections::{HashMap, HashSet};
use std::time::Duration;

/// Create the node of a role (stale resources of dead nodes are removed by iceoryx2 on
/// creation), and install the signal handlers of [`crate::signals`] over iceoryx2's.
pub fn open_node(name: &str) -> Result<Node<ipc::Service>, IpcError> {
    quiet_defaults();
    let node_name = NodeName::new(name).map_err(|e| IpcError::Node {
        name: name.to_string(),
        cause: Box::new(e),
    })?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .create::<ipc::Service>()
        .map_err(|e| IpcError::Node {
            name: name.to_string(),
            cause: Box::new(e),
        })?;
    // The first wait installs iceoryx2's handlers; ours go over them (and chain to them).
    if let Err(NodeWaitFailure::TerminationRequest) = node.wait(Duration::ZERO) {
        signals::note_termination(Signal::SIGTERM);
    }
    signals::install();
    Ok(node)
}

/// iceoryx2 warns that it runs on its default config, which is intended here (its own tools see
/// the runtime with the same defaults); keep its log to errors unless IOX2_LOG_LEVEL says
/// otherwise.
pub(crate) fn quiet_defaults() {
    set_log_level_from_env_or(LogLevel::Error);
}

/// Err(Terminated) if a termination signal (SIGINT, SIGTERM, SIGHUP, SIGQUIT) arrived. Any other
/// signal (SIGCONT, for one) is not a reason to stop.
pub fn check_signal(node: &Node<ipc::Service>) -> Result<(), IpcError> {
    // Without this module's handlers, only iceoryx2's see SIGINT and SIGTERM.
    if !signals::installed() {
        if let Err(NodeWaitFailure::TerminationRequest) = node.wait(Duration::ZERO) {
            signals::note_termination(Signal::SIGTERM);
        }
    }
    match signals::termination() {
        Some(signal) => Err(IpcError::Terminated { signal }),
        None => Ok(()),
    }
}

/// The nodes on this host whose processes are alive, at one moment.
#[derive(Debug, Clone, Default)]
pub struct LiveNodes(pub(super) HashSet<UniqueNodeId>);

impl LiveNodes {
    /// Look at every node on this host.
    pub fn scan() -> Self {
        let mut ids = HashSet::new();
        for_each_node(|state| {
            if let NodeState::Alive(view) = state {
                ids.insert(*view.id());
            }
        });
        Self(ids)
    }
}

/// The names of the nodes on this host (alive or dead) whose details can be read.
pub(super) fn node_names() -> HashMap<UniqueNodeId, String> {
    let mut names = HashMap::new();
    for_each_node(|state| {
        let view = match &state {
            NodeState::Alive(v) => v.details().as_ref().map(|d| (*v.id(), d)),
            NodeState::Dead(v) => v.details().as_ref().map(|d| (*v.id(), d)),
            _ => None,
        };
        if let Some((id, d)) = view {
            names.insert(id, d.name().as_str().to_string());
        }
    });
    names
}

/// The nodes of this host whose name is `name` and whose processes are alive.
pub fn live_nodes_named(name: &str) -> Vec<UniqueNodeId> {
    let mut ids = Vec::new();
    for_each_node(|state| {
        if let NodeState::Alive(v) = &state {
            if v.details()
                .as_ref()
                .is_some_and(|d| d.name().as_str() == name)
            {
                ids.push(*v.id());
            }
        }
    });
    ids
}

/// How many nodes on this host are dead (their processes ended without cleaning up).
pub fn dead_nodes() -> usize {
    let mut n = 0;
    for_each_node(|state| n += usize::from(matches!(state, NodeState::Dead(_))));
    n
}

/// Call `f` with the state of every node on this host (cost: one directory listing and one
/// liveness check per node).
fn for_each_node(mut f: impl FnMut(NodeState<ipc::Service>)) {
    quiet_defaults();
    let _ = Node::<ipc::Service>::list(Config::global_config(), |state| {
        f(state);
        CallbackProgression::Continue
    });
}

/// Remove the resources of every dead node on this host (what iceoryx2 also does when a node
/// is created); returns how many were removed.
pub fn cleanup_dead_nodes(node: &Node<ipc::Service>) -> u64 {
    node.try_cleanup_dead_nodes().cleanups
}

/// Wait until `ready()` holds, checking every millisecond, for at most `timeout` (of time this
/// process was running: see [`Patience`]).
pub fn wait_until(
    node: &Node<ipc::Service>,
    what: &str,
    timeout: Duration,
    mut ready: impl FnMut() -> bool,
) -> Result<(), IpcError> {
    let mut patience = Patience::new(timeout);
    while !ready() {
        if patience.exhausted() {
            return Err(IpcError::Timeout {
                service: what.to_string(),
                timeout,
            });
        }
        check_signal(node)?;
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(())
}
