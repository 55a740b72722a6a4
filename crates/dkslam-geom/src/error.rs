/// Errors of the geometry crate.
#[derive(Debug, thiserror::Error)]
pub enum GeomError {
    /// Alignment needs at least as many point pairs as its degrees of freedom determine.
    #[error("alignment needs at least {needed} point pairs, got {got}")]
    TooFewPoints {
        /// Minimum number of pairs.
        needed: usize,
        /// Number supplied.
        got: usize,
    },
    /// The two point sets have different lengths.
    #[error(
        "alignment point sets differ in length: {source_len} source vs {target_len} target points"
    )]
    LengthMismatch {
        /// Number of source points.
        source_len: usize,
        /// Number of target points.
        target_len: usize,
    },
    /// The input is degenerate (all points equal, collinear for a rotation, ...).
    #[error("degenerate input: {0}")]
    Degenerate(String),
    /// A camera parameter is out of range.
    #[error("invalid camera: {0}")]
    InvalidCamera(String),
}

/// Result type of the geometry crate.
pub type Result<T> = std::result::Result<T, GeomError>;
