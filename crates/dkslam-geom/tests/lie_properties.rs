//! Property tests of the Lie groups: group laws, exp/log round trips, adjoints, and analytic
//! Jacobians against central finite differences.

#![allow(clippy::unwrap_used)] // Test code: a failed unwrap is a failed test.

use dkslam_geom::{so3, Matrix3, Matrix6, Matrix7, Se3, Sim3, Vector3, Vector6, Vector7};
use proptest::prelude::*;

const H: f64 = 1e-6;

/// `assert_jacobians!(group, mat, vec, n, a, t_inv, jl, jr, tol)` asserts (with `prop_assert!`)
/// that the left and right Jacobians `jl`, `jr` of `group` at the twist `a` (`t_inv` the inverse
/// of its exponential) match central finite differences to `tol` relative to their norm; `mat`,
/// `vec` and `n` are the group's matrix, vector and dimension.
macro_rules! assert_jacobians {
    ($group:ident, $mat:ident, $vec:ident, $n:literal,
     $a:ident, $t_inv:ident, $jl:ident, $jr:ident, $tol:literal) => {
        let (a, t_inv, jl, jr) = ($a, $t_inv, $jl, $jr);
        let mut num_l = $mat::zeros();
        let mut num_r = $mat::zeros();
        for k in 0..$n {
            let mut d = $vec::zeros();
            d[k] = H;
            let (p, m) = ($group::exp(&(a + d)), $group::exp(&(a - d)));
            num_l.set_column(k, &(((p * t_inv).log() - (m * t_inv).log()) / (2.0 * H)));
            num_r.set_column(k, &(((t_inv * p).log() - (t_inv * m).log()) / (2.0 * H)));
        }
        prop_assert!(
            (jl - num_l).norm() < $tol * (1.0 + jl.norm()),
            "left\n{jl}\n{num_l}"
        );
        prop_assert!(
            (jr - num_r).norm() < $tol * (1.0 + jr.norm()),
            "right\n{jr}\n{num_r}"
        );
    };
}

fn vec3(max: f64) -> impl Strategy<Value = Vector3<f64>> {
    (-max..max, -max..max, -max..max).prop_map(|(a, b, c)| Vector3::new(a, b, c))
}

/// A rotation vector with angle below `max_angle` (including tiny ones).
fn rotvec(max_angle: f64) -> impl Strategy<Value = Vector3<f64>> {
    prop_oneof![
        vec3(1.0).prop_map(move |v| v * (max_angle / 3.0f64.sqrt())),
        vec3(1e-6),
    ]
}

fn twist() -> impl Strategy<Value = Vector6<f64>> {
    (vec3(5.0), rotvec(2.8)).prop_map(|(r, p)| Vector6::new(r.x, r.y, r.z, p.x, p.y, p.z))
}

fn sim_twist() -> impl Strategy<Value = Vector7> {
    (twist(), prop_oneof![-1.0..1.0, -1e-9..1e-9]).prop_map(|(t, s)| {
        let mut v = Vector7::zeros();
        v.fixed_rows_mut::<6>(0).copy_from(&t);
        v[6] = s;
        v
    })
}

fn se3_close(a: &Se3, b: &Se3, tol: f64) -> bool {
    (a.to_matrix() - b.to_matrix()).norm() < tol
}

