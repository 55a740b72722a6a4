//! SE(3): rigid-body transforms with exp/log, adjoint and Jacobians.
//!
//! Tangent vectors are `[rho, phi]` (translation part first). With `T = exp(xi)`:
//! `R = exp(phi)`, `t = J_l(phi) rho` where `J_l` is the SO(3) left Jacobian.

use std::ops::Mul;

use nalgebra::{
    Isometry3, Matrix3, Matrix4, Matrix6, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6,
};

use crate::so3;

/// A rigid-body transform `p' = R p + t`.
///
/// Name values by the frames they map between, e.g. `world_from_cam`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Se3 {
    /// Rotation part.
    pub rotation: UnitQuaternion<f64>,
    /// Translation part.
    pub translation: Vector3<f64>,
}

impl Default for Se3 {
    fn default() -> Self {
        Self::identity()
    }
}

impl Se3 {
    /// The identity transform.
    pub fn identity() -> Self {
        Self {
            rotation: UnitQuaternion::identity(),
            translation: Vector3::zeros(),
        }
    }

    /// A transform from its rotation and translation.
    pub fn new(rotation: UnitQuaternion<f64>, translation: Vector3<f64>) -> Self {
        Self {
            rotation,
            translation,
        }
    }

    /// A transform from a rotation matrix (re-orthonormalised) and a translation.
    pub fn from_rotation_matrix(rotation: &Matrix3<f64>, translation: Vector3<f64>) -> Self {
        let rot = Rotation3::from_matrix(rotation);
        Self {
            rotation: UnitQuaternion::from_rotation_matrix(&rot),
            translation,
        }
    }

    /// A transform from a homogeneous 4x4 matrix; the rotation block is projected onto SO(3).
    pub fn from_matrix(m: &Matrix4<f64>) -> Self {
        let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
        let t: Vector3<f64> = m.fixed_view::<3, 1>(0, 3).into_owned();
        Self::from_rotation_matrix(&r, t)
    }

    /// The homogeneous 4x4 matrix.
    pub fn to_matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&self.rotation_matrix());
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }

    /// The rotation as a 3x3 matrix.
    pub fn rotation_matrix(&self) -> Matrix3<f64> {
        self.rotation.to_rotation_matrix().into_inner()
    }

    /// The inverse transform (`cam_from_world` from `world_from_cam`).
    pub fn inverse(&self) -> Self {
        let rinv = self.rotation.inverse();
        Self {
            rotation: rinv,
            translation: -(rinv * self.translation),
        }
    }

    /// Composition `self * other` (apply `other` first). The rotation is renormalised:
    /// `inverse` is the conjugate, so a quaternion of norm `1 + e` gives `a * b^-1 * b` a norm
    /// of about `1 + 3e`, and a chain of relative poses (the coarse stage's
    /// `predicted * last^-1`, then `* last`, frame after frame) grows float noise into a
    /// visibly non-unit quaternion within 30 frames (norm 1.004 on KITTI), at which point
    /// rotating by the quaternion and by its matrix disagree.
    pub fn compose(&self, other: &Se3) -> Self {
        Self {
            rotation: UnitQuaternion::new_normalize((self.rotation * other.rotation).into_inner()),
            translation: self.rotation * other.translation + self.translation,
        }
    }

    /// Applies the transform to a point.
    pub fn transform_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
    }

    /// Applies only the rotation (to a direction).
    pub fn transform_vector(&self, v: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * v
    }

    /// The exponential map of a twist `[rho, phi]`.
    pub fn exp(xi: &Vector6<f64>) -> Self {
        let rho = xi.fixed_rows::<3>(0).into_owned();
        let phi = xi.fixed_rows::<3>(3).into_owned();
        Self {
            rotation: so3::exp(&phi),
            translation: so3::left_jacobian(&phi) * rho,
        }
    }

    /// The logarithm map: the twist `[rho, phi]` with rotation angle in `[0, pi]`.
    pub fn log(&self) -> Vector6<f64> {
        let phi = so3::log(&self.rotation);
        let rho = so3::left_jacobian_inverse(&phi) * self.translation;
        let mut xi = Vector6::zeros();
        xi.fixed_rows_mut::<3>(0).copy_from(&rho);
        xi.fixed_rows_mut::<3>(3).copy_from(&phi);
        xi
    }

    /// The 4x4 matrix of a twist (the Lie algebra element).
    pub fn hat(xi: &Vector6<f64>) -> Matrix4<f64> {
        let mut m = Matrix4::zeros();
        let phi = xi.fixed_rows::<3>(3).into_owned();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&so3::hat(&phi));
        m.fixed_view_mut::<3, 1>(0, 3)
            .copy_from(&xi.fixed_rows::<3>(0));
        m
    }

    /// The adjoint `Ad(T) = [[R, [t]x R], [0, R]]`, so that `T exp(xi) T^-1 = exp(Ad(T) xi)`.
    pub fn adjoint(&self) -> Matrix6<f64> {
        let r = self.rotation_matrix();
        let mut a = Matrix6::zeros();
        a.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
        a.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
        a.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(so3::hat(&self.translation) * r));
        a
    }

    /// The 6x6 matrix `ad(xi) = [[phi^, rho^], [0, phi^]]` of the Lie bracket.
    pub fn ad(xi: &Vector6<f64>) -> Matrix6<f64> {
        let rho = xi.fixed_rows::<3>(0).into_owned();
        let phi = xi.fixed_rows::<3>(3).into_owned();
        let mut a = Matrix6::zeros();
        let ph = so3::hat(&phi);
        a.fixed_view_mut::<3, 3>(0, 0).copy_from(&ph);
        a.fixed_view_mut::<3, 3>(3, 3).copy_from(&ph);
        a.fixed_view_mut::<3, 3>(0, 3).copy_from(&so3::hat(&rho));
        a
    }

    /// The left Jacobian: `exp(xi + d) ~= exp(J_l(xi) d) exp(xi)`.
    pub fn left_jacobian(xi: &Vector6<f64>) -> Matrix6<f64> {
        let rho = xi.fixed_rows::<3>(0).into_owned();
        let phi = xi.fixed_rows::<3>(3).into_owned();
        let jl = so3::left_jacobian(&phi);
        let q = q_matrix(&rho, &phi);
        let mut j = Matrix6::zeros();
        j.fixed_view_mut::<3, 3>(0, 0).copy_from(&jl);
        j.fixed_view_mut::<3, 3>(3, 3).copy_from(&jl);
        j.fixed_view_mut::<3, 3>(0, 3).copy_from(&q);
        j
    }

    /// The right Jacobian: `exp(xi + d) ~= exp(xi) exp(J_r(xi) d)`; equals `J_l(-xi)`.
    pub fn right_jacobian(xi: &Vector6<f64>) -> Matrix6<f64> {
        Self::left_jacobian(&(-xi))
    }

    /// The inverse of the left Jacobian (closed form).
    pub fn left_jacobian_inverse(xi: &Vector6<f64>) -> Matrix6<f64> {
        let rho = xi.fixed_rows::<3>(0).into_owned();
        let phi = xi.fixed_rows::<3>(3).into_owned();
        let jinv = so3::left_jacobian_inverse(&phi);
        let q = q_matrix(&rho, &phi);
        let mut j = Matrix6::zeros();
        j.fixed_view_mut::<3, 3>(0, 0).copy_from(&jinv);
        j.fixed_view_mut::<3, 3>(3, 3).copy_from(&jinv);
        j.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(-jinv * q * jinv));
        j
    }

    /// The inverse of the right Jacobian.
    pub fn right_jacobian_inverse(xi: &Vector6<f64>) -> Matrix6<f64> {
        Self::left_jacobian_inverse(&(-xi))
    }

    /// Geodesic interpolation: `self * exp(s * log(self^-1 * other))`, `s` in `[0, 1]`.
    pub fn interpolate(&self, other: &Se3, s: f64) -> Self {
        let delta = self.inverse().compose(other).log();
        self.compose(&Se3::exp(&(delta * s)))
    }

    /// Rotation angle of the transform in radians, in `[0, pi]`.
    pub fn angle(&self) -> f64 {
        self.rotation.angle()
    }

    /// Conversion to nalgebra's isometry.
    pub fn to_isometry(&self) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::from(self.translation), self.rotation)
    }
}

