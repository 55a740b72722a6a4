//! Bundle adjustment end to end: synthetic recovery, fixed variables, robust kernels and
//! outliers, degenerate input, thread determinism, pose-only refinement, BAL files.

mod common;

use common::shared_data;

use dkslam_ba::synthetic::{generate, SyntheticModel, SyntheticSpec};
use dkslam_ba::{
    io, optimize_pose, solve, BaOptions, BaProblem, Camera, CameraIndex, Gauge, Intrinsics,
    PointIndex, PoseMatch, PoseOnlyOptions, RobustKernel, Termination,
};
use dkslam_geom::rng::SplitMix64;
use dkslam_geom::{Se3, Vector6};
use nalgebra::{Vector2, Vector3};

fn rotation_error(a: &Se3, b: &Se3) -> f64 {
    a.rotation.angle_to(&b.rotation)
}

#[test]
fn a_synthetic_problem_recovers_the_true_cameras_and_points_to_noise_level() {
    let spec = sized(12, 1500);
    let mut s = generate(&spec);
    let truth_cost = s.truth.squared_cost();
    let options = BaOptions {
        gauge: Gauge::FixFirstTwoPoses,
        ..Default::default()
    };
    let report = solve(&mut s.problem, &options).expect("solves");
    assert!(report.termination.is_converged(), "{report:?}");
    assert!(report.is_usable());
    // Least squares fits some of the noise: with m residuals and n free parameters the
    // optimum's expected cost is (1 - n/m) times the truth's.
    let m = 2.0 * s.problem.observations.len() as f64;
    let n = 6.0 * (spec.cameras - 2) as f64 + 3.0 * s.problem.points.len() as f64;
    let ratio = report.final_cost / truth_cost;
    assert!(
        (ratio - (1.0 - n / m)).abs() < 0.05,
        "cost ratio {ratio}, expected {}",
        1.0 - n / m
    );
    assert!(report.initial_cost > 3.0 * truth_cost, "{report:?}");
    // The gauge (two fixed cameras 0.5 m apart, points 6-14 m away) lets the error grow
    // towards the far end: bound the mean and the worst camera.
    let mut sum = 0.0;
    for (i, (c, t)) in s.problem.cameras.iter().zip(&s.truth.cameras).enumerate() {
        let dc = (c.center_in_world() - t.center_in_world()).norm();
        let dr = rotation_error(&c.cam_from_world, &t.cam_from_world);
        sum += dc;
        assert!(dc < 0.06, "camera {i}: centre error {dc} m");
        assert!(dr < 3e-3, "camera {i}: rotation error {dr} rad");
    }
    let mean = sum / s.problem.cameras.len() as f64;
    assert!(mean < 0.02, "mean centre error {mean} m");
    // Points: the error relative to each point's own triangulation uncertainty (information
    // J^T J of its observations at the truth, 1 px noise) is chi-square with 3 degrees of
    // freedom when only the point is uncertain; camera errors add a little.
    let mut info = vec![nalgebra::Matrix3::<f64>::zeros(); s.truth.points.len()];
    for o in &s.truth.observations {
        let j = dkslam_ba::reprojection_jacobians(
            &s.truth.cameras[o.camera.0],
            &s.truth.points[o.point.0].point_in_world,
            &o.pixel,
        )
        .expect("projectable");
        info[o.point.0] += j.point.transpose() * j.point;
    }
    let mahalanobis = s
        .problem
        .points
        .iter()
        .zip(&s.truth.points)
        .zip(&info)
        .map(|((a, b), w)| {
            let e = a.point_in_world - b.point_in_world;
            (e.transpose() * w * e)[0]
        })
        .sum::<f64>()
        / s.problem.points.len() as f64;
    assert!(
        mahalanobis < 6.0,
        "mean squared Mahalanobis point error {mahalanobis}"
    );
}

#[test]
fn bal_model_with_intrinsics_converges_to_the_noise_floor() {
    let spec = SyntheticSpec {
        model: SyntheticModel::Bal,
        ..sized(8, 800)
    };
    let mut s = generate(&spec);
    let truth_cost = s.truth.squared_cost();
    let report = solve(&mut s.problem, &BaOptions::default()).expect("solves");
    assert!(report.is_usable(), "{report:?}");
    assert!(
        report.final_cost <= truth_cost * 1.0001,
        "{report:?} truth {truth_cost}"
    );
    assert_eq!(report.reduced_dimension, 8 * 9);
}

