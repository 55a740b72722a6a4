//! The pinhole camera with OpenCV's radial-tangential (Brown-Conrady) distortion.
//!
//! The readers of calibration files (KITTI `calib.txt`, EuRoC `sensor.yaml`, ORB-SLAM3
//! settings) that produce a [`PinholeCamera`] live in `dkslam_data::calib`.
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

use nalgebra::{Matrix2, Matrix2x3, Matrix3, Vector2, Vector3};

use crate::{GeomError, Result};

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
}

/// The Jacobian `d pixel / d point` of the undistorted pinhole projection
/// `(fx x / z + cx, fy y / z + cy)` of a point in the camera frame (`z` must be non-zero).
pub fn pinhole_jacobian(fx: f64, fy: f64, p: &Vector3<f64>) -> Matrix2x3<f64> {
    let iz = 1.0 / p.z;
    Matrix2x3::new(
        fx * iz,
        0.0,
        -fx * p.x * iz * iz,
        0.0,
        fy * iz,
        -fy * p.y * iz * iz,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A camera `[fx, fy, cx, cy]` with radial-tangential distortion `[k1, k2, p1, p2, k3]`.
    fn radtan_cam(k: [f64; 4], size: (u32, u32), d: [f64; 5]) -> PinholeCamera {
        let [fx, fy, cx, cy] = k;
        let [k1, k2, p1, p2, k3] = d;
        let distortion = Distortion::RadTan { k1, k2, p1, p2, k3 };
        PinholeCamera::new(fx, fy, cx, cy, size.0, size.1, distortion).unwrap()
    }

    /// EuRoC's cam0.
    fn euroc_cam() -> PinholeCamera {
        let k = [458.654, 457.296, 367.215, 248.375];
        radtan_cam(
            k,
            (752, 480),
            [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0],
        )
    }

    /// TUM freiburg1 (strong distortion).
    fn fr1_cam() -> PinholeCamera {
        let k = [517.3, 516.5, 318.6, 255.3];
        radtan_cam(k, (640, 480), [0.2624, -0.9531, -0.0054, 0.0026, 1.1633])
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
}