/// Barfoot's `Q(rho, phi)`, the upper-right block of the SE(3) left Jacobian.
fn q_matrix(rho: &Vector3<f64>, phi: &Vector3<f64>) -> Matrix3<f64> {
    let theta = phi.norm();
    let rx = so3::hat(rho);
    let px = so3::hat(phi);
    let (c1, c2, c3) = if theta < 1e-3 {
        let t2 = theta * theta;
        (
            1.0 / 6.0 - t2 / 120.0,
            1.0 / 24.0 - t2 / 720.0,
            1.0 / 120.0 - t2 / 2520.0,
        )
    } else {
        let t2 = theta * theta;
        let (s, c) = theta.sin_cos();
        (
            (theta - s) / (t2 * theta),
            (t2 + 2.0 * c - 2.0) / (2.0 * t2 * t2),
            (2.0 * theta - 3.0 * s + theta * c) / (2.0 * t2 * t2 * theta),
        )
    };
    let pr = px * rx;
    let rp = rx * px;
    let prp = pr * px;
    rx * 0.5
        + (pr + rp + prp) * c1
        + (px * pr + rp * px - prp * 3.0) * c2
        + (prp * px + px * prp) * c3
}

impl Mul for Se3 {
    type Output = Se3;
    fn mul(self, rhs: Se3) -> Se3 {
        self.compose(&rhs)
    }
}

impl Mul<&Se3> for &Se3 {
    type Output = Se3;
    fn mul(self, rhs: &Se3) -> Se3 {
        self.compose(rhs)
    }
}

impl Mul<Vector3<f64>> for &Se3 {
    type Output = Vector3<f64>;
    fn mul(self, rhs: Vector3<f64>) -> Vector3<f64> {
        self.transform_point(&rhs)
    }
}

impl From<Isometry3<f64>> for Se3 {
    fn from(iso: Isometry3<f64>) -> Self {
        Self::new(iso.rotation, iso.translation.vector)
    }
}

impl From<Se3> for Isometry3<f64> {
    fn from(t: Se3) -> Self {
        t.to_isometry()
    }
}
