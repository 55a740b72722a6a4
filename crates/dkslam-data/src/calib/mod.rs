//! Readers of camera calibration files: the `P0:` row of a KITTI odometry `calib.txt`
//! ([`read_kitti_calib`]), a EuRoC MAV `cam0/sensor.yaml` with its extrinsics
//! ([`read_euroc_sensor_yaml`], [`EurocCameraInfo`]), and the camera of an ORB-SLAM3 settings
//! file ([`read_orbslam3_settings`]).
//!
//! Each format has a `read_*` function that reads a file and a `parse_*` function that parses
//! text already in memory; the path given to a `parse_*` function is only used in error
//! messages. The result is a validated [`PinholeCamera`] of `dkslam-geom`.
//!
//! # Errors
//!
//! All readers report [`DataError::Read`] when the file cannot be read, and
//! [`DataError::Parse`] naming the file, the 1-based line (0 when the problem is not tied to one
//! line, such as a missing field) and, for the YAML formats, the field. A KITTI image size with
//! a zero dimension is [`DataError::Geom`] with [`GeomError::InvalidCamera`].
//!
//! # Example
//!
//! ```
//! use std::path::Path;
//! use dkslam_data::calib;
//!
//! let text = "P0: 707.0912 0 601.8873 0 0 707.0912 183.1104 0 0 0 1 0\n";
//! let cam = calib::parse_kitti_calib(text, Path::new("calib.txt"), 1226, 370).unwrap();
//! assert_eq!((cam.fx, cam.cx, cam.cy), (707.0912, 601.8873, 183.1104));
//!
//! let e = calib::parse_kitti_calib("P1: 1 2\n", Path::new("seq/calib.txt"), 1226, 370);
//! assert!(e.unwrap_err().to_string().starts_with("seq/calib.txt:0: no 'P0:' row"));
//! ```
//!
//! [`PinholeCamera`]: dkslam_geom::PinholeCamera
//! [`GeomError::InvalidCamera`]: dkslam_geom::GeomError::InvalidCamera

mod euroc;
mod kitti;
mod orbslam3;
mod yaml;

use std::path::Path;

use crate::{DataError, Result};

pub use euroc::{parse_euroc_sensor_yaml, read_euroc_sensor_yaml, EurocCameraInfo};
pub use kitti::{parse_kitti_calib, read_kitti_calib};
pub use orbslam3::{parse_orbslam3_settings, read_orbslam3_settings};

/// The whole text of a calibration file.
fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|source| DataError::Read {
        path: path.to_path_buf(),
        source,
    })
}

/// A number that parses as `f64` and is finite.
fn parse_finite(s: &str) -> Option<f64> {
    s.parse::<f64>().ok().filter(|v| v.is_finite())
}
