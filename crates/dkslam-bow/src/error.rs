//! The crate's error type.

use std::path::PathBuf;

/// What can go wrong configuring, saving or loading a database.
#[derive(Debug, thiserror::Error)]
pub enum BowError {
    /// A parameter is out of its documented range.
    #[error("invalid BoW parameter `{field}`: {reason}")]
    InvalidParams {
        /// The field of [`crate::BowParams`].
        field: &'static str,
        /// What was wrong.
        reason: String,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A saved database is not valid (wrong magic or version, truncated, corrupt).
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        message: String,
    },
}

/// `Result` with [`BowError`].
pub type Result<T> = std::result::Result<T, BowError>;
