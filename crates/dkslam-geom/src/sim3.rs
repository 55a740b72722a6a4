//! Sim(3): similarity transforms `p' = s R p + t`, for monocular scale drift and loop closing.
//!
//! Tangent vectors are `[rho (3), phi (3), sigma]` with `s = exp(sigma)`.

use std::ops::Mul;

use nalgebra::{Matrix3, Matrix4, SMatrix, SVector, UnitQuaternion, Vector3};

use crate::{so3, Se3};

/// A Sim(3) tangent vector `[rho, phi, sigma]`.
pub type Vector7 = SVector<f64, 7>;
type Matrix7 = SMatrix<f64, 7, 7>;

/// Below this `|sigma|`, `(e^sigma - 1)/sigma` is replaced by its first-order expansion.
const SMALL: f64 = 1e-12;
/// Terms of the Jacobian series stop once they fall below this fraction of the sum.
const SERIES_TOL: f64 = 1e-18;
/// Hard cap on the number of series terms.
const SERIES_MAX_TERMS: usize = 80;

/// A similarity transform `p' = scale * rotation * p + translation`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sim3 {
    /// Rotation part.
    pub rotation: UnitQuaternion<f64>,
    /// Translation part.
    pub translation: Vector3<f64>,
    /// Scale, strictly positive.
    pub scale: f64,
}

impl Default for Sim3 {
    fn default() -> Self {
        Self::identity()
    }
}

impl Sim3 {
    /// The identity.
    pub fn identity() -> Self {
        Self {
            rotation: UnitQuaternion::identity(),
            translation: Vector3::zeros(),
            scale: 1.0,
        }
    }

    /// A similarity from its parts (the scale must be positive).
    pub fn new(rotation: UnitQuaternion<f64>, translation: Vector3<f64>, scale: f64) -> Self {
        Self {
            rotation,
            translation,
            scale,
        }
    }

    /// A rigid transform seen as a similarity with scale 1.
    pub fn from_se3(t: &Se3) -> Self {
        Self::new(t.rotation, t.translation, 1.0)
    }

    /// The rigid part `(R, t / s)`, the pose that ORB-SLAM keeps after a Sim(3) correction.
    pub fn to_se3_unscaled(&self) -> Se3 {
        Se3::new(self.rotation, self.translation / self.scale)
    }

