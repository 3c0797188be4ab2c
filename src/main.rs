//! `fimrh`: the one command-line binary. It parses the command line, runs the verb, and maps its
//! error to an exit code; the work lives in the libraries.

mod cli;

fn main() -> std::process::ExitCode {
    cli::main()
}
