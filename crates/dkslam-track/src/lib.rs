//! Monocular tracking and local mapping for dkslam (paper section III.B): two-view
//! initialisation, coarse-to-fine tracking against the last frame and the local map, the
//! keyframe decision, and local mapping (triangulation, fusion, local BA, culling).

mod config;
mod error;
mod frame;
mod mapping;
pub mod matching;
mod photometric;
mod tracker;
pub mod two_view;

pub use config::{
    InitParams, KeyframeParams, MappingParams, MatchParams, TrackerConfig, CONFIG_VERSION,
};
pub use error::{Result, TrackError};
pub use frame::Frame;
pub use tracker::{FrameReport, InitStatus, LostReason, StageTimes, Tracker, TrackingState};
