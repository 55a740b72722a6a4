//! Tests of the metrics against hand computations and the reference values.

use super::*;
use crate::TrajPose;
use dkslam_geom::{Se3, Vector6};

fn traj(poses: Vec<Se3>, with_ts: bool) -> Trajectory {
    Trajectory::from_se3(
        poses
            .into_iter()
            .enumerate()
            .map(|(i, p)| (i as u64, with_ts.then_some(i as i64 * 100_000_000), p)),
    )
}

fn straight(n: usize, step: f64) -> Vec<Se3> {
    (0..n)
        .map(|i| Se3::exp(&Vector6::new(0.0, 0.0, i as f64 * step, 0.0, 0.0, 0.0)))
        .collect()
}

#[test]
fn stats_match_hand_computation() {
    let s = ErrorStats::of(&[3.0, 4.0, 1.0, 2.0]);
    assert_eq!(s.count, 4);
    assert!((s.rmse - (30.0f64 / 4.0).sqrt()).abs() < 1e-15);
    assert_eq!(s.mean, 2.5);
    assert_eq!(s.median, 2.5);
    assert_eq!(s.min, 1.0);
    assert_eq!(s.max, 4.0);
    assert!((s.std - 1.25f64.sqrt()).abs() < 1e-15);
}

#[test]
fn association_follows_evo() {
    let gt = traj(straight(10, 1.0), true);
    let mut est = traj(straight(4, 1.0), true);
    // 5 ms and 20 ms off: the first associates, the second not.
    est.poses[0].timestamp_ns = Some(5_000_000);
    est.poses[1].timestamp_ns = Some(120_000_000);
    let p = associate(&gt, &est, Association::default()).unwrap();
    assert_eq!(p.est_index, vec![0, 2, 3]);
    assert_eq!(p.gt_index, vec![0, 2, 3]);
    let none = traj(straight(3, 1.0), false);
    assert!(associate(&gt, &none, Association::default()).is_err());
    let mut far = est.clone();
    for q in &mut far.poses {
        q.timestamp_ns = q.timestamp_ns.map(|t| t + 10_000_000_000);
    }
    let e = associate(&gt, &far, Association::default()).unwrap_err();
    assert!(
        e.to_string().contains("no timestamps could be associated"),
        "{e}"
    );
}

#[test]
fn frame_association_refuses_length_mismatch() {
    let gt = traj(straight(10, 1.0), false);
    let est = traj(straight(9, 1.0), false);
    let e = associate(&gt, &est, Association::Frame).unwrap_err();
    assert!(
        e.to_string().contains("one line per ground-truth frame"),
        "{e}"
    );
}

#[test]
fn sim3_ate_removes_scale_and_se3_does_not() {
    let gt: Vec<Se3> = (0..20)
        .map(|i| {
            let f = i as f64 * 0.3;
            Se3::exp(&Vector6::new(
                f.sin() * 5.0,
                0.2 * f,
                f.cos() * 3.0,
                0.0,
                0.1 * f,
                0.0,
            ))
        })
        .collect();
    let g = Se3::exp(&Vector6::new(1.0, 2.0, 3.0, 0.3, -0.2, 0.1));
    let est: Vec<Se3> = gt
        .iter()
        .map(|p| {
            let mut q = g.compose(p);
            q.translation = g.rotation * (p.translation * 0.5) + g.translation;
            q
        })
        .collect();
    let p = associate(&traj(gt, true), &traj(est, true), Association::default()).unwrap();
    let sim = ate(&p, Some(AlignmentKind::Sim3)).unwrap();
    assert!(sim.stats.rmse < 1e-9, "{}", sim.stats.rmse);
    assert!((sim.scale - 2.0).abs() < 1e-9);
    let se = ate(&p, Some(AlignmentKind::Se3)).unwrap();
    assert!(se.stats.rmse > 0.5);
}

