//! Exit-code classes of docs/cli.md: 1 for usage or input errors, 2 for internal errors.

/// A failed command: whose fault it was decides the exit code.
#[derive(Debug)]
pub enum Failure {
    /// Bad usage or bad input (exit 1).
    Input(anyhow::Error),
    /// Our fault or not built yet (exit 2).
    Internal(anyhow::Error),
}

impl<E: Into<anyhow::Error>> From<E> for Failure {
    fn from(e: E) -> Self {
        Failure::Input(e.into())
    }
}

/// Result of a subcommand.
pub type CmdResult = Result<(), Failure>;
