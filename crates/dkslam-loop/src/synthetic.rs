//! A synthetic loop for tests and benchmarks: a camera circles past a textured cylinder wall
//! (radius 11-13 m around a 4 m circle, looking outwards), the estimate drifts in rotation,
//! translation and scale with every keyframe, and a tracker-like rule gives a point a new
//! landmark whenever it comes back into view after leaving it, so the second lap re-observes
//! the first lap's points under new ids. [`run_loop`] builds the map keyframe by keyframe and
//! runs the loop closer after each, as the SLAM does after local mapping.

use std::time::Instant;

use dkslam_bow::BowParams;
use dkslam_geom::rng::SplitMix64;
use dkslam_geom::{umeyama, AlignmentKind, Se3, Sim3, UnitQuaternion, Vector7};
use dkslam_map::{Descriptor256, KeyframeId, Keypoint, LandmarkId, Map, MapBow, NewKeyframe};
use nalgebra::{Vector2, Vector3};

use crate::closer::LoopCloser;
use crate::config::LoopConfig;
use crate::error::Result;
use crate::outcome::LoopOutcome;
use crate::worker::LoopWorker;

/// What to generate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopSceneSpec {
    /// Keyframes in one lap.
    pub per_lap: usize,
    /// Keyframes in all (more than `per_lap` revisits the start).
    pub keyframes: usize,
    /// Points on the wall.
    pub points: usize,
    /// Drift strength (1: see [`drift`]).
    pub drift: f64,
    /// The BoW database's recent window (keyframes).
    pub recent_window: usize,
    /// Stop after the first closed loop.
    pub stop_at_loop: bool,
    /// Seed of everything random.
    pub seed: u64,
}

impl Default for LoopSceneSpec {
    fn default() -> Self {
        Self {
            per_lap: 60,
            keyframes: 80,
            points: 3000,
            drift: 1.0,
            recent_window: 15,
            stop_at_loop: true,
            seed: 3,
        }
    }
}

/// The result of [`run_loop`].
#[derive(Debug)]
pub struct LoopRun {
    /// The map at the end.
    pub map: Map,
    /// Keyframe ids in creation order (index = keyframe number of the scene).
    pub ids: Vec<KeyframeId>,
    /// The loop outcome of every keyframe, with the keyframe number and the wall time of
    /// [`LoopCloser::process`].
    pub outcomes: Vec<(usize, LoopOutcome, std::time::Duration)>,
}

impl LoopRun {
    /// Sim(3)-aligned RMSE of the keyframe centres against the truth, metres.
    pub fn ate(&self, per_lap: usize) -> Option<f64> {
        let est: Vec<Vector3<f64>> = self
            .ids
            .iter()
            .filter_map(|k| self.map.keyframe(*k).map(|kf| kf.center_in_world()))
            .collect();
        let gt: Vec<Vector3<f64>> = (0..est.len())
            .map(|k| true_pose(k, per_lap).translation)
            .collect();
        let al = umeyama(&est, &gt, AlignmentKind::Sim3).ok()?;
        let se: f64 = est
            .iter()
            .zip(&gt)
            .map(|(e, g)| (al.apply(e) - g).norm_squared())
            .sum();
        Some((se / est.len().max(1) as f64).sqrt())
    }
}

/// True `world_from_cam` of keyframe `k` of `per_lap`: on a circle of radius 4, looking
/// outwards at the wall.
pub fn true_pose(k: usize, per_lap: usize) -> Se3 {
    let a = std::f64::consts::TAU * k as f64 / per_lap.max(1) as f64;
    let center = Vector3::new(4.0 * a.cos(), 0.1 * (3.0 * a).sin(), 4.0 * a.sin());
    // Camera z along the outward radius, y down.
    let z = Vector3::new(a.cos(), 0.0, a.sin());
    let y = Vector3::new(0.0, 1.0, 0.0);
    let x = y.cross(&z);
    let r = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]));
    Se3::new(UnitQuaternion::from_rotation_matrix(&r), center)
}