#[test]
fn fixed_cameras_and_points_stay_bit_identical() {
    let mut s = generate(&sized(8, 500));
    for c in [0, 3, 5] {
        s.problem.cameras[c].pose_fixed = true;
    }
    for p in (0..s.problem.points.len()).step_by(7) {
        s.problem.points[p].fixed = true;
    }
    let before = s.problem.clone();
    let report = solve(&mut s.problem, &BaOptions::default()).expect("solves");
    assert!(report.successful_iterations > 0);
    for c in [0, 3, 5] {
        assert_eq!(before.cameras[c], s.problem.cameras[c]);
    }
    assert_ne!(before.cameras[4], s.problem.cameras[4]);
    for p in (0..s.problem.points.len()).step_by(7) {
        assert_eq!(before.points[p], s.problem.points[p]);
    }
    assert_ne!(before.points[1], s.problem.points[1]);
}

#[test]
fn outliers_are_down_weighted_by_the_kernel_and_marked() {
    let spec = SyntheticSpec {
        outlier_fraction: 0.05,
        ..sized(10, 1000)
    };
    let clean = {
        let mut s = generate(&SyntheticSpec {
            outlier_fraction: 0.0,
            ..spec
        });
        solve(
            &mut s.problem,
            &BaOptions {
                gauge: Gauge::FixFirstTwoPoses,
                ..Default::default()
            },
        )
        .expect("solves");
        s.problem
    };
    let mut s = generate(&spec);
    assert!(s.outliers.len() > 100);
    let options = BaOptions {
        kernel: RobustKernel::Cauchy { c: 2.0 },
        gauge: Gauge::FixFirstTwoPoses,
        max_iterations: 100,
        ..Default::default()
    };
    let report = solve(&mut s.problem, &options).expect("solves");
    assert!(report.is_usable(), "{report:?}");
    let truth: std::collections::BTreeSet<usize> = s.outliers.iter().copied().collect();
    let marked: std::collections::BTreeSet<usize> = report.outliers.iter().copied().collect();
    let found = truth.intersection(&marked).count();
    // Some random pixels land near the true projection by chance and are not outliers.
    assert!(
        found as f64 > 0.9 * truth.len() as f64,
        "{found} of {}",
        truth.len()
    );
    // About 5 % of the inliers exceed the 95 % chi-square threshold by chance.
    let false_marks = marked.difference(&truth).count();
    let inliers = s.problem.observations.len() - truth.len();
    assert!(
        (false_marks as f64) < 0.07 * inliers as f64,
        "{false_marks} of {inliers}"
    );
    // Cameras end close to the outlier-free solution.
    for (c, t) in s.problem.cameras.iter().zip(&clean.cameras) {
        assert!((c.center_in_world() - t.center_in_world()).norm() < 0.05);
    }
}

#[test]
fn results_are_identical_with_one_and_two_threads() {
    let spec = SyntheticSpec {
        model: SyntheticModel::Bal,
        ..sized(10, 2000)
    };
    let mut a = generate(&spec).problem;
    let mut b = a.clone();
    let solve_on = |problem: &mut BaProblem, threads: usize| {
        let options = BaOptions {
            threads,
            ..Default::default()
        };
        solve(problem, &options).expect("solves")
    };
    let ra = solve_on(&mut a, 1);
    let rb = solve_on(&mut b, 2);
    assert_eq!(ra.final_cost.to_bits(), rb.final_cost.to_bits());
    assert_eq!(ra.iterations, rb.iterations);
    assert_eq!(a, b);
}

/// The default synthetic problem with `cameras` cameras and `points` points.
fn sized(cameras: usize, points: usize) -> SyntheticSpec {
    SyntheticSpec {
        cameras,
        points,
        ..Default::default()
    }
}

fn pinhole() -> Intrinsics {
    Intrinsics::Pinhole {
        fx: 500.0,
        fy: 500.0,
        cx: 320.0,
        cy: 240.0,
    }
}

