//! Data for dkslam: dataset readers (KITTI odometry, EuRoC MAV, TUM RGB-D), trajectory files
//! (TUM, KITTI, EuRoC CSV) and evaluation metrics (ATE, RPE, KITTI t_rel/r_rel).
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

pub mod augment;
pub mod dataset;
mod error;
pub mod metrics;
pub mod synth;
pub mod trajectory;

pub use dataset::{Dataset, EurocMav, Frame, KittiOdometry, TumRgbd};
pub use error::{DataError, Result};
pub use trajectory::{
    detect_format, format_trajectory, parse_trajectory, read_trajectory, write_trajectory,
    TrajPose, Trajectory, TrajectoryFormat,
};

use std::path::Path;

/// Writes `bytes` to `path` through a temporary file in the same directory and a rename, creating
/// the parent directories; an existing file is replaced only once the new one is complete.
///
/// # Errors
/// [`DataError::Io`] naming the file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    }
    let mut tmp_name = path.file_name().unwrap_or_default().to_os_string();
    tmp_name.push(".tmp");
    let tmp = path.with_file_name(tmp_name);
    std::fs::write(&tmp, bytes).map_err(|e| DataError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| DataError::io(path, e))
}
