//! Tests of the two-view reconstruction on synthetic scenes with known motion.

use super::*;
use nalgebra::{Rotation3, UnitQuaternion};

fn k() -> K {
    Matrix3::new(500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0)
}

fn scene(planar: bool, n: usize, seed: u64) -> Vec<Vector3<f64>> {
    let mut rng = SplitMix64::new(seed);
    let mut u = || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    (0..n)
        .map(|_| {
            let x = (u() - 0.5) * 8.0;
            let y = (u() - 0.5) * 6.0;
            let z = if planar {
                10.0 + 0.2 * x
            } else {
                6.0 + 8.0 * u()
            };
            Vector3::new(x, y, z)
        })
        .collect()
}

fn project(
    k: &K,
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    x: &Vector3<f64>,
    noise: f64,
    i: usize,
) -> Vector2<f64> {
    let q = k * (r * x + t);
    let jitter = Vector2::new(
        ((i * 7919) % 13) as f64 / 13.0 - 0.5,
        ((i * 104729) % 11) as f64 / 11.0 - 0.5,
    );
    Vector2::new(q.x / q.z, q.y / q.z) + jitter * noise
}

fn run(planar: bool, r: Matrix3<f64>, t: Vector3<f64>) -> Result<TwoView, TwoViewFailure> {
    run_with(planar, r, t, &TwoViewParams::default())
}

type Views = (Vec<Vector2<f64>>, Vec<Vector2<f64>>);

/// The 300-point scene seen from the identity and from `(r, t)`, with 0.5 px jitter.
fn views(planar: bool, r: &Matrix3<f64>, t: &Vector3<f64>) -> Views {
    let pts = scene(planar, 300, 3);
    let i3 = Matrix3::identity();
    let z = Vector3::zeros();
    let p1 = pts
        .iter()
        .enumerate()
        .map(|(i, x)| project(&k(), &i3, &z, x, 0.5, i))
        .collect();
    let p2 = pts
        .iter()
        .enumerate()
        .map(|(i, x)| project(&k(), r, t, x, 0.5, i + 1))
        .collect();
    (p1, p2)
}

fn run_with(
    planar: bool,
    r: Matrix3<f64>,
    t: Vector3<f64>,
    params: &TwoViewParams,
) -> Result<TwoView, TwoViewFailure> {
    let (p1, p2) = views(planar, &r, &t);
    reconstruct(&p1, &p2, &[], &k(), params, 11)
}

/// Asserts that the reconstruction has the rotation `r` and the direction of `t`, within
/// `(rotation, translation)` (Frobenius norm and unit-vector distance).
fn assert_motion(v: &TwoView, r: &Matrix3<f64>, t: &Vector3<f64>, (tol_r, tol_t): (f64, f64)) {
    assert!((v.rotation - r).norm() < tol_r, "{}", v.rotation);
    let dt = (v.translation - t.normalize()).norm();
    assert!(dt < tol_t, "{}", v.translation);
}

#[test]
fn general_scene_recovers_the_motion() {
    let r = *Rotation3::from_euler_angles(0.02, -0.05, 0.01).matrix();
    let t = Vector3::new(-0.8, 0.1, 0.2);
    let v = run(false, r, t).expect("reconstruction");
    assert_eq!(v.model, TwoViewModel::Fundamental);
    assert_motion(&v, &r, &t, (1e-2, 2e-2));
    let tri = v.points.iter().flatten().count();
    assert!(tri > 250, "{tri}");
}

#[test]
fn mostly_wrong_matches_are_refused_as_few_inliers() {
    let r = *Rotation3::from_euler_angles(0.02, -0.05, 0.01).matrix();
    let t = Vector3::new(-0.8, 0.1, 0.2);
    let (p1, p2) = views(false, &r, &t);
    // Pair the first `wrong` points with other points' projections (a rotation of the
    // index): wrong matches, as from a baseline the descriptors no longer bridge.
    let with_wrong = |wrong: usize| {
        let mut q = p2.clone();
        for (i, v) in q.iter_mut().enumerate().take(wrong) {
            *v = p2[(i + 37) % wrong];
        }
        reconstruct(&p1, &q, &[], &k(), &TwoViewParams::default(), 11)
    };
    match with_wrong(270) {
        Err(TwoViewFailure::FewInliers {
            inliers, matches, ..
        }) => {
            assert_eq!(matches, 300);
            assert!(inliers < 75, "{inliers}");
        }
        other => panic!("expected FewInliers, got {other:?}"),
    }
    // A third of the matches wrong still reconstructs.
    let v = with_wrong(100).expect("reconstruction with a third of the matches wrong");
    assert!((v.rotation - r).norm() < 2e-2, "{}", v.rotation);
}

