//! Loop closing on a drifted synthetic map: a camera circles twice past a textured cylinder
//! wall, the estimate drifts in rotation, translation and scale, and the second lap re-observes
//! the first lap's points under new landmark ids (as a tracker that does not know it is back).

use dkslam_bow::{BowParams, LoopResult};
use dkslam_geom::rng::SplitMix64;
use dkslam_geom::{umeyama, AlignmentKind, PinholeCamera, Se3, Sim3, UnitQuaternion, Vector7};
use dkslam_loop::{LoopCloser, LoopConfig, LoopOutcome, Rejection};
use dkslam_map::{BinaryDescriptor, KeyframeId, Keypoint, LandmarkId, Map, MapBow, NewKeyframe};
use nalgebra::{Vector2, Vector3};

const PER_LAP: usize = 60;

fn camera() -> PinholeCamera {
    dkslam_map::synthetic::synthetic_camera()
}

/// True `world_from_cam` of keyframe `k`: on a circle of radius 4, looking outwards.
fn true_pose(k: usize) -> Se3 {
    let a = std::f64::consts::TAU * k as f64 / PER_LAP as f64;
    let center = Vector3::new(4.0 * a.cos(), 0.1 * (3.0 * a).sin(), 4.0 * a.sin());
    // Camera z along the outward radius, y down.
    let z = Vector3::new(a.cos(), 0.0, a.sin());
    let y = Vector3::new(0.0, 1.0, 0.0);
    let x = y.cross(&z);
    let r = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]));
    Se3::new(UnitQuaternion::from_rotation_matrix(&r), center)
}

/// The estimate's drift after `k` keyframes: a world similarity growing with `k`.
fn drift(k: usize, strength: f64) -> Sim3 {
    let t = k as f64 * strength;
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
    descriptors: Vec<BinaryDescriptor>,
}

