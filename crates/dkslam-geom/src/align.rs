//! Umeyama alignment of two point sets: the SE(3) or Sim(3) transform that maps `source` onto
//! `target` in the least-squares sense (S. Umeyama, PAMI 1991), as evo and kitti-odom-eval use it.

use nalgebra::{Matrix3, Vector3};

use crate::{GeomError, Result, Se3, Sim3};

/// Which transform to estimate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum AlignmentKind {
    /// Rotation and translation (6 DoF).
    Se3,
    /// Rotation, translation and scale (7 DoF), for monocular trajectories.
    Sim3,
}

/// The transform `target ~= scale * rotation * source + translation`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Alignment {
    /// Rotation (orthonormal, det +1).
    pub rotation: Matrix3<f64>,
    /// Translation.
    pub translation: Vector3<f64>,
    /// Scale (1 for [`AlignmentKind::Se3`]).
    pub scale: f64,
}

impl Alignment {
    /// The identity alignment.
    pub fn identity() -> Self {
        Self {
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
            scale: 1.0,
        }
    }

    /// Maps a source point into the target frame.
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p * self.scale + self.translation
    }

    /// As a [`Sim3`].
    pub fn to_sim3(&self) -> Sim3 {
        let se3 = Se3::from_rotation_matrix(&self.rotation, self.translation);
        Sim3::new(se3.rotation, self.translation, self.scale)
    }
}

/// Least-squares alignment of `source` onto `target` (same length, paired by index).
///
/// Follows Umeyama's closed form exactly as evo implements it: centroids, the cross-covariance
/// `1/n sum (y - mean_y)(x - mean_x)^T`, its SVD with a reflection fix, and for Sim(3) the scale
/// `trace(D S) / sigma_x^2`.
///
/// # Errors
/// [`GeomError::LengthMismatch`], [`GeomError::TooFewPoints`] (fewer than 3 pairs, or 1 for a
/// pure translation problem is not offered), and [`GeomError::Degenerate`] when the source points
/// all coincide.
pub fn umeyama(
    source: &[Vector3<f64>],
    target: &[Vector3<f64>],
    kind: AlignmentKind,
) -> Result<Alignment> {
    if source.len() != target.len() {
        return Err(GeomError::LengthMismatch {
            source_len: source.len(),
            target_len: target.len(),
        });
    }
    const MIN_POINTS: usize = 3;
    if source.len() < MIN_POINTS {
        return Err(GeomError::TooFewPoints {
            needed: MIN_POINTS,
            got: source.len(),
        });
    }
    let n = source.len() as f64;
    let mean_x = source.iter().fold(Vector3::zeros(), |a, p| a + p) / n;
    let mean_y = target.iter().fold(Vector3::zeros(), |a, p| a + p) / n;
    let sigma_x = source
        .iter()
        .map(|p| (p - mean_x).norm_squared())
        .sum::<f64>()
        / n;
    if sigma_x <= f64::MIN_POSITIVE {
        return Err(GeomError::Degenerate(
            "all source points coincide; alignment is undefined".into(),
        ));
    }
    let mut outer = Matrix3::zeros();
    for (x, y) in source.iter().zip(target) {
        outer += (y - mean_y) * (x - mean_x).transpose();
    }
    let cov = outer / n;
    let svd = cov.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(GeomError::Degenerate(
            "SVD of the cross-covariance failed".into(),
        ));
    };
    let d = svd.singular_values;
    let mut s = Matrix3::identity();
    if u.determinant() * v_t.determinant() < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let rotation = u * s * v_t;
    let scale = match kind {
        AlignmentKind::Se3 => 1.0,
        AlignmentKind::Sim3 => (Matrix3::from_diagonal(&d) * s).trace() / sigma_x,
    };
    let translation = mean_y - rotation * mean_x * scale;
    Ok(Alignment {
        rotation,
        translation,
        scale,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::so3;

    fn cloud() -> Vec<Vector3<f64>> {
        (0..20)
            .map(|i| {
                let f = i as f64;
                Vector3::new(f.sin() * 3.0, (0.7 * f).cos() * 2.0, 0.1 * f * f - 1.0)
            })
            .collect()
    }

    #[test]
    fn recovers_exact_similarity() {
        let r = so3::exp_matrix(&Vector3::new(0.4, -1.1, 0.3));
        let t = Vector3::new(5.0, -2.0, 0.5);
        let s = 2.5;
        let src = cloud();
        let dst: Vec<_> = src.iter().map(|p| r * p * s + t).collect();
        let a = umeyama(&src, &dst, AlignmentKind::Sim3).unwrap();
        assert!((a.rotation - r).norm() < 1e-12);
        assert!((a.translation - t).norm() < 1e-11);
        assert!((a.scale - s).abs() < 1e-12);
        let b = umeyama(&src, &dst, AlignmentKind::Se3).unwrap();
        assert_eq!(b.scale, 1.0);
        assert!((b.rotation - r).norm() < 1e-12);
    }

    #[test]
    fn se3_of_scaled_set_has_closed_form_translation() {
        // With the rotation known to be identity, the SE(3) solution maps centroid to centroid.
        let src = cloud();
        let dst: Vec<_> = src.iter().map(|p| p * 2.0).collect();
        let a = umeyama(&src, &dst, AlignmentKind::Se3).unwrap();
        assert!((a.rotation - Matrix3::identity()).norm() < 1e-12);
        let n = src.len() as f64;
        let mx = src.iter().fold(Vector3::zeros(), |a, p| a + p) / n;
        assert!((a.translation - mx).norm() < 1e-12);
    }

    #[test]
    fn reflection_is_not_returned() {
        // A mirrored planar set: the best proper rotation has det +1.
        let src = vec![
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
            Vector3::new(-1.0, 0.0, 0.0),
            Vector3::new(0.0, -2.0, 0.0),
        ];
        let dst: Vec<_> = src.iter().map(|p| Vector3::new(-p.x, p.y, p.z)).collect();
        let a = umeyama(&src, &dst, AlignmentKind::Se3).unwrap();
        assert!((a.rotation.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn rejects_bad_input() {
        let p = vec![Vector3::zeros(); 3];
        assert!(matches!(
            umeyama(&p, &p[..2], AlignmentKind::Se3),
            Err(GeomError::LengthMismatch { .. })
        ));
        assert!(matches!(
            umeyama(&p[..2], &p[..2], AlignmentKind::Se3),
            Err(GeomError::TooFewPoints { .. })
        ));
        assert!(matches!(
            umeyama(&p, &p, AlignmentKind::Sim3),
            Err(GeomError::Degenerate(_))
        ));
    }
}
