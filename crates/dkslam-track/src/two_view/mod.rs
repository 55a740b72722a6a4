//! Two-view geometry for monocular initialisation (ORB-SLAM's `Initializer`): a homography and
//! a fundamental matrix estimated in parallel by seeded RANSAC on the same 8-point samples,
//! model selection by the score ratio `R_H = S_H / (S_H + S_F)`, motion recovery (Faugeras'
//! homography decomposition, or the essential matrix's four solutions), and triangulation with
//! cheirality, parallax and reprojection checks.
//!
//! Conventions: pixels are undistorted, `x2 ~ H21 x1`, `x2^T F21 x1 = 0`, and the motion is
//! `cam2_from_cam1` (`X2 = R X1 + t`, `|t| = 1`).

use dkslam_geom::rng::SplitMix64;
use nalgebra::{Matrix3, Matrix4, SMatrix, SymmetricEigen, Vector2, Vector3};

#[cfg(test)]
mod tests;

/// Chi-square 95 % with 1 degree of freedom (point-to-epipolar-line distance).
const CHI2_1DOF_95: f64 = 3.841;
/// Chi-square 95 % with 2 degrees of freedom (homography transfer error, reprojection).
const CHI2_2DOF_95: f64 = 5.991;
/// `cos` of the parallax under which a point counts as at infinity (ORB-SLAM: 0.99998).
const COS_PARALLAX_INFINITE: f64 = 0.99998;
/// A second motion explaining more than this fraction of the best one's points makes the
/// reconstruction ambiguous (ORB-SLAM: 0.75 for homographies, 0.7 for the essential matrix).
const SIMILAR_GOOD_RATIO: f64 = 0.75;
/// Points per RANSAC sample (both models, as ORB-SLAM).
const SAMPLE_SIZE: usize = 8;

/// Parameters of the two-view reconstruction.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TwoViewParams {
    /// RANSAC iterations for each model (default 200).
    pub ransac_iterations: usize,
    /// Keypoint position noise, pixels (default 1).
    pub sigma_px: f64,
    /// `R_H` above which the homography is chosen (ORB-SLAM3: 0.50; ORB-SLAM2: 0.40).
    pub homography_ratio: f64,
    /// Minimum parallax of the triangulated points, degrees (default 1).
    pub min_parallax_deg: f64,
    /// Minimum triangulated points (default 50).
    pub min_triangulated: usize,
    /// Fraction of the model's inliers that the chosen motion must triangulate (default 0.8;
    /// ORB-SLAM: 0.9, which refuses most adjacent KITTI frames with learned keypoints by a few
    /// points).
    pub min_good_fraction: f64,
    /// Refuse as pure rotation when a rotation alone explains this fraction of the homography's
    /// inliers (default 0.9).
    pub max_rotation_explained: f64,
    /// Fraction of the matches that the chosen model must explain (default 0.25). Below it
    /// the matches with the first frame have degraded (the baseline outgrew the descriptors'
    /// invariance and most matches are wrong): the reconstruction is refused with
    /// [`TwoViewFailure::FewInliers`] and the tracker starts again from the current frame.
    pub min_inlier_fraction: f64,
}

impl Default for TwoViewParams {
    fn default() -> Self {
        Self {
            ransac_iterations: 200,
            sigma_px: 1.0,
            homography_ratio: 0.50,
            min_parallax_deg: 1.0,
            min_triangulated: 50,
            min_good_fraction: 0.8,
            max_rotation_explained: 0.9,
            min_inlier_fraction: 0.25,
        }
    }
}

/// Which model explained the two views.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum TwoViewModel {
    /// A homography (planar scene or little parallax).
    Homography,
    /// A fundamental matrix (general scene).
    Fundamental,
}

