//! Geometry for dkslam: SO(3)/SE(3)/Sim(3) Lie groups ([`Se3`], [`Sim3`]), the pinhole camera
//! with radial-tangential distortion ([`PinholeCamera`]), Umeyama alignment ([`umeyama`]) and
//! the homography DLT ([`homography`]). Every crate above it takes its poses, cameras and
//! `nalgebra` types from here (they are re-exported at the crate root).
//!
//! Depends on `dkslam-base` in the workspace (its seeded generator is re-exported as [`rng`]);
//! externally on `nalgebra` and `thiserror`. The readers of calibration files are in
//! `dkslam-data` (`dkslam_data::calib`).
//!
//! # Conventions
//!
//! - Poses are named by the frames they map between: `world_from_cam` maps a point expressed in the
//!   camera frame into the world frame (`p_world = world_from_cam * p_cam`).
//! - Tangent vectors of SE(3) are ordered `[rho (translation, 3), phi (rotation, 3)]`; Sim(3) appends
//!   `sigma` (log of the scale) as a seventh coordinate. Rotations are in radians.
//! - Left and right Jacobians follow Barfoot's *State Estimation for Robotics*:
//!   `exp(xi + d) ~= exp(J_l(xi) d) * exp(xi)` and `exp(xi + d) ~= exp(xi) * exp(J_r(xi) d)`.
//!
//! # Example
//!
//! ```
//! use dkslam_geom::{Distortion, PinholeCamera, Se3, Vector3, Vector6};
//!
//! let world_from_cam = Se3::exp(&Vector6::new(1.0, 0.0, 0.5, 0.0, 0.3, 0.0));
//! let cam_from_world = world_from_cam.inverse();
//! let point_in_world = Vector3::new(2.0, -1.0, 4.0);
//! let point_in_cam = cam_from_world.transform_point(&point_in_world);
//! let back = world_from_cam.transform_point(&point_in_cam);
//! assert!((back - point_in_world).norm() < 1e-12);
//! assert!((world_from_cam.log() - Vector6::new(1.0, 0.0, 0.5, 0.0, 0.3, 0.0)).norm() < 1e-12);
//!
//! // A 640x480 camera without distortion: project the point, then unproject the pixel.
//! let camera = PinholeCamera::new(500.0, 500.0, 319.5, 239.5, 640, 480, Distortion::None).unwrap();
//! let pixel = camera.project(&point_in_cam).unwrap(); // `None` behind the camera
//! assert!(camera.is_in_image(&pixel, 0.0));
//! let ray = camera.unproject(&pixel); // z = 1
//! assert!((ray * point_in_cam.z - point_in_cam).norm() < 1e-9);
//! ```

pub mod align;
pub mod camera;
mod error;
pub mod homography;
/// The seeded generator and hashes (in `dkslam-base`, shared by every crate).
pub use dkslam_base::rng;
pub mod se3;
pub mod sim3;
pub mod so3;

pub use align::{umeyama, Alignment, AlignmentKind};
pub use camera::{Distortion, PinholeCamera};
pub use error::{GeomError, Result};
pub use nalgebra::{
    Isometry3, Matrix3, Matrix4, Matrix6, Point3, Rotation3, SMatrix, SVector, Translation3,
    UnitQuaternion, Vector2, Vector3, Vector4, Vector6,
};
pub use se3::Se3;
pub use sim3::{Sim3, Vector7};

/// A 7x7 matrix (Sim(3) adjoint and Jacobians).
pub type Matrix7 = SMatrix<f64, 7, 7>;
