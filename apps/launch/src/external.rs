//! Roles that another program takes (`fimrh run --world external`, `--planner external`): the
//! launcher starts everything else and waits for a process that takes each such role, that is
//! an iceoryx2 node with the role's name (docs/protocol.md).

use crate::options::Role;
use fimrh_ipc::{live_nodes_named, Node};
use std::time::Duration;

/// How the wait for an external role ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Taken {
    /// Every role has its process.
    All,
    /// Nobody took `role` within the timeout.
    Missing(Role),
    /// A termination signal arrived.
    Terminated(nix::sys::signal::Signal),
}

/// Say which roles the launcher waits for, and the node name a process that takes one must have.
pub fn announce(run_id: &str, roles: &[Role], timeout: Duration) {
    for role in roles {
        fimrh_run::say!(
            "waiting up to {:.0} s for a program to take the {role} role of run \
             `{run_id}`: an iceoryx2 node named `{}` on the services `fimrh/{run_id}/…` \
             (docs/protocol.md; examples in clients/python/examples)",
            timeout.as_secs_f64(),
            role.node_name()
        );
    }
}

/// Wait until every role of `roles` has a live node of its name, for at most `timeout`.
pub fn wait_for(node: &Node, roles: &[Role], timeout: Duration) -> Taken {
    // Time spent stopped (SIGTSTP, SIGSTOP) does not count.
    let mut patience = fimrh_ipc::Patience::new(timeout);
    let mut left: Vec<Role> = roles.to_vec();
    loop {
        left.retain(|r| live_nodes_named(&r.node_name()).is_empty());
        let Some(&first) = left.first() else {
            return Taken::All;
        };
        if patience.exhausted() {
            return Taken::Missing(first);
        }
        if let Some(signal) = fimrh_ipc::signals::termination() {
            return Taken::Terminated(signal);
        }
        if node.wait(Duration::from_millis(50)).is_err() {
            if let Some(signal) = fimrh_ipc::signals::termination() {
                return Taken::Terminated(signal);
            }
        }
    }
}
