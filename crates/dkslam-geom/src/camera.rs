//! The pinhole camera with OpenCV's radial-tangential (Brown-Conrady) distortion, and readers for
//! the calibration files of KITTI odometry (`calib.txt`) and EuRoC MAV (`cam0/sensor.yaml`).
//!
//! # Model
//!
//! A point `p = (X, Y, Z)` in the camera frame (x right, y down, z forward) has normalised
//! coordinates `(x, y) = (X / Z, Y / Z)`. Distortion maps them to `(x_d, y_d)` with
//! `r^2 = x^2 + y^2`:
//!
//! ```text
//! radial = 1 + k1 r^2 + k2 r^4 + k3 r^6
//! x_d = x radial + 2 p1 x y + p2 (r^2 + 2 x^2)
//! y_d = y radial + p1 (r^2 + 2 y^2) + 2 p2 x y
//! ```
//!
//! and the pixel is `(u, v) = (fx x_d + cx, fy y_d + cy)`. Pixel coordinates put the centre of
//! the top-left pixel at `(0, 0)`; `u` grows to the right and `v` downwards.
//!
//! # Example
//!
//! ```
//! use dkslam_geom::{Distortion, PinholeCamera, Vector3};
//!
//! let cam = PinholeCamera::new(
//!     458.654, 457.296, 367.215, 248.375, 752, 480,
//!     Distortion::RadTan { k1: -0.28340811, k2: 0.07395907, p1: 0.00019359, p2: 1.76187114e-05, k3: 0.0 },
//! )
//! .unwrap();
//! let point_in_cam = Vector3::new(0.3, -0.2, 2.0);
//! let pixel = cam.project(&point_in_cam).unwrap();
//! assert!(cam.is_in_image(&pixel, 0.0));
//! // `unproject` gives the ray with z = 1; scale it by the depth to get the point back.
//! let back = cam.unproject(&pixel) * point_in_cam.z;
//! assert!((back - point_in_cam).norm() < 1e-9);
//! ```

use std::path::{Path, PathBuf};

use nalgebra::{Matrix2, Matrix2x3, Matrix3, Matrix4, Vector2, Vector3};

use crate::{GeomError, Result, Se3};

/// Points with a depth `z` at or below this value (in the unit of the point, usually metres) are
/// not projected.
pub const MIN_DEPTH: f64 = 1e-9;

/// Maximum number of Gauss-Newton iterations of [`PinholeCamera::undistort_normalized`].
pub const UNDISTORT_MAX_ITERATIONS: usize = 20;

/// [`PinholeCamera::undistort_normalized`] stops once `|distort(x) - x_d|` (normalised image
/// coordinates) falls below this value; at a focal length of 1000 px it is 1e-11 px.
pub const UNDISTORT_TOLERANCE: f64 = 1e-14;

/// How often an undistortion step that increases the residual is halved before the iteration
/// gives up (it only happens far outside the calibrated field of view).
pub const UNDISTORT_MAX_STEP_HALVINGS: usize = 10;

/// The Jacobian of the distortion is treated as singular below this absolute determinant.
const SINGULAR_DETERMINANT: f64 = 1e-12;

/// Tolerance on the fixed entries of a KITTI projection matrix (zero skew, third row `0 0 1`).
const KITTI_STRUCTURE_TOLERANCE: f64 = 1e-9;

/// Tolerance on the orthonormality of the rotation block and on the last row `0 0 0 1` of an
/// EuRoC `T_BS` matrix.
const T_BS_TOLERANCE: f64 = 1e-6;

/// Lens distortion of normalised image coordinates.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Distortion {
    /// An ideal pinhole (rectified images such as KITTI's).
    #[default]
    None,
    /// OpenCV's radial-tangential (Brown-Conrady) model; `k3 = 0` when the calibration has only
    /// four coefficients (EuRoC, Kalibr's `radtan`).
    RadTan {
        /// Second-order radial coefficient.
        k1: f64,
        /// Fourth-order radial coefficient.
        k2: f64,
        /// First tangential coefficient.
        p1: f64,
        /// Second tangential coefficient.
        p2: f64,
        /// Sixth-order radial coefficient.
        k3: f64,
    },
}

impl Distortion {
    /// The coefficients in OpenCV order `[k1, k2, p1, p2, k3]` (all zero for [`Distortion::None`]).
    pub fn coefficients(&self) -> [f64; 5] {
        match *self {
            Self::None => [0.0; 5],
            Self::RadTan { k1, k2, p1, p2, k3 } => [k1, k2, p1, p2, k3],
        }
    }

    /// Whether this is the identity (no model, or all coefficients zero).
    pub fn is_identity(&self) -> bool {
        self.coefficients().iter().all(|c| *c == 0.0)
    }

    /// Applies the distortion to normalised coordinates `(x, y)`.
    pub fn apply(&self, normalized: &Vector2<f64>) -> Vector2<f64> {
        match *self {
            Self::None => *normalized,
            Self::RadTan { k1, k2, p1, p2, k3 } => {
                let (x, y) = (normalized.x, normalized.y);
                let r2 = x * x + y * y;
                let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                Vector2::new(
                    x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
                    y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
                )
            }
        }
    }

    /// The 2x2 Jacobian `d distorted / d normalized` at `normalized`.
    pub fn jacobian(&self, normalized: &Vector2<f64>) -> Matrix2<f64> {
        match *self {
            Self::None => Matrix2::identity(),
            Self::RadTan { k1, k2, p1, p2, k3 } => {
                let (x, y) = (normalized.x, normalized.y);
                let r2 = x * x + y * y;
                let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                // d radial / d r2.
                let dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2);
                let (drdx, drdy) = (2.0 * x * dradial, 2.0 * y * dradial);
                Matrix2::new(
                    radial + x * drdx + 2.0 * p1 * y + 6.0 * p2 * x,
                    x * drdy + 2.0 * p1 * x + 2.0 * p2 * y,
                    y * drdx + 2.0 * p1 * x + 2.0 * p2 * y,
                    radial + y * drdy + 6.0 * p1 * y + 2.0 * p2 * x,
                )
            }
        }
    }
}

/// A pinhole camera with optional radial-tangential distortion.
///
/// Intrinsics are in pixels. See the [module documentation](self) for the model and the pixel
/// convention. The fields are public; [`PinholeCamera::new`] and [`PinholeCamera::validate`]
/// check them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PinholeCamera {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Lens distortion.
    pub distortion: Distortion,
}

/// A camera read from an EuRoC `sensor.yaml`, with its extrinsics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EurocCameraInfo {
    /// The intrinsics, image size and distortion.
    pub camera: PinholeCamera,
    /// `T_BS`: maps points from the camera (sensor) frame into the body (IMU) frame.
    pub body_from_cam: Se3,
    /// `rate_hz`, when the file gives it.
    pub rate_hz: Option<f64>,
}

impl PinholeCamera {
    /// A validated camera.
    ///
    /// # Errors
    /// [`GeomError::InvalidCamera`] as [`PinholeCamera::validate`].
    pub fn new(
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        width: u32,
        height: u32,
        distortion: Distortion,
    ) -> Result<Self> {
        let cam = Self {
            fx,
            fy,
            cx,
            cy,
            width,
            height,
            distortion,
        };
        cam.validate()?;
        Ok(cam)
    }

