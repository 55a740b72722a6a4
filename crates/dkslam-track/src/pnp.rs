//! Camera pose from 3D-2D matches: seeded RANSAC over the linear six-point DLT (relocalisation,
//! where no pose prior exists), refined afterwards by the caller's pose-only optimisation.

use dkslam_geom::rng::SplitMix64;
use dkslam_geom::Se3;
use nalgebra::{Matrix3, SMatrix, SymmetricEigen, Vector2, Vector3};

/// Points per RANSAC sample (the linear DLT needs six).
pub const PNP_SAMPLE: usize = 6;

/// `cam_from_world` from at least six matches of world points and normalised image points
/// (`x / z`, `y / z`) by the direct linear transform; `None` when degenerate (coplanar points,
/// points behind the camera).
pub fn pnp_dlt(points: &[Vector3<f64>], normalised: &[Vector2<f64>]) -> Option<Se3> {
    if points.len() < PNP_SAMPLE || points.len() != normalised.len() {
        return None;
    }
    // Centre and scale the points for conditioning.
    let n = points.len() as f64;
    let mean = points.iter().fold(Vector3::zeros(), |a, p| a + p) / n;
    let scale = points.iter().map(|p| (p - mean).norm()).sum::<f64>() / n;
    if scale <= 0.0 {
        return None;
    }
    let mut ata = SMatrix::<f64, 12, 12>::zeros();
    for (p, x) in points.iter().zip(normalised) {
        let q = (p - mean) / scale;
        let r1 = SMatrix::<f64, 12, 1>::from_column_slice(&[
            q.x,
            q.y,
            q.z,
            1.0,
            0.0,
            0.0,
            0.0,
            0.0,
            -x.x * q.x,
            -x.x * q.y,
            -x.x * q.z,
            -x.x,
        ]);
        let r2 = SMatrix::<f64, 12, 1>::from_column_slice(&[
            0.0,
            0.0,
            0.0,
            0.0,
            q.x,
            q.y,
            q.z,
            1.0,
            -x.y * q.x,
            -x.y * q.y,
            -x.y * q.z,
            -x.y,
        ]);
        ata += r1 * r1.transpose() + r2 * r2.transpose();
    }
    let eig = SymmetricEigen::new(ata);
    let i = crate::two_view::index_of_smallest(eig.eigenvalues.as_slice());
    let v = eig.eigenvectors.column(i);
    let m = Matrix3::new(v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]);
    let t = Vector3::new(v[3], v[7], v[11]);
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let s = svd.singular_values.mean();
    if s <= 0.0 {
        return None;
    }
    let mut r = u * vt;
    let mut t = t / s;
    if r.determinant() < 0.0 {
        r = -r;
        t = -t;
    }
    // Undo the conditioning: x ~ R (p - mean) / scale + t  =>  R p + (scale t - R mean).
    let t = scale * t - r * mean;
    let pose = Se3::from_rotation_matrix(&r, t);
    // Cheirality: most points in front.
    let front = points
        .iter()
        .filter(|p| pose.transform_point(p).z > 0.0)
        .count();
    (2 * front > points.len()).then_some(pose)
}

/// RANSAC over [`pnp_dlt`]: `iterations` seeded samples; a match is an inlier when its
/// reprojection error in normalised coordinates is below `threshold[i]`. Returns the pose
/// re-estimated on the best sample's inliers, and the inlier flags.
pub fn pnp_ransac(
    points: &[Vector3<f64>],
    normalised: &[Vector2<f64>],
    threshold: &[f64],
    iterations: usize,
    seed: u64,
) -> Option<(Se3, Vec<bool>)> {
    let n = points.len();
    if n < PNP_SAMPLE || normalised.len() != n || threshold.len() != n {
        return None;
    }
    let inliers_of = |pose: &Se3| -> Vec<bool> {
        (0..n)
            .map(|i| {
                let pc = pose.transform_point(&points[i]);
                pc.z > 0.0
                    && (Vector2::new(pc.x / pc.z, pc.y / pc.z) - normalised[i]).norm()
                        < threshold[i]
            })
            .collect()
    };
    let mut rng = SplitMix64::new(seed);
    let mut best: Option<(usize, Vec<bool>)> = None;
    for _ in 0..iterations {
        let mut sample = [0usize; PNP_SAMPLE];
        let mut k = 0;
        while k < PNP_SAMPLE {
            let c = (rng.next_u64() % n as u64) as usize;
            if !sample[..k].contains(&c) {
                sample[k] = c;
                k += 1;
            }
        }
        let p: Vec<Vector3<f64>> = sample.iter().map(|&i| points[i]).collect();
        let x: Vec<Vector2<f64>> = sample.iter().map(|&i| normalised[i]).collect();
        let Some(pose) = pnp_dlt(&p, &x) else {
            continue;
        };
        let inl = inliers_of(&pose);
        let count = inl.iter().filter(|&&b| b).count();
        if best.as_ref().is_none_or(|(c, _)| count > *c) {
            best = Some((count, inl));
        }
    }
    let (count, inl) = best?;
    if count < PNP_SAMPLE {
        return None;
    }
    let p: Vec<Vector3<f64>> = (0..n).filter(|&i| inl[i]).map(|i| points[i]).collect();
    let x: Vec<Vector2<f64>> = (0..n).filter(|&i| inl[i]).map(|i| normalised[i]).collect();
    let pose = pnp_dlt(&p, &x)?;
    let inl = inliers_of(&pose);
    Some((pose, inl))
}

#[cfg(test)]
mod tests {
    use super::*;
    use dkslam_geom::UnitQuaternion;

    #[test]
    fn ransac_pnp_recovers_the_pose_despite_outliers() {
        let truth = Se3::new(
            UnitQuaternion::from_euler_angles(0.2, -0.4, 0.1),
            Vector3::new(0.5, -0.3, 2.0),
        );
        let mut rng = SplitMix64::new(9);
        let mut u = || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        let mut points = Vec::new();
        let mut obs = Vec::new();
        for i in 0..120 {
            let pc = Vector3::new((u() - 0.5) * 4.0, (u() - 0.5) * 3.0, 3.0 + 5.0 * u());
            points.push(truth.inverse().transform_point(&pc));
            let mut x =
                Vector2::new(pc.x / pc.z, pc.y / pc.z) + Vector2::new(u() - 0.5, u() - 0.5) / 500.0;
            if i % 3 == 0 {
                x += Vector2::new(u() - 0.5, u() - 0.5) * 0.3; // outlier
            }
            obs.push(x);
        }
        let th = vec![3.0 / 500.0; points.len()];
        let (pose, inliers) = pnp_ransac(&points, &obs, &th, 200, 1).expect("pose");
        let e = pose.compose(&truth.inverse());
        assert!(e.rotation.angle() < 2e-3, "{}", e.rotation.angle());
        assert!(e.translation.norm() < 2e-2, "{}", e.translation.norm());
        let found = inliers.iter().filter(|&&b| b).count();
        assert!((78..=84).contains(&found), "{found}");
        assert!(pnp_dlt(&points[..5], &obs[..5]).is_none());
    }
}
