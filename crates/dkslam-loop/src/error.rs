//! Errors of loop closing (invalid configuration or a map that refused an operation). A loop
//! that is not closed is not an error: see [`crate::LoopOutcome`].

/// What went wrong.
#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    /// A configuration field is out of range; names the field.
    #[error("loop configuration: `{field}` {reason}")]
    InvalidConfig {
        /// The field (TOML path).
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// The configuration file does not parse; names the source.
    #[error("loop configuration {source_name}: {message}")]
    Parse {
        /// File name or other source.
        source_name: String,
        /// The parser's message.
        message: String,
    },
    /// The map refused an operation (an internal inconsistency; the map says which).
    #[error(transparent)]
    Map(#[from] dkslam_map::MapError),
    /// The optimiser refused its problem.
    #[error(transparent)]
    Ba(#[from] dkslam_ba::BaError),
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, LoopError>;
