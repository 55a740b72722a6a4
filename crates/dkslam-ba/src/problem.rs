//! The bundle-adjustment problem: cameras, points and observations, and the reprojection
//! residual with its analytic Jacobians.
//!
//! Frames and units: a camera holds `cam_from_world`; a point holds `point_in_world`; an
//! observation's `pixel` is in pixels, already undistorted for [`Intrinsics::Pinhole`] (the
//! tracker undistorts keypoints once) and raw for [`Intrinsics::Bal`] (whose model has its own
//! radial distortion). Residual = predicted pixel - observed pixel.
//!
//! Pose updates are left perturbations: `cam_from_world <- exp(delta) * cam_from_world` with
//! `delta = [rho, phi]` (translation first, the `dkslam-geom` convention).

use dkslam_geom::{so3, Se3};
use nalgebra::{Matrix2x3, SMatrix, Vector2, Vector3};

use crate::error::{BaError, Result};

/// Below this `|z|` (in the camera frame) a point cannot be projected and its observation is
/// left out of the step (it is reported in [`crate::BaReport::invalid_observations`]).
pub const MIN_PROJECTION_DEPTH: f64 = 1e-6;

/// The index of a camera in its [`BaProblem`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct CameraIndex(pub usize);

/// The index of a point in its [`BaProblem`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct PointIndex(pub usize);

/// The index of an observation in its [`BaProblem`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ObservationIndex(pub usize);

/// A camera's projection model and its parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Intrinsics {
    /// Pinhole on undistorted pixels: `u = fx x/z + cx`, `v = fy y/z + cy`, `z > 0` in front.
    /// Always fixed (the SLAM calibrates beforehand).
    Pinhole {
        /// Focal length in x, pixels.
        fx: f64,
        /// Focal length in y, pixels.
        fy: f64,
        /// Principal point x, pixels.
        cx: f64,
        /// Principal point y, pixels.
        cy: f64,
    },
    /// The Bundle Adjustment in the Large model: `p = -P.xy / P.z` (the camera looks down
    /// `-z`), `r = 1 + k1 |p|^2 + k2 |p|^4`, pixel `= f r p` (origin at the image centre).
    /// May be optimised ([`Camera::intrinsics_fixed`] = false).
    Bal {
        /// Focal length, pixels.
        f: f64,
        /// Second-order radial distortion.
        k1: f64,
        /// Fourth-order radial distortion.
        k2: f64,
    },
}

impl Intrinsics {
    /// The intrinsic parameters that can be optimised (`[f, k1, k2]` for BAL, none for pinhole).
    pub fn variable_params(&self) -> &'static [&'static str] {
        match self {
            Self::Pinhole { .. } => &[],
            Self::Bal { .. } => &["f", "k1", "k2"],
        }
    }

    fn is_finite(&self) -> bool {
        match *self {
            Self::Pinhole { fx, fy, cx, cy } => {
                fx.is_finite() && fy.is_finite() && cx.is_finite() && cy.is_finite()
            }
            Self::Bal { f, k1, k2 } => f.is_finite() && k1.is_finite() && k2.is_finite(),
        }
    }

    /// Adds `d` to the variable parameters (BAL: `f += d0, k1 += d1, k2 += d2`).
    pub(crate) fn plus(&self, d: &[f64; 3]) -> Self {
        match *self {
            Self::Pinhole { .. } => *self,
            Self::Bal { f, k1, k2 } => Self::Bal {
                f: f + d[0],
                k1: k1 + d[1],
                k2: k2 + d[2],
            },
        }
    }
}

/// One camera: pose, intrinsics and which of them are held fixed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// The pose, mapping world points into the camera frame.
    pub cam_from_world: Se3,
    /// The projection model.
    pub intrinsics: Intrinsics,
    /// The pose is not optimised.
    pub pose_fixed: bool,
    /// The intrinsics are not optimised (always true for [`Intrinsics::Pinhole`]).
    pub intrinsics_fixed: bool,
}

impl Camera {
    /// A camera with a variable pose and fixed intrinsics.
    pub fn new(cam_from_world: Se3, intrinsics: Intrinsics) -> Self {
        Self {
            cam_from_world,
            intrinsics,
            pose_fixed: false,
            intrinsics_fixed: true,
        }
    }

    /// The same camera with its pose fixed.
    pub fn fixed(mut self) -> Self {
        self.pose_fixed = true;
        self
    }

    /// The camera centre in the world frame.
    pub fn center_in_world(&self) -> Vector3<f64> {
        self.cam_from_world.inverse().translation
    }
}

/// One 3-D point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    /// Position in the world frame.
    pub point_in_world: Vector3<f64>,
    /// The point is not optimised.
    pub fixed: bool,
}

