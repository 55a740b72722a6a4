//! DK-SLAM monocular visual SLAM: the facade that ties extraction ([`dkslam_features`]),
//! tracking and local mapping ([`dkslam_track`]) and loop closing ([`dkslam_loop`]) into one
//! [`Slam`] that takes images and gives poses. The `dkslam` command line is the `dkslam-cli`
//! crate. The facade re-exports the types of its signatures ([`PinholeCamera`], [`Se3`],
//! [`GrayImage`], [`Map`], ...), so that a program needs no other dkslam crate to drive it.
//!
//! Depends on `dkslam-geom`, `dkslam-features`, `dkslam-map`, `dkslam-track` and `dkslam-loop` in
//! the workspace (not on `dkslam-maml`, the trainer); externally on `image`, `serde` with `toml`
//! ([`SlamConfig`] files), `thiserror` and `tracing`, and on `rerun` with the `rerun` feature.
//!
//! # Examples
//!
//! A static camera on a small image rendered in memory (the renderer of `dkslam-data`, a
//! dev-dependency): without parallax the monocular map cannot start, and each report says why.
//!
//! ```
//! use dkslam::{Slam, SlamConfig, SlamError, TrackingState};
//! use dkslam_data::synth::{Preset, Sequence, SequenceSpec};
//!
//! let mut spec = SequenceSpec::new(Preset::Static);
//! (spec.width, spec.height, spec.frames, spec.texture_size) = (160, 120, Some(3), 64);
//! let seq = Sequence::new(&spec).unwrap();
//! let textures = seq.textures();
//! let mut renderer = seq.renderer(&textures);
//! let mut slam = Slam::new(SlamConfig::default(), seq.camera).unwrap();
//! for i in 0..seq.len() {
//!     let image = seq.render_frame(&mut renderer, i);
//!     let out = slam.process(&image, seq.timestamps_ns[i]).unwrap();
//!     assert_eq!(out.report.index, i);
//!     assert!(matches!(out.report.state, TrackingState::NotInitialised(_)), "{:?}", out.report.state);
//! }
//! assert_eq!(slam.frames(), 3);
//! assert!(slam.map().is_empty());
//! // An image of another size is refused.
//! let wrong = dkslam::GrayImage::new(80, 60);
//! assert!(matches!(slam.process(&wrong, i64::MAX), Err(SlamError::ImageSize { .. })));
//! ```
//!
//! The usual loop over a camera's images (`no_run`: a sketch over images and a camera of your
//! own, and it writes `map.dkmap` into the working directory):
//!
//! ```no_run
//! use dkslam::{Slam, SlamConfig};
//! # fn run(camera: dkslam::PinholeCamera, images: Vec<(i64, dkslam::GrayImage)>) -> dkslam::Result<()> {
//! let mut slam = Slam::new(SlamConfig::default(), camera)?;
//! for (t_ns, image) in &images {
//!     let out = slam.process(image, *t_ns)?;
//!     let r = &out.report;
//!     println!("{} {:?} {:?}", r.index, r.state, r.world_from_cam.map(|p| p.translation));
//! }
//! slam.save_map(std::path::Path::new("map.dkmap"))?;
//! # Ok(()) }
//! ```
//!
//! [`Slam`] is the synchronous mode: local mapping and loop closing finish before
//! [`Slam::process`] returns, so two runs on the same input give byte-identical results.
//! [`AsyncSlam`] is the async mode: extraction, tracking and the global BA after a loop
//! closure on their own threads over bounded channels (see its documentation for what runs
//! where).

mod config;
mod observer;
mod pipeline;
#[cfg(feature = "rerun")]
mod rerun_observer;
mod slam;

pub use config::{
    ExtractorKind, ExtractorSettings, LocalMapping, Mode, SlamConfig, Threading,
    MAX_EXTRACTION_WORKERS, SLAM_CONFIG_VERSION,
};
pub use dkslam_track::{
    ArchivedMap, CoarseReport, CoarseVerdict, FrameReport, PoseDifference, StageTimes,
    TrackingState,
};
pub use observer::{LogObserver, Observer};
pub use pipeline::{AsyncSlam, QUEUE_FRAMES};
#[cfg(feature = "rerun")]
pub use rerun_observer::{RerunError, RerunObserver};
pub use slam::{FrameOutcome, Slam, SlamError};

// The types of the facade's signatures, so that `dkslam` alone is enough to drive it: the
// camera and poses, the image type, the map and its ids, and what a loop closure reports.
pub use dkslam_geom::{PinholeCamera, Se3, Sim3};
pub use dkslam_loop::LoopClosure;
pub use dkslam_map::{BaImportReport, KeyframeId, LandmarkId, Map};
pub use dkslam_track::{InitStatus, LostReason};
pub use image::GrayImage;

/// Result alias of the facade.
pub type Result<T> = std::result::Result<T, SlamError>;
