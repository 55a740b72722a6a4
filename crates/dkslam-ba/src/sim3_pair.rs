//! Sim(3) between two keyframes from matched map points (ORB-SLAM's `OptimizeSim3`, used by
//! loop closing to refine the similarity that maps the loop keyframe's camera frame onto the
//! current one's).
//!
//! Each match pairs a point known in camera 1 (`point1`, observed at `pixel1` in image 1) with a
//! point known in camera 2 (`point2`, observed at `pixel2` in image 2); both are the same scene
//! point. The unknown `S12` maps camera-2 coordinates into camera 1. Residuals, per match:
//! `r1 = proj1(S12 point2) - pixel1` and `r2 = proj2(S12^-1 point1) - pixel2`, each weighted by
//! its information. Updates are left perturbations `S12 <- exp(delta) S12` with `delta =
//! [rho, phi, sigma]`, so `d(S12 p)/d delta = [I, -[S12 p]x, S12 p]` and
//! `d(S12^-1 q)/d delta = -(R^T / s) [I, -[q]x, q]`.
//!
//! Rounds as ORB-SLAM: LM iterations with a Huber kernel, then every match whose chi-square
//! (either side) exceeds the threshold is dropped, then more iterations on the rest without the
//! kernel.

use dkslam_geom::Sim3;
use nalgebra::{Matrix2x3, SMatrix, SVector, Vector2, Vector3};

use crate::error::{BaError, Result};
use crate::kernel::RobustKernel;
use crate::problem::{project, Intrinsics};

type Matrix7 = SMatrix<f64, 7, 7>;
type Vector7 = SVector<f64, 7>;

/// One scene point seen by both keyframes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sim3Match {
    /// The point in camera 1's frame (from keyframe 1's map point).
    pub point1: Vector3<f64>,
    /// The point in camera 2's frame (from keyframe 2's map point).
    pub point2: Vector3<f64>,
    /// Its keypoint in image 1 (undistorted pixels).
    pub pixel1: Vector2<f64>,
    /// Its keypoint in image 2 (undistorted pixels).
    pub pixel2: Vector2<f64>,
    /// Information `1/sigma^2` of `pixel1`.
    pub information1: f64,
    /// Information `1/sigma^2` of `pixel2`.
    pub information2: f64,
}

/// Options of [`optimize_sim3`] (defaults: ORB-SLAM's loop closing).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sim3Options {
    /// Iterations of the first, robust round (default 5).
    pub robust_iterations: usize,
    /// Iterations after the outliers are removed (default 10; ORB-SLAM: 5 when none was).
    pub final_iterations: usize,
    /// Chi-square threshold of one side (default 10, ORB-SLAM's `th2`), also the Huber
    /// threshold (`delta = sqrt`).
    pub chi2_threshold: f64,
    /// Keep the scale of the start (default false; ORB-SLAM fixes it for stereo and RGB-D).
    /// Reprojections alone do not observe the scale when the two camera centres (nearly)
    /// coincide; a caller that knows the scale from the 3D points can hold it.
    pub fix_scale: bool,
}

impl Default for Sim3Options {
    fn default() -> Self {
        Self {
            robust_iterations: 5,
            final_iterations: 10,
            chi2_threshold: 10.0,
            fix_scale: false,
        }
    }
}

/// The result of [`optimize_sim3`].
#[derive(Clone, Debug, PartialEq)]
pub struct Sim3Report {
    /// The refined `S12`.
    pub s12: Sim3,
    /// Per match: an inlier after the last round (both sides under the threshold).
    pub inliers: Vec<bool>,
    /// Number of inliers.
    pub num_inliers: usize,
    /// Unweighted `0.5 sum chi2` over the final inliers, before and after.
    pub initial_cost: f64,
    /// The same after.
    pub final_cost: f64,
}

fn projection_jacobian(intrinsics: &Intrinsics, p: &Vector3<f64>) -> Option<Matrix2x3<f64>> {
    match *intrinsics {
        Intrinsics::Pinhole { fx, fy, .. } => {
            if p.z < crate::problem::MIN_PROJECTION_DEPTH {
                return None;
            }
            Some(dkslam_geom::camera::pinhole_jacobian(fx, fy, p))
        }
        Intrinsics::Bal { .. } => None,
    }
}

/// `[I, -[p]x, p]`, the derivative of `exp(delta) p` at `delta = 0`.
fn point_generator(p: &Vector3<f64>) -> SMatrix<f64, 3, 7> {
    let mut g = SMatrix::<f64, 3, 7>::zeros();
    g.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&nalgebra::Matrix3::identity());
    g.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&(-p.cross_matrix()));
    g.fixed_view_mut::<3, 1>(0, 6).copy_from(p);
    g
}

