//! The coarse stage (paper eqs. 1-2): semi-direct alignment of the current image to the last
//! one. The last frame's tracked landmarks, taken into its camera frame, carry 4x4 patches of
//! the last image; the relative pose `cur_from_last` that makes the current image match them is
//! found by inverse-compositional Gauss-Newton over SE(3) on an image pyramid (coarse to fine),
//! with Huber weights and an affine brightness model `I_cur = a I_last + b` re-fitted each
//! iteration, starting from the constant-velocity prediction.

use dkslam_features::ImageF32;
use dkslam_geom::{PinholeCamera, Se3};
use dkslam_map::Map;
use nalgebra::{Matrix6, SMatrix, Vector2, Vector3, Vector6};

use crate::frame::Frame;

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
    /// Point in the last camera frame.
    p: Vector3<f64>,
    /// Reference intensities, then the Jacobians of the intensity w.r.t. the twist.
    reference: Vec<f32>,
    jacobians: Vec<Vector6<f64>>,
    /// Pixel offsets of the patch samples at the level (around the projection of `p`).
    offsets: Vec<(f32, f32)>,
}

/// Refines `cam_from_world` of `cur` by photometric alignment against `last`; `None` when there
/// are too few points or the alignment does not converge to a consistent match (the caller
/// keeps the prediction).
pub fn align(
    map: &Map,
    last: &Frame,
    cur: &Frame,
    camera: &PinholeCamera,
    cam_from_world: &Se3,
) -> Option<Se3> {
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
    if points.len() < MIN_POINTS {
        return None;
    }
    let ref_pyr = pyramid(&last.image);
    let cur_pyr = pyramid(&cur.image);
    let mut t = cam_from_world.compose(&last.world_from_cam); // cur_from_last
    let mut mean_residual = f32::INFINITY;
    for level in (0..ref_pyr.len().min(cur_pyr.len())).rev() {
        let s = 1.0 / f64::from(1u32 << level);
        let (fx, fy) = (camera.fx * s, camera.fy * s);
        // Pixel centres: level-0 pixel u maps to (u + 0.5) s - 0.5.
        let (cx, cy) = ((camera.cx + 0.5) * s - 0.5, (camera.cy + 0.5) * s - 0.5);
        let project = |p: &Vector3<f64>| Vector2::new(fx * p.x / p.z + cx, fy * p.y / p.z + cy);
        let ref_img = &ref_pyr[level];
        let cur_img = &cur_pyr[level];
        // Templates and their Jacobians (fixed for the level: inverse compositional).
        let mut patches = Vec::with_capacity(points.len());
        for p in &points {
            let u = project(p);
            let (ux, uy) = (u.x as f32, u.y as f32);
            let mut reference = Vec::with_capacity(16);
            let mut jacobians = Vec::with_capacity(16);
            let mut offsets = Vec::with_capacity(16);
            // d(pixel)/d(point) at the level.
            let dpi = dkslam_geom::camera::pinhole_jacobian(fx, fy, p);
            // d(point)/d(twist) for p' = exp(xi) p: [I | -[p]x].
            let dp = SMatrix::<f64, 3, 6>::new(
                1.0, 0.0, 0.0, 0.0, p.z, -p.y, //
                0.0, 1.0, 0.0, -p.z, 0.0, p.x, //
                0.0, 0.0, 1.0, p.y, -p.x, 0.0,
            );
            let jw = dpi * dp;
            let mut ok = true;
            for &oy in &PATCH {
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
                        break;
                    };
                    let g = nalgebra::RowVector2::new(
                        f64::from(0.5 * (xp - xm)),
                        f64::from(0.5 * (yp - ym)),
                    );
                    reference.push(v);
                    jacobians.push((g * jw).transpose());
                    offsets.push((ox, oy));
                }
                if !ok {
                    break;
                }
            }
            if ok {
                patches.push(PatchPoint {
                    p: *p,
                    reference,
                    jacobians,
                    offsets,
                });
            }
        }
        if patches.len() < MIN_POINTS {
            continue;
        }
        let (mut gain, mut bias) = (1.0f32, 0.0f32);
        for _ in 0..ITERATIONS {
            // Warp, residuals, brightness fit.
            let mut samples: Vec<(usize, usize, f32, f32)> = Vec::new();
            for (pi, patch) in patches.iter().enumerate() {
                let pc = t.transform_point(&patch.p);
                if pc.z <= 0.0 {
                    continue;
                }
                let u = project(&pc);
                for (k, &(ox, oy)) in patch.offsets.iter().enumerate() {
                    if let Some(v) = sample(cur_img, u.x as f32 + ox, u.y as f32 + oy) {
                        samples.push((pi, k, patch.reference[k], v));
                    }
                }
            }
            if samples.len() < MIN_POINTS * 8 {
                return None;
            }
            // Weighted least squares for I_cur = a I_ref + b with the current Huber weights.
            let weight = |r: f32| {
                if r.abs() <= HUBER {
                    1.0
                } else {
                    HUBER / r.abs()
                }
            };
            let (mut sw, mut sx, mut sy, mut sxx, mut sxy) = (0.0f64, 0.0, 0.0, 0.0, 0.0);
            for &(_, _, r0, c) in &samples {
                let w = f64::from(weight(c - (gain * r0 + bias)));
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
                    gain = a as f32;
                    bias = ((sy - a * sx) / sw) as f32;
                }
            }
            let mut h = Matrix6::<f64>::zeros();
            let mut g = Vector6::<f64>::zeros();
            let mut abs_sum = 0.0f32;
            let mut inliers = 0usize;
            for &(pi, k, r0, c) in &samples {
                let r = c - (gain * r0 + bias);
                let w = f64::from(weight(r));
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
            let delta = h.cholesky().map(|c| c.solve(&g))?;
            if !delta.iter().all(|v| v.is_finite()) {
                return None;
            }
            t = t.compose(&Se3::exp(&delta).inverse());
            if delta.norm() < STEP_TOLERANCE {
                break;
            }
        }
    }
    if mean_residual.is_nan() || mean_residual > MAX_MEAN_RESIDUAL {
        return None;
    }
    Some(t.compose(&last_cw))
}
