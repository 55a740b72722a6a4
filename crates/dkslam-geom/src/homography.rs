//! Homographies between images: estimation from point correspondences (normalised DLT) and
//! point mapping.

use nalgebra::{DMatrix, Matrix3, Vector2, Vector3};

use crate::{GeomError, Result};

/// Maps a pixel through a homography; `None` when it goes to infinity.
pub fn map_point(h: &Matrix3<f64>, p: &Vector2<f64>) -> Option<Vector2<f64>> {
    let q = h * Vector3::new(p.x, p.y, 1.0);
    (q.z.abs() > 1e-12).then(|| Vector2::new(q.x / q.z, q.y / q.z))
}

/// Hartley normalisation: translate the centroid to the origin and scale the mean distance to
/// sqrt(2). Returns the transform and the normalised points.
fn normalise(points: &[Vector2<f64>]) -> (Matrix3<f64>, Vec<Vector2<f64>>) {
    let n = points.len() as f64;
    let c = points.iter().fold(Vector2::zeros(), |a, p| a + p) / n;
    let mean_dist = points.iter().map(|p| (p - c).norm()).sum::<f64>() / n;
    let s = if mean_dist > 0.0 {
        std::f64::consts::SQRT_2 / mean_dist
    } else {
        1.0
    };
    let t = Matrix3::new(s, 0.0, -s * c.x, 0.0, s, -s * c.y, 0.0, 0.0, 1.0);
    (t, points.iter().map(|p| (p - c) * s).collect())
}

/// The homography `H` with `dst ~ H src`, from at least 4 correspondences (normalised DLT,
/// least squares for more than 4), scaled so that `H[(2, 2)] = 1` where possible.
///
/// # Errors
/// [`GeomError::LengthMismatch`], [`GeomError::TooFewPoints`], and [`GeomError::Degenerate`]
/// for collinear configurations.
pub fn homography_from_points(src: &[Vector2<f64>], dst: &[Vector2<f64>]) -> Result<Matrix3<f64>> {
    if src.len() != dst.len() {
        return Err(GeomError::LengthMismatch {
            source_len: src.len(),
            target_len: dst.len(),
        });
    }
    if src.len() < 4 {
        return Err(GeomError::TooFewPoints {
            needed: 4,
            got: src.len(),
        });
    }
    let (ts, s) = normalise(src);
    let (td, d) = normalise(dst);
    let mut a = DMatrix::<f64>::zeros(2 * s.len().max(5), 9);
    for (i, (p, q)) in s.iter().zip(&d).enumerate() {
        let (x, y, u, v) = (p.x, p.y, q.x, q.y);
        let r0 = [-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u];
        let r1 = [0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v];
        for k in 0..9 {
            a[(2 * i, k)] = r0[k];
            a[(2 * i + 1, k)] = r1[k];
        }
    }
    // The null vector: the right singular vector of the smallest singular value (the padding
    // rows of zeros keep the matrix at least 9 rows tall for the SVD).
    let svd = a.svd(false, true);
    let v_t = svd
        .v_t
        .ok_or_else(|| GeomError::Degenerate("SVD failed".into()))?;
    let (k, smallest) = svd
        .singular_values
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .ok_or_else(|| GeomError::Degenerate("no singular values".into()))?;
    let second = svd
        .singular_values
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != k)
        .map(|(_, v)| *v)
        .fold(f64::INFINITY, f64::min);
    if second <= 1e-9 * svd.singular_values.max() || !smallest.is_finite() {
        return Err(GeomError::Degenerate(
            "the points are collinear or coincide".into(),
        ));
    }
    let h = v_t.row(k);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let td_inv = td
        .try_inverse()
        .ok_or_else(|| GeomError::Degenerate("normalisation".into()))?;
    let mut out = td_inv * hn * ts;
    if out[(2, 2)].abs() > 1e-12 {
        out /= out[(2, 2)];
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_known_homography() {
        let h = Matrix3::new(1.1, 0.05, 12.0, -0.03, 0.95, -7.0, 1e-4, -2e-4, 1.0);
        let src: Vec<Vector2<f64>> = [
            (0.0, 0.0),
            (640.0, 0.0),
            (640.0, 480.0),
            (0.0, 480.0),
            (320.0, 100.0),
            (50.0, 300.0),
        ]
        .iter()
        .map(|&(x, y)| Vector2::new(x, y))
        .collect();
        let dst: Vec<Vector2<f64>> = src.iter().map(|p| map_point(&h, p).unwrap()).collect();
        for n in [4, 6] {
            let est = homography_from_points(&src[..n], &dst[..n]).unwrap();
            assert!((est - h).norm() < 1e-8 * h.norm(), "{n} points:\n{est}");
        }
        let line: Vec<Vector2<f64>> = (0..5)
            .map(|i| Vector2::new(i as f64, 2.0 * i as f64))
            .collect();
        assert!(homography_from_points(&line, &line).is_err());
        assert!(homography_from_points(&src[..3], &dst[..3]).is_err());
    }
}
