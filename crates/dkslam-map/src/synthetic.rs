//! Seeded synthetic maps, for tests, benchmarks and fuzz seeds.
//!
//! A camera drives forward along `+z` (a keyframe every [`SyntheticMapSpec::step`] metres, with
//! a slow sway); each landmark is born in front of one keyframe at a random pixel and depth and
//! is observed, with pixel noise, by the following keyframes while it stays in the image, up to
//! a random track length. Every keyframe is filled up with unmatched keypoints to the requested
//! count; descriptors of one landmark differ by a few random bits between observations.

use dkslam_geom::rng::SplitMix64;
use dkslam_geom::{Distortion, PinholeCamera, Se3, UnitQuaternion};
use nalgebra::{Vector2, Vector3};

use crate::error::Result;
use crate::ids::KeyframeId;
use crate::keyframe::{Descriptor256, Keypoint, NewKeyframe, Pyramid};
use crate::map::Map;

/// What to generate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SyntheticMapSpec {
    /// Number of keyframes.
    pub keyframes: usize,
    /// Number of landmarks.
    pub landmarks: usize,
    /// Keypoints per keyframe (at least the observations it gets).
    pub keypoints_per_keyframe: usize,
    /// Track lengths are drawn uniformly from `2..=max_track_length` (then cut where the
    /// landmark leaves the image).
    pub max_track_length: usize,
    /// Length of the float descriptors (0: binary only).
    pub descriptor_dim: u16,
    /// Tracked frames recorded per keyframe.
    pub frames_per_keyframe: usize,
    /// Distance between keyframes, metres.
    pub step: f64,
    /// Pixel noise of the observations (uniform in `±noise_px`).
    pub noise_px: f64,
    /// Seed of everything random.
    pub seed: u64,
}

impl Default for SyntheticMapSpec {
    fn default() -> Self {
        Self {
            keyframes: 20,
            landmarks: 2000,
            keypoints_per_keyframe: 500,
            max_track_length: 6,
            descriptor_dim: 0,
            frames_per_keyframe: 3,
            step: 0.5,
            noise_px: 0.5,
            seed: 1,
        }
    }
}

/// The camera of the synthetic maps (640 x 480, f = 500 px, no distortion).
pub fn synthetic_camera() -> PinholeCamera {
    PinholeCamera {
        fx: 500.0,
        fy: 500.0,
        cx: 319.5,
        cy: 239.5,
        width: 640,
        height: 480,
        distortion: Distortion::None,
    }
}

/// The pose of synthetic keyframe `i`.
pub fn synthetic_pose(i: usize, step: f64) -> Se3 {
    let t = i as f64;
    let yaw = 0.05 * (t * 0.05).sin();
    Se3::new(
        UnitQuaternion::from_euler_angles(0.0, yaw, 0.0),
        Vector3::new(2.0 * (t * 0.02).sin(), 0.0, t * step),
    )
}

