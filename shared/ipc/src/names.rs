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

    /// Planner worker `k`.
    pub fn worker(k: usize) -> String {
        format!("fimrh-worker-{k}")
    }
}

/// The names of every iceoryx2 service of run `run_id` that exists on this host (what
/// `iox2 service list` shows, filtered to the run).
pub fn services_of_run(run_id: &str) -> Vec<String> {
    use iceoryx2::prelude::*;
    let prefix = format!("{}/", ServiceNames::new(run_id).root());
    let mut found = Vec::new();
    let _ = ipc::Service::list(Config::global_config(), |s| {
        let name = s.static_details.name().to_string();
        if name.starts_with(&prefix) {
            found.push(name);
        }
        CallbackProgression::Continue
    });
    found.sort();
    found.dedup();
    found
}
