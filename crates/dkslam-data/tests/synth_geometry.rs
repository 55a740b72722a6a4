//! Geometry of the synthetic renderer: rendered points land where the camera model projects
//! them, pure rotations are homographies `K R K^-1`, and written sequences load through the
//! dataset readers with exact ground truth and loop ground truth.

#![allow(clippy::unwrap_used)] // Test code: a failed unwrap is a failed test.

use dkslam_data::dataset::{Dataset, EurocMav, KittiOdometry};
use dkslam_data::metrics::{self, Association};
use dkslam_data::synth::paths::look_along;
use dkslam_data::synth::{
    self, Face, Layouts, Material, Preset, Renderer, Scene, Sequence, SequenceSpec, TextureSet,
};
use dkslam_geom::{
    AlignmentKind, Distortion, PinholeCamera, Se3, UnitQuaternion, Vector2, Vector3,
};

fn camera(w: u32, h: u32) -> PinholeCamera {
    PinholeCamera::new(
        0.78 * w as f64,
        0.78 * w as f64,
        (w as f64 - 1.0) / 2.0,
        (h as f64 - 1.0) / 2.0,
        w,
        h,
        Distortion::None,
    )
    .unwrap()
}

#[test]
fn a_rendered_point_lands_at_its_projection() {
    let cam = camera(160, 120);
    let textures = TextureSet::new(3, 64);
    let renderer = Renderer::new(cam, &textures);
    let mut worst: f64 = 0.0;
    for k in 0..12 {
        let f = k as f64;
        let world_from_cam = Se3::new(
            UnitQuaternion::from_euler_angles(0.3 * f.sin(), 0.7 * f.cos(), 0.2 * f),
            Vector3::new(f, -0.5 * f, 2.0 - f),
        );
        // A point in front of the camera, anywhere in the image.
        let p_cam = Vector3::new(0.9 * (1.3 * f).sin(), 0.6 * (0.7 * f).cos(), 4.0 + f % 5.0);
        let p_world = world_from_cam.transform_point(&p_cam);
        // A small square around it, parallel to the image plane and turned in it, so that the
        // pixel-centre coverage errors of its edges average out over the rows.
        let a = 0.08 * p_cam.z;
        let turn = 0.5 + 0.1 * f;
        let ex = world_from_cam.transform_vector(&Vector3::new(turn.cos(), turn.sin(), 0.0)) * a;
        let ey = world_from_cam.transform_vector(&Vector3::new(-turn.sin(), turn.cos(), 0.0)) * a;
        let scene = Scene {
            faces: vec![Face {
                corners: [
                    p_world - ex - ey,
                    p_world + ex - ey,
                    p_world + ex + ey,
                    p_world - ex + ey,
                ],
                material: Material::Plain,
                albedo: 1.0,
                uv_offset: [0.0, 0.0],
                two_sided: true,
            }],
            light_dir: Vector3::new(0.0, -1.0, 0.0),
            ambient: 1.0,
            sky: None,
        };
        let img = renderer.radiance(&scene, &world_from_cam);
        let (mut sx, mut sy, mut n) = (0.0, 0.0, 0.0);
        for (i, v) in img.iter().enumerate() {
            if *v > 0.25 {
                sx += (i % 160) as f64;
                sy += (i / 160) as f64;
                n += 1.0;
            }
        }
        assert!(n > 50.0, "square not visible in view {k}");
        let expected = cam.project(&p_cam).unwrap();
        let err = (Vector2::new(sx / n, sy / n) - expected).norm();
        worst = worst.max(err);
        assert!(
            err < 0.5,
            "view {k}: rendered centre {:.3},{:.3} vs projection {expected:?}: {err:.3} px",
            sx / n,
            sy / n
        );
    }
    eprintln!("worst rendered-vs-projected error: {worst:.3} px");
}

fn bilinear(img: &[f32], w: usize, x: f64, y: f64) -> f32 {
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let at = |xx: usize, yy: usize| img[yy * w + xx];
    let top = at(x0, y0) * (1.0 - fx) + at(x0 + 1, y0) * fx;
    let bot = at(x0, y0 + 1) * (1.0 - fx) + at(x0 + 1, y0 + 1) * fx;
    top * (1.0 - fy) + bot * fy
}