    /// Checks that the focal lengths are finite and positive, the principal point and the
    /// distortion coefficients finite, and the image non-empty.
    ///
    /// # Errors
    /// [`GeomError::InvalidCamera`] naming the parameter, its value and what was expected.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [("fx", self.fx), ("fy", self.fy)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(GeomError::InvalidCamera(format!(
                    "{name} = {v}: expected a finite focal length > 0 (pixels)"
                )));
            }
        }
        for (name, v) in [("cx", self.cx), ("cy", self.cy)] {
            if !v.is_finite() {
                return Err(GeomError::InvalidCamera(format!(
                    "{name} = {v}: expected a finite principal point coordinate (pixels)"
                )));
            }
        }
        if self.width == 0 || self.height == 0 {
            return Err(GeomError::InvalidCamera(format!(
                "image size {}x{}: expected width and height > 0",
                self.width, self.height
            )));
        }
        let names = ["k1", "k2", "p1", "p2", "k3"];
        for (name, v) in names.iter().zip(self.distortion.coefficients()) {
            if !v.is_finite() {
                return Err(GeomError::InvalidCamera(format!(
                    "distortion coefficient {name} = {v}: expected a finite number"
                )));
            }
        }
        Ok(())
    }

    /// The intrinsic matrix `[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`.
    pub fn k_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Whether the camera has a non-trivial distortion.
    pub fn has_distortion(&self) -> bool {
        !self.distortion.is_identity()
    }

    /// Normalised coordinates to pixels (no distortion applied).
    pub fn normalized_to_pixel(&self, normalized: &Vector2<f64>) -> Vector2<f64> {
        Vector2::new(
            self.fx * normalized.x + self.cx,
            self.fy * normalized.y + self.cy,
        )
    }

    /// Pixels to normalised coordinates (no distortion removed).
    pub fn pixel_to_normalized(&self, pixel: &Vector2<f64>) -> Vector2<f64> {
        Vector2::new((pixel.x - self.cx) / self.fx, (pixel.y - self.cy) / self.fy)
    }

    /// Applies the distortion to normalised coordinates.
    pub fn distort_normalized(&self, normalized: &Vector2<f64>) -> Vector2<f64> {
        self.distortion.apply(normalized)
    }

    /// Inverts the distortion: the normalised coordinates `x` with `distort(x) = distorted`.
    ///
    /// Gauss-Newton (Newton, the system being square) started at `distorted`, at most
    /// [`UNDISTORT_MAX_ITERATIONS`] iterations, stopping once the residual is below
    /// [`UNDISTORT_TOLERANCE`]; a step that increases the residual is halved up to
    /// [`UNDISTORT_MAX_STEP_HALVINGS`] times. Inside the calibrated field of view it converges
    /// in a few iterations. If it does not converge (far outside the image, where the polynomial
    /// folds back) the best estimate found is returned.
    pub fn undistort_normalized(&self, distorted: &Vector2<f64>) -> Vector2<f64> {
        if self.distortion.is_identity() {
            return *distorted;
        }
        let mut x = *distorted;
        let mut residual = self.distortion.apply(&x) - distorted;
        let mut residual_norm = residual.norm();
        for _ in 0..UNDISTORT_MAX_ITERATIONS {
            if residual_norm < UNDISTORT_TOLERANCE {
                break;
            }
            let j = self.distortion.jacobian(&x);
            let det = j.determinant();
            if det.is_nan() || det.abs() <= SINGULAR_DETERMINANT {
                break;
            }
            // Inverse of the 2x2 Jacobian in closed form.
            let j_inv = Matrix2::new(j[(1, 1)], -j[(0, 1)], -j[(1, 0)], j[(0, 0)]) / det;
            let mut step = j_inv * residual;
            let mut improved = false;
            for _ in 0..=UNDISTORT_MAX_STEP_HALVINGS {
                let candidate = x - step;
                let r = self.distortion.apply(&candidate) - distorted;
                let n = r.norm();
                if n < residual_norm {
                    x = candidate;
                    residual = r;
                    residual_norm = n;
                    improved = true;
                    break;
                }
                step *= 0.5;
            }
            if !improved {
                break;
            }
        }
        x
    }

    /// Removes the distortion from a pixel: the pixel where an ideal pinhole camera with the same
    /// `K` would see the same ray (see [`PinholeCamera::undistort_normalized`]).
    pub fn undistort_point(&self, pixel: &Vector2<f64>) -> Vector2<f64> {
        let distorted = self.pixel_to_normalized(pixel);
        self.normalized_to_pixel(&self.undistort_normalized(&distorted))
    }

    /// Projects a point in the camera frame to pixels, with distortion. `None` when the depth
    /// is at most [`MIN_DEPTH`]. The pixel may lie outside the image (see
    /// [`PinholeCamera::is_in_image`]).
    pub fn project(&self, point_in_cam: &Vector3<f64>) -> Option<Vector2<f64>> {
        let normalized = Self::normalize(point_in_cam)?;
        Some(self.normalized_to_pixel(&self.distortion.apply(&normalized)))
    }

    /// Projects a point in the camera frame with the ideal pinhole (distortion ignored). `None`
    /// when the depth is at most [`MIN_DEPTH`].
    pub fn project_undistorted(&self, point_in_cam: &Vector3<f64>) -> Option<Vector2<f64>> {
        Some(self.normalized_to_pixel(&Self::normalize(point_in_cam)?))
    }

    /// The ray through a (distorted) pixel, scaled to `z = 1`: `(x, y, 1)` with `(x, y)` the
    /// undistorted normalised coordinates. Multiply by a depth to get a point.
    pub fn unproject(&self, pixel: &Vector2<f64>) -> Vector3<f64> {
        let n = self.undistort_normalized(&self.pixel_to_normalized(pixel));
        Vector3::new(n.x, n.y, 1.0)
    }

    /// The unit-length bearing vector through a (distorted) pixel.
    pub fn unproject_bearing(&self, pixel: &Vector2<f64>) -> Vector3<f64> {
        self.unproject(pixel).normalize()
    }

    /// The Jacobian `d pixel / d point_in_cam` of [`PinholeCamera::project`], distortion
    /// included. `None` when the depth is at most [`MIN_DEPTH`].
    pub fn project_jacobian(&self, point_in_cam: &Vector3<f64>) -> Option<Matrix2x3<f64>> {
        let normalized = Self::normalize(point_in_cam)?;
        let inv_z = 1.0 / point_in_cam.z;
        // d normalized / d point.
        let dn_dp = Matrix2x3::new(
            inv_z,
            0.0,
            -normalized.x * inv_z,
            0.0,
            inv_z,
            -normalized.y * inv_z,
        );
        let dd_dn = self.distortion.jacobian(&normalized);
        let f = Matrix2::new(self.fx, 0.0, 0.0, self.fy);
        Some(f * dd_dn * dn_dp)
    }

    /// Whether a pixel lies in the image at least `margin` pixels away from its border:
    /// `margin <= u <= width - 1 - margin` and the same for `v` (pixel centres are integers).
    pub fn is_in_image(&self, pixel: &Vector2<f64>, margin: f64) -> bool {
        let max_u = f64::from(self.width) - 1.0 - margin;
        let max_v = f64::from(self.height) - 1.0 - margin;
        pixel.x >= margin && pixel.y >= margin && pixel.x <= max_u && pixel.y <= max_v
    }

    fn normalize(point_in_cam: &Vector3<f64>) -> Option<Vector2<f64>> {
        if point_in_cam.z.is_nan() || point_in_cam.z <= MIN_DEPTH {
            return None;
        }
        Some(Vector2::new(
            point_in_cam.x / point_in_cam.z,
            point_in_cam.y / point_in_cam.z,
        ))
    }

    /// Reads the left grayscale camera (`P0:` row) of a KITTI odometry `calib.txt`. KITTI images
    /// are rectified, so there is no distortion; the file does not give the image size.
    ///
    /// # Errors
    /// [`GeomError::Io`] when the file cannot be read, and those of
    /// [`PinholeCamera::parse_kitti_calib`].
    pub fn from_kitti_calib(path: &Path, width: u32, height: u32) -> Result<Self> {
        let text = read_text(path)?;
        Self::parse_kitti_calib(&text, path, width, height)
    }

    /// Parses the text of a KITTI odometry `calib.txt`: the row `P0:` followed by the 12
    /// numbers of the 3x4 projection matrix, row-major (`fx = P[0]`, `cx = P[2]`, `fy = P[5]`,
    /// `cy = P[6]`). Other rows are ignored. `path` is only used in error messages.
    ///
    /// # Errors
    /// [`GeomError::Parse`] naming the file and line for a missing or repeated `P0:` row, a
    /// wrong number of values, a value that is not a finite number, a non-zero skew or a third
    /// row other than `0 0 1`; [`GeomError::InvalidCamera`] for non-positive focal lengths or
    /// an empty image size.
    pub fn parse_kitti_calib(text: &str, path: &Path, width: u32, height: u32) -> Result<Self> {
        const KEY: &str = "P0:";
        if width == 0 || height == 0 {
            return Err(GeomError::InvalidCamera(format!(
                "image size {width}x{height}: expected width and height > 0"
            )));
        }
        let mut found: Option<(usize, [f64; 12])> = None;
        for (i, raw) in text.lines().enumerate() {
            let line_no = i + 1;
            let Some(rest) = raw.trim().strip_prefix(KEY) else {
                continue;
            };
            if let Some((first, _)) = found {
                return Err(parse_error(
                    path,
                    line_no,
                    format!("second '{KEY}' row (the first is on line {first}); expected one"),
                ));
            }
            let fields: Vec<&str> = rest.split_whitespace().collect();
            if fields.len() != 12 {
                return Err(parse_error(
                    path,
                    line_no,
                    format!(
                        "'{KEY}' row has {} values; expected 12 (the 3x4 projection matrix, row-major)",
                        fields.len()
                    ),
                ));
            }
            let mut p = [0.0; 12];
            for (k, (slot, field)) in p.iter_mut().zip(&fields).enumerate() {
                *slot = parse_finite(field).ok_or_else(|| {
                    parse_error(
                        path,
                        line_no,
                        format!("'{KEY}' value {}: '{field}' is not a finite number", k + 1),
                    )
                })?;
            }
            let expected_zero_or_one = [
                (1, 0.0, "skew P[1]"),
                (4, 0.0, "P[4]"),
                (8, 0.0, "P[8]"),
                (9, 0.0, "P[9]"),
                (10, 1.0, "P[10]"),
            ];
            for (idx, want, name) in expected_zero_or_one {
                if (p[idx] - want).abs() > KITTI_STRUCTURE_TOLERANCE {
                    return Err(parse_error(
                        path,
                        line_no,
                        format!(
                            "'{KEY}' {name} = {}; expected {want} (a pinhole [fx 0 cx tx; 0 fy cy ty; 0 0 1 tz])",
                            p[idx]
                        ),
                    ));
                }
            }
            found = Some((line_no, p));
        }
        let Some((line_no, p)) = found else {
            return Err(parse_error(
                path,
                0,
                format!("no '{KEY}' row; expected a line '{KEY}' followed by 12 numbers (3x4 projection matrix of the left camera)"),
            ));
        };
        Self::new(p[0], p[5], p[2], p[6], width, height, Distortion::None).map_err(|e| match e {
            GeomError::InvalidCamera(m) => parse_error(path, line_no, format!("'{KEY}' {m}")),
            other => other,
        })
    }

    /// Reads an EuRoC MAV camera description (`mav0/cam0/sensor.yaml`).
    ///
    /// # Errors
    /// [`GeomError::Io`] when the file cannot be read, and those of
    /// [`PinholeCamera::parse_euroc_sensor_yaml`].
    pub fn from_euroc_sensor_yaml(path: &Path) -> Result<EurocCameraInfo> {
        let text = read_text(path)?;
        Self::parse_euroc_sensor_yaml(&text, path)
    }

    /// Parses an EuRoC `sensor.yaml`: `camera_model: pinhole`, `intrinsics: [fu, fv, cu, cv]`,
    /// `resolution: [width, height]`, `distortion_model: radial-tangential` (also `radtan`,
    /// `plumb_bob`, or `none`) with `distortion_coefficients: [k1, k2, p1, p2]` (optionally `k3`
    /// fifth), the 4x4 `T_BS` block (`rows`, `cols`, `data`) and the optional `rate_hz`.
    ///
    /// Only the YAML subset these files use is read: an optional `%YAML` directive, `#`
    /// comments, `key: value` lines, nested blocks by indentation, and flow lists `[a, b]` that
    /// may span several lines. `path` is only used in error messages.
    ///
    /// # Errors
    /// [`GeomError::Parse`] naming the file, the line and the field for YAML it does not
    /// understand, a missing field, a value of the wrong kind or count, an unsupported
    /// `camera_model` or `distortion_model`, or a `T_BS` that is not a rigid transform.
    pub fn parse_euroc_sensor_yaml(text: &str, path: &Path) -> Result<EurocCameraInfo> {
        let doc = yaml::parse(text, path)?;
        let fields = Fields {
            path,
            entries: &doc,
        };

        if let Some(e) = fields.get("sensor_type") {
            let t = fields.scalar(e, "'camera'")?;
            if t != "camera" {
                return Err(field_error(
                    path,
                    e,
                    format!("'{t}' is not supported; expected 'camera'"),
                ));
            }
        }
        let model_entry = fields.require("camera_model", "'pinhole'")?;
        let model = fields.scalar(model_entry, "'pinhole'")?;
        if model != "pinhole" {
            return Err(field_error(
                path,
                model_entry,
                format!("camera model '{model}' is not supported; expected 'pinhole'"),
            ));
        }

        let intr_entry = fields.require("intrinsics", "[fu, fv, cu, cv]")?;
        let intr = fields.numbers(intr_entry, &[4], "[fu, fv, cu, cv]")?;
        let res_entry = fields.require("resolution", "[width, height]")?;
        let res = fields.numbers(res_entry, &[2], "[width, height]")?;
        let mut size = [0u32; 2];
        for (slot, v) in size.iter_mut().zip(&res) {
            if !(v.fract() == 0.0 && *v >= 1.0 && *v <= f64::from(u32::MAX)) {
                return Err(field_error(
                    path,
                    res_entry,
                    format!("{v} is not a valid image dimension; expected positive integers [width, height]"),
                ));
            }
            // Checked just above: an integer in 1..=u32::MAX.
            *slot = *v as u32;
        }

        let distortion = fields.distortion()?;
        let camera = Self::new(
            intr[0], intr[1], intr[2], intr[3], size[0], size[1], distortion,
        )
        .map_err(|e| match e {
            GeomError::InvalidCamera(m) => field_error(path, intr_entry, m),
            other => other,
        })?;

        let body_from_cam = fields.t_bs()?;

        let rate_hz = match fields.get("rate_hz") {
            None => None,
            Some(e) => {
                let v = fields.numbers_or_scalar(e, "a positive number")?;
                if v <= 0.0 {
                    return Err(field_error(
                        path,
                        e,
                        format!("{v}: expected a positive rate in Hz"),
                    ));
                }
                Some(v)
            }
        };

        Ok(EurocCameraInfo {
            camera,
            body_from_cam,
            rate_hz,
        })
    }
}

