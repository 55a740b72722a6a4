//! SO(3) helpers: hat/vee, exponential and logarithm maps, and the left/right Jacobians.
//!
//! Rotation vectors are in radians. Small angles are handled with Taylor expansions below
//! [`SMALL_ANGLE`], so every function is smooth through zero.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// Below this angle (radians) closed forms are replaced by their Taylor expansions.
pub const SMALL_ANGLE: f64 = 1e-5;

/// The skew-symmetric matrix `[v]x` with `[v]x w = v x w`.
pub fn hat(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The vector of a skew-symmetric matrix (the inverse of [`hat`]; the symmetric part is ignored).
pub fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(
        0.5 * (m[(2, 1)] - m[(1, 2)]),
        0.5 * (m[(0, 2)] - m[(2, 0)]),
        0.5 * (m[(1, 0)] - m[(0, 1)]),
    )
}

/// Coefficients `(a, b)` with `sin(t)/t = a` and `(1 - cos t)/t^2 = b`, stable near zero.
fn sin_cos_coeffs(theta: f64) -> (f64, f64) {
    if theta < SMALL_ANGLE {
        let t2 = theta * theta;
        (1.0 - t2 / 6.0, 0.5 - t2 / 24.0)
    } else {
        let half = 0.5 * theta;
        let s = half.sin();
        (theta.sin() / theta, 2.0 * s * s / (theta * theta))
    }
}

/// `(t - sin t)/t^3`, stable near zero.
fn third_coeff(theta: f64) -> f64 {
    if theta < 1e-3 {
        let t2 = theta * theta;
        1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0
    } else {
        (theta - theta.sin()) / (theta * theta * theta)
    }
}

/// The exponential map: rotation vector (axis * angle, radians) to a unit quaternion.
pub fn exp(phi: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(*phi)
}

/// The exponential map as a rotation matrix (Rodrigues' formula).
pub fn exp_matrix(phi: &Vector3<f64>) -> Matrix3<f64> {
    let theta = phi.norm();
    let (a, b) = sin_cos_coeffs(theta);
    let k = hat(phi);
    Matrix3::identity() + k * a + k * k * b
}

/// The logarithm map: unit quaternion to the rotation vector with angle in `[0, pi]`.
pub fn log(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    // Choose the hemisphere with w >= 0 so the angle is in [0, pi].
    let (w, v) = if q.w < 0.0 {
        (-q.w, -q.imag())
    } else {
        (q.w, q.imag())
    };
    let n = v.norm();
    if n < 1e-12 {
        // Angle ~ 2n; first order: phi = 2 v / w.
        return v * (2.0 / w);
    }
    let angle = 2.0 * n.atan2(w);
    v * (angle / n)
}

/// The logarithm of a rotation matrix (which must be orthonormal).
pub fn log_matrix(r: &Matrix3<f64>) -> Vector3<f64> {
    let rot = Rotation3::from_matrix_unchecked(*r);
    log(&UnitQuaternion::from_rotation_matrix(&rot))
}

/// The left Jacobian `J_l(phi) = I + (1 - cos t)/t^2 [phi]x + (t - sin t)/t^3 [phi]x^2`.
pub fn left_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
    let theta = phi.norm();
    let (_, b) = sin_cos_coeffs(theta);
    let c = third_coeff(theta);
    let k = hat(phi);
    Matrix3::identity() + k * b + k * k * c
}

/// The right Jacobian `J_r(phi) = J_l(-phi)`.
pub fn right_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
    left_jacobian(&(-phi))
}

/// The inverse of the left Jacobian:
/// `J_l^-1 = I - 1/2 [phi]x + (1/t^2 - (1 + cos t)/(2 t sin t)) [phi]x^2`.
pub fn left_jacobian_inverse(phi: &Vector3<f64>) -> Matrix3<f64> {
    let theta = phi.norm();
    let k = hat(phi);
    let c = if theta < 1e-3 {
        let t2 = theta * theta;
        1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0
    } else {
        let half = 0.5 * theta;
        // (1 + cos t)/(2 t sin t) = cot(t/2) / (2 t)
        1.0 / (theta * theta) - half.cos() / (2.0 * theta * half.sin())
    };
    Matrix3::identity() - k * 0.5 + k * k * c
}

/// The inverse of the right Jacobian, `J_r^-1(phi) = J_l^-1(-phi)`.
pub fn right_jacobian_inverse(phi: &Vector3<f64>) -> Matrix3<f64> {
    left_jacobian_inverse(&(-phi))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_log_round_trip_including_small_and_large_angles() {
        for phi in [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1e-9, -2e-9, 3e-10),
            Vector3::new(1e-4, 2e-4, -3e-5),
            Vector3::new(0.3, -0.2, 0.9),
            Vector3::new(0.0, 3.1, 0.0),
        ] {
            let back = log(&exp(&phi));
            assert!((back - phi).norm() < 1e-12, "{phi:?} -> {back:?}");
            let m = exp_matrix(&phi);
            assert!((m - exp(&phi).to_rotation_matrix().into_inner()).norm() < 1e-12);
        }
    }

    #[test]
    fn jacobian_inverses_are_inverses() {
        for phi in [
            Vector3::new(1e-7, 0.0, 0.0),
            Vector3::new(2e-4, -1e-4, 1e-4),
            Vector3::new(0.3, -0.2, 0.9),
            Vector3::new(-1.0, 2.0, 0.4),
        ] {
            let p = left_jacobian(&phi) * left_jacobian_inverse(&phi);
            assert!((p - Matrix3::identity()).norm() < 1e-12, "{phi:?}");
            let q = right_jacobian(&phi) * right_jacobian_inverse(&phi);
            assert!((q - Matrix3::identity()).norm() < 1e-12, "{phi:?}");
        }
    }

    #[test]
    fn hat_vee_round_trip() {
        let v = Vector3::new(1.0, -2.0, 3.0);
        assert_eq!(vee(&hat(&v)), v);
        let w = Vector3::new(0.5, 0.1, -0.7);
        assert!((hat(&v) * w - v.cross(&w)).norm() < 1e-15);
    }
}
