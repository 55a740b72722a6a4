//! The map and graph store of dkslam: one owned structure for everything the SLAM knows, with
//! typed ids and ordered iteration, so tracking, local mapping and loop closing read and change
//! it without raw pointers, global counters or per-object locks.
//!
//! - [`Keyframe`]s: timestamp, `world_from_cam`, camera, keypoints with pyramid level, binary
//!   and float descriptors, BoW vector, and the [`Landmark`] each keypoint observes.
//! - [`Landmark`]s: `point_in_world`, observations, representative descriptor, viewing
//!   direction and valid distance range, visible/found counters, reference keyframe.
//! - Graphs on petgraph: covisibility (weight = shared landmarks, kept incrementally), the
//!   spanning tree, loop edges, and the [`EssentialGraph`] built from them.
//! - Operations that keep the invariants listed on [`Map`] ([`Map::check`] verifies them):
//!   add/remove keyframes and landmarks, add/erase observations, fuse landmarks, culling
//!   ([`CullParams`]), Sim(3) corrections ([`Map::apply_sim3_correction`]), BA export/import
//!   ([`Map::export_ba`], [`Map::import_ba`]).
//! - A per-frame trajectory stored relative to reference keyframes ([`Map::trajectory`]).
//! - Versioned, checksummed save/load with atomic replacement ([`Map::save`], [`Map::load`]).
//!
//! Tracking (`dkslam-track`) and loop closing (`dkslam-loop`) both work on one [`Map`]; a
//! [`BaWorker`] solves exported BA problems on a thread of its own for the async modes.
//!
//! Depends on `dkslam-base`, `dkslam-geom`, `dkslam-ba` (the BA problems it exports and imports)
//! and `dkslam-bow` (its BoW database, [`MapBow`]; [`BowParams`] and [`LoopResult`] are
//! re-exported) in the workspace; externally on `nalgebra`, `petgraph` (the graphs),
//! `thiserror` and `tracing`, and on `serde` with the `serde` feature. The crate's
//! [README](https://github.com/dkslam/dkslam/blob/main/crates/dkslam-map/README.md)
//! (`crates/dkslam-map/README.md`, whose example also runs as a doctest) describes the
//! structures, the invariants and the file format, and how to fuzz the loader.
//!
//! Frames and units: poses are `world_from_cam` (camera to world, camera looking down `+z`),
//! positions in map units (metres up to the monocular scale), keypoints in undistorted pixels at
//! pyramid level 0, timestamps in nanoseconds.
//!
//! ```
//! use dkslam_map::{Keypoint, Map, NewKeyframe};
//! use dkslam_map::synthetic::synthetic_camera;
//! use dkslam_geom::Se3;
//! use nalgebra::Vector3;
//!
//! let kp = |x: f32, y: f32| Keypoint { x, y, level: 0, angle: None };
//! let mut map = Map::new();
//! let frame = |z: f64| NewKeyframe::new(
//!     0,
//!     Se3::new(Default::default(), Vector3::new(0.0, 0.0, z)),
//!     synthetic_camera(),
//!     vec![kp(100.0, 100.0), kp(200.0, 120.0)],
//!     vec![[1, 2, 3, 4], [5, 6, 7, 8]],
//! );
//! let a = map.add_keyframe(frame(0.0), None).unwrap();
//! let b = map.add_keyframe(frame(0.5), Some(a)).unwrap();
//! let l = map.add_landmark(Vector3::new(0.0, 0.0, 10.0), &[(a, 0), (b, 1)]).unwrap();
//! assert_eq!(map.covisibility_weight(a, b), 1);
//! assert_eq!(map.parent(b).unwrap(), Some(a));
//! map.check().unwrap();
//!
//! // Saving and loading reproduces the map exactly.
//! let copy = Map::from_bytes(&map.to_bytes(), "memory".as_ref()).unwrap();
//! assert_eq!(copy.landmark(l), map.landmark(l));
//! ```

mod ba;
mod check;
mod correction;
mod cull;
mod error;
mod ids;
mod io;
mod keyframe;
mod landmark;
mod map;
pub mod synthetic;
mod trajectory;
mod worker;

pub use ba::{
    map_ba_options, BaExport, BaExportOptions, BaImportReport, BaSelection, BundleAdjustment,
};
pub use check::InvariantViolation;
pub use correction::CorrectionReport;
pub use cull::{CullParams, LandmarkCull};
/// The BoW types of the map's database ([`MapBow`]): its parameters and what a loop query
/// returns, so that the crates above the map need no direct dependency on `dkslam-bow`.
pub use dkslam_bow::{BowParams, LoopResult, UpkeepTimes};
pub use error::{MapError, Result};
pub use ids::{KeyframeId, LandmarkId};
pub use io::{fuzzing, MAP_FORMAT_VERSION};
pub use keyframe::{BowVector, Descriptor256, Keyframe, Keypoint, NewKeyframe, Pyramid};
pub use landmark::{
    hamming, representative_descriptor, Landmark, DISTANCE_RANGE_HIGH, DISTANCE_RANGE_LOW,
};
pub use map::{EssentialEdge, EssentialGraph, LocalMap, Map, MapBow, MemoryUsage, ReplaceOutcome};
pub use trajectory::{FrameRecord, RelativePose};
pub use worker::{BaWorker, Solved};

/// The crate README's example, compiled and run as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;