/// The estimate's drift after `k` keyframes: a world similarity growing with `k` (per 60
/// keyframes at strength 1: 1.2 m, 14 degrees of yaw, scale exp(-0.18)).
pub fn drift(k: usize, per_lap: usize, strength: f64) -> Sim3 {
    let t = k as f64 * strength * 60.0 / per_lap.max(1) as f64;
    Sim3::exp(&Vector7::from_column_slice(&[
        0.02 * t,
        0.01 * t,
        -0.015 * t,
        0.0,
        0.004 * t,
        0.0,
        -0.003 * t,
    ]))
}

fn apply_to_pose(s: &Sim3, p: &Se3) -> Se3 {
    Se3::new(s.rotation * p.rotation, s.transform_point(&p.translation))
}

struct Scene {
    points: Vec<Vector3<f64>>,
    descriptors: Vec<Descriptor256>,
}

fn scene(seed: u64, count: usize) -> Scene {
    let mut rng = SplitMix64::new(seed);
    let mut points = Vec::new();
    let mut descriptors = Vec::new();
    for _ in 0..count {
        let a = rng.range(0.0, std::f64::consts::TAU);
        let r = rng.range(11.0, 13.0);
        points.push(Vector3::new(r * a.cos(), rng.range(-3.0, 3.0), r * a.sin()));
        descriptors.push([
            rng.next_u64(),
            rng.next_u64(),
            rng.next_u64(),
            rng.next_u64(),
        ]);
    }
    Scene {
        points,
        descriptors,
    }
}

/// How [`run_loop_with`] closes loops.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LoopMode {
    /// [`LoopCloser::process`] after each keyframe (the sync mode).
    Sync,
    /// A [`LoopWorker`]: each keyframe submitted, then its work polled. With `wait` each poll
    /// waits until nothing is in flight (deterministic: the loop is written back before the
    /// next keyframe); without it the poll takes only what is finished, so keyframes go on
    /// being added while the loop thread works (the async mode), and the last poll waits. A
    /// global BA the worker defers runs at once, in place.
    Thread {
        /// Wait after every keyframe.
        wait: bool,
    },
}

/// Builds the scene's map keyframe by keyframe, running a loop closer with `config` after each.
///
/// # Errors
/// Invalid configuration or BoW parameters; a map operation refused.
pub fn run_loop(spec: &LoopSceneSpec, config: LoopConfig) -> Result<LoopRun> {
    run_loop_with(spec, config, LoopMode::Sync)
}