/// Why two views gave no reconstruction.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum TwoViewFailure {
    /// Fewer matches than a RANSAC sample.
    TooFewMatches {
        /// Matches given.
        matches: usize,
    },
    /// Neither model found inliers.
    NoModel,
    /// The best motion's points have too little parallax (static camera, pure rotation).
    LowParallax {
        /// The model that was tried.
        model: TwoViewModel,
        /// Parallax of the best motion, degrees.
        parallax_deg: f64,
    },
    /// Several motions explain the views about as well.
    Ambiguous {
        /// The model that was tried.
        model: TwoViewModel,
    },
    /// A rotation alone explains the matches: the translation cannot be observed.
    PureRotation {
        /// Fraction of the homography's inliers that the best rotation explains.
        explained: f64,
    },
    /// The chosen model explains too small a fraction of the matches: most matches are wrong.
    FewInliers {
        /// The model that was chosen.
        model: TwoViewModel,
        /// Its inliers.
        inliers: usize,
        /// Matches given.
        matches: usize,
    },
    /// Too few points pass the checks.
    TooFewTriangulated {
        /// The model that was tried.
        model: TwoViewModel,
        /// Points that passed.
        triangulated: usize,
        /// What was needed.
        required: usize,
    },
}

/// A two-view reconstruction.
#[derive(Clone, Debug, PartialEq)]
pub struct TwoView {
    /// The model chosen.
    pub model: TwoViewModel,
    /// `R_H`.
    pub score_ratio: f64,
    /// Rotation of `cam2_from_cam1`.
    pub rotation: Matrix3<f64>,
    /// Translation of `cam2_from_cam1`, unit length.
    pub translation: Vector3<f64>,
    /// Triangulated points in camera 1, per match (`None`: not triangulated).
    pub points: Vec<Option<Vector3<f64>>>,
    /// Parallax of the reconstruction, degrees (ORB-SLAM's 50th-largest).
    pub parallax_deg: f64,
}

/// Intrinsic matrix as a plain 3x3.
pub type K = Matrix3<f64>;

fn homogeneous(p: &Vector2<f64>) -> Vector3<f64> {
    Vector3::new(p.x, p.y, 1.0)
}

/// Hartley normalisation: centroid to the origin, mean distance sqrt(2).
fn normalise(points: &[Vector2<f64>]) -> (Vec<Vector2<f64>>, Matrix3<f64>) {
    let n = points.len().max(1) as f64;
    let mean = points.iter().fold(Vector2::zeros(), |a, p| a + p) / n;
    let dist = points.iter().map(|p| (p - mean).norm()).sum::<f64>() / n;
    let s = if dist > 0.0 {
        std::f64::consts::SQRT_2 / dist
    } else {
        1.0
    };
    let t = Matrix3::new(s, 0.0, -s * mean.x, 0.0, s, -s * mean.y, 0.0, 0.0, 1.0);
    (points.iter().map(|p| (p - mean) * s).collect(), t)
}

/// Index of the smallest value (the first on ties): picks the eigenvector of the smallest
/// eigenvalue, the least-squares null vector of `A` when decomposing `A^T A`.
pub(crate) fn index_of_smallest(values: &[f64]) -> usize {
    values
        .iter()
        .enumerate()
        .fold(
            (0, f64::INFINITY),
            |b, (i, &v)| if v < b.1 { (i, v) } else { b },
        )
        .0
}

/// The unit vector minimising `|A x|` for the rows given (smallest eigenvector of `A^T A`).
fn null_vector_9(rows: &[[f64; 9]]) -> SMatrix<f64, 9, 1> {
    let mut ata = SMatrix::<f64, 9, 9>::zeros();
    for r in rows {
        let v = SMatrix::<f64, 9, 1>::from_row_slice(r);
        ata += v * v.transpose();
    }
    let eig = SymmetricEigen::new(ata);
    let i = index_of_smallest(eig.eigenvalues.as_slice());
    eig.eigenvectors.column(i).into_owned()
}

/// DLT homography `x2 ~ H x1` from normalised points.
fn homography_dlt(p1: &[Vector2<f64>], p2: &[Vector2<f64>]) -> Matrix3<f64> {
    let mut rows = Vec::with_capacity(2 * p1.len());
    for (a, b) in p1.iter().zip(p2) {
        let (u1, v1, u2, v2) = (a.x, a.y, b.x, b.y);
        rows.push([0.0, 0.0, 0.0, -u1, -v1, -1.0, v2 * u1, v2 * v1, v2]);
        rows.push([u1, v1, 1.0, 0.0, 0.0, 0.0, -u2 * u1, -u2 * v1, -u2]);
    }
    let h = null_vector_9(&rows);
    Matrix3::from_row_slice(h.as_slice())
}

