//! Trajectory metrics that reproduce `evo` (ATE/APE, RPE) and the KITTI odometry devkit /
//! `kitti-odom-eval` (t_rel, r_rel).
//!
//! All computations work on the 4x4 matrices as read from the files (no re-orthonormalisation),
//! with general matrix inverses, as the reference tools do.

use std::collections::BTreeMap;

use dkslam_geom::{umeyama, Alignment, AlignmentKind, Vector3};
use nalgebra::Matrix4;
use serde::Serialize;

use crate::{DataError, Result, Trajectory};

#[cfg(test)]
mod tests;

/// evo's default maximum timestamp difference for association: 0.01 s.
pub const DEFAULT_MAX_DIFF_NS: i64 = 10_000_000;

/// KITTI devkit segment lengths in metres.
pub const KITTI_SEGMENT_LENGTHS_M: [f64; 8] =
    [100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0];
/// KITTI devkit: a segment starts at every 10th ground-truth frame.
pub const KITTI_STEP_FRAMES: usize = 10;
/// KITTI devkit frame period (10 Hz), used only for the reported speed of a segment.
pub const KITTI_FRAME_PERIOD_S: f64 = 0.1;

/// How two trajectories are paired.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Association {
    /// By timestamp (evo): every pose of the shorter trajectory is paired with the nearest pose of
    /// the longer one if they differ by at most `max_diff_ns`; `offset_ns` is added to the
    /// estimate's timestamps first.
    Timestamp {
        /// Maximum allowed difference, ns (evo default 0.01 s).
        max_diff_ns: i64,
        /// Offset added to the estimate's timestamps, ns.
        offset_ns: i64,
    },
    /// By frame index: poses with the same frame number are paired (KITTI files).
    Frame,
}

impl Default for Association {
    fn default() -> Self {
        Self::Timestamp {
            max_diff_ns: DEFAULT_MAX_DIFF_NS,
            offset_ns: 0,
        }
    }
}

impl Association {
    /// By timestamp, pairing poses at most `max_diff_ns` apart, without an offset.
    pub fn by_timestamp(max_diff_ns: i64) -> Self {
        Self::Timestamp {
            max_diff_ns,
            offset_ns: 0,
        }
    }
}

/// Paired poses of a ground truth and an estimate, in the order of the pairing.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PosePairs {
    /// Ground-truth poses.
    pub gt: Vec<Matrix4<f64>>,
    /// Estimated poses.
    pub est: Vec<Matrix4<f64>>,
    /// Index of each pair's pose in the ground-truth trajectory.
    pub gt_index: Vec<usize>,
    /// Index of each pair's pose in the estimated trajectory.
    pub est_index: Vec<usize>,
}

impl PosePairs {
    /// Number of pairs.
    pub fn len(&self) -> usize {
        self.gt.len()
    }

    /// Whether there are no pairs.
    pub fn is_empty(&self) -> bool {
        self.gt.is_empty()
    }
}

fn position(m: &Matrix4<f64>) -> Vector3<f64> {
    m.fixed_view::<3, 1>(0, 3).into_owned()
}

