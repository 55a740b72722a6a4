//! DK-SLAM monocular visual SLAM: the facade that ties extraction ([`dkslam_features`]),
//! tracking and local mapping ([`dkslam_track`]) and loop closing ([`dkslam_loop`]) into one
//! [`Slam`] that takes images and gives poses. The `dkslam` command line is the `dkslam-cli`
//! crate.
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

pub use config::{ExtractorKind, ExtractorSettings, Mode, SlamConfig, SLAM_CONFIG_VERSION};
pub use dkslam_track::{FrameReport, StageTimes, TrackingState};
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