/// Eight-point fundamental matrix `x2^T F x1 = 0` from normalised points, rank 2 enforced.
fn fundamental_8pt(p1: &[Vector2<f64>], p2: &[Vector2<f64>]) -> Matrix3<f64> {
    let rows: Vec<[f64; 9]> = p1
        .iter()
        .zip(p2)
        .map(|(a, b)| {
            let (u1, v1, u2, v2) = (a.x, a.y, b.x, b.y);
            [u2 * u1, u2 * v1, u2, v2 * u1, v2 * v1, v2, u1, v1, 1.0]
        })
        .collect();
    let f = Matrix3::from_row_slice(null_vector_9(&rows).as_slice());
    let svd = f.svd(true, true);
    match (svd.u, svd.v_t) {
        (Some(u), Some(vt)) => {
            let mut s = svd.singular_values;
            s[2] = 0.0;
            u * Matrix3::from_diagonal(&s) * vt
        }
        _ => f,
    }
}

/// The homography `x2 ~ H x1` of at least four point pairs (pixels or any other coordinates)
/// by the DLT between Hartley normalisations: the solver the initialiser's RANSAC runs on each
/// sample, for callers outside it (and the kornia-3d comparison in docs/benchmarks.md). Scaled
/// to unit Frobenius norm; `None` for fewer than four pairs or unequal lengths.
pub fn homography_normalised_dlt(p1: &[Vector2<f64>], p2: &[Vector2<f64>]) -> Option<Matrix3<f64>> {
    if p1.len() < 4 || p1.len() != p2.len() {
        return None;
    }
    let (n1, t1) = normalise(p1);
    let (n2, t2) = normalise(p2);
    let h = t2.try_inverse()? * homography_dlt(&n1, &n2) * t1;
    let norm = h.norm();
    (norm > 0.0 && norm.is_finite()).then(|| h / norm)
}

/// The fundamental matrix `x2^T F x1 = 0` of at least eight point pairs by the normalised
/// eight-point algorithm with rank 2 enforced: the initialiser's per-sample solver, for callers
/// outside it. Scaled to unit Frobenius norm; `None` for fewer than eight pairs or unequal
/// lengths.
pub fn fundamental_normalised_8pt(
    p1: &[Vector2<f64>],
    p2: &[Vector2<f64>],
) -> Option<Matrix3<f64>> {
    if p1.len() < 8 || p1.len() != p2.len() {
        return None;
    }
    let (n1, t1) = normalise(p1);
    let (n2, t2) = normalise(p2);
    let f = t2.transpose() * fundamental_8pt(&n1, &n2) * t1;
    let norm = f.norm();
    (norm > 0.0 && norm.is_finite()).then(|| f / norm)
}

/// ORB-SLAM's homography score and inliers (symmetric transfer error).
fn score_homography(
    h21: &Matrix3<f64>,
    p1: &[Vector2<f64>],
    p2: &[Vector2<f64>],
    inv_sigma2: &[f64],
) -> (f64, Vec<bool>) {
    let Some(h12) = h21.try_inverse() else {
        return (0.0, vec![false; p1.len()]);
    };
    let transfer = |h: &Matrix3<f64>, from: &Vector2<f64>, to: &Vector2<f64>| {
        let q = h * homogeneous(from);
        (q.z.abs() > 1e-12).then(|| (Vector2::new(q.x / q.z, q.y / q.z) - to).norm_squared())
    };
    score_pairs(p1, p2, inv_sigma2, CHI2_2DOF_95, |a, b| {
        [transfer(&h12, b, a), transfer(h21, a, b)]
    })
}

/// ORB-SLAM's fundamental score and inliers (distance to the epipolar lines, both ways).
fn score_fundamental(
    f21: &Matrix3<f64>,
    p1: &[Vector2<f64>],
    p2: &[Vector2<f64>],
    inv_sigma2: &[f64],
) -> (f64, Vec<bool>) {
    let to_line = |line: Vector3<f64>, x: &Vector3<f64>| {
        let den = line.x * line.x + line.y * line.y;
        // `<=`, as ORB-SLAM tests it: only a zero-length line is rejected (NaN passes on).
        if den <= 0.0 {
            None
        } else {
            Some(line.dot(x).powi(2) / den)
        }
    };
    score_pairs(p1, p2, inv_sigma2, CHI2_1DOF_95, |a, b| {
        let x1 = homogeneous(a);
        let x2 = homogeneous(b);
        [to_line(f21 * x1, &x2), to_line(f21.transpose() * x2, &x1)]
    })
}

