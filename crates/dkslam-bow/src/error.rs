//! The crate's error type.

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
    #[error(transparent)]
    Io(#[from] dkslam_base::fs::FileError),
    /// A saved database is not valid (wrong magic or version, truncated, corrupt).
    #[error(transparent)]
    Format(#[from] dkslam_base::fs::FormatError),
}

/// `Result` with [`BowError`].
pub type Result<T> = std::result::Result<T, BowError>;