fn unit(rng: &mut SplitMix64) -> f64 {
    (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

/// Builds a map following `spec` (see the module docs). Deterministic in `spec`.
///
/// # Errors
/// Only if `spec` makes invalid keyframes (none with the defaults); map errors pass through.
pub fn synthetic_map(spec: &SyntheticMapSpec) -> Result<Map> {
    let camera = synthetic_camera();
    let pyramid = Pyramid::default();
    let mut rng = SplitMix64::new(spec.seed);
    let poses: Vec<Se3> = (0..spec.keyframes)
        .map(|i| synthetic_pose(i, spec.step))
        .collect();
    let cam_from_world: Vec<Se3> = poses.iter().map(Se3::inverse).collect();
    // Landmarks and their observations (keyframe index, pixel, level, descriptor).
    struct Track {
        point: Vector3<f64>,
        observations: Vec<(usize, Vector2<f64>, u8, Descriptor256)>,
    }
    let mut tracks = Vec::with_capacity(spec.landmarks);
    let mut per_kf = vec![0usize; spec.keyframes];
    for j in 0..spec.landmarks {
        if spec.keyframes == 0 {
            break;
        }
        let home = j * spec.keyframes / spec.landmarks.max(1);
        let pixel = Vector2::new(
            unit(&mut rng) * f64::from(camera.width - 1),
            unit(&mut rng) * f64::from(camera.height - 1),
        );
        let depth = 8.0 + 30.0 * unit(&mut rng);
        let point_in_cam = camera.unproject(&pixel) * depth;
        let point = poses[home].transform_point(&point_in_cam);
        let length =
            2 + (rng.next_u64() % spec.max_track_length.saturating_sub(1).max(1) as u64) as usize;
        let base: Descriptor256 = [
            rng.next_u64(),
            rng.next_u64(),
            rng.next_u64(),
            rng.next_u64(),
        ];
        let level = (rng.next_u64() % 4) as u8;
        let mut observations = Vec::new();
        for k in home..(home + length).min(spec.keyframes) {
            let pc = cam_from_world[k].transform_point(&point);
            let Some(px) = camera.project(&pc) else { break };
            let noisy = px
                + Vector2::new(
                    (2.0 * unit(&mut rng) - 1.0) * spec.noise_px,
                    (2.0 * unit(&mut rng) - 1.0) * spec.noise_px,
                );
            if !camera.is_in_image(&noisy, 0.0) {
                break;
            }
            let mut d = base;
            for _ in 0..(rng.next_u64() % 8) {
                let bit = rng.next_u64() % 256;
                d[(bit / 64) as usize] ^= 1 << (bit % 64);
            }
            observations.push((k, noisy, level, d));
            per_kf[k] += 1;
        }
        tracks.push(Track {
            point,
            observations,
        });
    }
    // Keyframes: observation keypoints first, in landmark order, then filler keypoints.
    let mut keypoints: Vec<Vec<Keypoint>> = per_kf
        .iter()
        .map(|&n| Vec::with_capacity(n.max(spec.keypoints_per_keyframe)))
        .collect();
    let mut binary: Vec<Vec<Descriptor256>> = per_kf
        .iter()
        .map(|&n| Vec::with_capacity(n.max(spec.keypoints_per_keyframe)))
        .collect();
    let mut slot = Vec::with_capacity(tracks.len());
    for t in &tracks {
        let mut s = Vec::with_capacity(t.observations.len());
        for &(k, px, level, d) in &t.observations {
            s.push((k, keypoints[k].len() as u32));
            keypoints[k].push(Keypoint {
                x: px.x as f32,
                y: px.y as f32,
                level,
                angle: Some((unit(&mut rng) * std::f64::consts::TAU) as f32),
            });
            binary[k].push(d);
        }
        slot.push(s);
    }
    let mut map = Map::new();
    let mut ids: Vec<KeyframeId> = Vec::with_capacity(spec.keyframes);
    let dim = usize::from(spec.descriptor_dim);
    for (k, (mut kps, mut bin)) in keypoints.into_iter().zip(binary).enumerate() {
        while kps.len() < spec.keypoints_per_keyframe {
            kps.push(Keypoint {
                x: (unit(&mut rng) * f64::from(camera.width - 1)) as f32,
                y: (unit(&mut rng) * f64::from(camera.height - 1)) as f32,
                level: (rng.next_u64() % u64::from(pyramid.levels)) as u8,
                angle: Some((unit(&mut rng) * std::f64::consts::TAU) as f32),
            });
            bin.push([
                rng.next_u64(),
                rng.next_u64(),
                rng.next_u64(),
                rng.next_u64(),
            ]);
        }
        let descriptors: Vec<f32> = (0..kps.len() * dim)
            .map(|_| (2.0 * unit(&mut rng) - 1.0) as f32 / (dim as f32).sqrt())
            .collect();
        let mut new = NewKeyframe::new((k as i64) * 100_000_000, poses[k], camera, kps, bin);
        new.pyramid = pyramid;
        new.descriptors = descriptors;
        new.descriptor_dim = spec.descriptor_dim;
        let id = map.add_keyframe(new, ids.last().copied())?;
        ids.push(id);
    }
    for (t, s) in tracks.iter().zip(&slot) {
        if s.is_empty() {
            continue;
        }
        let obs: Vec<(KeyframeId, u32)> = s.iter().map(|&(k, i)| (ids[k], i)).collect();
        map.add_landmark(t.point, &obs)?;
    }
    // Frames between keyframes, each relative to the keyframe before it.
    for (k, &id) in ids.iter().enumerate() {
        for f in 0..spec.frames_per_keyframe {
            let s = f as f64 / spec.frames_per_keyframe as f64;
            let pose = poses[k].interpolate(&synthetic_pose(k + 1, spec.step), s);
            let ts = (k as i64) * 100_000_000
                + (f as i64) * 100_000_000 / spec.frames_per_keyframe as i64;
            map.record_frame(ts, &pose, id)?;
        }
    }
    Ok(map)
}