/// ORB-SLAM's model score over the correspondences: `errors(a, b)` gives the two squared
/// errors of a pair in pixels (`None` where the model cannot map it). Each, scaled by the
/// pair's `inv_sigma2`, above `chi2_max` makes the pair an outlier; each below adds
/// `CHI2_2DOF_95 - chi2` to the score.
fn score_pairs(
    p1: &[Vector2<f64>],
    p2: &[Vector2<f64>],
    inv_sigma2: &[f64],
    chi2_max: f64,
    errors: impl Fn(&Vector2<f64>, &Vector2<f64>) -> [Option<f64>; 2],
) -> (f64, Vec<bool>) {
    let mut score = 0.0;
    let inliers = p1
        .iter()
        .zip(p2)
        .zip(inv_sigma2)
        .map(|((a, b), &inv_sigma2)| {
            let mut ok = true;
            for error in errors(a, b) {
                match error {
                    Some(e) => {
                        let chi2 = e * inv_sigma2;
                        if chi2 > chi2_max {
                            ok = false;
                        } else {
                            score += CHI2_2DOF_95 - chi2;
                        }
                    }
                    None => ok = false,
                }
            }
            ok
        })
        .collect();
    (score, inliers)
}

/// Draws `iterations` samples of `SAMPLE_SIZE` distinct indices below `n`.
fn samples(n: usize, iterations: usize, seed: u64) -> Vec<[usize; SAMPLE_SIZE]> {
    let mut rng = SplitMix64::new(seed);
    (0..iterations)
        .map(|_| {
            let mut s = [0usize; SAMPLE_SIZE];
            let mut k = 0;
            while k < SAMPLE_SIZE {
                let c = (rng.next_u64() % n as u64) as usize;
                if !s[..k].contains(&c) {
                    s[k] = c;
                    k += 1;
                }
            }
            s
        })
        .collect()
}

struct Fit {
    model: Matrix3<f64>,
    score: f64,
    inliers: Vec<bool>,
}

fn ransac(
    p1: &[Vector2<f64>],
    p2: &[Vector2<f64>],
    samples: &[[usize; SAMPLE_SIZE]],
    inv_sigma2: &[f64],
    homography: bool,
) -> Fit {
    let (n1, t1) = normalise(p1);
    let (n2, t2) = normalise(p2);
    let t2_inv = t2.try_inverse().unwrap_or_else(Matrix3::identity);
    let mut best = Fit {
        model: Matrix3::zeros(),
        score: 0.0,
        inliers: vec![false; p1.len()],
    };
    for s in samples {
        let a: Vec<Vector2<f64>> = s.iter().map(|&i| n1[i]).collect();
        let b: Vec<Vector2<f64>> = s.iter().map(|&i| n2[i]).collect();
        let (model, (score, inliers)) = if homography {
            let h = t2_inv * homography_dlt(&a, &b) * t1;
            (h, score_homography(&h, p1, p2, inv_sigma2))
        } else {
            let f = t2.transpose() * fundamental_8pt(&a, &b) * t1;
            (f, score_fundamental(&f, p1, p2, inv_sigma2))
        };
        if score > best.score {
            best = Fit {
                model,
                score,
                inliers,
            };
        }
    }
    best
}

/// Linear (DLT) triangulation of one point from two projection matrices.
pub fn triangulate(
    x1: &Vector2<f64>,
    x2: &Vector2<f64>,
    p1: &SMatrix<f64, 3, 4>,
    p2: &SMatrix<f64, 3, 4>,
) -> Option<Vector3<f64>> {
    let mut a = Matrix4::zeros();
    a.set_row(0, &(x1.x * p1.row(2) - p1.row(0)));
    a.set_row(1, &(x1.y * p1.row(2) - p1.row(1)));
    a.set_row(2, &(x2.x * p2.row(2) - p2.row(0)));
    a.set_row(3, &(x2.y * p2.row(2) - p2.row(1)));
    let eig = SymmetricEigen::new(a.transpose() * a);
    let i = index_of_smallest(eig.eigenvalues.as_slice());
    let v = eig.eigenvectors.column(i);
    if v[3].abs() < 1e-12 {
        return None;
    }
    let p = Vector3::new(v[0] / v[3], v[1] / v[3], v[2] / v[3]);
    p.iter().all(|c| c.is_finite()).then_some(p)
}