/// Pairs a ground truth with an estimate.
///
/// # Errors
/// [`DataError::Invalid`] when a trajectory lacks timestamps for [`Association::Timestamp`], or
/// when no pair is found; [`DataError::Mismatch`] for [`Association::Frame`] when the estimate has
/// a frame the ground truth lacks, or when neither file has explicit frame indices and the
/// lengths differ (a KITTI result must have one line per ground-truth frame).
pub fn associate(gt: &Trajectory, est: &Trajectory, how: Association) -> Result<PosePairs> {
    let mut pairs = PosePairs::default();
    match how {
        Association::Timestamp {
            max_diff_ns,
            offset_ns,
        } => {
            for (name, t) in [("ground truth", gt), ("estimate", est)] {
                if !t.has_timestamps() {
                    return Err(DataError::Invalid(format!(
                        "the {name} has no timestamps; association by timestamp needs them"
                    )));
                }
            }
            let stamps = |t: &Trajectory, off: i64| -> Vec<i64> {
                t.poses
                    .iter()
                    .map(|p| p.timestamp_ns.unwrap_or_default() + off)
                    .collect()
            };
            let gt_s = stamps(gt, 0);
            let est_s = stamps(est, offset_ns);
            // As evo: the shorter trajectory queries the longer one.
            let est_longer = est_s.len() > gt_s.len();
            let (short, long) = if est_longer {
                (&gt_s, &est_s)
            } else {
                (&est_s, &gt_s)
            };
            for (i_short, &t) in short.iter().enumerate() {
                let Some(i_long) = nearest(long, t) else {
                    continue;
                };
                if (long[i_long] - t).abs() <= max_diff_ns {
                    let (ig, ie) = if est_longer {
                        (i_short, i_long)
                    } else {
                        (i_long, i_short)
                    };
                    pairs.gt_index.push(ig);
                    pairs.est_index.push(ie);
                }
            }
            if pairs.gt_index.is_empty() {
                return Err(DataError::Invalid(format!(
                    "no timestamps could be associated within {:.6} s (ground truth {} .. {}, estimate {} .. {}); check the time base or the offset",
                    max_diff_ns as f64 * 1e-9,
                    crate::trajectory::format_ns_as_seconds(gt_s[0]),
                    crate::trajectory::format_ns_as_seconds(gt_s[gt_s.len() - 1]),
                    crate::trajectory::format_ns_as_seconds(est_s[0]),
                    crate::trajectory::format_ns_as_seconds(est_s[est_s.len() - 1]),
                )));
            }
        }
        Association::Frame => {
            if !gt.explicit_frames && !est.explicit_frames && gt.len() != est.len() {
                return Err(DataError::Mismatch(format!(
                    "the ground truth has {} poses and the estimate {}; without frame indices a KITTI estimate needs one line per ground-truth frame",
                    gt.len(),
                    est.len()
                )));
            }
            let by_frame: BTreeMap<u64, usize> = gt
                .poses
                .iter()
                .enumerate()
                .map(|(i, p)| (p.frame, i))
                .collect();
            for (ie, p) in est.poses.iter().enumerate() {
                let Some(&ig) = by_frame.get(&p.frame) else {
                    return Err(DataError::Mismatch(format!(
                        "the estimate has frame {} but the ground truth has only frames {}..{}",
                        p.frame,
                        gt.poses.first().map_or(0, |p| p.frame),
                        gt.poses.last().map_or(0, |p| p.frame)
                    )));
                };
                pairs.gt_index.push(ig);
                pairs.est_index.push(ie);
            }
            if pairs.gt_index.is_empty() {
                return Err(DataError::Invalid("the estimate has no poses".into()));
            }
        }
    }
    pairs.gt = pairs
        .gt_index
        .iter()
        .map(|&i| gt.poses[i].world_from_cam)
        .collect();
    pairs.est = pairs
        .est_index
        .iter()
        .map(|&i| est.poses[i].world_from_cam)
        .collect();
    Ok(pairs)
}

/// Index of the value of sorted-or-not `v` nearest to `t` (first on ties, as numpy's argmin).
fn nearest(v: &[i64], t: i64) -> Option<usize> {
    let mut best: Option<(usize, i64)> = None;
    if v.windows(2).all(|w| w[0] <= w[1]) {
        let k = v.partition_point(|&x| x < t);
        for i in [k.wrapping_sub(1), k] {
            if let Some(&x) = v.get(i) {
                let d = (x - t).abs();
                if best.is_none_or(|(_, bd)| d < bd) {
                    best = Some((i, d));
                }
            }
        }
        // Leftmost among equal distances, like argmin.
        if let Some((i, d)) = best {
            let mut j = i;
            while j > 0 && (v[j - 1] - t).abs() == d {
                j -= 1;
            }
            return Some(j);
        }
        return None;
    }
    for (i, &x) in v.iter().enumerate() {
        let d = (x - t).abs();
        if best.is_none_or(|(_, bd)| d < bd) {
            best = Some((i, d));
        }
    }
    best.map(|(i, _)| i)
}

