//! The calibration and dataset readers on the real snippets under `../shared/data` (KITTI 06,
//! EuRoC V1_01).
//!
//! When the folder is absent the tests print why and pass, except when the `CI` environment
//! variable is set: there the data must be present and its absence fails the test (see
//! [`dkslam_data::testdata`]).

#![allow(clippy::unwrap_used)] // Test code: a failed unwrap is a failed test.

use dkslam_data::{calib, testdata, Dataset, EurocMav, KittiOdometry};
use dkslam_geom::{Distortion, PinholeCamera, Se3, Vector2, Vector3};

/// The `P0:` camera of KITTI 06 (`kitti/06-first51/calib.txt`, 1226x370 images).
fn assert_kitti_06_camera(cam: &PinholeCamera) {
    assert_eq!(
        (cam.fx, cam.fy, cam.cx, cam.cy),
        (707.0912, 707.0912, 601.8873, 183.1104)
    );
    assert_eq!((cam.width, cam.height), (1226, 370));
    assert_eq!(cam.distortion, Distortion::None);
}

/// `cam0` of EuRoC V1_01 (`mav0/cam0/sensor.yaml`).
fn assert_euroc_v101_camera(cam: &PinholeCamera) {
    assert_eq!(
        (cam.fx, cam.fy, cam.cx, cam.cy),
        (458.654, 457.296, 367.215, 248.375)
    );
    assert_eq!((cam.width, cam.height), (752, 480));
    assert!(matches!(cam.distortion, Distortion::RadTan { .. }));
    let radtan = [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0];
    assert_eq!(cam.distortion.coefficients(), radtan);
}

/// `T_BS` of EuRoC V1_01 `cam0` as written in `sensor.yaml`. The rotation block is
/// re-orthonormalised when read, so it is compared to 1e-8; the translation is kept exactly.
fn assert_euroc_v101_t_bs(body_from_cam: &Se3) {
    let m = body_from_cam.to_matrix();
    let want = [
        [
            0.0148655429818,
            -0.999880929698,
            0.00414029679422,
            -0.0216401454975,
        ],
        [
            0.999557249008,
            0.0149672133247,
            0.025715529948,
            -0.064676986768,
        ],
        [
            -0.0257744366974,
            0.00375618835797,
            0.999660727178,
            0.00981073058949,
        ],
        [0.0, 0.0, 0.0, 1.0],
    ];
    for (r, row) in want.iter().enumerate() {
        for (c, v) in row.iter().enumerate() {
            let tolerance = if c == 3 { 1e-12 } else { 1e-8 };
            assert!(
                (m[(r, c)] - v).abs() < tolerance,
                "T_BS[{r}][{c}] = {} vs {v}",
                m[(r, c)]
            );
        }
    }
}

#[test]
fn kitti_06_calib_txt() {
    let Some(data) = testdata::shared_data() else {
        return;
    };
    let path = data.join("kitti/06-first51/calib.txt");
    let cam = calib::read_kitti_calib(&path, 1226, 370).unwrap();
    assert_kitti_06_camera(&cam);
    let k = cam.k_matrix();
    assert_eq!(k[(0, 2)], 601.8873);
    assert_eq!(k[(2, 2)], 1.0);
}

/// The EuRoC snippet inside the shared data.
const EUROC_V101: &str = "euroc/V1_01-micro-static";

#[test]
fn euroc_v101_sensor_yaml() {
    let Some(root) = testdata::shared_data_at(EUROC_V101) else {
        return;
    };
    let info = calib::read_euroc_sensor_yaml(&root.join("mav0/cam0/sensor.yaml")).unwrap();
    let cam = info.camera;
    assert_euroc_v101_camera(&cam);
    assert_eq!(info.rate_hz, Some(20.0));
    assert_euroc_v101_t_bs(&info.body_from_cam);

    // The distorted camera round-trips every image corner.
    for (u, v) in [(0.0, 0.0), (751.0, 0.0), (0.0, 479.0), (751.0, 479.0)] {
        let px = Vector2::new(u, v);
        let back = cam.project(&(cam.unproject(&px) * 2.0)).unwrap();
        assert!((back - px).norm() < 1e-9, "{px:?} -> {back:?}");
    }
    assert!(cam.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
}

#[test]
fn kitti_06_first51() {
    let Some(data) = testdata::shared_data() else {
        return;
    };
    let seq = KittiOdometry::open(data.join("kitti/06-first51")).unwrap();
    assert_eq!(seq.name(), "kitti/06-first51");
    assert_eq!(seq.len(), 51);
    // The image size comes from the first image, the rest from calib.txt.
    assert_kitti_06_camera(seq.camera());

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
    let Some(root) = testdata::shared_data_at(EUROC_V101) else {
        return;
    };
    let seq = EurocMav::open(&root).unwrap();
    assert_eq!(seq.name(), "euroc/V1_01-micro-static");
    assert_eq!(seq.len(), 95);
    assert_euroc_v101_camera(seq.camera());
    assert_euroc_v101_t_bs(&seq.body_from_cam());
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
