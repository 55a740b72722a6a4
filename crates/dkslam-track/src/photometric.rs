//! The coarse stage (paper eqs. 1-2): semi-direct alignment of the current image to the last
//! one. The last frame's tracked landmarks, taken into its camera frame, carry 4x4 patches of
//! the last image; the relative pose `cur_from_last` that makes the current image match them is
//! found by inverse-compositional Gauss-Newton over SE(3) on an image pyramid (coarse to fine),
//! with Huber weights and an affine brightness model `I_cur = a I_last + b` re-fitted each
//! iteration, starting from the constant-velocity prediction.
//!
//! Every call returns a [`CoarseReport`]: what the stage did (points, patches, iterations, the
//! photometric cost at the prediction and at its result, the brightness it fitted) and whether
//! its pose was used. The checks of [`CoarseParams`] give the pose up, and the fine stage
//! starts from the prediction, when the cost does not fall enough or the pose moves further
//! from the prediction than the motion model allows.

use dkslam_features::ImageF32;
use dkslam_geom::{PinholeCamera, Se3};
use dkslam_map::Map;
use nalgebra::{Matrix6, SMatrix, Vector2, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use crate::config::CoarseParams;
use crate::frame::Frame;
use crate::tracker::PoseDifference;

/// Pyramid levels of the alignment (halving), coarsest first.
const LEVELS: usize = 3;
/// Gauss-Newton iterations per level.
const ITERATIONS: usize = 10;
/// Patch offsets (a 4x4 patch centred on the point), pixels at the level.
const PATCH: [f32; 4] = [-1.5, -0.5, 0.5, 1.5];
/// Huber threshold on intensity residuals (images in [0, 1]).
const HUBER: f32 = 0.04;
/// Points needed for an alignment.
const MIN_POINTS: usize = 20;
/// Stop a level when the update is below this norm.
const STEP_TOLERANCE: f64 = 1e-6;
/// Reject the alignment when the mean absolute residual of the inliers exceeds this.
const MAX_MEAN_RESIDUAL: f32 = 0.08;

/// What became of the coarse stage's pose on one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum CoarseVerdict {
    /// The fine stage started from it.
    Used,
    /// Fewer than 20 of the last frame's landmarks (or their patches) to align.
    TooFewPoints,
    /// Too few patch samples inside the current image during an iteration.
    TooFewSamples,
    /// The normal equations were singular or the step not finite.
    Singular,
    /// The inliers' mean absolute residual stayed above 0.08 at the finest level.
    HighResidual,
    /// The photometric cost fell by less than [`CoarseParams::min_cost_reduction`].
    CostNotReduced,
    /// The pose moved further from the prediction than [`CoarseParams`] allows.
    BeyondMotionModel,
    /// The fine stage found more inliers from the constant-velocity prediction than from the
    /// stage's pose ([`CoarseParams::compare_inliers`]).
    FewerInliers,
}

impl CoarseVerdict {
    /// The name used in `coarse.csv`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Used => "used",
            Self::TooFewPoints => "too_few_points",
            Self::TooFewSamples => "too_few_samples",
            Self::Singular => "singular",
            Self::HighResidual => "high_residual",
            Self::CostNotReduced => "cost_not_reduced",
            Self::BeyondMotionModel => "beyond_motion_model",
            Self::FewerInliers => "fewer_inliers",
        }
    }
}

/// What the coarse stage did on one frame ([`crate::FrameReport::coarse`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CoarseReport {
    /// Whether its pose was used, and if not why.
    pub verdict: CoarseVerdict,
    /// The last frame's landmarks in front of its camera.
    pub points: usize,
    /// Patches aligned at the finest level reached.
    pub patches: usize,
    /// Gauss-Newton iterations over all levels.
    pub iterations: usize,
    /// Mean Huber cost per patch sample at full resolution, at the constant-velocity
    /// prediction (brightness fitted); `NaN` when it could not be evaluated.
    pub cost_before: f32,
    /// The same at the stage's pose.
    pub cost_after: f32,
    /// The brightness gain `a` of `I_cur = a I_last + b` at the end.
    pub gain: f32,
    /// The brightness offset `b` (intensities in [0, 1]).
    pub bias: f32,
    /// The stage's pose against the prediction (zero when it has none).
    pub from_prediction: PoseDifference,
    /// Once the frame is tracked: the stage's pose against the final (local-map) pose.
    pub error: Option<PoseDifference>,
    /// Once the frame is tracked: the prediction against the final pose.
    pub prediction_error: Option<PoseDifference>,
    /// Once the frame is tracked: the final pose against the last frame's (the motion).
    pub motion: Option<PoseDifference>,
}