#[test]
fn rpe_of_constant_drift() {
    // The estimate moves 1.1 m per frame where the ground truth moves 1 m.
    let gt = traj(straight(11, 1.0), true);
    let est = traj(straight(11, 1.1), true);
    let p = associate(&gt, &est, Association::default()).unwrap();
    let r = rpe(&p, Delta::Frames(1), None, false).unwrap();
    assert_eq!(r.id_pairs.len(), 10);
    assert!((r.trans.mean - 0.1).abs() < 1e-12);
    assert!(r.rot_deg.max < 1e-9);
    let r = rpe(&p, Delta::Meters(2.0), None, false).unwrap();
    // Path on the estimate from frame 0: 2.2 m accumulate at frames 2, 4, 6, 8, 10.
    assert_eq!(r.id_pairs, vec![(0, 2), (2, 4), (4, 6), (6, 8), (8, 10)]);
    assert!((r.trans.mean - 0.2).abs() < 1e-12);
    assert!(rpe(&p, Delta::Meters(100.0), None, false).is_err());
    assert!(rpe(&p, Delta::Frames(0), None, false).is_err());
}

#[test]
fn kitti_segments_follow_the_devkit() {
    // 1 m per frame, 1000 frames; the estimate drifts 1 % in length.
    let n = 1000;
    let gt = traj(straight(n, 1.0), false);
    let est = traj(straight(n, 1.01), false);
    let r = kitti_odometry(&gt, &est, None).unwrap();
    // A segment of length L from frame f ends at f + L + 1 (first frame strictly farther),
    // so its error is 0.01 * (L + 1) / L.
    let mut expected = Vec::new();
    for f in (0..n).step_by(10) {
        for len in KITTI_SEGMENT_LENGTHS_M {
            if f + len as usize + 1 < n {
                expected.push(0.01 * (len + 1.0) / len);
            }
        }
    }
    let expected = expected.iter().sum::<f64>() / expected.len() as f64 * 100.0;
    assert!(
        (r.t_rel_percent - expected).abs() < 1e-9,
        "{} vs {expected}",
        r.t_rel_percent
    );
    assert!(r.r_rel_deg_per_100m.abs() < 1e-9);
    // Segment of 100 m from frame 0 ends at the first frame with dist > 100: frame 101.
    let s0 = r.segments[0];
    assert_eq!(
        (s0.first_frame, s0.last_frame, s0.length_m),
        (0, 101, 100.0)
    );
    // A start at frame 190 has only lengths up to 800 m if 190 + 801 < 1000.
    let count_800 = r.segments.iter().filter(|s| s.length_m == 800.0).count();
    assert_eq!(
        count_800,
        (0..n).step_by(10).filter(|f| f + 801 < n).count()
    );
    assert_eq!(r.per_length.len(), 8);
    // With Sim(3) alignment the scale drift is removed.
    let r = kitti_odometry(&gt, &est, Some(AlignmentKind::Sim3)).unwrap();
    assert!(r.t_rel_percent < 1e-9);
}

#[test]
fn short_segments_measure_the_drift_of_short_drives() {
    // 60 frames of 1 m: too short for the devkit, long enough for 10..50 m segments.
    let gt = traj(straight(60, 1.0), false);
    let est = traj(straight(60, 1.02), false);
    assert!(kitti_odometry(&gt, &est, None).unwrap().segments.is_empty());
    let r = kitti_odometry_lengths(&gt, &est, None, &SHORT_SEGMENT_LENGTHS_M).unwrap();
    let mut expected = Vec::new();
    for f in (0..60).step_by(10) {
        for len in SHORT_SEGMENT_LENGTHS_M {
            if f + len as usize + 1 < 60 {
                expected.push(0.02 * (len + 1.0) / len);
            }
        }
    }
    assert_eq!(r.segments.len(), expected.len());
    let expected = expected.iter().sum::<f64>() / expected.len() as f64 * 100.0;
    assert!(
        (r.t_rel_percent - expected).abs() < 1e-9,
        "{}",
        r.t_rel_percent
    );
    assert_eq!(r.per_length.len(), 5);
    for bad in [&[][..], &[10.0, 0.0][..], &[f64::NAN][..], &[-5.0][..]] {
        assert!(matches!(
            kitti_odometry_lengths(&gt, &est, None, bad),
            Err(DataError::Invalid(_))
        ));
    }
}

#[test]
fn kitti_rejects_unordered_ground_truth() {
    let mut gt = traj(straight(20, 1.0), false);
    gt.poses.swap(3, 4);
    let est = traj(straight(20, 1.0), false);
    assert!(kitti_odometry(&gt, &est, None).is_err());
    let _unused: Option<TrajPose> = None;
}
