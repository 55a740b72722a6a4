//! Reads the real calibration files under `../shared/data` (KITTI 06, EuRoC V1_01).
//!
//! When the folder is absent the tests print why and pass, except when the `CI` environment
//! variable is set: there the data must be present and its absence fails the test.

#![allow(clippy::unwrap_used)] // Test code: a failed unwrap is a failed test.

use std::path::{Path, PathBuf};

use dkslam_geom::{Distortion, PinholeCamera, Vector2, Vector3};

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
fn kitti_06_calib() {
    let Some(data) = shared_data() else { return };
    let path = data.join("kitti/06-first51/calib.txt");
    let cam = PinholeCamera::from_kitti_calib(&path, 1226, 370).unwrap();
    assert_eq!(cam.fx, 707.0912);
    assert_eq!(cam.fy, 707.0912);
    assert_eq!(cam.cx, 601.8873);
    assert_eq!(cam.cy, 183.1104);
    assert_eq!((cam.width, cam.height), (1226, 370));
    assert_eq!(cam.distortion, Distortion::None);
    let k = cam.k_matrix();
    assert_eq!(k[(0, 2)], 601.8873);
    assert_eq!(k[(2, 2)], 1.0);
}

#[test]
fn euroc_v101_sensor_yaml() {
    let Some(data) = shared_data() else { return };
    let path = data.join("euroc/V1_01-micro-static/mav0/cam0/sensor.yaml");
    let info = PinholeCamera::from_euroc_sensor_yaml(&path).unwrap();
    let cam = info.camera;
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
    assert_eq!(info.rate_hz, Some(20.0));

    // T_BS as written in the file (the rotation is re-orthonormalised, so compare loosely).
    let m = info.body_from_cam.to_matrix();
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
            assert!(
                (m[(r, c)] - v).abs() < 1e-8,
                "T_BS[{r}][{c}] = {} vs {v}",
                m[(r, c)]
            );
        }
    }

    // The distorted camera round-trips every image corner.
    for (u, v) in [(0.0, 0.0), (751.0, 0.0), (0.0, 479.0), (751.0, 479.0)] {
        let px = Vector2::new(u, v);
        let back = cam.project(&(cam.unproject(&px) * 2.0)).unwrap();
        assert!((back - px).norm() < 1e-9, "{px:?} -> {back:?}");
    }
    assert!(cam.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
}
