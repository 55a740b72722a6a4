//! Unit tests of the tracker's state between frames.

use super::*;
use crate::config::WeakTracking;
use dkslam_geom::Distortion;
use nalgebra::{UnitQuaternion, Vector3};

#[test]
fn a_scaled_correction_scales_the_motion_model() {
    let camera =
        PinholeCamera::new(500.0, 500.0, 320.0, 240.0, 640, 480, Distortion::None).expect("camera");
    let mut tracker = Tracker::new(TrackerConfig::default(), camera).expect("tracker");
    let mut home = Mapper::new().expect("mapper");
    let rotation = UnitQuaternion::from_euler_angles(0.01, 0.02, 0.0);
    tracker.velocity = Some(Se3::new(rotation, Vector3::new(0.1, 0.0, 0.5)));
    tracker.map_corrected(&mut home, 2.0);
    let v = tracker.velocity.expect("velocity kept");
    assert!((v.translation - Vector3::new(0.2, 0.0, 1.0)).norm() < 1e-12);
    assert!(v.rotation.angle_to(&rotation) < 1e-12);
    // A scale that is not a positive number leaves it alone.
    tracker.map_corrected(&mut home, f64::NAN);
    tracker.map_corrected(&mut home, 0.0);
    let w = tracker.velocity.expect("velocity kept");
    assert!((w.translation - v.translation).norm() < 1e-12);
}

#[test]
fn a_pose_found_again_far_from_the_prediction_is_refused() {
    let camera =
        PinholeCamera::new(500.0, 500.0, 320.0, 240.0, 640, 480, Distortion::None).expect("camera");
    let mut tracker = Tracker::new(TrackerConfig::default(), camera).expect("tracker");
    // 0.02 map units per frame forward; 9 frames since the last tracked one.
    tracker.velocity = Some(Se3::new(
        UnitQuaternion::identity(),
        Vector3::new(0.0, 0.0, -0.02),
    ));
    let predicted = Se3::new(UnitQuaternion::identity(), Vector3::new(0.0, 0.0, -0.18));
    let at = |z: f64| Se3::new(UnitQuaternion::identity(), Vector3::new(0.0, 0.0, z));
    // While tracking (no lost frame) nothing is refused.
    let jump = |t: &Tracker, pose: &Se3| {
        reloc::implausible_jump(t.lost_frames, t.velocity.as_ref(), pose, &predicted, 9.0)
    };
    assert!(jump(&tracker, &at(-5.0)).is_none());
    tracker.lost_frames = 9;
    // allowed: 3 * 9 * 0.02 + 0.05 = 0.59
    assert!(jump(&tracker, &at(-0.6)).is_none());
    match jump(&tracker, &at(-1.0)) {
        Some(LostReason::ImplausibleJump { jump, allowed }) => {
            assert!((jump - 0.82).abs() < 1e-9, "{jump}");
            assert!((allowed - 0.59).abs() < 1e-9, "{allowed}");
        }
        other => panic!("{other:?}"),
    }
    // Without a motion model there is no prediction to compare with.
    tracker.velocity = None;
    assert!(jump(&tracker, &at(-1.0)).is_none());
}

#[test]
fn localisation_needs_a_map_with_keyframes() {
    let camera =
        PinholeCamera::new(500.0, 500.0, 320.0, 240.0, 640, 480, Distortion::None).expect("camera");
    let e = match Tracker::localize_in(
        TrackerConfig::default(),
        camera,
        &Mapper::from_map(Map::new()),
    ) {
        Ok(_) => panic!("an empty map is refused"),
        Err(e) => e.to_string(),
    };
    assert!(e.contains("no keyframes"), "{e}");
    let t = Tracker::new(TrackerConfig::default(), camera).expect("tracker");
    assert!(!t.is_localization());
    assert_eq!(t.mode(), TrackerMode::Mapping);
    assert!(t.trajectory(&Mapper::new().expect("mapper")).is_empty());
}

