//! Pose-only optimisation: the tracker's 3D-2D refinement of one camera pose against fixed map
//! points, with ORB-SLAM-style outlier rounds.
//!
//! Each round runs a few Levenberg-Marquardt iterations on the current inliers (6x6 normal
//! equations, nalgebra Cholesky), then re-classifies every match, the excluded ones included,
//! by its chi-square: above the threshold it is an outlier for the next round, below it comes
//! back. The first rounds use a Huber kernel, the last ones plain least squares (ORB-SLAM: 4
//! rounds of 10 iterations, Huber in the first two, chi-square 5.991).

use dkslam_geom::{Se3, Vector6};
use nalgebra::{Matrix6, Vector2, Vector3};

use crate::error::{BaError, Result};
use crate::kernel::RobustKernel;
use crate::options::CHI2_2DOF_95;
use crate::problem::{reprojection_jacobians, reprojection_residual, Camera, Intrinsics};

/// With fewer matches than this the pose is left unchanged ([`PoseOnlyReport::optimised`] false).
pub const MIN_POSE_MATCHES: usize = 3;

/// One 3D-2D correspondence.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseMatch {
    /// The (fixed) map point.
    pub point_in_world: Vector3<f64>,
    /// Its measured pixel in the current image (undistorted for pinhole intrinsics).
    pub pixel: Vector2<f64>,
    /// Isotropic information `1/sigma^2` (see [`crate::Observation::information_at_level`]).
    pub information: f64,
}

/// Options of [`optimize_pose`]; defaults are ORB-SLAM's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseOnlyOptions {
    /// Outlier rounds (default 4).
    pub rounds: usize,
    /// LM iterations per round (default 10).
    pub iterations_per_round: usize,
    /// Rounds (from the first) that use the Huber kernel (default 2).
    pub robust_rounds: usize,
    /// Chi-square threshold on `information * |r|^2` (default 5.991); also the Huber threshold
    /// (`delta = sqrt(chi2_threshold)`).
    pub chi2_threshold: f64,
    /// Stop the rounds early when fewer inliers than this remain (default 10).
    pub min_inliers: usize,
    /// An LM iteration stops the round when its step is below this norm (default 1e-10).
    pub step_tolerance: f64,
}

impl Default for PoseOnlyOptions {
    fn default() -> Self {
        Self {
            rounds: 4,
            iterations_per_round: 10,
            robust_rounds: 2,
            chi2_threshold: CHI2_2DOF_95,
            min_inliers: 10,
            step_tolerance: 1e-10,
        }
    }
}

impl PoseOnlyOptions {
    /// Checks the fields.
    pub fn validate(&self) -> Result<()> {
        if self.rounds == 0 {
            return Err(BaError::InvalidOptions {
                field: "rounds",
                reason: "must be at least 1".into(),
            });
        }
        if !(self.chi2_threshold.is_finite() && self.chi2_threshold > 0.0) {
            return Err(BaError::InvalidOptions {
                field: "chi2_threshold",
                reason: format!("must be finite and positive, got {}", self.chi2_threshold),
            });
        }
        if !(self.step_tolerance.is_finite() && self.step_tolerance >= 0.0) {
            return Err(BaError::InvalidOptions {
                field: "step_tolerance",
                reason: format!(
                    "must be finite and non-negative, got {}",
                    self.step_tolerance
                ),
            });
        }
        Ok(())
    }
}

/// The result of [`optimize_pose`].
#[derive(Clone, Debug, PartialEq)]
pub struct PoseOnlyReport {
    /// The refined pose (the initial one when not optimised).
    pub cam_from_world: Se3,
    /// Per match: an inlier after the last round.
    pub inliers: Vec<bool>,
    /// Number of inliers.
    pub num_inliers: usize,
    /// Rounds run.
    pub rounds: usize,
    /// LM iterations run, all rounds.
    pub iterations: usize,
    /// `0.5 * sum info |r|^2` over the final inliers at the initial pose.
    pub initial_inlier_cost: f64,
    /// The same at the final pose.
    pub final_inlier_cost: f64,
    /// False when there were too few matches to optimise.
    pub optimised: bool,
}

struct Normal {
    h: Matrix6<f64>,
    g: Vector6<f64>,
    cost: f64,
}

fn normal_equations(
    camera: &Camera,
    matches: &[PoseMatch],
    active: &[bool],
    kernel: &RobustKernel,
) -> Normal {
    let mut h = Matrix6::zeros();
    let mut g = Vector6::zeros();
    let mut cost = 0.0;
    for (m, _) in matches.iter().zip(active).filter(|(_, a)| **a) {
        if let Some(j) = reprojection_jacobians(camera, &m.point_in_world, &m.pixel) {
            let chi2 = m.information * j.residual.norm_squared();
            let w = m.information * kernel.weight(chi2);
            let jp = j.camera.fixed_view::<2, 6>(0, 0).into_owned();
            let jtw = jp.transpose() * w;
            h += jtw * jp;
            g += jtw * j.residual;
            cost += 0.5 * kernel.rho(chi2);
        }
    }
    Normal { h, g, cost }
}

