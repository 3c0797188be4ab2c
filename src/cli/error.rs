//! The binary's one error type: its kind decides the exit code — 2 when the user's input is
//! wrong (arguments, config, problem file), 1 when running failed.

use std::fmt;

/// An error with its exit code.
#[derive(Debug)]
pub enum CliError {
    /// The user's input is wrong: exit code 2.
    User(anyhow::Error),
    /// Running failed: exit code 1.
    Failed(anyhow::Error),
}

impl CliError {
    /// The process's exit code.
    pub fn code(&self) -> u8 {
        match self {
            CliError::User(_) => 2,
            CliError::Failed(_) => 1,
        }
    }
}

impl fmt::Display for CliError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CliError::User(e) | CliError::Failed(e) => write!(f, "{e:#}"),
        }
    }
}

/// A user error with this message.
pub fn user(message: impl fmt::Display) -> CliError {
    CliError::User(anyhow::anyhow!("{message}"))
}

impl From<anyhow::Error> for CliError {
    fn from(e: anyhow::Error) -> Self {
        CliError::Failed(e)
    }
}

impl From<fimrh_core::config::ConfigError> for CliError {
    fn from(e: fimrh_core::config::ConfigError) -> Self {
        CliError::User(e.into())
    }
}

impl From<fimrh_core::problem_file::ProblemFileError> for CliError {
    fn from(e: fimrh_core::problem_file::ProblemFileError) -> Self {
        CliError::User(e.into())
    }
}

impl From<fimrh_core::plan::PlanError> for CliError {
    fn from(e: fimrh_core::plan::PlanError) -> Self {
        CliError::User(e.into())
    }
}

impl From<fimrh_lab::LabError> for CliError {
    fn from(e: fimrh_lab::LabError) -> Self {
        match e {
            // Partial folders that are not one whole sweep are the user's input.
            fimrh_lab::LabError::Merge(e) => CliError::User(e.into()),
            e => CliError::Failed(e.into()),
        }
    }
}

impl From<fimrh_launch::LaunchError> for CliError {
    fn from(e: fimrh_launch::LaunchError) -> Self {
        CliError::Failed(e.into())
    }
}

impl From<fimrh_run::ServiceError> for CliError {
    fn from(e: fimrh_run::ServiceError) -> Self {
        CliError::Failed(e.into())
    }
}

impl From<fimrh_run::dir::DirError> for CliError {
    fn from(e: fimrh_run::dir::DirError) -> Self {
        CliError::Failed(e.into())
    }
}

impl From<fimrh_bench::BenchError> for CliError {
    fn from(e: fimrh_bench::BenchError) -> Self {
        match e {
            fimrh_bench::BenchError::Usage(m) => user(m),
            e => CliError::Failed(e.into()),
        }
    }
}
