//! fimrh-launch: the launcher of `fimrh run`. It checks that the host has room for the run
//! ([`preflight`]), starts the world, the estimator, the planner coordinator and the workers as
//! copies of this binary ([`options`] says with which arguments), supervises them — restarting
//! the estimator and the workers when they die, ending the run when a process that holds state
//! which cannot be rebuilt dies, or a program that took a role of the run is gone — records what
//! happened (`events.csv`, `resources.csv`), and writes the run's summary.

mod external;
mod launcher;
pub mod options;
pub mod preflight;
mod supervisor;
#[cfg(test)]
mod tests;

pub use launcher::{launch, LaunchError, Launched};
pub use options::{child_args, Role};
pub use supervisor::{
    after_death, death, AfterDeath, Ended, Restart, Stop, RESTART_LIMIT, RESTART_WINDOW,
};