    /// The homogeneous 4x4 matrix `[[sR, t], [0, 1]]`.
    pub fn to_matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(self.rotation.to_rotation_matrix().into_inner() * self.scale));
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }

    /// The inverse.
    pub fn inverse(&self) -> Self {
        let rinv = self.rotation.inverse();
        let sinv = 1.0 / self.scale;
        Self {
            rotation: rinv,
            translation: -(rinv * self.translation) * sinv,
            scale: sinv,
        }
    }

    /// Composition `self * other`.
    pub fn compose(&self, other: &Sim3) -> Self {
        Self {
            // Renormalised, as in `Se3::compose`.
            rotation: UnitQuaternion::new_normalize((self.rotation * other.rotation).into_inner()),
            translation: self.rotation * other.translation * self.scale + self.translation,
            scale: self.scale * other.scale,
        }
    }

    /// Applies the similarity to a point.
    pub fn transform_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p * self.scale + self.translation
    }

    /// The exponential map of `[rho, phi, sigma]`.
    pub fn exp(xi: &Vector7) -> Self {
        let rho = xi.fixed_rows::<3>(0).into_owned();
        let phi = xi.fixed_rows::<3>(3).into_owned();
        let sigma = xi[6];
        Self {
            rotation: so3::exp(&phi),
            translation: w_matrix(&phi, sigma) * rho,
            scale: sigma.exp(),
        }
    }

    /// The logarithm map.
    pub fn log(&self) -> Vector7 {
        let phi = so3::log(&self.rotation);
        let sigma = self.scale.ln();
        let w = w_matrix(&phi, sigma);
        // W is invertible for every finite (phi, sigma) with |phi| < 2 pi.
        let rho = w.lu().solve(&self.translation).unwrap_or(self.translation);
        let mut xi = Vector7::zeros();
        xi.fixed_rows_mut::<3>(0).copy_from(&rho);
        xi.fixed_rows_mut::<3>(3).copy_from(&phi);
        xi[6] = sigma;
        xi
    }

    /// The adjoint `[[sR, [t]x R, -t], [0, R, 0], [0, 0, 1]]`: `T exp(xi) T^-1 = exp(Ad(T) xi)`.
    pub fn adjoint(&self) -> Matrix7 {
        let r = self.rotation.to_rotation_matrix().into_inner();
        let mut a = Matrix7::zeros();
        a.fixed_view_mut::<3, 3>(0, 0).copy_from(&(r * self.scale));
        a.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(so3::hat(&self.translation) * r));
        a.fixed_view_mut::<3, 1>(0, 6)
            .copy_from(&(-self.translation));
        a.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
        a[(6, 6)] = 1.0;
        a
    }

    /// The matrix of the Lie bracket, `ad(xi) xi2 = [xi, xi2]`.
    pub fn ad(xi: &Vector7) -> Matrix7 {
        let rho = xi.fixed_rows::<3>(0).into_owned();
        let phi = xi.fixed_rows::<3>(3).into_owned();
        let sigma = xi[6];
        let ph = so3::hat(&phi);
        let mut a = Matrix7::zeros();
        a.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(ph + Matrix3::identity() * sigma));
        a.fixed_view_mut::<3, 3>(0, 3).copy_from(&so3::hat(&rho));
        a.fixed_view_mut::<3, 1>(0, 6).copy_from(&(-rho));
        a.fixed_view_mut::<3, 3>(3, 3).copy_from(&ph);
        a
    }

    /// The left Jacobian `sum_n ad(xi)^n / (n+1)!`: `exp(xi + d) ~= exp(J_l d) exp(xi)`.
    pub fn left_jacobian(xi: &Vector7) -> Matrix7 {
        jacobian_series(&Self::ad(xi))
    }

    /// The right Jacobian `J_l(-xi)`: `exp(xi + d) ~= exp(xi) exp(J_r d)`.
    pub fn right_jacobian(xi: &Vector7) -> Matrix7 {
        jacobian_series(&Self::ad(&(-xi)))
    }

    /// The inverse of the left Jacobian (numerically, by LU; `None` if singular).
    pub fn left_jacobian_inverse(xi: &Vector7) -> Option<Matrix7> {
        Self::left_jacobian(xi).try_inverse()
    }

    /// The inverse of the right Jacobian (numerically, by LU; `None` if singular).
    pub fn right_jacobian_inverse(xi: &Vector7) -> Option<Matrix7> {
        Self::right_jacobian(xi).try_inverse()
    }
}

/// `sum_{n>=0} A^n / (n+1)!`, summed until the terms vanish.
fn jacobian_series(a: &Matrix7) -> Matrix7 {
    let mut sum = Matrix7::identity();
    let mut term = Matrix7::identity();
    for n in 1..SERIES_MAX_TERMS {
        term = term * a / ((n + 1) as f64);
        sum += term;
        if term.norm() <= SERIES_TOL * sum.norm() {
            break;
        }
    }
    sum
}

/// Below this rotation angle `W` uses its Taylor expansion in the angle (terms up to `theta^4`,
/// truncation error below `theta^6 / 5040`).
const W_TAYLOR_ANGLE: f64 = 1e-2;
/// Below this `|sigma|` the moments use their power series instead of the recurrence.
const MOMENT_SERIES_SIGMA: f64 = 1.0;

