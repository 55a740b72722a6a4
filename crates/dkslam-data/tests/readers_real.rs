//! The dataset readers on the real snippets under `../shared/data` (KITTI 06, EuRoC V1_01).
//!
//! When the folder is absent the tests print why and pass, except when the `CI` environment
//! variable is set: there the data must be present and its absence fails the test.

#![allow(clippy::unwrap_used)] // Test code: a failed unwrap is a failed test.

use std::path::{Path, PathBuf};

use dkslam_data::{Dataset, EurocMav, KittiOdometry};
use dkslam_geom::Distortion;

/// `../shared/data` relative to the project root, or `None` (with a message) when absent.
fn shared_data() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    if dir.is_dir() {
        return Some(dir);
    }
    if std::env::var_os("CI").is_some() {
        panic!(
            "shared test data not found at {} (required when CI is set)",
            dir.display()
        );
    }
    eprintln!(
        "skipping: shared test data not found at {} (set CI=1 to make this an error)",
        dir.display()
    );
    None
}

#[test]
fn kitti_06_first51() {
    let Some(data) = shared_data() else { return };
    let seq = KittiOdometry::open(data.join("kitti/06-first51")).unwrap();
    assert_eq!(seq.name(), "kitti/06-first51");
    assert_eq!(seq.len(), 51);
    let cam = seq.camera();
    assert_eq!(
        (cam.fx, cam.fy, cam.cx, cam.cy),
        (707.0912, 707.0912, 601.8873, 183.1104)
    );
    assert_eq!((cam.width, cam.height), (1226, 370));
    assert_eq!(cam.distortion, Distortion::None);

    let first = seq.frame(0).unwrap();
    assert_eq!(first.timestamp_ns, 0);
    assert!(first.path.ends_with("image_0/000000.png"));
    let f1 = seq.frame(1).unwrap();
    assert_eq!(f1.timestamp_ns, 104_498_900);
    assert!(seq.frame(51).is_none());
    assert_eq!(seq.frames().count(), 51);

    let gt = seq.ground_truth().unwrap();
    assert_eq!(gt.len(), 51);
    assert!((gt.poses[1].position().z - 1.198998).abs() < 1e-9);
    assert_eq!(gt.poses[1].timestamp_ns, Some(104_498_900));
    assert!(seq.ground_truth_path().unwrap().ends_with("poses.txt"));

    let image = seq.frame(50).unwrap().load_gray().unwrap();
    assert_eq!(image.dimensions(), (1226, 370));
    // A real street scene: neither constant nor saturated.
    let (min, max) = image
        .pixels()
        .fold((255u8, 0u8), |(lo, hi), p| (lo.min(p.0[0]), hi.max(p.0[0])));
    assert!(max - min > 100, "{min}..{max}");
}

#[test]
fn euroc_v101_micro_static() {
    let Some(data) = shared_data() else { return };
    let root = data.join("euroc/V1_01-micro-static");
    let seq = EurocMav::open(&root).unwrap();
    assert_eq!(seq.name(), "euroc/V1_01-micro-static");
    assert_eq!(seq.len(), 95);
    let cam = seq.camera();
    assert_eq!(
        (cam.fx, cam.fy, cam.cx, cam.cy),
        (458.654, 457.296, 367.215, 248.375)
    );
    assert_eq!((cam.width, cam.height), (752, 480));
    assert_eq!(
        cam.distortion,
        Distortion::RadTan {
            k1: -0.28340811,
            k2: 0.07395907,
            p1: 0.00019359,
            p2: 1.76187114e-05,
            k3: 0.0,
        }
    );
    let t_bs = seq.body_from_cam().to_matrix();
    assert!((t_bs[(0, 3)] + 0.0216401454975).abs() < 1e-12);
    assert!((t_bs[(1, 0)] - 0.999557249008).abs() < 1e-8);
    assert_eq!(seq.rate_hz(), Some(20.0));
    assert_eq!(
        seq.frame(0).unwrap().timestamp_ns,
        1_403_715_273_262_142_976
    );
    // The snippet has no body ground truth, only the camera poses in TUM format.
    assert!(seq.ground_truth().is_none());

    // The same sequence opened at mav0.
    assert_eq!(EurocMav::open(root.join("mav0")).unwrap().len(), 95);

    let seq = seq
        .with_ground_truth_tum(root.join("cam0_groundtruth_tum.txt"))
        .unwrap();
    let gt = seq.ground_truth().unwrap();
    assert_eq!(gt.len(), 95);
    // The ground truth was written at the camera timestamps (to float precision).
    for (pose, frame) in gt.poses.iter().zip(seq.frames()) {
        let dt = pose.timestamp_ns.unwrap() - frame.timestamp_ns;
        assert!(dt.abs() < 1_000, "frame {}: {dt} ns", frame.index);
    }
    // The drone sits still: 1.7 cm of motion in total.
    let spread = (gt.poses[94].position() - gt.poses[0].position()).norm();
    assert!(spread < 0.05, "{spread}");

    let image = seq.frame(94).unwrap().load_gray().unwrap();
    assert_eq!(image.dimensions(), (752, 480));
}
