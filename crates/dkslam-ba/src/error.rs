//! The crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong building, solving, reading or writing a problem.
#[derive(Debug, thiserror::Error)]
pub enum BaError {
    /// The problem itself is malformed (an index out of range, a non-finite value, ...).
    #[error("invalid problem: {0}")]
    InvalidProblem(String),
    /// An option is out of its documented range.
    #[error("invalid options: `{field}` {reason}")]
    InvalidOptions {
        /// The offending field of the options struct.
        field: &'static str,
        /// What was wrong with it.
        reason: String,
    },
    /// A file could not be opened, read or written.
    #[error(transparent)]
    Io(#[from] dkslam_base::fs::FileError),
    /// A file was read but its content is not what the format says.
    #[error("{path}:{line}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number where the problem was found.
        line: usize,
        /// What was expected.
        message: String,
    },
    /// The sparse linear solver could not be set up for this structure.
    #[error("sparse linear solver: {0}")]
    Linear(String),
}

/// `Result` with [`BaError`].
pub type Result<T> = std::result::Result<T, BaError>;