impl PinholeCamera {
    /// Reads the camera of an ORB-SLAM3 settings file (the `.yaml` passed to its examples).
    ///
    /// # Errors
    /// [`GeomError::Io`] when the file cannot be read, and those of
    /// [`PinholeCamera::parse_orbslam3_yaml`].
    pub fn from_orbslam3_yaml(path: &Path) -> Result<Self> {
        let text = read_text(path)?;
        Self::parse_orbslam3_yaml(&text, path)
    }

    /// Parses the camera of an ORB-SLAM3 settings file: `Camera.type: "PinHole"`, the
    /// intrinsics `fx fy cx cy`, the radial-tangential distortion `k1 k2 p1 p2 [k3]` (zero when
    /// absent) and `Camera.width` / `Camera.height`. Both layouts are read: the settings
    /// version 1.0 (`Camera1.fx`, ...) and the older one (`Camera.fx`, ...). Only top-level
    /// `Camera.*` / `Camera1.*` lines are used; everything else (extractor, viewer, IMU,
    /// matrices) is ignored. `path` is only used in error messages.
    ///
    /// # Errors
    /// [`GeomError::Parse`] naming the file, line and key for a missing key, a value that is
    /// not a number or not a valid image size, a camera type other than `PinHole` (the
    /// fisheye `KannalaBrandt8` model is not supported), or intrinsics the camera refuses.
    pub fn parse_orbslam3_yaml(text: &str, path: &Path) -> Result<Self> {
        let mut keys: std::collections::BTreeMap<&str, (usize, &str)> =
            std::collections::BTreeMap::new();
        for (i, raw) in text.lines().enumerate() {
            if raw.starts_with(char::is_whitespace) {
                continue;
            }
            let line = raw.split('#').next().unwrap_or("").trim();
            let Some((k, v)) = line.split_once(':') else {
                continue;
            };
            let k = k.trim();
            if k.starts_with("Camera.") || k.starts_with("Camera1.") {
                let v = v.trim().trim_matches('"').trim_matches('\'');
                keys.insert(k, (i + 1, v));
            }
        }
        if keys.is_empty() {
            return Err(parse_error(
                path,
                0,
                "no 'Camera.*' or 'Camera1.*' settings; is this an ORB-SLAM3 settings file?",
            ));
        }
        if let Some(&(line, t)) = keys.get("Camera.type") {
            if t != "PinHole" {
                return Err(parse_error(
                    path,
                    line,
                    format!("'Camera.type' is '{t}'; only \"PinHole\" is supported"),
                ));
            }
        }
        let find = |name: &str| {
            keys.get(format!("Camera1.{name}").as_str())
                .or_else(|| keys.get(format!("Camera.{name}").as_str()))
                .copied()
        };
        let number = |name: &str, default: Option<f64>| -> Result<(usize, f64)> {
            match find(name) {
                Some((line, v)) => v
                    .parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .map(|x| (line, x))
                    .ok_or_else(|| {
                        parse_error(path, line, format!("'{name}' is '{v}'; expected a number"))
                    }),
                None => default.map(|d| (0, d)).ok_or_else(|| {
                    parse_error(
                        path,
                        0,
                        format!("no 'Camera1.{name}' (settings 1.0) or 'Camera.{name}'"),
                    )
                }),
            }
        };
        let (fx_line, fx) = number("fx", None)?;
        let (_, fy) = number("fy", None)?;
        let (_, cx) = number("cx", None)?;
        let (_, cy) = number("cy", None)?;
        let mut size = [0u32; 2];
        for (slot, name) in size.iter_mut().zip(["width", "height"]) {
            let (line, v) = number(name, None)?;
            if !(v.fract() == 0.0 && v >= 1.0 && v <= f64::from(u32::MAX)) {
                return Err(parse_error(
                    path,
                    line,
                    format!("'{name}' is {v}; expected a positive whole number of pixels"),
                ));
            }
            // Checked just above: an integer in 1..=u32::MAX.
            *slot = v as u32;
        }
        let mut coefficients = [0.0; 5];
        for (c, name) in coefficients.iter_mut().zip(["k1", "k2", "p1", "p2", "k3"]) {
            *c = number(name, Some(0.0))?.1;
        }
        let [k1, k2, p1, p2, k3] = coefficients;
        let distortion = if coefficients.iter().all(|&c| c == 0.0) {
            Distortion::None
        } else {
            Distortion::RadTan { k1, k2, p1, p2, k3 }
        };
        Self::new(fx, fy, cx, cy, size[0], size[1], distortion).map_err(|e| match e {
            GeomError::InvalidCamera(m) => parse_error(path, fx_line, m),
            other => other,
        })
    }
}