#[test]
fn pure_rotation_is_the_homography_k_r_k_inv() {
    let (w, h) = (160usize, 120usize);
    let cam = camera(w as u32, h as u32);
    let seq = Sequence::new(&SequenceSpec {
        frames: Some(1),
        texture_size: 128,
        ..SequenceSpec::new(Preset::CityLoop)
    })
    .unwrap();
    let textures = seq.textures();
    let renderer = Renderer::new(cam, &textures);
    let pose1 = look_along(
        Vector3::new(0.0, 0.0, 5.0),
        Vector3::new(0.1, 0.0, 1.0),
        0.0,
    );
    let rot = UnitQuaternion::from_euler_angles(0.03, 0.12, -0.05);
    let pose2 = Se3::new(pose1.rotation * rot, pose1.translation);
    let img1 = renderer.radiance(&seq.scene, &pose1);
    let img2 = renderer.radiance(&seq.scene, &pose2);
    // x2 ~ K R21 K^-1 x1 with R21 = cam2_from_world * world_from_cam1 (rotation only).
    let r21 = (pose2.rotation.inverse() * pose1.rotation)
        .to_rotation_matrix()
        .into_inner();
    let k = cam.k_matrix();
    let hom = k * r21 * k.try_inverse().unwrap();
    let (mut err_h, mut err_id, mut n) = (0.0f64, 0.0f64, 0usize);
    for y in 4..h - 4 {
        for x in 4..w - 4 {
            let p = hom * Vector3::new(x as f64, y as f64, 1.0);
            let (u, v) = (p.x / p.z, p.y / p.z);
            if u < 2.0 || v < 2.0 || u > (w - 3) as f64 || v > (h - 3) as f64 {
                continue;
            }
            let a = img1[y * w + x];
            err_h += (a - bilinear(&img2, w, u, v)).abs() as f64;
            err_id += (a - img2[y * w + x]).abs() as f64;
            n += 1;
        }
    }
    assert!(n > w * h / 2, "too little overlap: {n}");
    let (err_h, err_id) = (err_h / n as f64, err_id / n as f64);
    eprintln!("mean |I1 - I2(H x)| = {err_h:.4}, with the identity instead of H: {err_id:.4}");
    assert!(err_h < 0.02, "homography residual {err_h}");
    assert!(
        err_id > 4.0 * err_h,
        "the test must be able to fail: identity {err_id} vs H {err_h}"
    );
}

#[test]
fn written_city_loop_loads_through_the_readers_with_exact_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let spec = SequenceSpec {
        frames: Some(12),
        width: 96,
        height: 72,
        texture_size: 64,
        ..SequenceSpec::new(Preset::CityLoop)
    };
    let seq = Sequence::new(&spec).unwrap();
    let written = synth::write_sequence(&seq, dir.path(), Layouts::default(), |_, _| {}).unwrap();
    assert_eq!(written.frames, 12);
    let kitti = KittiOdometry::open(dir.path()).unwrap();
    assert_eq!(kitti.len(), 12);
    assert_eq!(kitti.camera().width, 96);
    assert!((kitti.camera().fx - seq.camera.fx).abs() < 1e-6);
    let gt = kitti.ground_truth().unwrap();
    let img = kitti.frame(5).unwrap().load_gray().unwrap();
    assert_eq!(img.dimensions(), (96, 72));
    // The ground truth against itself: zero error.
    let pairs = metrics::associate(gt, gt, Association::Frame).unwrap();
    let ate = metrics::ate(&pairs, Some(AlignmentKind::Sim3)).unwrap();
    assert!(ate.stats.rmse < 1e-9, "{}", ate.stats.rmse);
    // And it is the renderer's pose to the printed precision.
    for (p, q) in gt.poses.iter().zip(&seq.poses) {
        assert!((p.world_from_cam - q.to_matrix()).norm() < 1e-9);
    }
    let euroc = EurocMav::open(dir.path()).unwrap();
    assert_eq!(euroc.len(), 12);
    let egt = euroc.ground_truth().unwrap();
    assert_eq!(egt.len(), 12);
    assert!((egt.poses[7].world_from_cam - seq.poses[7].to_matrix()).norm() < 1e-9);
    assert_eq!(
        euroc.frame(7).unwrap().load_gray().unwrap(),
        img_at(&kitti, 7)
    );
    assert!(dir.path().join("loops.txt").is_file());
}

fn img_at(k: &KittiOdometry, i: usize) -> image::GrayImage {
    k.frame(i).unwrap().load_gray().unwrap()
}

#[test]
fn city_loop_ground_truth_revisits_the_first_lap() {
    let seq = Sequence::new(&SequenceSpec::new(Preset::CityLoop)).unwrap();
    assert_eq!(seq.len(), 400);
    let gt = seq.ground_truth();
    let lap = gt.path_length() / 2.0;
    assert!((lap - 200.0).abs() < 10.0, "lap length {lap}");
    let pairs = seq.loop_pairs();
    assert!(!pairs.is_empty());
    // Every loop pair is a whole number of laps (200 frames) apart, +-10 frames.
    for &(q, r) in &pairs {
        let laps = ((q - r) as f64 / 200.0).round();
        assert!(laps >= 1.0, "({q}, {r})");
        assert!(((q - r) as f64 - 200.0 * laps).abs() <= 10.0, "({q}, {r})");
    }
    // Most of the second lap has a loop partner.
    let queries: std::collections::BTreeSet<usize> = pairs.iter().map(|p| p.0).collect();
    assert!(queries.len() > 150, "{} queries with loops", queries.len());
}