/// Summary statistics of an error series, as evo reports them.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ErrorStats {
    /// Root mean square.
    pub rmse: f64,
    /// Mean.
    pub mean: f64,
    /// Median (mean of the two middle values for an even count).
    pub median: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Minimum.
    pub min: f64,
    /// Maximum.
    pub max: f64,
    /// Sum of squares.
    pub sse: f64,
    /// Number of values.
    pub count: usize,
}

impl ErrorStats {
    /// Statistics of `errors` (all zero for an empty slice).
    pub fn of(errors: &[f64]) -> Self {
        if errors.is_empty() {
            return Self::default();
        }
        let n = errors.len() as f64;
        let sse: f64 = errors.iter().map(|e| e * e).sum();
        let mean = errors.iter().sum::<f64>() / n;
        let var = errors.iter().map(|e| (e - mean) * (e - mean)).sum::<f64>() / n;
        let mut sorted = errors.to_vec();
        sorted.sort_by(f64::total_cmp);
        let m = sorted.len() / 2;
        let median = if sorted.len().is_multiple_of(2) {
            0.5 * (sorted[m - 1] + sorted[m])
        } else {
            sorted[m]
        };
        Self {
            rmse: (sse / n).sqrt(),
            mean,
            median,
            std: var.sqrt(),
            min: sorted[0],
            max: sorted[sorted.len() - 1],
            sse,
            count: errors.len(),
        }
    }
}

/// Aligns the estimate onto the ground truth as evo does (`traj_est.align(traj_ref)`): Umeyama on
/// the positions, then positions scaled by `s` and every pose left-multiplied by `[R | t]`.
///
/// # Errors
/// The alignment's errors (too few or degenerate points).
pub fn align_estimate(
    pairs: &PosePairs,
    kind: Option<AlignmentKind>,
) -> Result<(Alignment, Vec<Matrix4<f64>>)> {
    let Some(kind) = kind else {
        return Ok((Alignment::identity(), pairs.est.clone()));
    };
    let src: Vec<_> = pairs.est.iter().map(position).collect();
    let dst: Vec<_> = pairs.gt.iter().map(position).collect();
    let a = umeyama(&src, &dst, kind)?;
    Ok((a, apply_alignment(&a, &pairs.est)))
}

fn apply_alignment(a: &Alignment, poses: &[Matrix4<f64>]) -> Vec<Matrix4<f64>> {
    let mut t = Matrix4::identity();
    t.fixed_view_mut::<3, 3>(0, 0).copy_from(&a.rotation);
    t.fixed_view_mut::<3, 1>(0, 3).copy_from(&a.translation);
    poses
        .iter()
        .map(|p| {
            let mut q = *p;
            for r in 0..3 {
                q[(r, 3)] *= a.scale;
            }
            t * q
        })
        .collect()
}

/// Absolute trajectory error (evo's APE on the translation part).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AteResult {
    /// The alignment applied to the estimate.
    #[serde(skip)]
    pub alignment: Alignment,
    /// Scale of the alignment (1 unless Sim(3)).
    pub scale: f64,
    /// Per-pair position errors, metres.
    pub errors: Vec<f64>,
    /// Their statistics.
    pub stats: ErrorStats,
    /// The aligned estimate (one pose per pair).
    #[serde(skip)]
    pub aligned_est: Vec<Matrix4<f64>>,
}

/// ATE: position error after the chosen alignment (`None` compares the raw poses).
///
/// # Errors
/// Alignment errors; [`DataError::Invalid`] for no pairs.
pub fn ate(pairs: &PosePairs, alignment: Option<AlignmentKind>) -> Result<AteResult> {
    if pairs.is_empty() {
        return Err(DataError::Invalid(
            "ATE needs at least one pose pair".into(),
        ));
    }
    let (a, aligned) = align_estimate(pairs, alignment)?;
    let errors: Vec<f64> = aligned
        .iter()
        .zip(&pairs.gt)
        .map(|(e, g)| (position(e) - position(g)).norm())
        .collect();
    Ok(AteResult {
        alignment: a,
        scale: a.scale,
        stats: ErrorStats::of(&errors),
        errors,
        aligned_est: aligned,
    })
}

