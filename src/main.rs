//! `fimrh`: the one command-line binary. `main` only parses arguments and maps errors to exit
//! codes; the work lives in the modules.

mod bench;
mod cli;
mod experiment;
mod figures;
mod output;
mod problem;
mod runtime;
mod supervisor;
mod team_experiment;

use std::process::ExitCode;

fn main() -> ExitCode {
    cli::main()
}