#[test]
fn a_weak_frame_counts_only_with_enough_inliers_near_the_prediction() {
    let camera =
        PinholeCamera::new(500.0, 500.0, 320.0, 240.0, 640, 480, Distortion::None).expect("camera");
    let config = TrackerConfig {
        weak: WeakTracking {
            min_inliers: 15,
            max_translation_ratio: 0.5,
            max_rotation_deg: 1.0,
            relax_last_frame: false,
        },
        ..TrackerConfig::default()
    };
    let mut tracker = Tracker::new(config, camera).expect("tracker");
    // No motion model yet: never weak.
    let predicted = Se3::new(UnitQuaternion::identity(), Vector3::new(0.0, 0.0, -0.1));
    assert!(!tracker.is_weak_frame(7, 20, &predicted, &predicted, 1.0));
    // 0.1 map units a frame forward.
    tracker.velocity = Some(Se3::new(
        UnitQuaternion::identity(),
        Vector3::new(0.0, 0.0, -0.1),
    ));
    let at = |z: f64, yaw_deg: f64| {
        Se3::new(
            UnitQuaternion::from_euler_angles(0.0, yaw_deg.to_radians(), 0.0),
            Vector3::new(0.0, 0.0, z),
        )
    };
    // On the prediction: weak with 15 inliers or more, lost with fewer.
    assert!(tracker.is_weak_frame(7, 15, &predicted, &predicted, 1.0));
    assert!(!tracker.is_weak_frame(7, 14, &predicted, &predicted, 1.0));
    // The camera centre 0.04 from the prediction (0.4 of the step): weak; 0.06 (0.6): lost;
    // over 2 frames the step is 0.2, so 0.06 is 0.3 of it: weak.
    assert!(tracker.is_weak_frame(7, 20, &at(-0.14, 0.0), &predicted, 1.0));
    assert!(!tracker.is_weak_frame(7, 20, &at(-0.16, 0.0), &predicted, 1.0));
    assert!(tracker.is_weak_frame(7, 20, &at(-0.16, 0.0), &predicted, 2.0));
    // Turned 0.8 degrees from it: weak; 1.5 degrees: lost (the rotation alone also moves the
    // centre, 0.1 * sin(angle), well within the ratio).
    assert!(tracker.is_weak_frame(7, 20, &at(-0.1, 0.8), &predicted, 1.0));
    assert!(!tracker.is_weak_frame(7, 20, &at(-0.1, 1.5), &predicted, 1.0));
    // After a lost frame a weak frame does not recover tracking.
    tracker.lost_frames = 1;
    assert!(!tracker.is_weak_frame(7, 20, &predicted, &predicted, 1.0));
    // Off (min_inliers 0): never weak.
    tracker.lost_frames = 0;
    tracker.config.weak.min_inliers = 0;
    assert!(!tracker.is_weak_frame(7, 29, &predicted, &predicted, 1.0));
}

#[test]
fn weak_tracking_settings_out_of_range_are_refused_by_name() {
    let field = |c: TrackerConfig| match c.validate() {
        Err(TrackError::Config { field, reason }) => Some((field, reason)),
        _ => None,
    };
    let mut c = TrackerConfig::default();
    c.weak.min_inliers = 31;
    let (f, reason) = field(c).expect("refused");
    assert_eq!(f, "weak.min_inliers");
    assert!(reason.contains("31") && reason.contains("30"), "{reason}");
    c.weak.min_inliers = 30;
    assert!(c.validate().is_ok());
    c.weak.max_rotation_deg = f64::NAN;
    assert_eq!(field(c).map(|x| x.0), Some("weak.max_rotation_deg"));
    c.weak.max_rotation_deg = 1.0;
    c.weak.max_translation_ratio = -1.0;
    assert_eq!(field(c).map(|x| x.0), Some("weak.max_translation_ratio"));
    // From a file: an unknown key in [weak] is refused too.
    let e = TrackerConfig::from_toml("[weak]\nmin_inlier = 3\n", "t.toml").expect_err("unknown");
    assert!(format!("{e}").contains("t.toml"), "{e}");
}