fn cost_at(camera: &Camera, matches: &[PoseMatch], active: &[bool], kernel: &RobustKernel) -> f64 {
    matches
        .iter()
        .zip(active)
        .filter(|(_, a)| **a)
        .map(
            |(m, _)| match reprojection_residual(camera, &m.point_in_world, &m.pixel) {
                Some(r) => 0.5 * kernel.rho(m.information * r.norm_squared()),
                // A point behind the camera: an infinitely bad step.
                None => f64::INFINITY,
            },
        )
        .sum()
}

fn chi2_of(camera: &Camera, m: &PoseMatch) -> f64 {
    reprojection_residual(camera, &m.point_in_world, &m.pixel)
        .map(|r| m.information * r.norm_squared())
        .unwrap_or(f64::INFINITY)
}

/// Initial LM damping relative to the largest Hessian diagonal entry (g2o's tau).
const INITIAL_DAMPING_RATIO: f64 = 1e-5;

/// Refines `cam_from_world` against `matches` (see the module docs). Errors only for invalid
/// options or non-finite input; too few matches return the pose unchanged.
pub fn optimize_pose(
    intrinsics: &Intrinsics,
    cam_from_world: &Se3,
    matches: &[PoseMatch],
    options: &PoseOnlyOptions,
) -> Result<PoseOnlyReport> {
    options.validate()?;
    for (i, m) in matches.iter().enumerate() {
        let finite = m.point_in_world.iter().all(|v| v.is_finite())
            && m.pixel.iter().all(|v| v.is_finite())
            && m.information.is_finite()
            && m.information > 0.0;
        if !finite {
            return Err(BaError::InvalidProblem(format!(
                "match {i}: point, pixel or information is not finite (information must be > 0)"
            )));
        }
    }
    let mut camera = Camera::new(*cam_from_world, *intrinsics);
    let initial_camera = camera;
    let mut inliers = vec![true; matches.len()];
    let mut report = PoseOnlyReport {
        cam_from_world: *cam_from_world,
        inliers: vec![false; matches.len()],
        num_inliers: 0,
        rounds: 0,
        iterations: 0,
        initial_inlier_cost: 0.0,
        final_inlier_cost: 0.0,
        optimised: false,
    };
    if matches.len() < MIN_POSE_MATCHES {
        return Ok(report);
    }
    let huber = RobustKernel::Huber {
        delta: options.chi2_threshold.sqrt(),
    };
    for round in 0..options.rounds {
        let kernel = if round < options.robust_rounds {
            huber
        } else {
            RobustKernel::None
        };
        let mut lambda: Option<f64> = None;
        let mut v = 2.0;
        for _ in 0..options.iterations_per_round {
            report.iterations += 1;
            // Matches whose point cannot be projected from the current pose (behind or at
            // the camera) take no part in this step: the normal equations cannot use them,
            // and counting them as infinitely bad would reject every step and freeze the
            // pose where it started. A step that moves an active point behind the camera is
            // still refused (its cost is infinite).
            let active: Vec<bool> = matches
                .iter()
                .zip(&inliers)
                .map(|(m, &a)| {
                    a && reprojection_residual(&camera, &m.point_in_world, &m.pixel).is_some()
                })
                .collect();
            let ne = normal_equations(&camera, matches, &active, &kernel);
            let lam = *lambda.get_or_insert_with(|| {
                INITIAL_DAMPING_RATIO * (0..6).map(|d| ne.h[(d, d)]).fold(0.0, f64::max)
            });
            let mut damped = ne.h;
            for d in 0..6 {
                damped[(d, d)] += lam;
            }
            let Some(chol) = damped.cholesky() else {
                lambda = Some(lam * v);
                v *= 2.0;
                continue;
            };
            let delta = chol.solve(&(-ne.g));
            let candidate = Camera::new(Se3::exp(&delta) * camera.cam_from_world, *intrinsics);
            let new_cost = cost_at(&candidate, matches, &active, &kernel);
            let predicted = -(ne.g.dot(&delta) + 0.5 * (delta.transpose() * ne.h * delta)[0]);
            let rho = if predicted > 0.0 {
                (ne.cost - new_cost) / predicted
            } else {
                f64::NEG_INFINITY
            };
            if new_cost.is_finite() && rho > 0.0 {
                camera = candidate;
                let t = 2.0 * rho - 1.0;
                lambda = Some(lam * (1.0 - t * t * t).max(1.0 / 3.0));
                v = 2.0;
                if delta.norm() < options.step_tolerance {
                    break;
                }
            } else {
                lambda = Some(lam * v);
                v *= 2.0;
            }
        }
        report.rounds += 1;
        let mut n = 0;
        for (m, inl) in matches.iter().zip(inliers.iter_mut()) {
            *inl = chi2_of(&camera, m) <= options.chi2_threshold;
            n += usize::from(*inl);
        }
        if n < options.min_inliers {
            break;
        }
    }
    let n = inliers.iter().filter(|v| **v).count();
    report.initial_inlier_cost = cost_at(&initial_camera, matches, &inliers, &RobustKernel::None);
    report.final_inlier_cost = cost_at(&camera, matches, &inliers, &RobustKernel::None);
    report.cam_from_world = camera.cam_from_world;
    report.inliers = inliers;
    report.num_inliers = n;
    report.optimised = true;
    Ok(report)
}
