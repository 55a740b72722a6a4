//! Robust loss functions applied to the squared, information-weighted residual `s = r^T Omega r`.
//!
//! The cost of one residual is `0.5 * rho(s)` (the Ceres convention; with [`RobustKernel::None`]
//! it is half the squared Mahalanobis norm). The solvers use iteratively reweighted least squares:
//! each residual's normal-equation contribution is scaled by `rho'(s)`.

/// A robust kernel `rho(s)` over the squared residual `s`.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum RobustKernel {
    /// Plain least squares: `rho(s) = s`.
    #[default]
    None,
    /// Huber with threshold `delta` on the (unsquared) Mahalanobis norm: quadratic for
    /// `sqrt(s) <= delta`, linear beyond. ORB-SLAM uses `delta = sqrt(5.991)` for monocular
    /// reprojection errors.
    Huber {
        /// Threshold on `sqrt(s)`, in units of the residual's standard deviation.
        delta: f64,
    },
    /// Cauchy (Lorentzian): `rho(s) = c^2 ln(1 + s / c^2)`; outliers lose influence entirely.
    Cauchy {
        /// Scale on `sqrt(s)`.
        c: f64,
    },
}

impl RobustKernel {
    /// `rho(s)`.
    #[inline]
    pub fn rho(&self, s: f64) -> f64 {
        match *self {
            Self::None => s,
            Self::Huber { delta } => {
                if s <= delta * delta {
                    s
                } else {
                    2.0 * delta * s.sqrt() - delta * delta
                }
            }
            Self::Cauchy { c } => {
                let c2 = c * c;
                c2 * (s / c2).ln_1p()
            }
        }
    }

    /// `rho'(s)`: the IRLS weight of a residual with squared norm `s` (1 for inliers of Huber).
    #[inline]
    pub fn weight(&self, s: f64) -> f64 {
        match *self {
            Self::None => 1.0,
            Self::Huber { delta } => {
                if s <= delta * delta {
                    1.0
                } else {
                    delta / s.sqrt()
                }
            }
            Self::Cauchy { c } => 1.0 / (1.0 + s / (c * c)),
        }
    }

    /// Checks the parameter (finite and positive).
    pub fn is_valid(&self) -> bool {
        match *self {
            Self::None => true,
            Self::Huber { delta } => delta.is_finite() && delta > 0.0,
            Self::Cauchy { c } => c.is_finite() && c > 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weight_is_the_derivative_of_rho() {
        for kernel in [
            RobustKernel::None,
            RobustKernel::Huber { delta: 1.5 },
            RobustKernel::Cauchy { c: 2.0 },
        ] {
            for s in [0.01, 0.5, 1.0, 2.0, 2.3, 9.0, 100.0] {
                let h = 1e-6 * s;
                let numeric = (kernel.rho(s + h) - kernel.rho(s - h)) / (2.0 * h);
                assert!(
                    (numeric - kernel.weight(s)).abs() < 1e-6,
                    "{kernel:?} at {s}: {numeric} vs {}",
                    kernel.weight(s)
                );
            }
        }
    }

    #[test]
    fn huber_is_continuous_at_the_threshold_and_down_weights_beyond() {
        let k = RobustKernel::Huber { delta: 2.0 };
        assert!((k.rho(4.0 - 1e-12) - k.rho(4.0 + 1e-12)).abs() < 1e-9);
        assert!(k.weight(100.0) < 0.25);
        assert!(!RobustKernel::Huber { delta: -1.0 }.is_valid());
        assert!(!RobustKernel::Cauchy { c: f64::NAN }.is_valid());
    }
}
