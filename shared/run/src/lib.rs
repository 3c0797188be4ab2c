//! fimrh-run: what the processes of a run share — the run context with its runtime settings,
//! CPU affinity, and the run folder, whose every file has one writer type and one reader here
//! ([`dir`]).

mod affinity;
mod context;
pub mod dir;
pub mod say;

pub use affinity::{allowed_cpus, pin_main_thread, pool_builder};
pub use context::{follow_launcher, RunContext, ServiceError, EXIT_FINAL_WRITE};