/// The moments `M_k(sigma) = int_0^1 t^k exp(sigma t) dt` for `k = 0..=6`.
fn moments(sigma: f64) -> [f64; 7] {
    let mut m = [0.0; 7];
    if sigma.abs() < MOMENT_SERIES_SIGMA {
        // M_k = sum_n sigma^n / (n! (n + k + 1)); |sigma| < 1 converges to 1e-17 within 20 terms.
        for (k, mk) in m.iter_mut().enumerate() {
            let mut term = 1.0; // sigma^n / n!
            let mut sum = 0.0;
            for n in 0..30 {
                sum += term / (n + k + 1) as f64;
                term *= sigma / (n + 1) as f64;
            }
            *mk = sum;
        }
    } else {
        let e = sigma.exp();
        m[0] = sigma.exp_m1() / sigma;
        for k in 1..7 {
            m[k] = (e - k as f64 * m[k - 1]) / sigma;
        }
    }
    m
}

/// `W(phi, sigma) = int_0^1 exp(sigma t) exp(t [phi]x) dt`, the matrix with `t = W rho`:
/// `W = C0 I + C1 [phi]x + C2 [phi]x^2` with `C1 = int e^(sigma t) sin(theta t)/theta` and
/// `C2 = int e^(sigma t) (1 - cos(theta t))/theta^2`.
fn w_matrix(phi: &Vector3<f64>, sigma: f64) -> Matrix3<f64> {
    let theta = phi.norm();
    let k = so3::hat(phi);
    let (c0, c1, c2);
    if theta < W_TAYLOR_ANGLE {
        let m = moments(sigma);
        let t2 = theta * theta;
        c0 = m[0];
        c1 = m[1] - t2 / 6.0 * m[3] + t2 * t2 / 120.0 * m[5];
        c2 = m[2] / 2.0 - t2 / 24.0 * m[4] + t2 * t2 / 720.0 * m[6];
    } else {
        c0 = if sigma.abs() < SMALL {
            1.0 + 0.5 * sigma
        } else {
            sigma.exp_m1() / sigma
        };
        let scale = sigma.exp();
        let (sn, cs) = theta.sin_cos();
        let denom = theta * theta + sigma * sigma;
        // int_0^1 e^(sigma t) sin(theta t) dt and int_0^1 e^(sigma t) cos(theta t) dt.
        let int_sin = (scale * (sigma * sn - theta * cs) + theta) / denom;
        let int_cos = (scale * (sigma * cs + theta * sn) - sigma) / denom;
        c1 = int_sin / theta;
        c2 = (c0 - int_cos) / (theta * theta);
    }
    Matrix3::identity() * c0 + k * c1 + k * k * c2
}

impl Mul for Sim3 {
    type Output = Sim3;
    fn mul(self, rhs: Sim3) -> Sim3 {
        self.compose(&rhs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// W by numeric quadrature (composite Simpson), to check the closed forms.
    fn w_numeric(phi: &Vector3<f64>, sigma: f64) -> Matrix3<f64> {
        let n = 2000;
        let h = 1.0 / n as f64;
        let mut acc = Matrix3::zeros();
        for i in 0..=n {
            let t = i as f64 * h;
            let wgt = if i == 0 || i == n {
                1.0
            } else if i % 2 == 1 {
                4.0
            } else {
                2.0
            };
            acc += so3::exp_matrix(&(phi * t)) * ((sigma * t).exp() * wgt);
        }
        acc * (h / 3.0)
    }

    #[test]
    fn w_matches_quadrature_in_all_branches() {
        for (phi, sigma) in [
            (Vector3::new(0.0, 0.0, 0.0), 0.0),
            (Vector3::new(0.0, 0.0, 0.0), 0.7),
            (Vector3::new(0.3, -0.2, 0.5), 0.0),
            (Vector3::new(0.3, -0.2, 0.5), -0.4),
            (Vector3::new(2.0, 1.0, -0.5), 1.5),
            (Vector3::new(1e-6, -2e-6, 0.0), 1e-9),
            (Vector3::new(5e-3, 0.0, 1e-3), -2.5),
            (Vector3::new(0.02, 0.0, 0.0), 1e-7),
        ] {
            let d = (w_matrix(&phi, sigma) - w_numeric(&phi, sigma)).norm();
            assert!(d < 1e-10, "phi {phi:?} sigma {sigma}: {d}");
        }
    }
}