#[test]
fn degenerate_input_gives_a_report_or_an_error_never_a_panic() {
    // No observations at all.
    let mut p = BaProblem::new();
    p.add_camera(Camera::new(Se3::identity(), pinhole()));
    p.add_point(Vector3::new(0.0, 0.0, 5.0));
    let r = solve(&mut p, &BaOptions::default()).expect("empty is fine");
    assert_eq!(r.termination, Termination::NoVariables);
    assert!(r.is_usable());

    // A point seen once by a fixed camera: its depth is unobservable, damping keeps it finite.
    let mut p = BaProblem::new();
    let c = p.add_camera(Camera::new(Se3::identity(), pinhole()).fixed());
    let x = p.add_point(Vector3::new(0.1, 0.0, 5.0));
    p.add_observation(c, x, Vector2::new(335.0, 242.0));
    let r = solve(&mut p, &BaOptions::default()).expect("solves");
    assert!(r.is_usable(), "{r:?}");
    assert!(p.points[0].point_in_world.iter().all(|v| v.is_finite()));
    assert!(r.final_cost < 1e-6, "{r:?}");

    // A point behind the camera is reported, not used.
    let mut p = BaProblem::new();
    let c = p.add_camera(Camera::new(Se3::identity(), pinhole()).fixed());
    let x = p.add_point(Vector3::new(0.0, 0.0, -5.0));
    p.add_observation(c, x, Vector2::new(320.0, 240.0));
    let r = solve(&mut p, &BaOptions::default()).expect("solves");
    assert_eq!(r.invalid_observations, 1);

    // NaN and bad indices are errors that name what is wrong.
    let mut p = BaProblem::new();
    let c = p.add_camera(Camera::new(Se3::identity(), pinhole()));
    let x = p.add_point(Vector3::new(0.0, f64::NAN, 5.0));
    p.add_observation(c, x, Vector2::new(320.0, 240.0));
    let e = solve(&mut p, &BaOptions::default())
        .expect_err("NaN")
        .to_string();
    assert!(e.contains("point 0"), "{e}");
    p.points[0].point_in_world.y = 0.0;
    p.add_observation(CameraIndex(4), PointIndex(0), Vector2::zeros());
    let e = solve(&mut p, &BaOptions::default())
        .expect_err("index")
        .to_string();
    assert!(e.contains("camera 4"), "{e}");

    // Invalid options and impossible gauges are errors too.
    let mut p = generate(&sized(3, 50)).problem;
    let bad = BaOptions {
        function_tolerance: -1.0,
        ..Default::default()
    };
    assert!(solve(&mut p, &bad)
        .expect_err("bad option")
        .to_string()
        .contains("function_tolerance"));
    p.points[0].fixed = true;
    let g = BaOptions {
        gauge: Gauge::FixFirstPoseAndScale,
        ..Default::default()
    };
    assert!(solve(&mut p, &g).is_err());
}

#[test]
fn the_scale_gauge_holds_the_first_baseline() {
    let mut s = generate(&sized(6, 400));
    let d0 =
        (s.problem.cameras[1].center_in_world() - s.problem.cameras[0].center_in_world()).norm();
    let c0 = s.problem.cameras[0];
    let options = BaOptions {
        gauge: Gauge::FixFirstPoseAndScale,
        ..Default::default()
    };
    let report = solve(&mut s.problem, &options).expect("solves");
    assert!(report.termination.is_converged(), "{report:?}");
    let d1 =
        (s.problem.cameras[1].center_in_world() - s.problem.cameras[0].center_in_world()).norm();
    assert!((d1 - d0).abs() < 1e-9 * d0, "{d0} -> {d1}");
    assert_eq!(s.problem.cameras[0], c0);
    assert!(report.final_cost <= s.truth.squared_cost() * 1.0001);
}

#[test]
fn the_hold_scale_gauge_holds_it_only_where_the_marks_leave_it_free() {
    let baseline = |p: &dkslam_ba::BaProblem, a: usize, b: usize| {
        (p.cameras[b].center_in_world() - p.cameras[a].center_in_world()).norm()
    };
    let options = BaOptions {
        gauge: Gauge::AsMarkedHoldScale,
        ..Default::default()
    };
    // Only camera 0 fixed: the scale is free, so its baseline to camera 1 is held.
    let mut s = generate(&sized(6, 400));
    s.problem.cameras[0].pose_fixed = true;
    let c0 = s.problem.cameras[0];
    let d0 = baseline(&s.problem, 0, 1);
    let report = solve(&mut s.problem, &options).expect("solves");
    assert!(report.termination.is_converged(), "{report:?}");
    let d1 = baseline(&s.problem, 0, 1);
    assert!((d1 - d0).abs() < 1e-9 * d0, "{d0} -> {d1}");
    assert_eq!(s.problem.cameras[0], c0);
    // Two cameras fixed fix the scale already: the same as AsMarked, no rescaling.
    let mut a = generate(&sized(6, 400));
    a.problem.cameras[0].pose_fixed = true;
    a.problem.cameras[3].pose_fixed = true;
    let mut b = a.problem.clone();
    solve(&mut a.problem, &options).expect("solves");
    solve(
        &mut b,
        &BaOptions {
            gauge: Gauge::AsMarked,
            ..Default::default()
        },
    )
    .expect("solves");
    assert_eq!(a.problem.cameras, b.cameras);
    assert_eq!(a.problem.points, b.points);
}