/// The step between the two poses of an RPE pair.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum Delta {
    /// A number of (paired) frames.
    Frames(usize),
    /// A travelled path length of the estimate, metres (evo's `--delta_unit m`).
    Meters(f64),
}

/// Relative pose error, evo semantics (`evo_rpe`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RpeResult {
    /// The delta used.
    pub delta: Delta,
    /// The index pairs `(i, j)` into the pose pairs.
    pub id_pairs: Vec<(usize, usize)>,
    /// Translation error of each pair, metres.
    pub trans_errors: Vec<f64>,
    /// Rotation angle error of each pair, radians.
    pub rot_errors_rad: Vec<f64>,
    /// Statistics of the translation errors, metres.
    pub trans: ErrorStats,
    /// Statistics of the rotation errors, degrees.
    pub rot_deg: ErrorStats,
}

/// Relative tolerance evo uses for `--all_pairs` path deltas.
pub const RPE_REL_DELTA_TOL: f64 = 0.1;

/// RPE between the paired poses: `E = inv(inv(Q_i) Q_j) inv(P_i) P_j` (rigid inverses, as evo) over the index pairs chosen
/// on the (aligned) estimate, consecutive (`all_pairs = false`) or all pairs.
///
/// # Errors
/// [`DataError::Invalid`] when the delta selects no pair; alignment errors.
pub fn rpe(
    pairs: &PosePairs,
    delta: Delta,
    alignment: Option<AlignmentKind>,
    all_pairs: bool,
) -> Result<RpeResult> {
    let (_, est) = align_estimate(pairs, alignment)?;
    let n = est.len();
    let id_pairs: Vec<(usize, usize)> = match delta {
        Delta::Frames(0) => {
            return Err(DataError::Invalid(
                "RPE delta must be at least 1 frame".into(),
            ));
        }
        Delta::Frames(d) => {
            if all_pairs {
                (0..n.saturating_sub(d)).map(|i| (i, i + d)).collect()
            } else {
                let ids: Vec<usize> = (0..n).step_by(d).collect();
                ids.windows(2).map(|w| (w[0], w[1])).collect()
            }
        }
        Delta::Meters(d) => {
            if !(d > 0.0 && d.is_finite()) {
                return Err(DataError::Invalid(format!(
                    "RPE delta must be a positive length, got {d} m"
                )));
            }
            let pos: Vec<_> = est.iter().map(position).collect();
            if all_pairs {
                let tol = d * RPE_REL_DELTA_TOL;
                let mut acc = vec![0.0; n];
                for i in 1..n {
                    acc[i] = acc[i - 1] + (pos[i] - pos[i - 1]).norm();
                }
                let mut out = Vec::new();
                for i in 0..n.saturating_sub(1) {
                    let (mut best_j, mut best) = (i + 1, f64::INFINITY);
                    for (j, a) in acc.iter().enumerate().skip(i + 1) {
                        let e = (a - acc[i] - d).abs();
                        if e < best {
                            best = e;
                            best_j = j;
                        }
                    }
                    if best <= tol {
                        out.push((i, best_j));
                    }
                }
                out
            } else {
                // evo >= 1.38: the first pose always starts the first pair.
                let mut ids = vec![0];
                let mut path = 0.0;
                for i in 1..n {
                    path += (pos[i] - pos[i - 1]).norm();
                    if path >= d {
                        ids.push(i);
                        path = 0.0;
                    }
                }
                ids.windows(2).map(|w| (w[0], w[1])).collect()
            }
        }
    };
    if id_pairs.is_empty() {
        return Err(DataError::Invalid(format!(
            "RPE delta {delta:?} selects no pose pair among {n} poses; use a smaller delta"
        )));
    }
    let mut trans_errors = Vec::with_capacity(id_pairs.len());
    let mut rot_errors_rad = Vec::with_capacity(id_pairs.len());
    for &(i, j) in &id_pairs {
        let q_rel = relative_rigid(&pairs.gt[i], &pairs.gt[j]);
        let p_rel = relative_rigid(&est[i], &est[j]);
        let e = relative_rigid(&q_rel, &p_rel);
        trans_errors.push(position(&e).norm());
        rot_errors_rad.push(rotation_angle(&e));
    }
    let rot_deg: Vec<f64> = rot_errors_rad.iter().map(|r| r.to_degrees()).collect();
    Ok(RpeResult {
        delta,
        trans: ErrorStats::of(&trans_errors),
        rot_deg: ErrorStats::of(&rot_deg),
        id_pairs,
        trans_errors,
        rot_errors_rad,
    })
}