/// Residuals of one match and their Jacobians with respect to the left perturbation of `S12`
/// (`None` when either point falls behind its camera).
#[allow(clippy::type_complexity)]
fn residuals(
    k1: &Intrinsics,
    k2: &Intrinsics,
    s12: &Sim3,
    s21: &Sim3,
    m: &Sim3Match,
) -> Option<(
    Vector2<f64>,
    Vector2<f64>,
    SMatrix<f64, 2, 7>,
    SMatrix<f64, 2, 7>,
)> {
    let x1 = s12.transform_point(&m.point2);
    let x2 = s21.transform_point(&m.point1);
    let r1 = project(k1, &x1)? - m.pixel1;
    let r2 = project(k2, &x2)? - m.pixel2;
    let j1 = projection_jacobian(k1, &x1)? * point_generator(&x1);
    let linear21 = s21.rotation.to_rotation_matrix().into_inner() * s21.scale;
    let j2 = projection_jacobian(k2, &x2)? * (-(linear21 * point_generator(&m.point1)));
    Some((r1, r2, j1, j2))
}

fn chi2s(k1: &Intrinsics, k2: &Intrinsics, s12: &Sim3, m: &Sim3Match) -> (f64, f64) {
    let s21 = s12.inverse();
    let e1 = project(k1, &s12.transform_point(&m.point2))
        .map(|p| m.information1 * (p - m.pixel1).norm_squared());
    let e2 = project(k2, &s21.transform_point(&m.point1))
        .map(|p| m.information2 * (p - m.pixel2).norm_squared());
    (e1.unwrap_or(f64::INFINITY), e2.unwrap_or(f64::INFINITY))
}

fn cost(
    k1: &Intrinsics,
    k2: &Intrinsics,
    s12: &Sim3,
    matches: &[Sim3Match],
    active: &[bool],
    kernel: &RobustKernel,
) -> f64 {
    matches
        .iter()
        .zip(active)
        .filter(|(_, a)| **a)
        .map(|(m, _)| {
            let (a, b) = chi2s(k1, k2, s12, m);
            0.5 * (kernel.rho(a) + kernel.rho(b))
        })
        .sum()
}

/// LM on `S12` over the active matches; returns the new estimate.
#[allow(clippy::too_many_arguments)]
fn lm(
    k1: &Intrinsics,
    k2: &Intrinsics,
    start: Sim3,
    matches: &[Sim3Match],
    active: &[bool],
    kernel: &RobustKernel,
    iterations: usize,
    fix_scale: bool,
) -> Sim3 {
    let mut s12 = start;
    let mut lambda: Option<f64> = None;
    let mut v = 2.0;
    for _ in 0..iterations {
        let s21 = s12.inverse();
        let mut h = Matrix7::zeros();
        let mut g = Vector7::zeros();
        let mut c = 0.0;
        for (m, _) in matches.iter().zip(active).filter(|(_, a)| **a) {
            let Some((r1, r2, j1, j2)) = residuals(k1, k2, &s12, &s21, m) else {
                continue;
            };
            for (r, j, info) in [(r1, j1, m.information1), (r2, j2, m.information2)] {
                let chi2 = info * r.norm_squared();
                let w = info * kernel.weight(chi2);
                let jt = j.transpose() * w;
                h += jt * j;
                g += jt * r;
                c += 0.5 * kernel.rho(chi2);
            }
        }
        if fix_scale {
            for d in 0..7 {
                h[(6, d)] = 0.0;
                h[(d, 6)] = 0.0;
            }
            h[(6, 6)] = 1.0;
            g[6] = 0.0;
        }
        let lam =
            *lambda.get_or_insert_with(|| 1e-5 * (0..7).map(|d| h[(d, d)]).fold(0.0, f64::max));
        let mut damped = h;
        for d in 0..7 {
            damped[(d, d)] += lam.max(1e-12);
        }
        let Some(chol) = damped.cholesky() else {
            lambda = Some(lam * v);
            v *= 2.0;
            continue;
        };
        let delta = chol.solve(&(-g));
        let candidate = Sim3::exp(&delta).compose(&s12);
        let new_cost = cost(k1, k2, &candidate, matches, active, kernel);
        let predicted = -(g.dot(&delta) + 0.5 * (delta.transpose() * h * delta)[0]);
        let rho = if predicted > 0.0 {
            (c - new_cost) / predicted
        } else {
            f64::NEG_INFINITY
        };
        if new_cost.is_finite() && rho > 0.0 && candidate.scale > 0.0 {
            s12 = candidate;
            let t = 2.0 * rho - 1.0;
            lambda = Some(lam * (1.0 - t * t * t).max(1.0 / 3.0));
            v = 2.0;
            if delta.norm() < 1e-12 {
                break;
            }
        } else {
            lambda = Some(lam * v);
            v *= 2.0;
        }
    }
    s12
}