/// One measurement of a point in a camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// The observing camera.
    pub camera: CameraIndex,
    /// The observed point.
    pub point: PointIndex,
    /// The measured pixel.
    pub pixel: Vector2<f64>,
    /// Isotropic information `1 / sigma^2` (pixels^-2) of the measurement.
    pub information: f64,
}

impl Observation {
    /// Information for a keypoint detected at pyramid `level` of a pyramid with `scale_factor`
    /// between levels (ORB-SLAM: `sigma = scale_factor^level` pixels, information `1/sigma^2`).
    pub fn information_at_level(level: u32, scale_factor: f64) -> f64 {
        let sigma = scale_factor.powi(level as i32);
        1.0 / (sigma * sigma)
    }
}

/// A bundle-adjustment problem.
///
/// Build it with [`BaProblem::add_camera`], [`BaProblem::add_point`] and
/// [`BaProblem::add_observation`]; [`crate::solve`] optimises it in place.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BaProblem {
    /// The cameras, indexed by [`CameraIndex`].
    pub cameras: Vec<Camera>,
    /// The points, indexed by [`PointIndex`].
    pub points: Vec<Point>,
    /// The observations, indexed by [`ObservationIndex`].
    pub observations: Vec<Observation>,
}

impl BaProblem {
    /// An empty problem.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a camera.
    pub fn add_camera(&mut self, camera: Camera) -> CameraIndex {
        self.cameras.push(camera);
        CameraIndex(self.cameras.len() - 1)
    }

    /// Adds a variable point.
    pub fn add_point(&mut self, point_in_world: Vector3<f64>) -> PointIndex {
        self.points.push(Point {
            point_in_world,
            fixed: false,
        });
        PointIndex(self.points.len() - 1)
    }

    /// Adds an observation with unit information.
    pub fn add_observation(
        &mut self,
        camera: CameraIndex,
        point: PointIndex,
        pixel: Vector2<f64>,
    ) -> ObservationIndex {
        self.add_weighted_observation(camera, point, pixel, 1.0)
    }

    /// Adds an observation with the given isotropic information `1/sigma^2`.
    pub fn add_weighted_observation(
        &mut self,
        camera: CameraIndex,
        point: PointIndex,
        pixel: Vector2<f64>,
        information: f64,
    ) -> ObservationIndex {
        self.observations.push(Observation {
            camera,
            point,
            pixel,
            information,
        });
        ObservationIndex(self.observations.len() - 1)
    }

    /// Checks indices, finiteness, positive information and supported settings; the error
    /// names the first offending camera, point or observation.
    pub fn validate(&self) -> Result<()> {
        for (i, c) in self.cameras.iter().enumerate() {
            let t = &c.cam_from_world;
            let finite = t.translation.iter().all(|v| v.is_finite())
                && t.rotation.coords.iter().all(|v| v.is_finite());
            if !finite {
                return Err(BaError::InvalidProblem(format!(
                    "camera {i}: pose is not finite"
                )));
            }
            if !c.intrinsics.is_finite() {
                return Err(BaError::InvalidProblem(format!(
                    "camera {i}: intrinsics are not finite"
                )));
            }
            if let Intrinsics::Pinhole { fx, fy, .. } = c.intrinsics {
                if !c.intrinsics_fixed {
                    return Err(BaError::InvalidProblem(format!(
                        "camera {i}: pinhole intrinsics cannot be optimised (set intrinsics_fixed)"
                    )));
                }
                if fx <= 0.0 || fy <= 0.0 {
                    return Err(BaError::InvalidProblem(format!(
                        "camera {i}: focal lengths must be positive, got fx={fx}, fy={fy}"
                    )));
                }
            }
        }
        for (i, p) in self.points.iter().enumerate() {
            if !p.point_in_world.iter().all(|v| v.is_finite()) {
                return Err(BaError::InvalidProblem(format!(
                    "point {i}: position is not finite"
                )));
            }
        }
        for (i, o) in self.observations.iter().enumerate() {
            if o.camera.0 >= self.cameras.len() {
                return Err(BaError::InvalidProblem(format!(
                    "observation {i}: camera {} out of range ({} cameras)",
                    o.camera.0,
                    self.cameras.len()
                )));
            }
            if o.point.0 >= self.points.len() {
                return Err(BaError::InvalidProblem(format!(
                    "observation {i}: point {} out of range ({} points)",
                    o.point.0,
                    self.points.len()
                )));
            }
            if !(o.pixel.x.is_finite() && o.pixel.y.is_finite()) {
                return Err(BaError::InvalidProblem(format!(
                    "observation {i}: pixel is not finite"
                )));
            }
            if !(o.information.is_finite() && o.information > 0.0) {
                return Err(BaError::InvalidProblem(format!(
                    "observation {i}: information must be finite and positive, got {}",
                    o.information
                )));
            }
        }
        Ok(())
    }

