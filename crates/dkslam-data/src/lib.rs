//! Data for dkslam: dataset readers behind the [`Dataset`] trait (KITTI odometry, EuRoC MAV, TUM
//! RGB-D), camera calibration files ([`calib`]: KITTI `calib.txt`, EuRoC `sensor.yaml`,
//! ORB-SLAM3 settings), trajectory files (TUM, KITTI, EuRoC CSV) and evaluation metrics (ATE,
//! RPE, KITTI t_rel/r_rel). It also holds the synthetic sequence renderer ([`synth`]), the
//! homographic augmentation shared by the trainer and the keypoint evaluation ([`augment`]),
//! and the locator of the shared test data ([`testdata`]).
//!
//! Depends on `dkslam-base` and `dkslam-geom` in the workspace; externally on `nalgebra`,
//! `image` (decoding the dataset images), `rayon` (the renderer), `serde`, `thiserror` and
//! `tracing`.
//!
//! The metrics follow the reference tools exactly, and the crate's integration tests check them
//! against published outputs of `kitti-odom-eval` and `evo`:
//!
//! - KITTI t_rel/r_rel as in the KITTI devkit: path length over all ground-truth frames, segment
//!   starts every 10 frames, lengths 100..800 m, end frame = first frame strictly farther than
//!   `start + length`, error `inv(est_rel) * gt_rel`, averaged over all segments.
//! - ATE: RMSE of positions after Umeyama alignment (SE(3), Sim(3) or none).
//! - RPE as in evo: pairs by a delta in frames or metres, translation or rotation part.
//!
//! # Example
//!
//! ```
//! use std::path::Path;
//! use dkslam_data::{metrics, parse_trajectory, TrajectoryFormat};
//! use dkslam_geom::AlignmentKind;
//!
//! let gt = "0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n2 2 0 0 0 0 0 1\n3 3 1 0 0 0 0 1\n";
//! let est = "0 0 0 0 0 0 0 1\n1 2 0 0 0 0 0 1\n2 4 0 0 0 0 0 1\n3 6 2 0 0 0 0 1\n";
//! let gt = parse_trajectory(gt, Path::new("gt"), TrajectoryFormat::Tum).unwrap();
//! let est = parse_trajectory(est, Path::new("est"), TrajectoryFormat::Tum).unwrap();
//! let pairs = metrics::associate(&gt, &est, metrics::Association::default()).unwrap();
//! let ate = metrics::ate(&pairs, Some(AlignmentKind::Sim3)).unwrap();
//! assert!(ate.stats.rmse < 1e-9); // the estimate is the ground truth at twice the scale
//! ```
//!
//! A tiny synthetic sequence, rendered in memory, with its exact ground truth:
//!
//! ```
//! use dkslam_data::synth::{Preset, Sequence, SequenceSpec};
//!
//! let spec = SequenceSpec { frames: Some(3), width: 80, height: 60, texture_size: 64, ..SequenceSpec::new(Preset::CityLoop) };
//! let seq = Sequence::new(&spec).unwrap();
//! let textures = seq.textures();
//! let mut renderer = seq.renderer(&textures);
//! let img = seq.render_frame(&mut renderer, 0);
//! assert_eq!(img.dimensions(), (80, 60));
//! assert_eq!(seq.ground_truth().len(), 3);
//! ```

pub mod augment;
pub mod calib;
pub mod dataset;
mod error;
pub mod metrics;
pub mod synth;
pub mod testdata;
pub mod trajectory;

pub use dataset::{Dataset, EurocMav, Frame, KittiOdometry, TumRgbd};
pub use error::{DataError, Result};
pub use trajectory::{
    detect_format, format_trajectory, parse_trajectory, read_trajectory, write_trajectory,
    TrajPose, Trajectory, TrajectoryFormat,
};

use std::path::Path;

/// Writes `bytes` to `path` atomically ([`dkslam_base::fs::write_atomic`]: a synced temporary
/// sibling renamed over the target), creating the parent directories first; an existing file is
/// replaced only once the new one is complete.
///
/// # Errors
/// [`DataError::Io`] naming the file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    }
    dkslam_base::fs::write_atomic(path, bytes).map_err(|e| DataError::io(&e.path, e.source))
}