/// Refines `S12` (camera 2 into camera 1) against `matches` (see the module docs).
///
/// # Errors
/// [`BaError::InvalidProblem`] for non-finite input, a non-positive information, a BAL camera or
/// an invalid start; [`BaError::InvalidOptions`] for a threshold that is not finite and positive.
pub fn optimize_sim3(
    intrinsics1: &Intrinsics,
    intrinsics2: &Intrinsics,
    s12: &Sim3,
    matches: &[Sim3Match],
    options: &Sim3Options,
) -> Result<Sim3Report> {
    if !(options.chi2_threshold.is_finite() && options.chi2_threshold > 0.0) {
        return Err(BaError::InvalidOptions {
            field: "chi2_threshold",
            reason: format!(
                "must be finite and positive, got {}",
                options.chi2_threshold
            ),
        });
    }
    for k in [intrinsics1, intrinsics2] {
        if !matches!(k, Intrinsics::Pinhole { .. }) {
            return Err(BaError::InvalidProblem(
                "the Sim(3) optimisation needs pinhole intrinsics".into(),
            ));
        }
    }
    let valid_start = s12.translation.iter().all(|v| v.is_finite())
        && s12.rotation.coords.iter().all(|v| v.is_finite())
        && s12.scale.is_finite()
        && s12.scale > 0.0;
    if !valid_start {
        return Err(BaError::InvalidProblem(
            "the initial Sim(3) is not finite with a positive scale".into(),
        ));
    }
    for (i, m) in matches.iter().enumerate() {
        let finite = m
            .point1
            .iter()
            .chain(m.point2.iter())
            .all(|v| v.is_finite())
            && m.pixel1
                .iter()
                .chain(m.pixel2.iter())
                .all(|v| v.is_finite())
            && m.information1.is_finite()
            && m.information1 > 0.0
            && m.information2.is_finite()
            && m.information2 > 0.0;
        if !finite {
            return Err(BaError::InvalidProblem(format!(
                "match {i}: a point, pixel or information is not finite (information must be > 0)"
            )));
        }
    }
    let th = options.chi2_threshold;
    let huber = RobustKernel::Huber { delta: th.sqrt() };
    let mut active = vec![true; matches.len()];
    let mut s = lm(
        intrinsics1,
        intrinsics2,
        *s12,
        matches,
        &active,
        &huber,
        options.robust_iterations,
        options.fix_scale,
    );
    for (m, a) in matches.iter().zip(active.iter_mut()) {
        let (e1, e2) = chi2s(intrinsics1, intrinsics2, &s, m);
        *a = e1 <= th && e2 <= th;
    }
    s = lm(
        intrinsics1,
        intrinsics2,
        s,
        matches,
        &active,
        &RobustKernel::None,
        options.final_iterations,
        options.fix_scale,
    );
    for (m, a) in matches.iter().zip(active.iter_mut()) {
        let (e1, e2) = chi2s(intrinsics1, intrinsics2, &s, m);
        *a = e1 <= th && e2 <= th;
    }
    let none = RobustKernel::None;
    Ok(Sim3Report {
        initial_cost: cost(intrinsics1, intrinsics2, s12, matches, &active, &none),
        final_cost: cost(intrinsics1, intrinsics2, &s, matches, &active, &none),
        num_inliers: active.iter().filter(|a| **a).count(),
        inliers: active,
        s12: s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use dkslam_geom::rng::SplitMix64;
    use nalgebra::UnitQuaternion;

    fn k() -> Intrinsics {
        Intrinsics::Pinhole {
            fx: 500.0,
            fy: 500.0,
            cx: 320.0,
            cy: 240.0,
        }
    }

    fn truth() -> Sim3 {
        Sim3::new(
            UnitQuaternion::from_euler_angles(0.05, -0.3, 0.1),
            Vector3::new(0.4, -0.1, 0.3),
            1.7,
        )
    }

    /// Points in front of both cameras, their pixels, optionally noisy and with outliers.
    fn problem(n: usize, noise: f64, outliers: usize, seed: u64) -> Vec<Sim3Match> {
        let s12 = truth();
        let s21 = s12.inverse();
        let mut rng = SplitMix64::new(seed);
        let mut out = Vec::new();
        while out.len() < n {
            let p1 = Vector3::new(
                rng.range(-3.0, 3.0),
                rng.range(-2.0, 2.0),
                rng.range(4.0, 9.0),
            );
            let p2 = s21.transform_point(&p1);
            let (Some(u1), Some(u2)) = (project(&k(), &p1), project(&k(), &p2)) else {
                continue;
            };
            let jitter = |rng: &mut SplitMix64| {
                Vector2::new(rng.range(-noise, noise), rng.range(-noise, noise))
            };
            let mut m = Sim3Match {
                point1: p1,
                point2: p2,
                pixel1: u1 + jitter(&mut rng),
                pixel2: u2 + jitter(&mut rng),
                information1: 1.0,
                information2: 1.0,
            };
            if out.len() < outliers {
                m.pixel1 += Vector2::new(rng.range(30.0, 60.0), rng.range(-60.0, -30.0));
            }
            out.push(m);
        }
        out
    }

    #[test]
    fn analytic_jacobians_match_finite_differences() {
        let m = problem(1, 0.0, 0, 3)[0];
        let s12 = Sim3::new(
            UnitQuaternion::from_euler_angles(0.02, -0.25, 0.12),
            Vector3::new(0.35, -0.05, 0.25),
            1.5,
        );
        let (_, _, j1, j2) = residuals(&k(), &k(), &s12, &s12.inverse(), &m).unwrap();
        let h = 1e-6;
        for d in 0..7 {
            let mut e = Vector7::zeros();
            e[d] = h;
            let plus = Sim3::exp(&e).compose(&s12);
            let minus = Sim3::exp(&(-e)).compose(&s12);
            let (a1, a2, _, _) = residuals(&k(), &k(), &plus, &plus.inverse(), &m).unwrap();
            let (b1, b2, _, _) = residuals(&k(), &k(), &minus, &minus.inverse(), &m).unwrap();
            let n1 = (a1 - b1) / (2.0 * h);
            let n2 = (a2 - b2) / (2.0 * h);
            for r in 0..2 {
                assert!(
                    (n1[r] - j1[(r, d)]).abs() < 1e-4 * (1.0 + n1[r].abs()),
                    "j1 {r},{d}"
                );
                assert!(
                    (n2[r] - j2[(r, d)]).abs() < 1e-4 * (1.0 + n2[r].abs()),
                    "j2 {r},{d}"
                );
            }
        }
    }

    #[test]
    fn recovers_the_similarity_and_rejects_the_outliers() {
        let matches = problem(80, 0.5, 12, 7);
        let start = Sim3::exp(&Vector7::from_column_slice(&[
            0.05, -0.04, 0.03, 0.02, -0.03, 0.02, 0.08,
        ]))
        .compose(&truth());
        let r = optimize_sim3(&k(), &k(), &start, &matches, &Sim3Options::default()).unwrap();
        let err = r.s12.compose(&truth().inverse()).log();
        assert!(err.norm() < 5e-3, "error {err:?}");
        assert!((r.s12.scale / truth().scale - 1.0).abs() < 5e-3);
        assert!(r.inliers[..12].iter().all(|i| !i), "outliers kept");
        assert!(r.num_inliers >= 66, "inliers {}", r.num_inliers);
        assert!(r.final_cost <= r.initial_cost);
    }

    #[test]
    fn a_fixed_scale_stays_fixed() {
        let matches = problem(60, 0.5, 0, 9);
        let start = Sim3::new(truth().rotation, truth().translation, 1.5);
        let options = Sim3Options {
            fix_scale: true,
            ..Default::default()
        };
        let r = optimize_sim3(&k(), &k(), &start, &matches, &options).unwrap();
        assert!((r.s12.scale - 1.5).abs() < 1e-12, "{}", r.s12.scale);
        assert!(r.final_cost <= r.initial_cost);
    }

    #[test]
    fn refuses_bad_input() {
        let mut matches = problem(10, 0.0, 0, 1);
        matches[3].information2 = 0.0;
        let e = optimize_sim3(&k(), &k(), &truth(), &matches, &Sim3Options::default());
        assert!(matches!(e, Err(BaError::InvalidProblem(m)) if m.contains("match 3")));
        let bad = Sim3Options {
            chi2_threshold: f64::NAN,
            ..Default::default()
        };
        assert!(optimize_sim3(&k(), &k(), &truth(), &[], &bad).is_err());
    }
}