#[test]
fn planar_scene_uses_the_homography() {
    let r = *Rotation3::from_euler_angles(0.0, 0.04, 0.0).matrix();
    let t = Vector3::new(-1.0, 0.0, 0.1);
    // On an exact plane both models score alike (R_H about 0.45): ORB-SLAM2's threshold
    // picks the homography.
    let params = TwoViewParams {
        homography_ratio: 0.40,
        ..Default::default()
    };
    let v = run_with(true, r, t, &params).expect("reconstruction");
    assert_eq!(v.model, TwoViewModel::Homography);
    assert_motion(&v, &r, &t, (2e-2, 5e-2));
}

#[test]
fn pure_rotation_and_static_views_are_refused() {
    let r = *UnitQuaternion::from_euler_angles(0.0, 0.1, 0.0)
        .to_rotation_matrix()
        .matrix();
    let e = run(false, r, Vector3::zeros()).expect_err("pure rotation");
    assert!(
        matches!(e, TwoViewFailure::PureRotation { explained } if explained > 0.95),
        "{e:?}"
    );
    let e = run(false, Matrix3::identity(), Vector3::zeros()).expect_err("static");
    assert!(!matches!(e, TwoViewFailure::TooFewMatches { .. }), "{e:?}");
    let few = reconstruct(
        &[Vector2::zeros(); 5],
        &[Vector2::zeros(); 5],
        &[],
        &k(),
        &TwoViewParams::default(),
        1,
    );
    assert_eq!(few, Err(TwoViewFailure::TooFewMatches { matches: 5 }));
}

#[test]
fn the_public_solvers_fit_exact_matches_and_refuse_too_few() {
    let r = Rotation3::from_euler_angles(0.02, -0.05, 0.01).into_inner();
    let t = Vector3::new(0.4, 0.05, 0.1);
    let id = Matrix3::identity();
    let zero = Vector3::zeros();
    for planar in [true, false] {
        let pts = scene(planar, 60, 7);
        let x1: Vec<Vector2<f64>> = pts
            .iter()
            .enumerate()
            .map(|(i, p)| project(&k(), &id, &zero, p, 0.0, i))
            .collect();
        let x2: Vec<Vector2<f64>> = pts
            .iter()
            .enumerate()
            .map(|(i, p)| project(&k(), &r, &t, p, 0.0, i))
            .collect();
        // Fit on the first pairs, check on the others.
        let f = fundamental_normalised_8pt(&x1[..12], &x2[..12]);
        if planar {
            let h = homography_normalised_dlt(&x1[..6], &x2[..6]).unwrap();
            assert!((h.norm() - 1.0).abs() < 1e-12);
            for (a, b) in x1.iter().zip(&x2).skip(6) {
                let q = h * homogeneous(a);
                let err = (Vector2::new(q.x / q.z, q.y / q.z) - b).norm();
                assert!(err < 1e-6, "homography transfer error {err} px");
            }
        } else {
            let f = f.unwrap();
            assert!((f.norm() - 1.0).abs() < 1e-12);
            let e = k().transpose() * f * k();
            assert!(e.svd(false, false).singular_values[2].abs() < 1e-9);
            for (a, b) in x1.iter().zip(&x2).skip(12) {
                let line = f * homogeneous(a);
                let d = homogeneous(b).dot(&line) / line.xy().norm();
                assert!(d.abs() < 1e-6, "epipolar distance {d} px");
            }
        }
    }
    let p = [Vector2::new(1.0, 2.0); 7];
    assert!(homography_normalised_dlt(&p[..3], &p[..3]).is_none());
    assert!(fundamental_normalised_8pt(&p, &p).is_none());
    assert!(fundamental_normalised_8pt(&p, &p[..6]).is_none());
}
