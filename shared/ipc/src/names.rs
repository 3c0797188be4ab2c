//! Service names. Every name starts with `fimrh/<run id>/`, so runs never meet.

use iceoryx2::prelude::EventId;

/// Event id the coordinator sends on the control service when the run is over.
pub const SHUTDOWN_EVENT: EventId = EventId::new(1);

/// The service names of one run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    root: String,
}

impl ServiceNames {
    /// The names of run `run_id`.
    pub fn new(run_id: &str) -> Self {
        Self {
            root: format!("fimrh/{run_id}"),
        }
    }

    /// Why `run_id` cannot name a run, if it cannot: it must be letters, digits, `-` or `_`,
    /// and short enough that every service name of the run fits iceoryx2's limit.
    pub fn check_run_id(run_id: &str) -> Result<(), String> {
        if run_id.is_empty()
            || !run_id
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            return Err(format!(
                "must be letters, digits, '-' or '_', got `{run_id}`"
            ));
        }
        let longest = Self::new(run_id).longest();
        let most = iceoryx2::prelude::ServiceName::max_len();
        if longest > most {
            return Err(format!(
                "is {} characters long; at most {} fit (the longest service name of a run, \
                 `{}`, must fit iceoryx2's limit of {most})",
                run_id.len(),
                run_id.len() - (longest - most),
                Self::new("<run id>").problems()
            ));
        }
        Ok(())
    }

    /// The length of the longest service name of the run (its workers' channels included, up
    /// to the most workers a run may have).
    pub fn longest(&self) -> usize {
        [
            self.measurements(),
            self.estimates(),
            self.moves(),
            self.problems(),
            self.jobs(crate::MAX_WORKERS - 1),
            self.results(),
            self.control(),
        ]
        .iter()
        .map(String::len)
        .max()
        .unwrap_or(0)
    }

    /// `fimrh/<run id>`.
    pub fn root(&self) -> &str {
        &self.root
    }

    /// world → estimator.
    pub fn measurements(&self) -> String {
        format!("{}/measurements", self.root)
    }
    /// estimator → coordinator.
    pub fn estimates(&self) -> String {
        format!("{}/estimates", self.root)
    }
    /// coordinator → world.
    pub fn moves(&self) -> String {
        format!("{}/moves", self.root)
    }
    /// coordinator → workers: the problem state. Only the newest problem matters to a worker:
    /// both sides open it with [`crate::Backlog::Newest`].
    pub fn problems(&self) -> String {
        format!("{}/planner/problems", self.root)
    }
    /// coordinator → worker `k`: its jobs.
    pub fn jobs(&self, k: usize) -> String {
        format!("{}/planner/jobs/{k}", self.root)
    }
    /// workers → coordinator.
    pub fn results(&self) -> String {
        format!("{}/planner/results", self.root)
    }
    /// coordinator → everyone: shutdown.
    pub fn control(&self) -> String {
        format!("{}/control", self.root)
    }
}

/// Node names, after the roles.
pub mod node {
    /// The world simulator.
    pub const WORLD: &str = "fimrh-world";
    /// The estimator.
    pub const ESTIMATOR: &str = "fimrh-estimator";
    /// The planner coordinator.
    pub const COORDINATOR: &str = "fimrh-coordinator";
    /// The launcher of `fimrh run`.
    pub const LAUNCHER: &str = "fimrh-launcher";
    /// The gateway of the remote worker slots (`pool.remote` > 0).
    pub const GATEWAY: &str = "fimrh-gateway";

    /// Planner worker `k`.
    pub fn worker(k: usize) -> String {
        format!("fimrh-worker-{k}")
    }
}

/// The names of every iceoryx2 service of run `run_id` that exists on this host (what
/// `iox2 service list` shows, filtered to the run), those that dead processes left included.
pub fn services_of_run(run_id: &str) -> Vec<String> {
    run_services(run_id, |_| true)
}

/// [`services_of_run`] that a participant holds: a live node whose name starts with
/// [`crate::PARTICIPANT_PREFIX`] is attached, or its nodes cannot be read. Services that only
/// observers (or dead nodes) hold do not count: an observer may attach before a run starts
/// and never changes it (docs/protocol.md).
pub fn services_held_of_run(run_id: &str) -> Vec<String> {
    run_services(run_id, held_by_a_participant)
}

fn run_services(
    run_id: &str,
    keep: impl Fn(&iceoryx2::service::ServiceDetails<iceoryx2::prelude::ipc::Service>) -> bool,
) -> Vec<String> {
    use iceoryx2::prelude::*;
    crate::channel::nodes::quiet_defaults();
    let prefix = format!("{}/", ServiceNames::new(run_id).root());
    let mut found = Vec::new();
    let _ = ipc::Service::list(Config::global_config(), |s| {
        let name = s.static_details.name().to_string();
        if name.starts_with(&prefix) && keep(&s) {
            found.push(name);
        }
        CallbackProgression::Continue
    });
    found.sort();
    found.dedup();
    found
}

/// True unless every node attached to `s` is an observer or dead (unknown counts as held).
fn held_by_a_participant(
    s: &iceoryx2::service::ServiceDetails<iceoryx2::prelude::ipc::Service>,
) -> bool {
    use iceoryx2::node::{NodeState, NodeView};
    let Some(dynamic) = &s.dynamic_details else {
        return true;
    };
    dynamic.nodes.iter().any(|n| match n {
        NodeState::Alive(v) => v
            .details()
            .as_ref()
            .is_none_or(|d| d.name().as_str().starts_with(crate::PARTICIPANT_PREFIX)),
        NodeState::Dead(_) => false,
        NodeState::Inaccessible(_) | NodeState::Undefined(_) => true,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The longest run id accepted gives service names iceoryx2 accepts; one more character is
    /// refused, naming the limit.
    #[test]
    fn the_longest_run_id_fits_and_one_more_is_refused() {
        let most = iceoryx2::prelude::ServiceName::max_len();
        let fits = (1..400)
            .rev()
            .find(|&n| ServiceNames::check_run_id(&"r".repeat(n)).is_ok())
            .expect("some length fits");
        let names = ServiceNames::new(&"r".repeat(fits));
        for name in [
            names.problems(),
            names.jobs(crate::MAX_WORKERS - 1),
            names.measurements(),
        ] {
            assert!(name.len() <= most);
            iceoryx2::prelude::ServiceName::new(&name).expect("iceoryx2 takes it");
        }
        let e = ServiceNames::check_run_id(&"r".repeat(fits + 1)).expect_err("too long");
        assert!(e.contains(&format!("at most {fits} fit")), "{e}");
        assert!(ServiceNames::check_run_id("a/b").is_err());
        assert!(ServiceNames::check_run_id("").is_err());
    }
}