/// The result of [`align`]: the pose when the checks pass, and the report.
pub struct Alignment {
    /// `cam_from_world` of the current frame, when the stage's pose is to be used.
    pub pose: Option<Se3>,
    /// The stage's pose whether used or not, when the alignment ran to the end.
    pub estimate: Option<Se3>,
    /// What it did.
    pub report: CoarseReport,
}

fn downsample(img: &ImageF32) -> ImageF32 {
    let (w, h) = (img.width / 2, img.height / 2);
    let mut data = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let i = 2 * y * img.width + 2 * x;
            data.push(
                0.25 * (img.data[i]
                    + img.data[i + 1]
                    + img.data[i + img.width]
                    + img.data[i + img.width + 1]),
            );
        }
    }
    ImageF32 {
        width: w,
        height: h,
        data,
    }
}

fn pyramid(img: &ImageF32) -> Vec<ImageF32> {
    let mut v = vec![img.clone()];
    for _ in 1..LEVELS {
        let next = downsample(v.last().unwrap_or(img));
        if next.width < 16 || next.height < 16 {
            break;
        }
        v.push(next);
    }
    v
}

/// Bilinear sample inside the image (with a one-pixel margin), `None` outside.
fn sample(img: &ImageF32, x: f32, y: f32) -> Option<f32> {
    if !(x >= 1.0 && y >= 1.0 && x < img.width as f32 - 2.0 && y < img.height as f32 - 2.0) {
        return None;
    }
    Some(img.bilinear(x, y))
}

struct PatchPoint {
    /// Index of the point in the aligned set.
    point: usize,
    /// Point in the last camera frame.
    p: Vector3<f64>,
    /// Reference intensities, then the Jacobians of the intensity w.r.t. the twist.
    reference: Vec<f32>,
    jacobians: Vec<Vector6<f64>>,
    /// Pixel offsets of the patch samples at the level (around the projection of `p`).
    offsets: Vec<(f32, f32)>,
    /// Sum of squared image gradients over the patch.
    gradient: f64,
}

/// The camera at one pyramid level.
#[derive(Clone, Copy)]
struct LevelCamera {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
}

impl LevelCamera {
    fn new(camera: &PinholeCamera, level: usize) -> Self {
        let s = 1.0 / f64::from(1u32 << level);
        // Pixel centres: level-0 pixel u maps to (u + 0.5) s - 0.5.
        Self {
            fx: camera.fx * s,
            fy: camera.fy * s,
            cx: (camera.cx + 0.5) * s - 0.5,
            cy: (camera.cy + 0.5) * s - 0.5,
        }
    }
    fn project(&self, p: &Vector3<f64>) -> Vector2<f64> {
        Vector2::new(self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy)
    }
}

