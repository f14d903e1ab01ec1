//! The error type of both command lines, `dpvo` (which re-exports this
//! module as `dpvo_trainer::cli_error`) and `dpvo-fw`, mapped to the exit codes of
//! docs/design.md §7: 2 for bad input or usage (the message names the file and the
//! problem), 1 for an internal failure.

use std::path::Path;

/// A failed subcommand.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// Bad input or usage: exit code 2. The message names the file and what is wrong.
    #[error("{0}")]
    Input(String),
    /// Anything else: exit code 1.
    #[error(transparent)]
    Internal(#[from] anyhow::Error),
}

impl CliError {
    /// A bad-input error about `path`: "`path`: `what`".
    pub fn input(path: impl AsRef<Path>, what: impl std::fmt::Display) -> Self {
        CliError::Input(format!("{}: {}", path.as_ref().display(), what))
    }

    /// A usage error that is not about one file.
    pub fn usage(what: impl std::fmt::Display) -> Self {
        CliError::Input(what.to_string())
    }

    /// An internal failure described by `what` (exit code 1).
    pub fn internal(what: impl std::fmt::Display) -> Self {
        CliError::Internal(anyhow::anyhow!("{what}"))
    }

    /// The process exit code of docs/design.md §7: 2 also for an internal
    /// error whose cause is a bad input (an unwritable output path met deep
    /// in a writer, say).
    pub fn exit_code(&self) -> i32 {
        match self {
            CliError::Input(_) => 2,
            CliError::Internal(e) if e.chain().any(|c| matches!(c.downcast_ref::<CliError>(), Some(CliError::Input(_)))) => 2,
            CliError::Internal(_) => 1,
        }
    }
}

/// Result of a subcommand.
pub type CliResult<T = ()> = Result<T, CliError>;