#[cfg(test)]
mod orbslam3_tests {
    use super::*;

    const EUROC_V1: &str = r#"%YAML:1.0
File.version: "1.0"
Camera.type: "PinHole"
# Camera calibration and distortion parameters (OpenCV)
Camera1.fx: 458.654
Camera1.fy: 457.296
Camera1.cx: 367.215
Camera1.cy: 248.375
Camera1.k1: -0.28340811
Camera1.k2: 0.07395907
Camera1.p1: 0.00019359
Camera1.p2: 1.76187114e-05
Camera.width: 752
Camera.height: 480
Camera.fps: 20
Camera.RGB: 1
Tbc: !!opencv-matrix
   rows: 4
   cols: 4
   dt: f
   data: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
ORBextractor.nFeatures: 1000
"#;

    const KITTI_OLD: &str = "%YAML:1.0\nCamera.type: \"PinHole\"\nCamera.fx: 718.856\nCamera.fy: 718.856\nCamera.cx: 607.1928\nCamera.cy: 185.2157\nCamera.k1: 0.0\nCamera.k2: 0.0\nCamera.p1: 0.0\nCamera.p2: 0.0\nCamera.width: 1241\nCamera.height: 376\nCamera.fps: 10.0\n";

    #[test]
    fn both_settings_layouts_are_read() {
        let p = Path::new("euroc.yaml");
        let c = PinholeCamera::parse_orbslam3_yaml(EUROC_V1, p).expect("v1.0");
        assert_eq!((c.width, c.height), (752, 480));
        assert_eq!(
            (c.fx, c.fy, c.cx, c.cy),
            (458.654, 457.296, 367.215, 248.375)
        );
        assert_eq!(
            c.distortion.coefficients(),
            [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0]
        );
        let c = PinholeCamera::parse_orbslam3_yaml(KITTI_OLD, Path::new("kitti.yaml"))
            .expect("old layout");
        assert_eq!((c.width, c.height), (1241, 376));
        assert_eq!(c.fx, 718.856);
        assert_eq!(c.distortion, Distortion::None);
    }

    #[test]
    fn errors_name_the_file_line_and_key() {
        let p = Path::new("settings.yaml");
        let err = |text: &str| {
            PinholeCamera::parse_orbslam3_yaml(text, p)
                .expect_err("refused")
                .to_string()
        };
        let e = err(&EUROC_V1.replace("Camera1.cy: 248.375\n", ""));
        assert!(
            e.contains("settings.yaml") && e.contains("Camera1.cy"),
            "{e}"
        );
        let e = err(&EUROC_V1.replace("Camera1.fy: 457.296", "Camera1.fy: fast"));
        assert!(
            e.contains("settings.yaml:6") && e.contains("'fy' is 'fast'"),
            "{e}"
        );
        let e = err(&EUROC_V1.replace("\"PinHole\"", "\"KannalaBrandt8\""));
        assert!(e.contains(":3:") && e.contains("KannalaBrandt8"), "{e}");
        let e = err(&EUROC_V1.replace("Camera.width: 752", "Camera.width: 75.2"));
        assert!(e.contains("'width' is 75.2"), "{e}");
        let e = err("ORBextractor.nFeatures: 1000\n");
        assert!(e.contains("no 'Camera.*'"), "{e}");
        let e = err(&EUROC_V1.replace("Camera1.fx: 458.654", "Camera1.fx: -458.654"));
        assert!(e.contains("settings.yaml:5"), "{e}");
    }
}

fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|source| GeomError::Io {
        path: path.to_path_buf(),
        source,
    })
}

fn parse_error(path: &Path, line: usize, message: impl Into<String>) -> GeomError {
    GeomError::Parse {
        path: PathBuf::from(path),
        line,
        message: message.into(),
    }
}

fn field_error(path: &Path, entry: &yaml::Entry, message: impl std::fmt::Display) -> GeomError {
    parse_error(
        path,
        entry.line,
        format!("field '{}': {message}", entry.key),
    )
}

fn parse_finite(s: &str) -> Option<f64> {
    s.parse::<f64>().ok().filter(|v| v.is_finite())
}

/// Typed access to the top-level fields of a parsed `sensor.yaml`.
struct Fields<'a> {
    path: &'a Path,
    entries: &'a [yaml::Entry],
}