fn sim3_close(a: &Sim3, b: &Sim3, tol: f64) -> bool {
    (a.to_matrix() - b.to_matrix()).norm() < tol
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn se3_group_laws(a in twist(), b in twist(), c in twist()) {
        let (x, y, z) = (Se3::exp(&a), Se3::exp(&b), Se3::exp(&c));
        prop_assert!(se3_close(&((x * y) * z), &(x * (y * z)), 1e-10));
        prop_assert!(se3_close(&(x * x.inverse()), &Se3::identity(), 1e-12));
        prop_assert!(se3_close(&(x * Se3::identity()), &x, 1e-15));
        prop_assert!((x.to_matrix() * y.to_matrix() - (x * y).to_matrix()).norm() < 1e-10);
        let p = Vector3::new(0.3, -2.0, 4.0);
        prop_assert!(((x * y).transform_point(&p) - x.transform_point(&y.transform_point(&p))).norm() < 1e-10);
    }

    #[test]
    fn se3_exp_log_round_trip(a in twist()) {
        let t = Se3::exp(&a);
        prop_assert!((t.log() - a).norm() < 1e-9, "{:?} vs {:?}", t.log(), a);
        prop_assert!(se3_close(&Se3::exp(&t.log()), &t, 1e-10));
        // exp agrees with the matrix exponential of the twist.
        let m = Se3::hat(&a).exp();
        prop_assert!((m - t.to_matrix()).norm() < 1e-9);
    }

    #[test]
    fn se3_adjoint(a in twist(), b in twist()) {
        let t = Se3::exp(&a);
        let lhs = t * Se3::exp(&b) * t.inverse();
        let rhs = Se3::exp(&(t.adjoint() * b));
        prop_assert!(se3_close(&lhs, &rhs, 1e-9));
    }

    #[test]
    fn se3_jacobians_match_finite_differences(a in twist()) {
        let jl = Se3::left_jacobian(&a);
        let jr = Se3::right_jacobian(&a);
        let t_inv = Se3::exp(&a).inverse();
        assert_jacobians!(Se3, Matrix6, Vector6, 6, a, t_inv, jl, jr, 1e-6);
        // Closed-form inverses, and the series definition J_l = sum ad^n/(n+1)!.
        prop_assert!((jl * Se3::left_jacobian_inverse(&a) - Matrix6::identity()).norm() < 1e-9);
        prop_assert!((jr * Se3::right_jacobian_inverse(&a) - Matrix6::identity()).norm() < 1e-9);
        let ad = Se3::ad(&a);
        let (mut sum, mut term) = (Matrix6::identity(), Matrix6::identity());
        for n in 1..60 {
            term = term * ad / (n as f64 + 1.0);
            sum += term;
        }
        prop_assert!((sum - jl).norm() < 1e-9 * (1.0 + jl.norm()));
    }

    #[test]
    fn so3_jacobians_match_finite_differences(phi in rotvec(3.0)) {
        let jl = so3::left_jacobian(&phi);
        let r_inv = so3::exp(&phi).inverse();
        let mut num = Matrix3::zeros();
        for k in 0..3 {
            let mut d = Vector3::zeros();
            d[k] = H;
            let lp = so3::log(&(so3::exp(&(phi + d)) * r_inv));
            let lm = so3::log(&(so3::exp(&(phi - d)) * r_inv));
            num.set_column(k, &((lp - lm) / (2.0 * H)));
        }
        prop_assert!((jl - num).norm() < 1e-6);
        prop_assert!((so3::log(&so3::exp(&phi)) - phi).norm() < 1e-10);
    }

    #[test]
    fn sim3_group_laws_and_round_trip(a in sim_twist(), b in sim_twist()) {
        let (x, y) = (Sim3::exp(&a), Sim3::exp(&b));
        prop_assert!((x.to_matrix() * y.to_matrix() - (x * y).to_matrix()).norm() < 1e-9);
        prop_assert!(sim3_close(&(x * x.inverse()), &Sim3::identity(), 1e-12));
        prop_assert!((x.log() - a).norm() < 1e-8, "{:?} vs {:?}", x.log(), a);
        let p = Vector3::new(1.0, 2.0, -3.0);
        prop_assert!(((x * y).transform_point(&p) - x.transform_point(&y.transform_point(&p))).norm() < 1e-9);
        // exp agrees with the matrix exponential of [[phi^ + sigma I, rho], [0, 0]].
        let mut m = Se3::hat(&a.fixed_rows::<6>(0).into_owned());
        for i in 0..3 { m[(i, i)] = a[6]; }
        prop_assert!((m.exp() - x.to_matrix()).norm() < 1e-8);
    }

    #[test]
    fn sim3_adjoint_and_jacobians(a in sim_twist(), b in sim_twist()) {
        let t = Sim3::exp(&a);
        let lhs = t * Sim3::exp(&b) * t.inverse();
        prop_assert!(sim3_close(&lhs, &Sim3::exp(&(t.adjoint() * b)), 1e-8));
        let jl = Sim3::left_jacobian(&a);
        let jr = Sim3::right_jacobian(&a);
        let t_inv = t.inverse();
        assert_jacobians!(Sim3, Matrix7, Vector7, 7, a, t_inv, jl, jr, 1e-5);
        let jli = Sim3::left_jacobian_inverse(&a).unwrap();
        prop_assert!((jl * jli - Matrix7::identity()).norm() < 1e-9);
    }
}

#[test]
fn sim3_with_unit_scale_is_se3() {
    let xi = Vector6::new(1.0, -2.0, 0.5, 0.2, 0.4, -0.1);
    let mut v = Vector7::zeros();
    v.fixed_rows_mut::<6>(0).copy_from(&xi);
    let s = Sim3::exp(&v);
    assert!((s.to_matrix() - Se3::exp(&xi).to_matrix()).norm() < 1e-12);
    let jl6 = Se3::left_jacobian(&xi);
    let jl7 = Sim3::left_jacobian(&v);
    assert!((jl7.fixed_view::<6, 6>(0, 0) - jl6).norm() < 1e-12);
}

#[test]
fn relative_pose_chains_keep_the_quaternion_unit() {
    // The coarse tracking stage's pattern, frame after frame: a prediction relative to the
    // last pose, then composed back onto it. Start from a quaternion a hair off unit norm (as
    // float noise leaves it) and run 60 frames of it.
    let q = nalgebra::Quaternion::new(0.9, 0.1, -0.3, 0.2).normalize() * (1.0 + 1e-12);
    let mut last = Se3::new(
        nalgebra::UnitQuaternion::new_unchecked(q),
        Vector3::new(0.1, 0.2, 0.3),
    );
    let step = Se3::exp(&Vector6::new(0.01, 0.0, 0.05, 0.001, 0.002, 0.0));
    for _ in 0..60 {
        let predicted = step.compose(&last);
        let relative = predicted.compose(&last.inverse());
        last = relative.compose(&last);
    }
    let n = last.rotation.quaternion().norm();
    assert!((n - 1.0).abs() < 1e-12, "quaternion norm {n}");
    // Rotating by the quaternion and by its matrix agree.
    let p = Vector3::new(1.0, -2.0, 5.0);
    assert!(
        (last.transform_point(&p) - (last.rotation_matrix() * p + last.translation)).norm() < 1e-9
    );
}
