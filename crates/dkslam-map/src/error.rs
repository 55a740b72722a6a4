//! The crate's error type.

use crate::ids::{KeyframeId, LandmarkId};

/// What can go wrong changing, saving or loading a map.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    /// A BA thread ([`crate::BaWorker`]) could not be started or has stopped.
    #[error("{0}")]
    Thread(String),
    /// No keyframe with this id (never created, or removed).
    #[error("{0} is not in the map")]
    UnknownKeyframe(KeyframeId),
    /// No landmark with this id (never created, removed or fused into another).
    #[error("{0} is not in the map")]
    UnknownLandmark(LandmarkId),
    /// A keypoint index past the keyframe's keypoints.
    #[error("{keyframe}: keypoint {index} out of range (it has {len} keypoints)")]
    KeypointOutOfRange {
        /// The keyframe.
        keyframe: KeyframeId,
        /// The index asked for.
        index: u32,
        /// Its number of keypoints.
        len: usize,
    },
    /// The keypoint already observes a landmark.
    #[error("{keyframe}: keypoint {index} already observes {existing}")]
    KeypointTaken {
        /// The keyframe.
        keyframe: KeyframeId,
        /// The keypoint.
        index: u32,
        /// The landmark it observes.
        existing: LandmarkId,
    },
    /// The landmark is already observed by this keyframe (at another keypoint).
    #[error("{landmark} is already observed by {keyframe} (keypoint {index})")]
    AlreadyObserved {
        /// The landmark.
        landmark: LandmarkId,
        /// The keyframe.
        keyframe: KeyframeId,
        /// The keypoint that observes it.
        index: u32,
    },
    /// A keyframe handed to the map is inconsistent (lengths, values).
    #[error("invalid keyframe: `{field}` {reason}")]
    InvalidKeyframe {
        /// The field of [`crate::NewKeyframe`].
        field: &'static str,
        /// What was wrong.
        reason: String,
    },
    /// A value handed to the map is out of range (a non-finite point, a bad parameter).
    #[error("invalid `{field}`: {reason}")]
    InvalidValue {
        /// The argument or parameter.
        field: &'static str,
        /// What was wrong.
        reason: String,
    },
    /// A change would break the spanning tree (a cycle, a second root, removing the root).
    #[error("spanning tree: {0}")]
    SpanningTree(String),
    /// A BA result does not belong to the export it is imported against.
    #[error("BA import: {0}")]
    BaMismatch(String),
    /// A file could not be read or written.
    #[error(transparent)]
    Io(#[from] dkslam_base::fs::FileError),
    /// A saved map is not valid (wrong magic or version, truncated, corrupt, inconsistent).
    #[error(transparent)]
    Format(#[from] dkslam_base::fs::FormatError),
    /// The BoW database inside a saved map could not be read.
    #[error("BoW database: {0}")]
    Bow(#[from] dkslam_bow::BowError),
}

/// `Result` with [`MapError`].
pub type Result<T> = std::result::Result<T, MapError>;