/// `inv(a) * b` with a general inverse (as numpy's `inv(a) @ b`); a singular `a` gives NaNs.
fn relative(a: &Matrix4<f64>, b: &Matrix4<f64>) -> Matrix4<f64> {
    inv(a) * b
}

/// `inv(a) * b` with the rigid inverse `[R^T | -R^T t]`, as evo's `relative_se3` computes it
/// (the rotation block is assumed orthonormal and not re-orthonormalised).
fn relative_rigid(a: &Matrix4<f64>, b: &Matrix4<f64>) -> Matrix4<f64> {
    let rt = a.fixed_view::<3, 3>(0, 0).transpose();
    let mut ainv = Matrix4::identity();
    ainv.fixed_view_mut::<3, 3>(0, 0).copy_from(&rt);
    ainv.fixed_view_mut::<3, 1>(0, 3)
        .copy_from(&(-(rt * position(a))));
    ainv * b
}

fn inv(a: &Matrix4<f64>) -> Matrix4<f64> {
    a.try_inverse()
        .unwrap_or_else(|| Matrix4::from_element(f64::NAN))
}

/// Rotation angle of the rotation block, `acos(clamp((trace - 1) / 2))`, radians.
fn rotation_angle(e: &Matrix4<f64>) -> f64 {
    let d = 0.5 * (e[(0, 0)] + e[(1, 1)] + e[(2, 2)] - 1.0);
    d.clamp(-1.0, 1.0).acos()
}

/// One KITTI devkit segment.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct KittiSegment {
    /// First ground-truth frame of the segment.
    pub first_frame: usize,
    /// Last frame: the first whose path distance exceeds `first + length`.
    pub last_frame: usize,
    /// Segment length, metres.
    pub length_m: f64,
    /// Translation error divided by the length (a ratio; x100 for %).
    pub t_err: f64,
    /// Rotation error divided by the length, rad/m.
    pub r_err: f64,
    /// Speed assuming 10 Hz, m/s (as the devkit reports it).
    pub speed_mps: f64,
}

/// Average errors for one segment length.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct KittiLengthError {
    /// Segment length, metres.
    pub length_m: f64,
    /// Mean translation error, %.
    pub t_rel_percent: f64,
    /// Mean rotation error, deg/100 m.
    pub r_rel_deg_per_100m: f64,
    /// Number of segments of this length.
    pub count: usize,
}

/// The result of the KITTI odometry evaluation of one sequence.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct KittiResult {
    /// Mean translation error over all segments, %.
    pub t_rel_percent: f64,
    /// Mean rotation error over all segments, deg/100 m.
    pub r_rel_deg_per_100m: f64,
    /// Per-length breakdown (lengths with no segment are left out).
    pub per_length: Vec<KittiLengthError>,
    /// All segments.
    pub segments: Vec<KittiSegment>,
    /// ATE (RMSE of positions after alignment), metres, as kitti-odom-eval computes it.
    pub ate_m: f64,
    /// Mean translational RPE over consecutive estimated frames, metres.
    pub rpe_trans_m: f64,
    /// Mean rotational RPE over consecutive estimated frames, degrees.
    pub rpe_rot_deg: f64,
    /// Scale of the alignment.
    pub scale: f64,
    /// Number of estimated frames evaluated.
    pub frames: usize,
    /// Ground-truth path length, metres.
    pub path_length_m: f64,
    /// The aligned, re-anchored estimate (by ground-truth frame), for plots.
    #[serde(skip)]
    pub aligned_est: Vec<(usize, Matrix4<f64>)>,
    /// The re-anchored ground truth (all frames), for plots.
    #[serde(skip)]
    pub anchored_gt: Vec<Matrix4<f64>>,
}

