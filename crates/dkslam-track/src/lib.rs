//! Monocular tracking and local mapping for dkslam (paper section III.B).

mod error;
pub mod two_view;

pub use error::{Result, TrackError};