#[test]
fn pose_only_refinement_recovers_the_pose_and_rejects_outliers() {
    let mut rng = SplitMix64::new(7);
    let truth = Se3::exp(&Vector6::new(0.2, -0.1, 0.3, 0.05, -0.08, 0.02));
    let intr = pinhole();
    let mut matches = Vec::new();
    let mut outliers = Vec::new();
    while matches.len() < 500 {
        let pc = Vector3::new(
            rng.range(-4.0, 4.0),
            rng.range(-3.0, 3.0),
            rng.range(4.0, 20.0),
        );
        let Some(px) = dkslam_ba::project(&intr, &pc) else {
            continue;
        };
        if !(0.0..640.0).contains(&px.x) || !(0.0..480.0).contains(&px.y) {
            continue;
        }
        let outlier = rng.uniform() < 0.15;
        let pixel = if outlier {
            px + Vector2::new(rng.range(15.0, 60.0), rng.range(-60.0, -15.0))
        } else {
            px + Vector2::new(rng.normal(), rng.normal())
        };
        if outlier {
            outliers.push(matches.len());
        }
        matches.push(PoseMatch {
            point_in_world: truth.inverse().transform_point(&pc),
            pixel,
            information: 1.0,
        });
    }
    let start = Se3::exp(&Vector6::new(0.05, 0.04, -0.05, 0.01, 0.01, -0.01)) * truth;
    let r = optimize_pose(&intr, &start, &matches, &PoseOnlyOptions::default()).expect("solves");
    assert!(r.optimised);
    assert!(
        (r.cam_from_world.translation - truth.translation).norm() < 0.02,
        "{r:?}"
    );
    assert!(rotation_error(&r.cam_from_world, &truth) < 1e-3);
    for &k in &outliers {
        assert!(!r.inliers[k], "outlier {k} kept");
    }
    // About 5 % of the true inliers exceed the 95 % chi-square threshold by chance.
    assert!(
        r.num_inliers as f64 > 0.9 * (500 - outliers.len()) as f64,
        "{}",
        r.num_inliers
    );
    assert!(r.final_inlier_cost < r.initial_inlier_cost);

    let few = optimize_pose(&intr, &start, &matches[..2], &PoseOnlyOptions::default()).expect("ok");
    assert!(!few.optimised);
    assert_eq!(few.cam_from_world, start);
}

#[test]
fn the_tiny_dubrovnik_bal_problems_solve() {
    let Some(data) = shared_data() else { return };
    for name in ["dubrovnik-3-7-pre.txt", "dubrovnik-3-7-18-pre.txt"] {
        let mut p = io::read_bal(&data.join("bal").join(name)).expect("reads");
        let r = solve(&mut p, &BaOptions::default()).expect("solves");
        assert!(r.is_usable(), "{name}: {r:?}");
        assert!(r.final_cost < r.initial_cost, "{name}: {r:?}");
    }
}

#[test]
fn problem_49_7776_reaches_the_known_optimum() {
    let Some(data) = shared_data() else { return };
    let mut p = io::read_bal(&data.join("bal/problem-49-7776-pre.txt")).expect("reads");
    assert_eq!(
        (p.cameras.len(), p.points.len(), p.observations.len()),
        (49, 7776, 31843)
    );
    let r = solve(&mut p, &BaOptions::default()).expect("solves");
    assert!(r.is_usable(), "{r:?}");
    assert!(r.termination.is_converged(), "{r:?}");
    // Ceres' bundle_adjuster on this file: about 8.5e5 -> 1.0e4 (see docs/benchmarks.md).
    assert!(r.final_cost < 0.02 * r.initial_cost, "{r:?}");
}