/// The templates of one level and their Jacobians (fixed for the level: inverse
/// compositional); a point whose patch leaves the image has none.
fn patches_at(
    points: &[Vector3<f64>],
    active: &[bool],
    cam: LevelCamera,
    ref_img: &ImageF32,
) -> Vec<PatchPoint> {
    let mut patches = Vec::with_capacity(points.len());
    for (point, p) in points.iter().enumerate() {
        if !active[point] {
            continue;
        }
        let u = cam.project(p);
        let (ux, uy) = (u.x as f32, u.y as f32);
        let mut reference = Vec::with_capacity(16);
        let mut jacobians = Vec::with_capacity(16);
        let mut offsets = Vec::with_capacity(16);
        let mut gradient = 0.0;
        // d(pixel)/d(point) at the level.
        let dpi = dkslam_geom::camera::pinhole_jacobian(cam.fx, cam.fy, p);
        // d(point)/d(twist) for p' = exp(xi) p: [I | -[p]x].
        let dp = SMatrix::<f64, 3, 6>::new(
            1.0, 0.0, 0.0, 0.0, p.z, -p.y, //
            0.0, 1.0, 0.0, -p.z, 0.0, p.x, //
            0.0, 0.0, 1.0, p.y, -p.x, 0.0,
        );
        let jw = dpi * dp;
        let mut ok = true;
        'patch: for &oy in &PATCH {
            for &ox in &PATCH {
                let (x, y) = (ux + ox, uy + oy);
                let (Some(v), Some(xp), Some(xm), Some(yp), Some(ym)) = (
                    sample(ref_img, x, y),
                    sample(ref_img, x + 1.0, y),
                    sample(ref_img, x - 1.0, y),
                    sample(ref_img, x, y + 1.0),
                    sample(ref_img, x, y - 1.0),
                ) else {
                    ok = false;
                    break 'patch;
                };
                let g = nalgebra::RowVector2::new(
                    f64::from(0.5 * (xp - xm)),
                    f64::from(0.5 * (yp - ym)),
                );
                gradient += g.norm_squared();
                reference.push(v);
                jacobians.push((g * jw).transpose());
                offsets.push((ox, oy));
            }
        }
        if ok {
            patches.push(PatchPoint {
                point,
                p: *p,
                reference,
                jacobians,
                offsets,
                gradient,
            });
        }
    }
    patches
}

/// `(patch, sample, reference, current)` for every patch sample that lands in the current
/// image from `cur_from_last`.
fn warp(
    patches: &[PatchPoint],
    cam: LevelCamera,
    cur_img: &ImageF32,
    t: &Se3,
) -> Vec<(usize, usize, f32, f32)> {
    let mut samples = Vec::with_capacity(patches.len() * 16);
    for (pi, patch) in patches.iter().enumerate() {
        let pc = t.transform_point(&patch.p);
        if pc.z <= 0.0 {
            continue;
        }
        let u = cam.project(&pc);
        for (k, &(ox, oy)) in patch.offsets.iter().enumerate() {
            if let Some(v) = sample(cur_img, u.x as f32 + ox, u.y as f32 + oy) {
                samples.push((pi, k, patch.reference[k], v));
            }
        }
    }
    samples
}

fn huber_weight(r: f32) -> f32 {
    if r.abs() <= HUBER {
        1.0
    } else {
        HUBER / r.abs()
    }
}

fn huber_cost(r: f32) -> f32 {
    let a = r.abs();
    if a <= HUBER {
        0.5 * a * a
    } else {
        HUBER * (a - 0.5 * HUBER)
    }
}

/// Weighted least squares for `I_cur = a I_ref + b` with the Huber weights of the residuals
/// at `(gain, bias)`; the new `(gain, bias)`, or the old ones when the fit is degenerate or its
/// gain outside 0.3-3.
fn fit_brightness(samples: &[(usize, usize, f32, f32)], gain: f32, bias: f32) -> (f32, f32) {
    let (mut sw, mut sx, mut sy, mut sxx, mut sxy) = (0.0f64, 0.0, 0.0, 0.0, 0.0);
    for &(_, _, r0, c) in samples {
        let w = f64::from(huber_weight(c - (gain * r0 + bias)));
        let (x, y) = (f64::from(r0), f64::from(c));
        sw += w;
        sx += w * x;
        sy += w * y;
        sxx += w * x * x;
        sxy += w * x * y;
    }
    let den = sw * sxx - sx * sx;
    if den.abs() > 1e-12 {
        let a = (sw * sxy - sx * sy) / den;
        if a > 0.3 && a < 3.0 {
            return (a as f32, ((sy - a * sx) / sw) as f32);
        }
    }
    (gain, bias)
}