    /// The number of observations per point.
    pub fn track_lengths(&self) -> Vec<usize> {
        let mut n = vec![0; self.points.len()];
        for o in &self.observations {
            if let Some(c) = n.get_mut(o.point.0) {
                *c += 1;
            }
        }
        n
    }

    /// `0.5 * sum(information * |residual|^2)` over the projectable observations, without a
    /// robust kernel.
    pub fn squared_cost(&self) -> f64 {
        self.observations
            .iter()
            .filter_map(|o| {
                let c = self.cameras.get(o.camera.0)?;
                let p = self.points.get(o.point.0)?;
                let r = reprojection_residual(c, &p.point_in_world, &o.pixel)?;
                Some(0.5 * o.information * r.norm_squared())
            })
            .sum()
    }
}

/// Predicted pixel minus observed pixel, or `None` when the point is (numerically) in the
/// camera's plane.
pub fn reprojection_residual(
    camera: &Camera,
    point_in_world: &Vector3<f64>,
    observed: &Vector2<f64>,
) -> Option<Vector2<f64>> {
    let pc = camera.cam_from_world.transform_point(point_in_world);
    project(&camera.intrinsics, &pc).map(|p| p - observed)
}

/// Projects a point given in the camera frame, or `None` when it cannot be projected
/// (pinhole: behind or too near the camera; BAL: in the camera's plane).
pub fn project(intrinsics: &Intrinsics, pc: &Vector3<f64>) -> Option<Vector2<f64>> {
    match *intrinsics {
        Intrinsics::Pinhole { fx, fy, cx, cy } => {
            if pc.z < MIN_PROJECTION_DEPTH {
                return None;
            }
            Some(Vector2::new(fx * pc.x / pc.z + cx, fy * pc.y / pc.z + cy))
        }
        Intrinsics::Bal { f, k1, k2 } => {
            if pc.z.abs() < MIN_PROJECTION_DEPTH {
                return None;
            }
            let p = Vector2::new(-pc.x / pc.z, -pc.y / pc.z);
            let r2 = p.norm_squared();
            Some(p * (f * (1.0 + r2 * (k1 + k2 * r2))))
        }
    }
}

/// The residual and its Jacobians at one observation.
#[derive(Clone, Copy, Debug)]
pub struct ReprojectionJacobians {
    /// Predicted minus observed pixel.
    pub residual: Vector2<f64>,
    /// d residual / d [rho, phi, f, k1, k2]: the left pose perturbation, then the BAL
    /// intrinsics (zero columns for a pinhole camera).
    pub camera: SMatrix<f64, 2, 9>,
    /// d residual / d point_in_world.
    pub point: Matrix2x3<f64>,
}

