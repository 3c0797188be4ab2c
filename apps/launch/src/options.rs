//! The processes of a run and the command line each is started with.
//!
//! Every process reads the run's one description, the run folder's `config.toml` (the config
//! with `[runtime]` resolved, written by the launcher before anything starts), and is told on its
//! command line only what is its own: the run id and folder, the launcher's pid (every process
//! leaves when the launcher dies), the realization where the role uses it (the world and the
//! coordinator), and a worker's index and CPU.

use fimrh_core::config::{RoleHost, RuntimeConfig};
use fimrh_run::dir;
use fimrh_run::RunContext;
use std::fmt;

/// One process of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Role {
    /// The world simulator.
    World,
    /// The estimator.
    Estimator,
    /// The planner coordinator.
    Coordinator,
    /// Planner worker `k`.
    Worker(usize),
    /// The gateway of the remote planner workers (`pool.remote` > 0; fimrh-remote).
    Gateway,
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Role::World => f.write_str("world"),
            Role::Estimator => f.write_str("estimator"),
            Role::Coordinator => f.write_str("coordinator"),
            Role::Worker(k) => write!(f, "worker-{k}"),
            Role::Gateway => f.write_str("gateway"),
        }
    }
}

impl Role {
    /// The roles of a run with `workers` workers, in start order.
    pub fn all(workers: usize) -> Vec<Role> {
        let mut v = vec![Role::World, Role::Estimator, Role::Coordinator];
        v.extend((0..workers).map(Role::Worker));
        v
    }

    /// The roles of a run of `ctx`: [`Role::all`], and the gateway if it has remote slots.
    pub fn of_run(ctx: &RunContext) -> Vec<Role> {
        let mut v = Self::all(ctx.config.runtime.workers);
        if ctx.config.pool.remote > 0 {
            v.push(Role::Gateway);
        }
        v
    }

    /// True if `runtime` leaves this role to an external program (`runtime.world`,
    /// `runtime.planner` = `external`): the launcher starts no process for it.
    pub fn external(self, runtime: &RuntimeConfig) -> bool {
        let host = match self {
            Role::World => runtime.world,
            Role::Estimator => RoleHost::Process,
            // The gateway serves the planner's pool: it goes where the planner goes.
            Role::Coordinator | Role::Worker(_) | Role::Gateway => runtime.planner,
        };
        host == RoleHost::External
    }

    /// The iceoryx2 node name of the role's process (what an external program that takes the
    /// role must use).
    pub fn node_name(self) -> String {
        match self {
            Role::World => fimrh_ipc::node::WORLD.to_string(),
            Role::Estimator => fimrh_ipc::node::ESTIMATOR.to_string(),
            Role::Coordinator => fimrh_ipc::node::COORDINATOR.to_string(),
            Role::Worker(k) => fimrh_ipc::node::worker(k),
            Role::Gateway => fimrh_ipc::node::GATEWAY.to_string(),
        }
    }

    /// True if the run is over only when this process has finished its work (the workers and
    /// the gateway are not: the run ends without them).
    pub fn essential(self) -> bool {
        !matches!(self, Role::Worker(_) | Role::Gateway)
    }

    /// The `fimrh service` subcommand of the role.
    pub fn subcommand(self) -> &'static str {
        match self {
            Role::World => "world",
            Role::Estimator => "estimator",
            Role::Coordinator => "coordinator",
            Role::Worker(_) => "worker",
            Role::Gateway => "gateway",
        }
    }
}

/// The arguments of `fimrh` that start `role` of the run `ctx` (whose `config.toml` the launcher
/// has written into the run folder), with the worker's main thread on `cpu` if given.
pub fn child_args(role: Role, ctx: &RunContext, cpu: Option<usize>) -> Vec<String> {
    let mut v = vec![
        "service".to_string(),
        role.subcommand().to_string(),
        ctx.out.join(dir::CONFIG).display().to_string(),
        "--out".into(),
        ctx.out.display().to_string(),
        "--run-id".into(),
        ctx.run_id.clone(),
        "--launcher".into(),
        std::process::id().to_string(),
    ];
    match role {
        Role::World | Role::Coordinator => {
            v.extend(["--realization".into(), ctx.realization.to_string()]);
        }
        Role::Estimator | Role::Gateway => {}
        Role::Worker(k) => {
            v.extend(["--index".into(), k.to_string()]);
            if let Some(c) = cpu {
                v.extend(["--cpu".into(), c.to_string()]);
            }
        }
    }
    v
}