/// Mean Huber cost per sample at full resolution from `cur_from_last`, with the brightness
/// fitted (three reweighted rounds); `NaN` with too few samples.
fn cost(patches: &[PatchPoint], cam: LevelCamera, cur_img: &ImageF32, t: &Se3) -> f32 {
    let samples = warp(patches, cam, cur_img, t);
    if samples.len() < MIN_POINTS * 8 {
        return f32::NAN;
    }
    let (mut gain, mut bias) = (1.0, 0.0);
    for _ in 0..3 {
        (gain, bias) = fit_brightness(&samples, gain, bias);
    }
    let sum: f32 = samples
        .iter()
        .map(|&(_, _, r0, c)| huber_cost(c - (gain * r0 + bias)))
        .sum();
    sum / samples.len() as f32
}

/// Per-patch outlier rejection after a level: a patch whose mean absolute residual (from the
/// level's last warp) exceeds both the Huber threshold and `patch_outlier_factor` times the
/// median over the patches is left out of the finer levels (an occlusion, a moving object, a
/// specularity); at least [`MIN_POINTS`] stay.
fn reject_patches(
    patches: &[PatchPoint],
    samples: &[(usize, usize, f32, f32)],
    gain: f32,
    bias: f32,
    params: &CoarseParams,
    active: &mut [bool],
) {
    let mut sums = vec![(0.0f32, 0usize); patches.len()];
    for &(pi, _, r0, c) in samples {
        sums[pi].0 += (c - (gain * r0 + bias)).abs();
        sums[pi].1 += 1;
    }
    let means: Vec<(usize, f32)> = sums
        .iter()
        .enumerate()
        .filter(|(_, s)| s.1 > 0)
        .map(|(pi, s)| (pi, s.0 / s.1 as f32))
        .collect();
    if means.len() <= MIN_POINTS {
        return;
    }
    let mut sorted: Vec<f32> = means.iter().map(|m| m.1).collect();
    sorted.sort_by(f32::total_cmp);
    let limit = (params.patch_outlier_factor * sorted[sorted.len() / 2]).max(HUBER);
    let outliers = means.iter().filter(|m| m.1 > limit).count();
    if means.len() - outliers < MIN_POINTS {
        return;
    }
    for &(pi, m) in &means {
        if m > limit {
            active[patches[pi].point] = false;
        }
    }
}

