//! Integration tests: one binary, one module per area. They run the real `fimrh` binary.

mod common;
mod config_rejection;
mod experiment;
mod faults;
mod plan_cli;
mod runtime;
mod sim_cli;
