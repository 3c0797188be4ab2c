//! fimrh-launch: the launcher of `fimrh run`. It starts the world, the estimator, the planner
//! coordinator and the workers as copies of this binary ([`options`] says with which
//! arguments), supervises them — restarting the estimator and the workers when they die, ending
//! the run when a process that holds state which cannot be rebuilt dies — records what happened
//! (`events.csv`, `resources.csv`), and writes the run's summary.

mod external;
mod launcher;
pub mod options;
mod supervisor;

pub use launcher::{launch, LaunchError, Launched};
pub use options::{child_args, Role};
pub use supervisor::{Ended, Restart, Stop, RESTART_LIMIT, RESTART_WINDOW};
