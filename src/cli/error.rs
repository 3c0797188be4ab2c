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
            // A service that could not write its final files says so to its launcher (exit 3).
            CliError::Failed(e) => e
                .downcast_ref::<fimrh_run::ServiceError>()
                .map_or(1, fimrh_run::ServiceError::exit_code),
        }
    }
}

impl fmt::Display for CliError {
    /// The error and its causes, each cause once. fimrh's own errors print their cause and do
    /// not return it as a source (docs/architecture.md, errors); a cause whose text the message
    /// already holds (another crate's error that quotes its source) is not repeated.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CliError::User(e) | CliError::Failed(e) => {
                let mut text = e.to_string();
                for cause in e.chain().skip(1) {
                    let c = cause.to_string();
                    if !text.contains(&c) {
                        text.push_str(": ");
                        text.push_str(&c);
                    }
                }
                f.write_str(&text)
            }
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
            fimrh_lab::LabError::Out(e) => e.into(),
            fimrh_lab::LabError::Config(e) => e.into(),
            e => CliError::Failed(e.into()),
        }
    }
}

impl From<fimrh_launch::LaunchError> for CliError {
    fn from(e: fimrh_launch::LaunchError) -> Self {
        if e.is_usage() {
            CliError::User(e.into())
        } else {
            CliError::Failed(e.into())
        }
    }
}

impl From<fimrh_run::dir::OutError> for CliError {
    fn from(e: fimrh_run::dir::OutError) -> Self {
        CliError::User(e.into())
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A disk-full error is said once: fimrh's errors print their cause and do not return it
    /// as a source too, and a cause that another error quotes is not repeated.
    #[test]
    fn a_cause_the_message_quotes_is_not_repeated() {
        let e = fimrh_run::dir::DirError::Io {
            path: "run/estimates.csv".into(),
            cause: std::io::Error::from_raw_os_error(28),
        };
        assert!(std::error::Error::source(&e).is_none());
        let text = CliError::from(e).to_string();
        assert_eq!(text.matches("No space left on device").count(), 1, "{text}");
        assert!(text.contains("run/estimates.csv"), "{text}");
        let nested = CliError::Failed(
            anyhow::Error::new(std::io::Error::from_raw_os_error(28)).context("cannot write"),
        );
        let text = nested.to_string();
        assert!(
            text.starts_with("cannot write: No space left on device"),
            "{text}"
        );
        assert_eq!(text.matches("No space left").count(), 1, "{text}");
    }
}