/// KITTI odometry evaluation with the devkit conventions, reproducing kitti-odom-eval.
///
/// Both trajectories are re-anchored at the first estimated frame (`inv(P_0) P_i`), the estimate
/// is aligned (`None`, SE(3) = kitti-odom-eval `6dof`, Sim(3) = `7dof`), then every segment of
/// 100..800 m starting at ground-truth frames 0, 10, 20, ... whose first and last frames are both
/// estimated contributes `inv(est_rel) * gt_rel`. The ground truth must hold every frame `0..n`.
///
/// # Errors
/// [`DataError::Mismatch`] when the estimate has frames the ground truth lacks (see
/// [`associate`]); alignment errors.
pub fn kitti_odometry(
    gt: &Trajectory,
    est: &Trajectory,
    alignment: Option<AlignmentKind>,
) -> Result<KittiResult> {
    kitti_odometry_lengths(gt, est, alignment, &KITTI_SEGMENT_LENGTHS_M)
}

/// Segment lengths for drives shorter than the devkit's 100 m: 10, 20, ..., 50 m.
pub const SHORT_SEGMENT_LENGTHS_M: [f64; 5] = [10.0, 20.0, 30.0, 40.0, 50.0];

/// [`kitti_odometry`] with segments of the given `lengths` (metres) instead of the devkit's
/// 100..800 m: the same drift measure (translation error per metre of segment, rotation error
/// per metre) for drives too short for the devkit, for example the 60 m KITTI 06 snippet with
/// [`SHORT_SEGMENT_LENGTHS_M`]. Not comparable with published KITTI t_rel figures, which use
/// the devkit lengths.
///
/// # Errors
/// As [`kitti_odometry`]; [`DataError::Invalid`] when `lengths` is empty or holds a length
/// that is not a positive finite number.
pub fn kitti_odometry_lengths(
    gt: &Trajectory,
    est: &Trajectory,
    alignment: Option<AlignmentKind>,
    lengths: &[f64],
) -> Result<KittiResult> {
    if lengths.is_empty() {
        return Err(DataError::Invalid("segment lengths: none given".into()));
    }
    if let Some(l) = lengths.iter().find(|l| !(l.is_finite() && **l > 0.0)) {
        return Err(DataError::Invalid(format!(
            "segment length {l}: must be a positive number of metres"
        )));
    }
    if let Some((i, p)) = gt
        .poses
        .iter()
        .enumerate()
        .find(|(i, p)| p.frame != *i as u64)
    {
        return Err(DataError::Mismatch(format!(
            "the ground truth must list frames 0, 1, 2, ... in order; line {} holds frame {}",
            i + 1,
            p.frame
        )));
    }
    let pairs = associate(gt, est, Association::Frame)?;
    let n_gt = gt.len();
    let gt_all = gt.matrices();
    // Re-anchor both at the first estimated frame (the first in frame order).
    let first = (0..pairs.len())
        .min_by_key(|&k| pairs.gt_index[k])
        .unwrap_or(0);
    let gt0_inv = inv(&pairs.gt[first]);
    let est0_inv = inv(&pairs.est[first]);
    let anchored_gt: Vec<Matrix4<f64>> = gt_all.iter().map(|m| gt0_inv * m).collect();
    let anchored_est: Vec<Matrix4<f64>> = pairs.est.iter().map(|m| est0_inv * m).collect();
    let anchored_pairs = PosePairs {
        gt: pairs.gt_index.iter().map(|&i| anchored_gt[i]).collect(),
        est: anchored_est,
        gt_index: pairs.gt_index.clone(),
        est_index: pairs.est_index.clone(),
    };
    let (a, aligned) = align_estimate(&anchored_pairs, alignment)?;
    let mut est_by_frame: Vec<Option<Matrix4<f64>>> = vec![None; n_gt];
    for (k, &ig) in anchored_pairs.gt_index.iter().enumerate() {
        est_by_frame[ig] = Some(aligned[k]);
    }

    // Path distances over all ground-truth frames.
    let mut dist = vec![0.0; n_gt];
    for i in 1..n_gt {
        dist[i] = dist[i - 1] + (position(&gt_all[i]) - position(&gt_all[i - 1])).norm();
    }
    let mut segments = Vec::new();
    for first_frame in (0..n_gt).step_by(KITTI_STEP_FRAMES) {
        for &len in lengths {
            let Some(last_frame) = (first_frame..n_gt).find(|&i| dist[i] > dist[first_frame] + len)
            else {
                continue;
            };
            let (Some(e1), Some(e2)) = (est_by_frame[first_frame], est_by_frame[last_frame]) else {
                continue;
            };
            let gt_rel = relative(&anchored_gt[first_frame], &anchored_gt[last_frame]);
            let est_rel = relative(&e1, &e2);
            let err = inv(&est_rel) * gt_rel;
            let num_frames = (last_frame - first_frame + 1) as f64;
            segments.push(KittiSegment {
                first_frame,
                last_frame,
                length_m: len,
                t_err: position(&err).norm() / len,
                r_err: rotation_angle(&err) / len,
                speed_mps: len / (KITTI_FRAME_PERIOD_S * num_frames),
            });
        }
    }
    let mean = |f: &dyn Fn(&KittiSegment) -> f64, s: &[&KittiSegment]| -> f64 {
        if s.is_empty() {
            0.0
        } else {
            s.iter().map(|x| f(x)).sum::<f64>() / s.len() as f64
        }
    };
    let all: Vec<&KittiSegment> = segments.iter().collect();
    let to_deg100 = |r: f64| r.to_degrees() * 100.0;
    let per_length = lengths
        .iter()
        .filter_map(|&len| {
            let s: Vec<&KittiSegment> = segments.iter().filter(|x| x.length_m == len).collect();
            (!s.is_empty()).then(|| KittiLengthError {
                length_m: len,
                t_rel_percent: mean(&|x| x.t_err, &s) * 100.0,
                r_rel_deg_per_100m: to_deg100(mean(&|x| x.r_err, &s)),
                count: s.len(),
            })
        })
        .collect();

    // ATE and RPE as kitti-odom-eval computes them, in estimate order.
    let ate_errs: Vec<f64> = aligned
        .iter()
        .zip(&anchored_pairs.gt)
        .map(|(e, g)| (position(e) - position(g)).norm())
        .collect();
    let ate_m = ErrorStats::of(&ate_errs).rmse;
    let (mut rt, mut rr) = (Vec::new(), Vec::new());
    for f in 0..n_gt.saturating_sub(1) {
        if let (Some(p1), Some(p2)) = (est_by_frame[f], est_by_frame[f + 1]) {
            let gt_rel = relative(&anchored_gt[f], &anchored_gt[f + 1]);
            let est_rel = relative(&p1, &p2);
            let e = inv(&gt_rel) * est_rel;
            rt.push(position(&e).norm());
            rr.push(rotation_angle(&e));
        }
    }
    let avg = |v: &[f64]| {
        if v.is_empty() {
            0.0
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    Ok(KittiResult {
        t_rel_percent: mean(&|x| x.t_err, &all) * 100.0,
        r_rel_deg_per_100m: to_deg100(mean(&|x| x.r_err, &all)),
        per_length,
        segments,
        ate_m,
        rpe_trans_m: avg(&rt),
        rpe_rot_deg: avg(&rr).to_degrees(),
        scale: a.scale,
        frames: pairs.len(),
        path_length_m: dist.last().copied().unwrap_or(0.0),
        aligned_est: anchored_pairs
            .gt_index
            .iter()
            .copied()
            .zip(aligned)
            .collect(),
        anchored_gt,
    })
}