/// Projection matrix `K [R | t]`.
pub fn projection(k: &K, r: &Matrix3<f64>, t: &Vector3<f64>) -> SMatrix<f64, 3, 4> {
    let mut rt = SMatrix::<f64, 3, 4>::zeros();
    rt.fixed_view_mut::<3, 3>(0, 0).copy_from(r);
    rt.set_column(3, t);
    k * rt
}

struct Checked {
    good: usize,
    parallax_deg: f64,
    points: Vec<Option<Vector3<f64>>>,
}

/// ORB-SLAM's `CheckRT`: triangulates the inliers under `(r, t)` and counts those in front of
/// both cameras (or at infinity) with small reprojection errors.
fn check_rt(
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    p1: &[Vector2<f64>],
    p2: &[Vector2<f64>],
    inliers: &[bool],
    k: &K,
    th2: &[f64],
) -> Checked {
    let proj1 = projection(k, &Matrix3::identity(), &Vector3::zeros());
    let proj2 = projection(k, r, t);
    let o2 = -r.transpose() * t;
    let mut points = vec![None; p1.len()];
    let mut cos_parallax = Vec::new();
    let mut good = 0;
    let reproj = |pc: &Vector3<f64>, x: &Vector2<f64>| {
        let q = k * pc;
        (Vector2::new(q.x / q.z, q.y / q.z) - x).norm_squared()
    };
    for i in 0..p1.len() {
        if !inliers[i] {
            continue;
        }
        let Some(x) = triangulate(&p1[i], &p2[i], &proj1, &proj2) else {
            continue;
        };
        let n1 = x;
        let n2 = x - o2;
        let cos = n1.dot(&n2) / (n1.norm() * n2.norm());
        if x.z <= 0.0 && cos < COS_PARALLAX_INFINITE {
            continue;
        }
        let x2 = r * x + t;
        if x2.z <= 0.0 && cos < COS_PARALLAX_INFINITE {
            continue;
        }
        if reproj(&x, &p1[i]) > th2[i] || reproj(&x2, &p2[i]) > th2[i] {
            continue;
        }
        good += 1;
        cos_parallax.push(cos);
        if cos < COS_PARALLAX_INFINITE {
            points[i] = Some(x);
        }
    }
    let parallax_deg = if cos_parallax.is_empty() {
        0.0
    } else {
        cos_parallax.sort_by(f64::total_cmp);
        let idx = 50.min(cos_parallax.len() - 1);
        cos_parallax[idx].clamp(-1.0, 1.0).acos().to_degrees()
    };
    Checked {
        good,
        parallax_deg,
        points,
    }
}

/// The four motions of an essential matrix.
fn decompose_essential(e: &Matrix3<f64>) -> Vec<(Matrix3<f64>, Vector3<f64>)> {
    let svd = e.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Vec::new();
    };
    let t = u.column(2).normalize();
    let w = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let fix = |r: Matrix3<f64>| if r.determinant() < 0.0 { -r } else { r };
    let r1 = fix(u * w * vt);
    let r2 = fix(u * w.transpose() * vt);
    vec![(r1, t), (r1, -t), (r2, t), (r2, -t)]
}

