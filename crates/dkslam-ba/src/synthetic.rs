//! Seeded synthetic bundle-adjustment problems (tests, benchmarks, examples).
//!
//! Cameras move sideways along the world x axis (`spacing` apart), looking along +z with small
//! random rotations; points lie 6 to 14 m ahead. Each point is seen by a run of consecutive
//! cameras whose length is `2 + Geometric`, with mean [`SyntheticSpec::mean_track_length`],
//! wherever it projects into the image. Observations get Gaussian pixel noise; the returned
//! problem starts from perturbed poses, points (and BAL intrinsics), with cameras 0 and 1 exact
//! so that [`crate::Gauge::FixFirstTwoPoses`] keeps the true frame and scale.

use dkslam_geom::rng::SplitMix64;
use dkslam_geom::{Se3, Vector6};
use nalgebra::{UnitQuaternion, Vector2, Vector3};

use crate::problem::{project, BaProblem, Camera, Intrinsics};

/// Attempts at placing a point that at least two cameras see, before giving up on it.
const MAX_POINT_ATTEMPTS: usize = 50;

/// Which camera model the generated problem uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum SyntheticModel {
    /// Pinhole with fixed intrinsics (the SLAM's case): 6 parameters per camera.
    #[default]
    Pinhole,
    /// The BAL model with `f, k1, k2` optimised: 9 parameters per camera (Ceres' BAL case).
    Bal,
}

/// What to generate (defaults in [`SyntheticSpec::default`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SyntheticSpec {
    /// Number of cameras (default 10).
    pub cameras: usize,
    /// Number of points (default 1000).
    pub points: usize,
    /// Mean observations per point, at least 2 (default 4.1, as problem-49-7776).
    pub mean_track_length: f64,
    /// Camera model (default pinhole).
    pub model: SyntheticModel,
    /// Distance between consecutive cameras, metres (default 0.5).
    pub spacing: f64,
    /// Focal length, pixels (default 500).
    pub focal: f64,
    /// Image width and height, pixels (default 640 x 480).
    pub width: f64,
    /// See [`SyntheticSpec::width`].
    pub height: f64,
    /// Standard deviation of the pixel noise (default 1 px).
    pub pixel_noise: f64,
    /// Standard deviation of the start's rotation error per axis, radians (default 0.002).
    pub rotation_perturbation: f64,
    /// Standard deviation of the start's camera-centre error per axis, metres (default 0.02).
    pub translation_perturbation: f64,
    /// Standard deviation of the start's point error per axis, metres (default 0.05).
    pub point_perturbation: f64,
    /// Fraction of observations replaced by uniformly random pixels (default 0).
    pub outlier_fraction: f64,
    /// Seed of every random draw (default 1).
    pub seed: u64,
}

impl Default for SyntheticSpec {
    fn default() -> Self {
        Self {
            cameras: 10,
            points: 1000,
            mean_track_length: 4.1,
            model: SyntheticModel::Pinhole,
            spacing: 0.5,
            focal: 500.0,
            width: 640.0,
            height: 480.0,
            pixel_noise: 1.0,
            rotation_perturbation: 0.002,
            translation_perturbation: 0.02,
            point_perturbation: 0.05,
            outlier_fraction: 0.0,
            seed: 1,
        }
    }
}

/// A generated problem.
#[derive(Clone, Debug)]
pub struct Synthetic {
    /// The problem to solve (perturbed start, noisy observations).
    pub problem: BaProblem,
    /// The same observations with the true cameras and points.
    pub truth: BaProblem,
    /// Indices of the observations replaced by outliers.
    pub outliers: Vec<usize>,
}

fn gaussian3(rng: &mut SplitMix64, sigma: f64) -> Vector3<f64> {
    Vector3::new(rng.normal(), rng.normal(), rng.normal()) * sigma
}