/// The residual with analytic Jacobians, or `None` when the point cannot be projected.
pub fn reprojection_jacobians(
    camera: &Camera,
    point_in_world: &Vector3<f64>,
    observed: &Vector2<f64>,
) -> Option<ReprojectionJacobians> {
    let rot = camera.cam_from_world.rotation_matrix();
    let pc = rot * point_in_world + camera.cam_from_world.translation;
    // d pc / d [rho, phi] for the left perturbation exp(delta) * T: [I, -[pc]x].
    let mut dpc_dpose = SMatrix::<f64, 3, 6>::zeros();
    dpc_dpose
        .fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&nalgebra::Matrix3::identity());
    dpc_dpose
        .fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&(-so3::hat(&pc)));
    let mut jc = SMatrix::<f64, 2, 9>::zeros();
    let (residual, dpix_dpc) = match camera.intrinsics {
        Intrinsics::Pinhole { fx, fy, cx, cy } => {
            if pc.z < MIN_PROJECTION_DEPTH {
                return None;
            }
            let iz = 1.0 / pc.z;
            let x = pc.x * iz;
            let y = pc.y * iz;
            let predicted = Vector2::new(fx * x + cx, fy * y + cy);
            let d = Matrix2x3::new(fx * iz, 0.0, -fx * x * iz, 0.0, fy * iz, -fy * y * iz);
            (predicted - observed, d)
        }
        Intrinsics::Bal { f, k1, k2 } => {
            if pc.z.abs() < MIN_PROJECTION_DEPTH {
                return None;
            }
            let iz = 1.0 / pc.z;
            let p = Vector2::new(-pc.x * iz, -pc.y * iz);
            let r2 = p.norm_squared();
            let radial = 1.0 + r2 * (k1 + k2 * r2);
            let predicted = p * (f * radial);
            // d p / d pc
            let dp_dpc = Matrix2x3::new(-iz, 0.0, pc.x * iz * iz, 0.0, -iz, pc.y * iz * iz);
            // d pixel / d p = f (radial I + p (d radial / d p)^T), d radial / d p = (2 k1 + 4 k2 r2) p
            let dr = 2.0 * k1 + 4.0 * k2 * r2;
            let dpix_dp = (nalgebra::Matrix2::identity() * radial + p * p.transpose() * dr) * f;
            jc.fixed_view_mut::<2, 1>(0, 6).copy_from(&(p * radial));
            jc.fixed_view_mut::<2, 1>(0, 7).copy_from(&(p * (f * r2)));
            jc.fixed_view_mut::<2, 1>(0, 8)
                .copy_from(&(p * (f * r2 * r2)));
            (predicted - observed, dpix_dp * dp_dpc)
        }
    };
    jc.fixed_view_mut::<2, 6>(0, 0)
        .copy_from(&(dpix_dpc * dpc_dpose));
    Some(ReprojectionJacobians {
        residual,
        camera: jc,
        point: dpix_dpc * rot,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use dkslam_geom::Vector6;

    fn numeric_check(camera: Camera, point: Vector3<f64>) {
        let observed = Vector2::new(3.0, -2.0);
        let j = reprojection_jacobians(&camera, &point, &observed).expect("projectable");
        let h = 1e-6;
        for k in 0..9 {
            let perturbed = |s: f64| {
                let mut c = camera;
                if k < 6 {
                    let mut d = Vector6::zeros();
                    d[k] = s;
                    c.cam_from_world = Se3::exp(&d) * camera.cam_from_world;
                } else {
                    let mut d = [0.0; 3];
                    d[k - 6] = s;
                    c.intrinsics = camera.intrinsics.plus(&d);
                }
                reprojection_residual(&c, &point, &observed).expect("projectable")
            };
            let numeric = (perturbed(h) - perturbed(-h)) / (2.0 * h);
            let analytic = j.camera.column(k);
            let scale = 1.0 + analytic.norm();
            assert!(
                (numeric - analytic).norm() < 1e-5 * scale,
                "camera column {k}: numeric {numeric:?} analytic {analytic:?}"
            );
        }
        for k in 0..3 {
            let perturbed = |s: f64| {
                let mut p = point;
                p[k] += s;
                reprojection_residual(&camera, &p, &observed).expect("projectable")
            };
            let numeric = (perturbed(h) - perturbed(-h)) / (2.0 * h);
            let analytic = j.point.column(k);
            assert!(
                (numeric - analytic).norm() < 1e-5 * (1.0 + analytic.norm()),
                "point column {k}: numeric {numeric:?} analytic {analytic:?}"
            );
        }
    }

    fn pose() -> Se3 {
        Se3::exp(&Vector6::new(0.3, -0.2, 0.5, 0.1, -0.25, 0.4))
    }

    #[test]
    fn pinhole_jacobians_match_numeric_differentiation() {
        let camera = Camera::new(
            pose(),
            Intrinsics::Pinhole {
                fx: 520.0,
                fy: 510.0,
                cx: 320.0,
                cy: 240.0,
            },
        );
        let point = camera
            .cam_from_world
            .inverse()
            .transform_point(&Vector3::new(0.4, -0.3, 4.0));
        numeric_check(camera, point);
    }

    #[test]
    fn bal_jacobians_match_numeric_differentiation() {
        let mut camera = Camera::new(
            pose(),
            Intrinsics::Bal {
                f: 500.0,
                k1: -0.05,
                k2: 0.01,
            },
        );
        camera.intrinsics_fixed = false;
        let point = camera
            .cam_from_world
            .inverse()
            .transform_point(&Vector3::new(0.8, 0.5, -3.0));
        numeric_check(camera, point);
    }

    /// A pinhole camera at the origin, f = 500, principal point (0, 0).
    fn centred_camera() -> Camera {
        Camera::new(
            Se3::identity(),
            Intrinsics::Pinhole {
                fx: 500.0,
                fy: 500.0,
                cx: 0.0,
                cy: 0.0,
            },
        )
    }

    #[test]
    fn points_behind_a_pinhole_camera_are_not_projected() {
        let camera = centred_camera();
        assert!(
            reprojection_jacobians(&camera, &Vector3::new(0.0, 0.0, -1.0), &Vector2::zeros())
                .is_none()
        );
    }

    #[test]
    fn validate_names_the_offending_element() {
        let mut p = BaProblem::new();
        let c = p.add_camera(centred_camera());
        let x = p.add_point(Vector3::new(0.0, 0.0, 1.0));
        p.add_observation(c, x, Vector2::new(0.0, 0.0));
        p.add_observation(c, PointIndex(7), Vector2::new(0.0, 0.0));
        let e = p.validate().expect_err("bad index").to_string();
        assert!(e.contains("observation 1") && e.contains("point 7"), "{e}");
        p.observations.pop();
        p.points[0].point_in_world.x = f64::NAN;
        let e = p.validate().expect_err("NaN").to_string();
        assert!(e.contains("point 0"), "{e}");
    }
}