/// The eight motions of a calibrated homography (Faugeras and Lustman).
fn decompose_homography(h21: &Matrix3<f64>, k: &K) -> Vec<(Matrix3<f64>, Vector3<f64>)> {
    let Some(k_inv) = k.try_inverse() else {
        return Vec::new();
    };
    let a = k_inv * h21 * k;
    let svd = a.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Vec::new();
    };
    let v = vt.transpose();
    let s = u.determinant() * vt.determinant();
    let (d1, d2, d3) = (
        svd.singular_values[0],
        svd.singular_values[1],
        svd.singular_values[2],
    );
    if d1 / d2 < 1.00001 || d2 / d3 < 1.00001 {
        return Vec::new();
    }
    let aux1 = ((d1 * d1 - d2 * d2) / (d1 * d1 - d3 * d3)).sqrt();
    let aux3 = ((d2 * d2 - d3 * d3) / (d1 * d1 - d3 * d3)).sqrt();
    let x1 = [aux1, aux1, -aux1, -aux1];
    let x3 = [aux3, -aux3, aux3, -aux3];
    let mut out = Vec::with_capacity(8);
    // d' = d2.
    let aux_s = ((d1 * d1 - d2 * d2) * (d2 * d2 - d3 * d3)).sqrt() / ((d1 + d3) * d2);
    let c = (d2 * d2 + d1 * d3) / ((d1 + d3) * d2);
    let st = [aux_s, -aux_s, -aux_s, aux_s];
    for i in 0..4 {
        let rp = Matrix3::new(c, 0.0, -st[i], 0.0, 1.0, 0.0, st[i], 0.0, c);
        let r = s * u * rp * vt;
        let tp = Vector3::new(x1[i], 0.0, -x3[i]) * (d1 - d3);
        out.push((r, (u * tp).normalize()));
    }
    // d' = -d2.
    let aux_s = ((d1 * d1 - d2 * d2) * (d2 * d2 - d3 * d3)).sqrt() / ((d1 - d3) * d2);
    let c = (d1 * d3 - d2 * d2) / ((d1 - d3) * d2);
    let sp = [aux_s, -aux_s, -aux_s, aux_s];
    for i in 0..4 {
        let rp = Matrix3::new(c, 0.0, sp[i], 0.0, -1.0, 0.0, sp[i], 0.0, -c);
        let r = s * u * rp * vt;
        let tp = Vector3::new(x1[i], 0.0, x3[i]) * (d1 + d3);
        out.push((r, (u * tp).normalize()));
    }
    let _ = v;
    out
}

/// Fits a rotation `b2 = R b1` to the bearings of `matches` (Kabsch, refitted once on its
/// inliers) and returns the fraction of `matches` it reprojects within the chi-square 95 %
/// bound; `None` with fewer than three matches.
fn rotation_explains(
    p1: &[Vector2<f64>],
    p2: &[Vector2<f64>],
    matches: &[usize],
    sigma2: &[f64],
    k: &K,
) -> Option<f64> {
    if matches.len() < 3 {
        return None;
    }
    let k_inv = k.try_inverse()?;
    let bearing = |p: &Vector2<f64>| (k_inv * homogeneous(p)).normalize();
    let fit = |set: &[usize]| -> Option<Matrix3<f64>> {
        let mut m = Matrix3::zeros();
        for &i in set {
            m += bearing(&p2[i]) * bearing(&p1[i]).transpose();
        }
        let svd = m.svd(true, true);
        let (u, vt) = (svd.u?, svd.v_t?);
        let d = (u * vt).determinant().signum();
        Some(u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * vt)
    };
    let inliers_of = |r: &Matrix3<f64>| -> Vec<usize> {
        matches
            .iter()
            .copied()
            .filter(|&i| {
                let q = k * (r * (k_inv * homogeneous(&p1[i])));
                q.z > 0.0
                    && (Vector2::new(q.x / q.z, q.y / q.z) - p2[i]).norm_squared()
                        <= CHI2_2DOF_95 * sigma2[i]
            })
            .collect()
    };
    let r = fit(matches)?;
    let first = inliers_of(&r);
    let r = if first.len() >= 3 { fit(&first)? } else { r };
    Some(inliers_of(&r).len() as f64 / matches.len() as f64)
}