/// Generates the problem described by `spec` (deterministic in `spec.seed`).
pub fn generate(spec: &SyntheticSpec) -> Synthetic {
    let mut rng = SplitMix64::new(spec.seed);
    let n_cams = spec.cameras.max(2);
    let pinhole = Intrinsics::Pinhole {
        fx: spec.focal,
        fy: spec.focal,
        cx: spec.width / 2.0,
        cy: spec.height / 2.0,
    };
    // Pinhole poses (z forward), then the model's camera.
    let pin_poses: Vec<Se3> = (0..n_cams)
        .map(|i| {
            let rot = UnitQuaternion::from_euler_angles(
                rng.normal() * 0.02,
                rng.normal() * 0.02,
                rng.normal() * 0.02,
            );
            let center = Vector3::new(i as f64 * spec.spacing, rng.normal() * 0.05, 0.0);
            let world_from_cam = Se3::new(rot, center);
            world_from_cam.inverse()
        })
        .collect();
    // BAL cameras look down -z: rotate the pinhole frame by pi about x.
    let flip = Se3::new(
        UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
        Vector3::zeros(),
    );
    let bal = Intrinsics::Bal {
        f: spec.focal,
        k1: -0.02,
        k2: 0.001,
    };
    let mut truth = BaProblem::new();
    for pose in &pin_poses {
        let cam = match spec.model {
            SyntheticModel::Pinhole => Camera::new(*pose, pinhole),
            SyntheticModel::Bal => {
                let mut c = Camera::new(flip * *pose, bal);
                c.intrinsics_fixed = false;
                c
            }
        };
        truth.add_camera(cam);
    }
    let p_geo = 1.0 / (spec.mean_track_length.max(2.0) - 1.0);
    let span = (n_cams - 1) as f64 * spec.spacing;
    for _ in 0..spec.points {
        for _ in 0..MAX_POINT_ATTEMPTS {
            let u = 1.0 - rng.uniform();
            let extra = if p_geo >= 1.0 {
                0
            } else {
                (u.ln() / (1.0 - p_geo).ln()).floor() as usize
            };
            let len = (2 + extra).min(n_cams);
            let first = rng.below((n_cams - len + 1) as u64) as usize;
            let mid = (first as f64 + (len - 1) as f64 / 2.0) * spec.spacing;
            let z = rng.range(6.0, 14.0);
            let half_w = z * spec.width / (2.0 * spec.focal) * 0.8;
            let half_h = z * spec.height / (2.0 * spec.focal) * 0.8;
            let x = (mid + rng.range(-half_w, half_w) * 0.5).clamp(-half_w, span + half_w);
            let y = rng.range(-half_h, half_h);
            let point = Vector3::new(x, y, z);
            let seen: Vec<(usize, Vector2<f64>)> = (first..first + len)
                .filter_map(|c| {
                    let pc = pin_poses[c].transform_point(&point);
                    let px = project(&pinhole, &pc)?;
                    let inside =
                        px.x >= 0.0 && px.x < spec.width && px.y >= 0.0 && px.y < spec.height;
                    inside.then_some(c)
                })
                .filter_map(|c| {
                    let cam = &truth.cameras[c];
                    let pc = cam.cam_from_world.transform_point(&point);
                    project(&cam.intrinsics, &pc).map(|px| (c, px))
                })
                .collect();
            if seen.len() < 2 {
                continue;
            }
            let pi = truth.add_point(point);
            for (c, px) in seen {
                let noisy = px + Vector2::new(rng.normal(), rng.normal()) * spec.pixel_noise;
                truth.add_observation(crate::CameraIndex(c), pi, noisy);
            }
            break;
        }
    }
    let mut outliers = Vec::new();
    if spec.outlier_fraction > 0.0 {
        for (k, o) in truth.observations.iter_mut().enumerate() {
            if rng.uniform() < spec.outlier_fraction {
                let offset = match spec.model {
                    SyntheticModel::Pinhole => Vector2::zeros(),
                    SyntheticModel::Bal => Vector2::new(spec.width / 2.0, spec.height / 2.0),
                };
                o.pixel =
                    Vector2::new(rng.range(0.0, spec.width), rng.range(0.0, spec.height)) - offset;
                outliers.push(k);
            }
        }
    }
    let mut problem = truth.clone();
    for (i, c) in problem.cameras.iter_mut().enumerate() {
        if i < 2 {
            continue;
        }
        let mut xi = Vector6::zeros();
        xi.fixed_rows_mut::<3>(3)
            .copy_from(&gaussian3(&mut rng, spec.rotation_perturbation));
        let rotated = Se3::exp(&xi) * c.cam_from_world;
        let center = c.center_in_world() + gaussian3(&mut rng, spec.translation_perturbation);
        c.cam_from_world = Se3::new(rotated.rotation, -(rotated.rotation * center));
        if let Intrinsics::Bal { f, k1, k2 } = c.intrinsics {
            c.intrinsics = Intrinsics::Bal {
                f: f * (1.0 + 0.01 * rng.normal()),
                k1,
                k2,
            };
        }
    }
    for p in problem.points.iter_mut() {
        p.point_in_world += gaussian3(&mut rng, spec.point_perturbation);
    }
    Synthetic {
        problem,
        truth,
        outliers,
    }
}