/// Aligns `cur` to `last` from the prediction `cam_from_world` of `cur`, and says whether the
/// result is to be used ([`Alignment::pose`] is `None` when the caller keeps the prediction).
pub fn align(
    map: &Map,
    last: &Frame,
    cur: &Frame,
    camera: &PinholeCamera,
    cam_from_world: &Se3,
    params: &CoarseParams,
) -> Alignment {
    let last_cw = last.world_from_cam.inverse();
    let points: Vec<Vector3<f64>> = last
        .landmarks
        .iter()
        .zip(&last.outliers)
        .filter(|(_, o)| !**o)
        .filter_map(|(l, _)| l.and_then(|l| map.landmark(l)))
        .map(|lm| last_cw.transform_point(lm.point_in_world()))
        .filter(|p| p.z > 0.0)
        .collect();
    let mut report = CoarseReport {
        verdict: CoarseVerdict::TooFewPoints,
        points: points.len(),
        patches: 0,
        iterations: 0,
        cost_before: f32::NAN,
        cost_after: f32::NAN,
        gain: 1.0,
        bias: 0.0,
        from_prediction: PoseDifference::default(),
        error: None,
        prediction_error: None,
        motion: None,
    };
    let give_up = |report: CoarseReport, verdict| Alignment {
        pose: None,
        estimate: None,
        report: CoarseReport { verdict, ..report },
    };
    if points.len() < MIN_POINTS {
        return give_up(report, CoarseVerdict::TooFewPoints);
    }
    let ref_pyr = pyramid(&last.image);
    let cur_pyr = pyramid(&cur.image);
    let predicted = cam_from_world.compose(&last.world_from_cam); // cur_from_last
    let mut t = predicted;
    let full = LevelCamera::new(camera, 0);
    let mut points = points;
    let mut full_patches = patches_at(&points, &vec![true; points.len()], full, &ref_pyr[0]);
    if params.patches > 0 && full_patches.len() > params.patches {
        // The patches with the strongest gradients, in their original order.
        full_patches.sort_by(|a, b| b.gradient.total_cmp(&a.gradient));
        full_patches.truncate(params.patches);
        full_patches.sort_by_key(|p| p.point);
        points = full_patches.iter().map(|p| p.p).collect();
        for (i, p) in full_patches.iter_mut().enumerate() {
            p.point = i;
        }
    }
    let mut active = vec![true; points.len()];
    report.cost_before = cost(&full_patches, full, &cur_pyr[0], &predicted);
    let mut mean_residual = f32::INFINITY;
    for level in (0..ref_pyr.len().min(cur_pyr.len())).rev() {
        let cam = LevelCamera::new(camera, level);
        let cur_img = &cur_pyr[level];
        let level_patches;
        let patches = if level == 0 && active.iter().all(|a| *a) {
            &full_patches
        } else {
            level_patches = patches_at(&points, &active, cam, &ref_pyr[level]);
            &level_patches
        };
        if patches.len() < MIN_POINTS {
            continue;
        }
        report.patches = patches.len();
        let (mut gain, mut bias) = (1.0f32, 0.0f32);
        let mut samples = Vec::new();
        for _ in 0..ITERATIONS {
            report.iterations += 1;
            samples = warp(patches, cam, cur_img, &t);
            if samples.len() < MIN_POINTS * 8 {
                return give_up(report, CoarseVerdict::TooFewSamples);
            }
            (gain, bias) = fit_brightness(&samples, gain, bias);
            (report.gain, report.bias) = (gain, bias);
            let mut h = Matrix6::<f64>::zeros();
            let mut g = Vector6::<f64>::zeros();
            let mut abs_sum = 0.0f32;
            let mut inliers = 0usize;
            for &(pi, k, r0, c) in &samples {
                let r = c - (gain * r0 + bias);
                let w = f64::from(huber_weight(r));
                if r.abs() <= HUBER {
                    abs_sum += r.abs();
                    inliers += 1;
                }
                let j = patches[pi].jacobians[k] * f64::from(gain);
                h += w * j * j.transpose();
                g += w * j * f64::from(r);
            }
            mean_residual = if inliers > 0 {
                abs_sum / inliers as f32
            } else {
                f32::INFINITY
            };
            let Some(delta) = h.cholesky().map(|c| c.solve(&g)) else {
                return give_up(report, CoarseVerdict::Singular);
            };
            if !delta.iter().all(|v| v.is_finite()) {
                return give_up(report, CoarseVerdict::Singular);
            }
            t = t.compose(&Se3::exp(&delta).inverse());
            if delta.norm() < STEP_TOLERANCE {
                break;
            }
        }
        if params.patch_outlier_factor > 0.0 && level > 0 {
            reject_patches(patches, &samples, gain, bias, params, &mut active);
        }
    }
    let pose = t.compose(&last_cw);
    report.cost_after = cost(&full_patches, full, &cur_pyr[0], &t);
    report.from_prediction = PoseDifference::between(&pose, cam_from_world);
    if report.iterations == 0 {
        return give_up(report, CoarseVerdict::TooFewPoints);
    }
    // A NaN cost counts as not reduced.
    let reduced = report.cost_after <= (1.0 - params.min_cost_reduction) * report.cost_before;
    let verdict = if mean_residual.is_nan() || mean_residual > MAX_MEAN_RESIDUAL {
        CoarseVerdict::HighResidual
    } else if params.min_cost_reduction > 0.0 && !reduced {
        CoarseVerdict::CostNotReduced
    } else if params.beyond_motion_model(&report.from_prediction, &predicted) {
        CoarseVerdict::BeyondMotionModel
    } else {
        CoarseVerdict::Used
    };
    Alignment {
        pose: (verdict == CoarseVerdict::Used).then_some(pose),
        estimate: Some(pose),
        report: CoarseReport { verdict, ..report },
    }
}