fn scene(seed: u64) -> Scene {
    let mut rng = SplitMix64::new(seed);
    let mut points = Vec::new();
    let mut descriptors = Vec::new();
    for _ in 0..3000 {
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

struct Run {
    map: Map,
    ids: Vec<KeyframeId>,
    outcomes: Vec<(usize, LoopOutcome)>,
}

/// Builds the map keyframe by keyframe, running the loop closer after each (as the SLAM does
/// after local mapping). `laps` in units of `PER_LAP`; `strength` of the drift.
fn run(keyframes: usize, strength: f64, config: LoopConfig, seed: u64) -> Run {
    let sc = scene(seed);
    let cam = camera();
    let mut rng = SplitMix64::new(seed ^ 0x5EED);
    let mut map = Map::new();
    map.set_bow(Some(
        MapBow::new(BowParams {
            recent_window: 15,
            ..Default::default()
        })
        .expect("synthetic scene"),
    ));
    let mut closer = LoopCloser::new(config).expect("synthetic scene");
    // Per physical point: its current landmark id and the last keyframe index that saw it.
    let mut current: Vec<Option<(LandmarkId, usize)>> = vec![None; sc.points.len()];
    let mut ids = Vec::new();
    let mut outcomes = Vec::new();
    for k in 0..keyframes {
        let truth = true_pose(k);
        let cw = truth.inverse();
        let d = drift(k, strength);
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
        for _ in 0..100 {
            keypoints.push(Keypoint {
                x: rng.range(0.0, 639.0) as f32,
                y: rng.range(0.0, 479.0) as f32,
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
        let kf = map
            .add_keyframe(new, ids.last().copied())
            .expect("synthetic scene");
        ids.push(kf);
        for (j, kp) in seen {
            // A tracker keeps a landmark while it is tracked from keyframe to keyframe; a point
            // that went out of view and comes back gets a new landmark.
            let alive = current[j].filter(|(l, last)| k - last <= 2 && map.landmark(*l).is_some());
            match alive {
                Some((l, _)) => {
                    map.add_observation(l, kf, kp).expect("synthetic scene");
                    current[j] = Some((l, k));
                }
                None => {
                    let l = map
                        .add_landmark(d.transform_point(&sc.points[j]), &[(kf, kp)])
                        .expect("synthetic scene");
                    current[j] = Some((l, k));
                }
            }
        }
        let bow = map.bow_mut().expect("synthetic scene");
        let out = bow.add_image(&binary);
        let v = bow.bow_vector(out.image).expect("synthetic scene").to_vec();
        map.set_keyframe_bow(kf, out.image, v)
            .expect("synthetic scene");
        let outcome = closer
            .process(&mut map, kf, &out.result)
            .expect("synthetic scene");
        let closed = matches!(outcome, LoopOutcome::Closed(_));
        outcomes.push((k, outcome));
        if closed {
            break;
        }
    }
    Run { map, ids, outcomes }
}

/// Sim(3)-aligned RMSE of the keyframe centres against the truth.
fn ate(map: &Map, ids: &[KeyframeId]) -> f64 {
    let est: Vec<Vector3<f64>> = ids
        .iter()
        .map(|k| map.keyframe(*k).expect("synthetic scene").center_in_world())
        .collect();
    let gt: Vec<Vector3<f64>> = (0..ids.len()).map(|k| true_pose(k).translation).collect();
    let al = umeyama(&est, &gt, AlignmentKind::Sim3).expect("synthetic scene");
    let se: f64 = est
        .iter()
        .zip(&gt)
        .map(|(e, g)| (al.apply(e) - g).norm_squared())
        .sum();
    (se / est.len() as f64).sqrt()
}

#[test]
fn closes_the_loop_at_the_right_place_and_removes_the_drift() {
    let no_loop = run(
        PER_LAP + 20,
        1.0,
        LoopConfig {
            enabled: false,
            ..Default::default()
        },
        3,
    );
    let with_loop = run(PER_LAP + 20, 1.0, LoopConfig::default(), 3);
    let (k, closure) = with_loop
        .outcomes
        .iter()
        .find_map(|(k, o)| o.closure().map(|c| (*k, c.clone())))
        .expect("no loop closed");
    // The loop keyframe shows the same place: the two cameras look within 36 degrees of each
    // other (the views then share most of their wall; 6 degrees per keyframe), and it is a
    // revisit, more than half a lap earlier.
    let loop_index = with_loop
        .ids
        .iter()
        .position(|i| *i == closure.loop_keyframe)
        .unwrap();
    let d = (k % PER_LAP).abs_diff(loop_index % PER_LAP);
    let gap_deg = d.min(PER_LAP - d) * 360 / PER_LAP;
    assert!(
        k - loop_index > PER_LAP / 2 && gap_deg <= 36,
        "closed {k} with {loop_index}"
    );
    assert!(closure.gms_inliers >= 20 && closure.sim3_inliers >= 20 && closure.matches >= 40);
    // The correction removes the drift accumulated over one lap (a scale of about
    // exp(-0.003 * 60) relative to the loop keyframe's).
    assert!(closure.global_ba);
    with_loop.map.check().unwrap();
    assert_eq!(
        with_loop.map.loop_edges(closure.current).unwrap(),
        vec![closure.loop_keyframe]
    );
    let n = with_loop.ids.len();
    let before = ate(&no_loop.map, &no_loop.ids[..n]);
    let after = ate(&with_loop.map, &with_loop.ids);
    eprintln!(
        "loop {k} -> {loop_index}: gms {} ransac {} sim3 {} matches {} fused {} connections {} \
         scale {:.4}; ATE {before:.3} m -> {after:.3} m; {:?}",
        closure.gms_inliers,
        closure.ransac_inliers,
        closure.sim3_inliers,
        closure.matches,
        closure.fused,
        closure.loop_connections,
        closure.correction.scale,
        closure.timings
    );
    assert!(after * 3.0 <= before, "ATE {before:.3} m -> {after:.3} m");
    // Without loop closing nothing is closed and the outcomes say so.
    assert!(no_loop
        .outcomes
        .iter()
        .all(|(_, o)| matches!(o, LoopOutcome::Disabled)));
}

#[test]
fn no_loop_before_the_revisit_and_rejections_are_typed() {
    let r = run(PER_LAP * 3 / 4, 1.0, LoopConfig::default(), 5);
    assert!(r.outcomes.iter().all(|(_, o)| o.closure().is_none()));
    assert!(r
        .outcomes
        .iter()
        .any(|(_, o)| matches!(o, LoopOutcome::NoCandidate(_))));
    // A candidate of a different place (keyframe 10 for keyframe 40) fails verification.
    let v = dkslam_loop::verify(&r.map, r.ids[40], r.ids[10], &LoopConfig::default());
    assert!(
        matches!(
            v,
            Err(Rejection::TooFewGmsInliers { .. } | Rejection::TooFewLandmarkMatches { .. })
        ),
        "{v:?}"
    );
}

#[test]
fn the_same_input_gives_the_same_correction() {
    let a = run(PER_LAP + 20, 1.0, LoopConfig::default(), 11);
    let b = run(PER_LAP + 20, 1.0, LoopConfig::default(), 11);
    assert_eq!(a.map, b.map);
    let strip = |o: &LoopOutcome| match o {
        LoopOutcome::Closed(c) => Some((c.current, c.loop_keyframe, c.matches, c.fused)),
        _ => None,
    };
    let sa: Vec<_> = a.outcomes.iter().map(|(_, o)| strip(o)).collect();
    let sb: Vec<_> = b.outcomes.iter().map(|(_, o)| strip(o)).collect();
    assert_eq!(sa, sb);
}

#[test]
fn a_loop_result_without_candidate_passes_the_reason_on() {
    let r = run(3, 1.0, LoopConfig::default(), 1);
    let mut closer = LoopCloser::new(LoopConfig::default()).unwrap();
    let mut map = r.map;
    let reason = dkslam_bow::NoLoopReason::NoCandidate;
    let o = closer
        .process(&mut map, r.ids[2], &LoopResult::NoLoop(reason))
        .unwrap();
    assert_eq!(o, LoopOutcome::NoCandidate(reason));
}