/// [`run_loop`] with the loops closed as `mode` says. In [`LoopMode::Thread`] an outcome is
/// recorded with the keyframe number at which it came out of the worker.
///
/// # Errors
/// As [`run_loop`]; the loop thread stopped.
pub fn run_loop_with(spec: &LoopSceneSpec, config: LoopConfig, mode: LoopMode) -> Result<LoopRun> {
    let sc = scene(spec.seed, spec.points);
    let cam = dkslam_map::synthetic::synthetic_camera();
    let mut rng = SplitMix64::new(spec.seed ^ 0x5EED);
    let mut map = Map::new();
    map.set_bow(Some(
        MapBow::new(BowParams {
            recent_window: spec.recent_window,
            ..Default::default()
        })
        .map_err(dkslam_map::MapError::from)?,
    ));
    let mut closer = LoopCloser::new(config)?;
    let mut worker = match mode {
        LoopMode::Sync => None,
        LoopMode::Thread { wait } => Some((LoopWorker::spawn(config)?, wait)),
    };
    // Per point: its current landmark and the last keyframe that saw it.
    let mut current: Vec<Option<(LandmarkId, usize)>> = vec![None; sc.points.len()];
    let mut ids = Vec::new();
    let mut outcomes = Vec::new();
    for k in 0..spec.keyframes {
        let truth = true_pose(k, spec.per_lap);
        let cw = truth.inverse();
        let d = drift(k, spec.per_lap, spec.drift);
        let estimate = apply_to_pose(&d, &truth);
        let mut keypoints = Vec::new();
        let mut binary = Vec::new();
        let mut seen = Vec::new();
        for (j, p) in sc.points.iter().enumerate() {
            let pc = cw.transform_point(p);
            let Some(px) = cam.project(&pc) else { continue };
            let noisy = px + Vector2::new(rng.range(-0.5, 0.5), rng.range(-0.5, 0.5));
            if !cam.is_in_image(&noisy, 2.0) {
                continue;
            }
            let mut desc = sc.descriptors[j];
            for _ in 0..rng.below(6) {
                let b = rng.below(256);
                desc[(b / 64) as usize] ^= 1 << (b % 64);
            }
            seen.push((j, keypoints.len() as u32));
            keypoints.push(Keypoint {
                x: noisy.x as f32,
                y: noisy.y as f32,
                level: 0,
                angle: None,
            });
            binary.push(desc);
        }
        // Unmatched clutter.
        for _ in 0..100 {
            keypoints.push(Keypoint {
                x: rng.range(0.0, f64::from(cam.width - 1)) as f32,
                y: rng.range(0.0, f64::from(cam.height - 1)) as f32,
                level: 0,
                angle: None,
            });
            binary.push([
                rng.next_u64(),
                rng.next_u64(),
                rng.next_u64(),
                rng.next_u64(),
            ]);
        }
        let new = NewKeyframe::new(
            k as i64 * 100_000_000,
            estimate,
            cam,
            keypoints,
            binary.clone(),
        );
        let kf = map.add_keyframe(new, ids.last().copied())?;
        ids.push(kf);
        for (j, kp) in seen {
            let alive = current[j].filter(|(l, last)| k - last <= 2 && map.landmark(*l).is_some());
            let l = match alive {
                Some((l, _)) => {
                    map.add_observation(l, kf, kp)?;
                    l
                }
                None => map.add_landmark(d.transform_point(&sc.points[j]), &[(kf, kp)])?,
            };
            current[j] = Some((l, k));
        }
        // The keyframe's descriptors are `binary`.
        let Some(query) = map.add_keyframe_to_bow(kf)? else {
            break;
        };
        let t = Instant::now();
        let mut closed = false;
        if let Some((w, wait)) = worker.as_mut() {
            if let Some(o) = w.submit(&map, 0, kf, &query)? {
                outcomes.push((k, o, t.elapsed()));
            }
            for o in thread_outcomes(w, &mut map, *wait)? {
                closed |= matches!(o, LoopOutcome::Closed(_));
                outcomes.push((k, o, t.elapsed()));
            }
        } else {
            let outcome = closer.process(&mut map, kf, &query)?;
            closed = matches!(outcome, LoopOutcome::Closed(_));
            outcomes.push((k, outcome, t.elapsed()));
        }
        if closed && spec.stop_at_loop {
            break;
        }
    }
    if let Some((w, _)) = worker.as_mut() {
        let t = Instant::now();
        let last = ids.len().saturating_sub(1);
        for o in thread_outcomes(w, &mut map, true)? {
            outcomes.push((last, o, t.elapsed()));
        }
    }
    Ok(LoopRun { map, ids, outcomes })
}

/// Polls `worker` and runs the global BA it defers.
fn thread_outcomes(worker: &mut LoopWorker, map: &mut Map, wait: bool) -> Result<Vec<LoopOutcome>> {
    let mut out = worker.poll(map, 0, wait)?;
    for o in &mut out {
        if let LoopOutcome::Closed(c) = o {
            if c.global_ba_deferred {
                crate::correct::global_ba(map, worker.config(), c)?;
            }
        }
    }
    Ok(out)
}