/// Reconstructs two views from matched undistorted pixels `p1[i] <-> p2[i]`; `scale[i]` is the
/// noise scale of match `i` (its keypoints' pyramid scale, 1 at level 0), which multiplies
/// [`TwoViewParams::sigma_px`]. Empty `scale` means 1 for all.
///
/// # Errors
/// A [`TwoViewFailure`] saying why not.
pub fn reconstruct(
    p1: &[Vector2<f64>],
    p2: &[Vector2<f64>],
    scale: &[f64],
    k: &K,
    params: &TwoViewParams,
    seed: u64,
) -> Result<TwoView, TwoViewFailure> {
    let n = p1.len().min(p2.len());
    if n < SAMPLE_SIZE {
        return Err(TwoViewFailure::TooFewMatches { matches: n });
    }
    let (p1, p2) = (&p1[..n], &p2[..n]);
    let sigma2: Vec<f64> = (0..n)
        .map(|i| (params.sigma_px * scale.get(i).copied().unwrap_or(1.0)).powi(2))
        .collect();
    let inv_sigma2: Vec<f64> = sigma2.iter().map(|s| 1.0 / s).collect();
    let draws = samples(n, params.ransac_iterations.max(1), seed);
    let (h, f) = rayon::join(
        || ransac(p1, p2, &draws, &inv_sigma2, true),
        || ransac(p1, p2, &draws, &inv_sigma2, false),
    );
    if h.score <= 0.0 && f.score <= 0.0 {
        return Err(TwoViewFailure::NoModel);
    }
    let ratio = h.score / (h.score + f.score);
    // Pure rotation: the fundamental matrix is degenerate and fits noise, so check directly
    // whether one rotation maps the rays of its inliers onto each other.
    // The rotation is fitted on the homography's inliers (a rotation is a special homography);
    // explaining nearly all of them means no translation is visible.
    let h_inliers: Vec<usize> = (0..n).filter(|&i| h.inliers[i]).collect();
    if let Some(explained) = rotation_explains(p1, p2, &h_inliers, &sigma2, k) {
        if explained >= params.max_rotation_explained {
            return Err(TwoViewFailure::PureRotation { explained });
        }
    }
    let th2: Vec<f64> = sigma2.iter().map(|s| 4.0 * s).collect();
    let f_inliers = f.inliers.iter().filter(|&&b| b).count();
    let (model, inliers, motions) = if ratio > params.homography_ratio {
        (
            TwoViewModel::Homography,
            h.inliers,
            decompose_homography(&h.model, k),
        )
    } else {
        let e = k.transpose() * f.model * k;
        (
            TwoViewModel::Fundamental,
            f.inliers,
            decompose_essential(&e),
        )
    };
    let n_inliers = inliers.iter().filter(|&&b| b).count();
    tracing::debug!(
        matches = n,
        h_inliers = h_inliers.len(),
        f_inliers,
        ratio,
        ?model,
        "two-view models"
    );
    if (n_inliers as f64) < params.min_inlier_fraction * n as f64 {
        return Err(TwoViewFailure::FewInliers {
            model,
            inliers: n_inliers,
            matches: n,
        });
    }
    let checked: Vec<Checked> = motions
        .iter()
        .map(|(r, t)| check_rt(r, t, p1, p2, &inliers, k, &th2))
        .collect();
    let Some((best, _)) = checked
        .iter()
        .enumerate()
        .max_by_key(|(i, c)| (c.good, usize::MAX - i))
    else {
        return Err(TwoViewFailure::TooFewTriangulated {
            model,
            triangulated: 0,
            required: params.min_triangulated,
        });
    };
    let best_good = checked[best].good;
    tracing::debug!(goods = ?checked.iter().map(|c| (c.good, c.parallax_deg)).collect::<Vec<_>>(), "two-view motions");
    // A competitor counts when it explains nearly as many points and would itself be
    // acceptable (a motion whose points have too little parallax is refused anyway).
    let similar = checked
        .iter()
        .enumerate()
        .filter(|(i, c)| {
            *i != best
                && c.good as f64 > SIMILAR_GOOD_RATIO * best_good as f64
                && c.parallax_deg >= params.min_parallax_deg
        })
        .count();
    let required = params
        .min_triangulated
        .max((params.min_good_fraction * n_inliers as f64).ceil() as usize);
    if best_good < required {
        return Err(TwoViewFailure::TooFewTriangulated {
            model,
            triangulated: best_good,
            required,
        });
    }
    if similar > 0 {
        // Low parallax makes all motions alike: report it as such when it is the cause.
        if checked[best].parallax_deg < params.min_parallax_deg {
            return Err(TwoViewFailure::LowParallax {
                model,
                parallax_deg: checked[best].parallax_deg,
            });
        }
        return Err(TwoViewFailure::Ambiguous { model });
    }
    if checked[best].parallax_deg < params.min_parallax_deg {
        return Err(TwoViewFailure::LowParallax {
            model,
            parallax_deg: checked[best].parallax_deg,
        });
    }
    let (rotation, translation) = motions[best];
    let Checked {
        points,
        parallax_deg,
        ..
    } = checked
        .into_iter()
        .nth(best)
        .ok_or(TwoViewFailure::NoModel)?;
    Ok(TwoView {
        model,
        score_ratio: ratio,
        rotation,
        translation,
        points,
        parallax_deg,
    })
}
