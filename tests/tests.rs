//! Integration tests: one binary, one module per area. Most run the real `fimrh` binary;
//! `in_process` runs the services as threads.

mod common;
mod config_rejection;
mod estimate_cli;
mod experiment;
mod faults;
mod garbage;
mod in_process;
mod plan_at;
mod plan_cli;
mod protocol;
mod runtime;
mod sim_cli;