impl<'a> Fields<'a> {
    fn get(&self, key: &str) -> Option<&'a yaml::Entry> {
        yaml::find(self.entries, key)
    }

    fn require(&self, key: &str, expected: &str) -> Result<&'a yaml::Entry> {
        self.get(key).ok_or_else(|| {
            parse_error(
                self.path,
                0,
                format!("missing field '{key}' (expected {expected})"),
            )
        })
    }

    fn scalar(&self, entry: &'a yaml::Entry, expected: &str) -> Result<&'a str> {
        match &entry.node {
            yaml::Node::Scalar(s) if !s.is_empty() => Ok(s),
            _ => Err(field_error(
                self.path,
                entry,
                format!("expected a single value {expected}"),
            )),
        }
    }

    fn numbers(&self, entry: &yaml::Entry, counts: &[usize], expected: &str) -> Result<Vec<f64>> {
        let yaml::Node::List(items) = &entry.node else {
            return Err(field_error(
                self.path,
                entry,
                format!("expected a list {expected}"),
            ));
        };
        if !counts.contains(&items.len()) {
            let counts: Vec<String> = counts.iter().map(ToString::to_string).collect();
            return Err(field_error(
                self.path,
                entry,
                format!(
                    "{} values; expected {} numbers {expected}",
                    items.len(),
                    counts.join(" or ")
                ),
            ));
        }
        items
            .iter()
            .enumerate()
            .map(|(k, s)| {
                parse_finite(s).ok_or_else(|| {
                    field_error(
                        self.path,
                        entry,
                        format!(
                            "value {}: '{s}' is not a finite number (expected {expected})",
                            k + 1
                        ),
                    )
                })
            })
            .collect()
    }

    fn numbers_or_scalar(&self, entry: &yaml::Entry, expected: &str) -> Result<f64> {
        let s = self.scalar(entry, expected)?;
        parse_finite(s).ok_or_else(|| {
            field_error(
                self.path,
                entry,
                format!("'{s}' is not a finite number (expected {expected})"),
            )
        })
    }

    fn distortion(&self) -> Result<Distortion> {
        const EXPECTED: &str = "[k1, k2, p1, p2] or [k1, k2, p1, p2, k3]";
        let coeffs = self.get("distortion_coefficients");
        let Some(model_entry) = self.get("distortion_model") else {
            return match coeffs {
                None => Ok(Distortion::None),
                Some(c) => Err(field_error(
                    self.path,
                    c,
                    "given without 'distortion_model' (expected distortion_model: radial-tangential)",
                )),
            };
        };
        let model = self.scalar(model_entry, "'radial-tangential'")?;
        match model {
            "radial-tangential" | "radtan" | "plumb_bob" => {
                let c_entry = self.require("distortion_coefficients", EXPECTED)?;
                let c = self.numbers(c_entry, &[4, 5], EXPECTED)?;
                Ok(Distortion::RadTan {
                    k1: c[0],
                    k2: c[1],
                    p1: c[2],
                    p2: c[3],
                    k3: c.get(4).copied().unwrap_or(0.0),
                })
            }
            "none" => Ok(Distortion::None),
            other => Err(field_error(
                self.path,
                model_entry,
                format!("distortion model '{other}' is not supported; expected 'radial-tangential' (or 'radtan', 'plumb_bob', 'none')"),
            )),
        }
    }

    fn t_bs(&self) -> Result<Se3> {
        const EXPECTED: &str = "a block with rows: 4, cols: 4 and data: [16 numbers, row-major]";
        let entry = self.require("T_BS", EXPECTED)?;
        let yaml::Node::Map(children) = &entry.node else {
            return Err(field_error(
                self.path,
                entry,
                format!("expected {EXPECTED}"),
            ));
        };
        let sub = Fields {
            path: self.path,
            entries: children,
        };
        for key in ["rows", "cols"] {
            let e = sub.get(key).ok_or_else(|| {
                field_error(
                    self.path,
                    entry,
                    format!("missing '{key}' (expected {EXPECTED})"),
                )
            })?;
            let v = sub.numbers_or_scalar(e, "4")?;
            if v != 4.0 {
                return Err(parse_error(
                    self.path,
                    e.line,
                    format!("field 'T_BS.{key}': {v}; expected 4"),
                ));
            }
        }
        let data_entry = sub.get("data").ok_or_else(|| {
            field_error(
                self.path,
                entry,
                format!("missing 'data' (expected {EXPECTED})"),
            )
        })?;
        let data = sub
            .numbers(data_entry, &[16], "(the 4x4 matrix, row-major)")
            .map_err(|e| match e {
                GeomError::Parse {
                    path,
                    line,
                    message,
                } => GeomError::Parse {
                    path,
                    line,
                    message: message.replacen("field 'data'", "field 'T_BS.data'", 1),
                },
                other => other,
            })?;
        let m = Matrix4::from_row_slice(&data);
        let t_err = |message: String| {
            parse_error(
                self.path,
                data_entry.line,
                format!("field 'T_BS.data': {message}"),
            )
        };
        let last_row = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
        let want = [0.0, 0.0, 0.0, 1.0];
        if last_row
            .iter()
            .zip(want)
            .any(|(a, b)| (a - b).abs() > T_BS_TOLERANCE)
        {
            return Err(t_err(format!(
                "last row is {last_row:?}; expected [0, 0, 0, 1]"
            )));
        }
        let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
        let ortho_err = (r.transpose() * r - Matrix3::identity()).abs().max();
        if ortho_err.is_nan() || ortho_err > T_BS_TOLERANCE || r.determinant() <= 0.0 {
            return Err(t_err(format!(
                "the rotation block is not a rotation (|R^T R - I| = {ortho_err:e}, det = {}); expected an orthonormal matrix with det +1",
                r.determinant()
            )));
        }
        Ok(Se3::from_matrix(&m))
    }
}

/// A parser for the small YAML subset of EuRoC / Kalibr / OpenCV calibration files.
mod yaml {
    use std::path::Path;

    use super::parse_error;
    use crate::Result;

    /// A value.
    #[derive(Clone, Debug, PartialEq)]
    pub(super) enum Node {
        /// A plain or quoted scalar (empty for `key:` with nothing below it).
        Scalar(String),
        /// A flow list of scalars.
        List(Vec<String>),
        /// A nested block of `key: value` entries.
        Map(Vec<Entry>),
    }

    /// A `key: value` entry with the 1-based line of its key.
    #[derive(Clone, Debug, PartialEq)]
    pub(super) struct Entry {
        pub(super) key: String,
        pub(super) line: usize,
        pub(super) node: Node,
    }

