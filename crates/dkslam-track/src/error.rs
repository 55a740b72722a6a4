//! The crate's error type.

/// What can go wrong configuring or running the tracker (failures to track are not errors: they
/// are [`crate::TrackingState`]s).
#[derive(Debug, thiserror::Error)]
pub enum TrackError {
    /// A configuration field is out of range.
    #[error("invalid tracker configuration `{field}`: {reason}")]
    Config {
        /// The field.
        field: &'static str,
        /// What was wrong.
        reason: String,
    },
    /// A map given for localisation cannot be used (no keyframes, no BoW database).
    #[error("map for localisation: {0}")]
    UnusableMap(String),
    /// Feature extraction failed.
    #[error("feature extraction: {0}")]
    Features(#[from] dkslam_features::FeatureError),
    /// A map operation failed (a bug if it happens: the tracker only passes valid ids).
    #[error("map: {0}")]
    Map(#[from] dkslam_map::MapError),
    /// Bundle adjustment refused its problem.
    #[error("bundle adjustment: {0}")]
    Ba(#[from] dkslam_ba::BaError),
    /// An input image does not match the camera.
    #[error("image of {width}x{height}, the camera is {camera_width}x{camera_height}")]
    ImageSize {
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
        /// Camera width.
        camera_width: u32,
        /// Camera height.
        camera_height: u32,
    },
}

/// `Result` with [`TrackError`].
pub type Result<T> = std::result::Result<T, TrackError>;
