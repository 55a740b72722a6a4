//! Monocular tracking and local mapping for dkslam (paper section III.B): two-view
//! initialisation, coarse-to-fine tracking against the last frame and the local map, the
//! keyframe decision, and local mapping (triangulation, fusion, local BA, culling).
//!
//! Contract: one [`Tracker`] per camera; frames come in time order as 8-bit grayscale images
//! of the camera's size with `timestamp_ns`, through any [`dkslam_features::FeatureExtractor`]
//! (keypoints are undistorted with the camera before use). Every frame gets a
//! [`FrameReport`] with a typed [`TrackingState`] (why initialisation refused, why tracking was
//! lost) and, when tracked, its `world_from_cam`. The map ([`Mapper::map`]; the [`Mapper`] owns it and takes every write) holds keyframes,
//! landmarks and every frame's pose relative to its reference keyframe; mapping runs
//! synchronously by default, so a run is deterministic for a given configuration (all RANSAC
//! draws are seeded by [`TrackerConfig::seed`]). [`Tracker::set_mapping_thread`] runs it on a
//! thread of its own instead, ORB-SLAM's way, with results that depend on timing.
//!
//! Depends on `dkslam-geom`, `dkslam-features` (the extractor trait and the matchers),
//! `dkslam-ba` (pose refinement, the two-view and local BA) and `dkslam-map` (the map, and the
//! BoW types through its re-exports) in the workspace; externally on `nalgebra`, `rayon`,
//! `image`, `serde` with `toml` (the configuration), `thiserror` and `tracing`. It does not
//! depend on `dkslam-loop`: the `dkslam` facade runs loop closing on the keyframes it reports.
//!
//! A static camera, rendered in memory (the renderer of `dkslam-data`, a dev-dependency):
//!
//! ```
//! use dkslam_data::synth::{Preset, Sequence, SequenceSpec};
//! use dkslam_features::{ExtractorConfig, OrbExtractor};
//! use dkslam_map::Pyramid;
//! use dkslam_track::{InitStatus, Mapper, Tracker, TrackerConfig, TrackingState};
//!
//! let mut spec = SequenceSpec::new(Preset::Static);
//! (spec.width, spec.height, spec.frames, spec.texture_size) = (160, 120, Some(3), 64);
//! let seq = Sequence::new(&spec).unwrap();
//! let textures = seq.textures();
//! let mut renderer = seq.renderer(&textures);
//! let mut orb = OrbExtractor::new(ExtractorConfig { levels: 4, max_keypoints: 300, threads: 1, ..Default::default() }).unwrap();
//! let mut tracker = Tracker::new(TrackerConfig::default(), seq.camera).unwrap();
//! let mut mapper = Mapper::new().unwrap();
//! for i in 0..seq.len() {
//!     let image = seq.render_frame(&mut renderer, i);
//!     let pyramid = Pyramid { scale_factor: 1.2, levels: 4 };
//!     let report = tracker.track_image(&mut mapper, &mut orb, &image, seq.timestamps_ns[i], pyramid).unwrap();
//!     // A camera that does not move never initialises, and says why.
//!     assert!(matches!(report.state, TrackingState::NotInitialised(_)), "{:?}", report.state);
//! }
//! assert!(mapper.map().is_empty());
//! ```

mod config;
mod epipolar;
mod error;
mod frame;
mod mapping;
mod mapping_thread;
pub mod matching;
mod photometric;
pub mod pnp;
mod tracker;
pub mod two_view;

pub use config::{
    CoarseParams, InitParams, KeyframeParams, MappingParams, MatchParams, TrackerConfig,
    WeakTracking, CONFIG_VERSION,
};
pub use error::{Result, TrackError};
pub use frame::{pyramid_of, Frame};
pub use photometric::{CoarseReport, CoarseVerdict};
pub use tracker::{
    ArchivedMap, FrameReport, InitStatus, LostReason, Mapper, PoseDifference, StageTimes, Tracker,
    TrackerMode, TrackingState,
};