    pub(super) fn find<'a>(entries: &'a [Entry], key: &str) -> Option<&'a Entry> {
        entries.iter().find(|e| e.key == key)
    }

    struct RawLine {
        line: usize,
        indent: usize,
        key: String,
        value: String,
    }

    /// Parses the document into its top-level entries.
    pub(super) fn parse(text: &str, path: &Path) -> Result<Vec<Entry>> {
        let mut raw = Vec::new();
        let mut lines = text.lines().enumerate();
        while let Some((i, line)) = lines.next() {
            let line_no = i + 1;
            let content = strip_comment(line).trim_end();
            let body = content.trim_start_matches(' ');
            if body.is_empty() {
                continue;
            }
            let indent = content.len() - body.len();
            if body.starts_with('\t') {
                return Err(parse_error(
                    path,
                    line_no,
                    "tab in indentation; YAML expects spaces",
                ));
            }
            if body.starts_with('%') || body == "---" {
                // A directive (`%YAML:1.0`) or the document start.
                continue;
            }
            if body == "..." {
                break;
            }
            if body.starts_with("- ") || body == "-" {
                return Err(parse_error(
                    path,
                    line_no,
                    "block list items ('- item') are not supported; expected a flow list [a, b]",
                ));
            }
            let Some((key, value)) = split_key(body) else {
                return Err(parse_error(
                    path,
                    line_no,
                    format!("'{body}' is not of the form 'key: value'"),
                ));
            };
            let mut value = strip_tag(value.trim()).to_string();
            if value.starts_with('[') {
                while !value.contains(']') {
                    let Some((_, next)) = lines.next() else {
                        return Err(parse_error(
                            path,
                            line_no,
                            format!("field '{key}': list is not closed; expected ']'"),
                        ));
                    };
                    value.push(' ');
                    value.push_str(strip_comment(next).trim());
                }
            }
            raw.push(RawLine {
                line: line_no,
                indent,
                key: unquote(key).to_string(),
                value,
            });
        }
        let mut idx = 0;
        let entries = parse_block(&raw, &mut idx, 0, path)?;
        Ok(entries)
    }

    fn parse_block(
        raw: &[RawLine],
        idx: &mut usize,
        indent: usize,
        path: &Path,
    ) -> Result<Vec<Entry>> {
        let mut out: Vec<Entry> = Vec::new();
        while let Some(r) = raw.get(*idx) {
            if r.indent < indent {
                break;
            }
            if r.indent > indent {
                return Err(parse_error(
                    path,
                    r.line,
                    format!(
                        "unexpected indentation of '{}' ({} spaces, expected {indent})",
                        r.key, r.indent
                    ),
                ));
            }
            *idx += 1;
            let node = if r.value.is_empty() {
                match raw.get(*idx) {
                    Some(next) if next.indent > indent => {
                        Node::Map(parse_block(raw, idx, next.indent, path)?)
                    }
                    _ => Node::Scalar(String::new()),
                }
            } else if r.value.starts_with('[') {
                Node::List(parse_flow_list(&r.value, &r.key, path, r.line)?)
            } else if r.value.starts_with('{')
                || r.value.starts_with('|')
                || r.value.starts_with('>')
            {
                return Err(parse_error(
                    path,
                    r.line,
                    format!(
                        "field '{}': flow mappings and block scalars are not supported; expected a scalar, a list [a, b] or a nested block",
                        r.key
                    ),
                ));
            } else {
                Node::Scalar(unquote(&r.value).to_string())
            };
            if let Some(prev) = out.iter().find(|e| e.key == r.key) {
                return Err(parse_error(
                    path,
                    r.line,
                    format!(
                        "field '{}' repeated (first on line {}); expected it once",
                        r.key, prev.line
                    ),
                ));
            }
            out.push(Entry {
                key: r.key.clone(),
                line: r.line,
                node,
            });
        }
        Ok(out)
    }

    fn parse_flow_list(value: &str, key: &str, path: &Path, line: usize) -> Result<Vec<String>> {
        let err = |m: &str| parse_error(path, line, format!("field '{key}': {m}"));
        let inner = value
            .strip_prefix('[')
            .and_then(|v| v.strip_suffix(']'))
            .ok_or_else(|| err("text after the closing ']'; expected a list [a, b, ...]"))?;
        if inner.contains(['[', ']', '{', '}']) {
            return Err(err(
                "nested lists are not supported; expected a flat list [a, b, ...]",
            ));
        }
        if inner.trim().is_empty() {
            return Ok(Vec::new());
        }
        let mut items: Vec<&str> = inner.split(',').map(str::trim).collect();
        if items.last().is_some_and(|s| s.is_empty()) {
            items.pop();
        }
        if items.iter().any(|s| s.is_empty()) {
            return Err(err(
                "empty list item; expected values separated by single commas",
            ));
        }
        Ok(items.into_iter().map(|s| unquote(s).to_string()).collect())
    }

    /// Cuts a `#` comment: at the start of the line or after whitespace, outside quotes.
    fn strip_comment(line: &str) -> &str {
        let mut quote: Option<char> = None;
        let mut prev_is_space = true;
        for (pos, c) in line.char_indices() {
            match quote {
                Some(q) if c == q => quote = None,
                Some(_) => {}
                None if c == '\'' || c == '"' => quote = Some(c),
                None if c == '#' && prev_is_space => return &line[..pos],
                None => {}
            }
            prev_is_space = c.is_whitespace();
        }
        line
    }

    /// Splits `key: value` at the first colon followed by a space or the end of the line.
    fn split_key(body: &str) -> Option<(&str, &str)> {
        let bytes = body.as_bytes();
        let pos = body
            .char_indices()
            .find(|&(p, c)| c == ':' && bytes.get(p + 1).is_none_or(|b| b.is_ascii_whitespace()))
            .map(|(p, _)| p)?;
        let key = body[..pos].trim();
        (!key.is_empty()).then(|| (key, &body[pos + 1..]))
    }

    /// Drops a leading tag such as OpenCV's `!!opencv-matrix`.
    fn strip_tag(value: &str) -> &str {
        if value.starts_with('!') {
            value
                .split_once(char::is_whitespace)
                .map_or("", |(_, rest)| rest.trim_start())
        } else {
            value
        }
    }

    fn unquote(s: &str) -> &str {
        for q in ['"', '\''] {
            if let Some(inner) = s.strip_prefix(q).and_then(|r| r.strip_suffix(q)) {
                return inner;
            }
        }
        s
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        #[test]
        fn parses_the_subset() {
            let text = "%YAML:1.0\n# c\na: 1 # trailing\nb: 'x # y'\nm: !!opencv-matrix\n  rows: 2\n  data: [1, 2,\n     3, 4,] # c\nl: []\nz:\n";
            let doc = parse(text, Path::new("t.yaml")).unwrap();
            assert_eq!(doc.len(), 5);
            assert_eq!(find(&doc, "a").unwrap().node, Node::Scalar("1".into()));
            assert_eq!(find(&doc, "b").unwrap().node, Node::Scalar("x # y".into()));
            let Node::Map(m) = &find(&doc, "m").unwrap().node else {
                panic!()
            };
            assert_eq!(find(m, "rows").unwrap().line, 6);
            let want: Vec<String> = ["1", "2", "3", "4"].iter().map(|s| s.to_string()).collect();
            assert_eq!(find(m, "data").unwrap().node, Node::List(want));
            assert_eq!(find(&doc, "l").unwrap().node, Node::List(vec![]));
            assert_eq!(find(&doc, "z").unwrap().node, Node::Scalar(String::new()));
        }

        #[test]
        fn rejects_what_it_does_not_understand() {
            let p = Path::new("s.yaml");
            let cases = [
                ("a: 1\n  b: 2\n", "s.yaml:2: unexpected indentation"),
                ("a: [1, 2] x\n", "s.yaml:1: field 'a': text after"),
                ("a: [1, 2\n", "s.yaml:1: field 'a': list is not closed"),
                ("a: [1,, 2]\n", "s.yaml:1: field 'a': empty list item"),
                ("a: [[1], 2]\n", "s.yaml:1: field 'a': nested"),
                ("a:\n - 1\n", "s.yaml:2: block list"),
                ("just text\n", "s.yaml:1: 'just text' is not of the form"),
                ("a: 1\na: 2\n", "s.yaml:2: field 'a' repeated"),
                ("a: {b: 1}\n", "s.yaml:1: field 'a': flow mappings"),
            ];
            for (text, want) in cases {
                let e = parse(text, p).unwrap_err().to_string();
                assert!(e.starts_with(want), "{text:?}: {e}");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn euroc_cam() -> PinholeCamera {
        PinholeCamera::new(
            458.654,
            457.296,
            367.215,
            248.375,
            752,
            480,
            Distortion::RadTan {
                k1: -0.28340811,
                k2: 0.07395907,
                p1: 0.00019359,
                p2: 1.76187114e-05,
                k3: 0.0,
            },
        )
        .unwrap()
    }

    fn fr1_cam() -> PinholeCamera {
        PinholeCamera::new(
            517.3,
            516.5,
            318.6,
            255.3,
            640,
            480,
            Distortion::RadTan {
                k1: 0.2624,
                k2: -0.9531,
                p1: -0.0054,
                p2: 0.0026,
                k3: 1.1633,
            },
        )
        .unwrap()
    }

    fn pixel_grid(cam: &PinholeCamera, step: usize) -> Vec<Vector2<f64>> {
        let mut out = Vec::new();
        for v in (0..cam.height as usize).step_by(step) {
            for u in (0..cam.width as usize).step_by(step) {
                out.push(Vector2::new(u as f64 + 0.25, v as f64 + 0.75));
            }
        }
        out.push(Vector2::new(
            f64::from(cam.width) - 1.0,
            f64::from(cam.height) - 1.0,
        ));
        out
    }

    #[test]
    fn validate_rejects_bad_parameters() {
        let mut cam = euroc_cam();
        assert!(cam.validate().is_ok());
        cam.fx = 0.0;
        let e = cam.validate().unwrap_err().to_string();
        assert!(e.contains("fx = 0"), "{e}");
        cam.fx = 1.0;
        cam.fy = f64::NAN;
        assert!(cam.validate().unwrap_err().to_string().contains("fy = NaN"));
        cam.fy = 1.0;
        cam.cx = f64::INFINITY;
        assert!(cam.validate().unwrap_err().to_string().contains("cx = inf"));
        cam.cx = 1.0;
        cam.width = 0;
        assert!(cam.validate().unwrap_err().to_string().contains("0x480"));
        cam.width = 10;
        cam.distortion = Distortion::RadTan {
            k1: 0.0,
            k2: f64::NAN,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
        };
        assert!(cam.validate().unwrap_err().to_string().contains("k2 = NaN"));
        assert!(PinholeCamera::new(-1.0, 1.0, 0.0, 0.0, 1, 1, Distortion::None).is_err());
    }

    #[test]
    fn k_matrix_and_pinhole_projection() {
        let cam =
            PinholeCamera::new(700.0, 710.0, 600.0, 180.0, 1226, 370, Distortion::None).unwrap();
        let k = cam.k_matrix();
        let p = Vector3::new(1.0, -0.5, 4.0);
        let h = k * p;
        let px = cam.project(&p).unwrap();
        assert!((px - Vector2::new(h.x / h.z, h.y / h.z)).norm() < 1e-12);
        assert_eq!(cam.project(&p), cam.project_undistorted(&p));
        assert!(cam.project(&Vector3::new(1.0, 1.0, 0.0)).is_none());
        assert!(cam.project(&Vector3::new(1.0, 1.0, -2.0)).is_none());
        assert!(cam.project(&Vector3::new(1.0, 1.0, f64::NAN)).is_none());
        assert!(cam.project_jacobian(&Vector3::new(1.0, 1.0, 0.0)).is_none());
        assert_eq!(cam.undistort_point(&px), px);
    }

    #[test]
    fn project_unproject_round_trip_with_distortion() {
        for cam in [euroc_cam(), fr1_cam()] {
            for px in pixel_grid(&cam, 37) {
                let ray = cam.unproject(&px);
                assert_eq!(ray.z, 1.0);
                for depth in [0.5, 3.0, 40.0] {
                    let back = cam.project(&(ray * depth)).unwrap();
                    assert!((back - px).norm() < 1e-9, "{px:?} -> {back:?}");
                }
                let b = cam.unproject_bearing(&px);
                assert!((b.norm() - 1.0).abs() < 1e-12);
                assert!((b.cross(&ray)).norm() < 1e-12);
            }
        }
    }

    #[test]
    fn undistort_inverts_distort_in_the_image() {
        for cam in [euroc_cam(), fr1_cam()] {
            // Distorted pixel -> ideal pixel -> distorted again.
            for px in pixel_grid(&cam, 11) {
                let ideal = cam.undistort_point(&px);
                let n = cam.pixel_to_normalized(&ideal);
                let again = cam.normalized_to_pixel(&cam.distort_normalized(&n));
                assert!((again - px).norm() < 1e-9, "{px:?}: {again:?}");
            }
            // Ideal normalised point whose image is inside -> distorted -> undistorted.
            for px in pixel_grid(&cam, 23) {
                let n = cam.pixel_to_normalized(&cam.undistort_point(&px)) * 0.97;
                let d = cam.distort_normalized(&n);
                let back = cam.undistort_normalized(&d);
                assert!(((back - n).component_mul(&Vector2::new(cam.fx, cam.fy))).norm() < 1e-9);
            }
        }
    }

    #[test]
    fn distortion_moves_points_as_expected() {
        let cam = euroc_cam();
        // Barrel distortion (k1 < 0) pulls a point towards the centre.
        let n = Vector2::new(0.5, 0.3);
        assert!(cam.distort_normalized(&n).norm() < n.norm());
        assert_eq!(Distortion::None.apply(&n), n);
        assert!(Distortion::RadTan {
            k1: 0.0,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0
        }
        .is_identity());
        assert!(!cam.distortion.is_identity());
        assert!(cam.has_distortion());
    }

    #[test]
    fn analytic_jacobian_matches_central_differences() {
        let points = [
            Vector3::new(0.3, -0.2, 2.0),
            Vector3::new(-1.1, 0.7, 1.5),
            Vector3::new(0.0, 0.0, 5.0),
            Vector3::new(2.0, 1.0, 3.0),
        ];
        for cam in [
            euroc_cam(),
            fr1_cam(),
            PinholeCamera {
                distortion: Distortion::None,
                ..euroc_cam()
            },
        ] {
            for p in points {
                let j = cam.project_jacobian(&p).unwrap();
                let h = 1e-6;
                for k in 0..3 {
                    let mut plus = p;
                    let mut minus = p;
                    plus[k] += h;
                    minus[k] -= h;
                    let num =
                        (cam.project(&plus).unwrap() - cam.project(&minus).unwrap()) / (2.0 * h);
                    let ana = j.column(k);
                    assert!(
                        (num - ana).norm() < 1e-5 * (1.0 + ana.norm()),
                        "{p:?} col {k}: {num:?} vs {ana:?}"
                    );
                }
                let n = Vector2::new(p.x / p.z, p.y / p.z);
                let jd = cam.distortion.jacobian(&n);
                for k in 0..2 {
                    let mut plus = n;
                    let mut minus = n;
                    plus[k] += 1e-7;
                    minus[k] -= 1e-7;
                    let num =
                        (cam.distort_normalized(&plus) - cam.distort_normalized(&minus)) / 2e-7;
                    assert!(
                        (num - jd.column(k)).norm() < 1e-7,
                        "{num:?} vs {:?}",
                        jd.column(k)
                    );
                }
            }
        }
    }

    #[test]
    fn in_image_respects_margin() {
        let cam = euroc_cam();
        assert!(cam.is_in_image(&Vector2::new(0.0, 0.0), 0.0));
        assert!(cam.is_in_image(&Vector2::new(751.0, 479.0), 0.0));
        assert!(!cam.is_in_image(&Vector2::new(751.5, 10.0), 0.0));
        assert!(!cam.is_in_image(&Vector2::new(-0.1, 10.0), 0.0));
        assert!(!cam.is_in_image(&Vector2::new(5.0, 10.0), 8.0));
        assert!(cam.is_in_image(&Vector2::new(8.0, 471.0), 8.0));
        assert!(!cam.is_in_image(&Vector2::new(8.0, f64::NAN), 0.0));
    }

    const KITTI: &str = "P0: 7.070912000000e+02 0.000000000000e+00 6.018873000000e+02 0.000000000000e+00 0.000000000000e+00 7.070912000000e+02 1.831104000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00\nP1: 7.070912000000e+02 0.000000000000e+00 6.018873000000e+02 -3.798145000000e+02 0.000000000000e+00 7.070912000000e+02 1.831104000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00\n";

    #[test]
    fn parses_kitti_calib() {
        let cam =
            PinholeCamera::parse_kitti_calib(KITTI, Path::new("calib.txt"), 1226, 370).unwrap();
        assert_eq!(
            (cam.fx, cam.fy, cam.cx, cam.cy),
            (707.0912, 707.0912, 601.8873, 183.1104)
        );
        assert_eq!((cam.width, cam.height), (1226, 370));
        assert_eq!(cam.distortion, Distortion::None);
        // The row may come after others.
        let swapped: String = KITTI.lines().rev().map(|l| format!("{l}\n")).collect();
        let cam2 = PinholeCamera::parse_kitti_calib(&swapped, Path::new("c"), 1226, 370).unwrap();
        assert_eq!(cam, cam2);
    }

    #[test]
    fn kitti_errors_name_file_and_line() {
        let p = Path::new("seq/calib.txt");
        let parse = |t: &str| {
            PinholeCamera::parse_kitti_calib(t, p, 1226, 370)
                .unwrap_err()
                .to_string()
        };
        let p1_only: String = KITTI.lines().skip(1).collect();
        let e = parse(&p1_only);
        assert!(e.starts_with("seq/calib.txt:0: no 'P0:' row"), "{e}");
        let e = parse("P1: 1 2\nP0: 1 0 2 0 0 1 3 0 0 0 1\n");
        assert!(
            e.starts_with("seq/calib.txt:2: 'P0:' row has 11 values; expected 12"),
            "{e}"
        );
        let e = parse("P0: 1 0 2 0 0 1 x3 0 0 0 1 0\n");
        assert!(
            e.starts_with("seq/calib.txt:1: 'P0:' value 7: 'x3' is not a finite number"),
            "{e}"
        );
        let e = parse("P0: 1 0 2 0 0 1 3 0 0 0 1 0\nP0: 1 0 2 0 0 1 3 0 0 0 1 0\n");
        assert!(e.starts_with("seq/calib.txt:2: second 'P0:' row"), "{e}");
        let e = parse("P0: 1 0.5 2 0 0 1 3 0 0 0 1 0\n");
        assert!(e.contains(":1: 'P0:' skew P[1] = 0.5"), "{e}");
        let e = parse("P0: -1 0 2 0 0 1 3 0 0 0 1 0\n");
        assert!(e.starts_with("seq/calib.txt:1: 'P0:' fx = -1"), "{e}");
        let e = PinholeCamera::parse_kitti_calib(KITTI, p, 0, 370)
            .unwrap_err()
            .to_string();
        assert!(e.contains("0x370"), "{e}");
        let e =
            PinholeCamera::from_kitti_calib(Path::new("/nonexistent/calib.txt"), 1, 1).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("cannot read /nonexistent/calib.txt"),
            "{e}"
        );
    }

    const EUROC: &str = "%YAML:1.0
# General sensor definitions.
sensor_type: camera
comment: VI-Sensor cam0 (MT9M034)

# Sensor extrinsics wrt. the body-frame.
T_BS:
  cols: 4
  rows: 4
  data: [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975,
         0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768,
        -0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949,
         0.0, 0.0, 0.0, 1.0]

# Camera specific definitions.
rate_hz: 20
resolution: [752, 480]
camera_model: pinhole
intrinsics: [458.654, 457.296, 367.215, 248.375] #fu, fv, cu, cv
distortion_model: radial-tangential
distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
";

    #[test]
    fn parses_euroc_sensor_yaml() {
        let info = PinholeCamera::parse_euroc_sensor_yaml(EUROC, Path::new("sensor.yaml")).unwrap();
        assert_eq!(info.camera, euroc_cam());
        assert_eq!(info.rate_hz, Some(20.0));
        let m = info.body_from_cam.to_matrix();
        assert!((m[(0, 1)] + 0.999880929698).abs() < 1e-9);
        assert!((m[(1, 3)] + 0.064676986768).abs() < 1e-15);
        assert!((m[(2, 0)] + 0.0257744366974).abs() < 1e-9);
    }

    fn euroc_error(text: &str) -> String {
        PinholeCamera::parse_euroc_sensor_yaml(text, Path::new("cam0/sensor.yaml"))
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn euroc_errors_name_file_line_and_field() {
        let cases = [
            ("intrinsics: [458.654, 457.296, 367.215, 248.375] #fu, fv, cu, cv\n", "", "cam0/sensor.yaml:0: missing field 'intrinsics' (expected [fu, fv, cu, cv])"),
            ("intrinsics: [458.654, 457.296, 367.215, 248.375]", "intrinsics: [458.654, 457.296, 367.215]", "cam0/sensor.yaml:19: field 'intrinsics': 3 values; expected 4 numbers"),
            ("intrinsics: [458.654, 457.296, 367.215, 248.375]", "intrinsics: [458.654, 457.296, abc, 248.375]", "cam0/sensor.yaml:19: field 'intrinsics': value 3: 'abc' is not a finite number"),
            ("intrinsics: [458.654, 457.296, 367.215, 248.375]", "intrinsics: 458.654", "cam0/sensor.yaml:19: field 'intrinsics': expected a list"),
            ("intrinsics: [458.654,", "intrinsics: [-458.654,", "cam0/sensor.yaml:19: field 'intrinsics': fx = -458.654"),
            ("camera_model: pinhole", "camera_model: omni", "cam0/sensor.yaml:18: field 'camera_model': camera model 'omni' is not supported; expected 'pinhole'"),
            ("camera_model: pinhole\n", "", "cam0/sensor.yaml:0: missing field 'camera_model'"),
            ("distortion_model: radial-tangential", "distortion_model: equidistant", "cam0/sensor.yaml:20: field 'distortion_model': distortion model 'equidistant' is not supported"),
            ("distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]", "distortion_coefficients: [-0.28340811, 0.07395907]", "cam0/sensor.yaml:21: field 'distortion_coefficients': 2 values; expected 4 or 5 numbers"),
            ("resolution: [752, 480]", "resolution: [752.5, 480]", "cam0/sensor.yaml:17: field 'resolution': 752.5 is not a valid image dimension"),
            ("rate_hz: 20", "rate_hz: -2", "cam0/sensor.yaml:16: field 'rate_hz': -2: expected a positive rate"),
            ("sensor_type: camera", "sensor_type: imu", "cam0/sensor.yaml:3: field 'sensor_type': 'imu' is not supported"),
            ("  rows: 4", "  rows: 3", "cam0/sensor.yaml:9: field 'T_BS.rows': 3; expected 4"),
            ("  rows: 4\n", "", "cam0/sensor.yaml:7: field 'T_BS': missing 'rows'"),
            ("0.0, 0.0, 0.0, 1.0]", "0.0, 0.0, 0.0]", "cam0/sensor.yaml:10: field 'T_BS.data': 15 values; expected 16 numbers"),
            ("0.0, 0.0, 0.0, 1.0]", "0.0, 0.0, 0.5, 1.0]", "cam0/sensor.yaml:10: field 'T_BS.data': last row"),
            ("0.0148655429818, -0.999880929698", "0.5, -0.999880929698", "cam0/sensor.yaml:10: field 'T_BS.data': the rotation block is not a rotation"),
            ("T_BS:\n  cols: 4\n  rows: 4\n  data: [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975,\n         0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768,\n        -0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949,\n         0.0, 0.0, 0.0, 1.0]\n", "", "cam0/sensor.yaml:0: missing field 'T_BS'"),
            ("  data: [", "  data: 1\n  x: [", "cam0/sensor.yaml:10: field 'T_BS.data': expected a list"),
        ];
        for (from, to, want) in cases {
            assert!(EUROC.contains(from), "{from}");
            let text = EUROC.replacen(from, to, 1);
            let e = euroc_error(&text);
            assert!(
                e.starts_with(want),
                "replacing {from:?}:\n got  {e}\n want {want}"
            );
        }
    }

    #[test]
    fn euroc_distortion_variants() {
        let five = EUROC.replace("1.76187114e-05]", "1.76187114e-05, 0.01]");
        let info = PinholeCamera::parse_euroc_sensor_yaml(&five, Path::new("s")).unwrap();
        assert_eq!(info.camera.distortion.coefficients()[4], 0.01);
        let none = EUROC
            .replace("distortion_model: radial-tangential\n", "")
            .replace(
                "distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]\n",
                "",
            );
        let info = PinholeCamera::parse_euroc_sensor_yaml(&none, Path::new("s")).unwrap();
        assert_eq!(info.camera.distortion, Distortion::None);
        let e = euroc_error(&EUROC.replace("distortion_model: radial-tangential\n", ""));
        assert!(
            e.contains("field 'distortion_coefficients': given without 'distortion_model'"),
            "{e}"
        );
        let no_rate = EUROC.replace("rate_hz: 20\n", "");
        let info = PinholeCamera::parse_euroc_sensor_yaml(&no_rate, Path::new("s")).unwrap();
        assert_eq!(info.rate_hz, None);
    }
}
