//! Unit tests of the tracker's state between frames.

use super::*;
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
