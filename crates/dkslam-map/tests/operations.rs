//! Property test: random sequences of map operations keep every invariant, and the map always
//! survives a save/load round trip bit for bit.

use std::collections::BTreeMap;

use dkslam_geom::{Se3, Sim3, UnitQuaternion};
use dkslam_map::synthetic::synthetic_camera;
use dkslam_map::{CullParams, KeyframeId, Keypoint, LandmarkId, Map, NewKeyframe, Pyramid};
use nalgebra::Vector3;
use proptest::prelude::*;

const KEYPOINTS: usize = 12;

#[derive(Clone, Debug)]
enum Op {
    AddKeyframe { parent: u8, z: i8 },
    AddLandmark { kfs: Vec<(u8, u8)> },
    AddObservation { landmark: u8, kf: u8, kp: u8 },
    EraseObservation { landmark: u8, which: u8 },
    RemoveLandmark { landmark: u8 },
    Replace { old: u8, new: u8 },
    RemoveKeyframe { kf: u8 },
    SetParent { child: u8, parent: u8 },
    ReparentBest { kf: u8 },
    LoopEdge { a: u8, b: u8 },
    CullKeyframes { kf: u8 },
    CullLandmarks { kf: u8 },
    RecordFrame { kf: u8, dz: i8 },
    Correct { first: u8, scale: u8 },
    MovePoint { landmark: u8, dx: i8 },
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        4 => (any::<u8>(), any::<i8>()).prop_map(|(parent, z)| Op::AddKeyframe { parent, z }),
        10 => prop::collection::vec((any::<u8>(), any::<u8>()), 1..5)
            .prop_map(|kfs| Op::AddLandmark { kfs }),
        3 => (any::<u8>(), any::<u8>(), any::<u8>())
            .prop_map(|(landmark, kf, kp)| Op::AddObservation { landmark, kf, kp }),
        2 => (any::<u8>(), any::<u8>()).prop_map(|(landmark, which)| Op::EraseObservation { landmark, which }),
        1 => any::<u8>().prop_map(|landmark| Op::RemoveLandmark { landmark }),
        2 => (any::<u8>(), any::<u8>()).prop_map(|(old, new)| Op::Replace { old, new }),
        1 => any::<u8>().prop_map(|kf| Op::RemoveKeyframe { kf }),
        1 => (any::<u8>(), any::<u8>()).prop_map(|(child, parent)| Op::SetParent { child, parent }),
        1 => any::<u8>().prop_map(|kf| Op::ReparentBest { kf }),
        1 => (any::<u8>(), any::<u8>()).prop_map(|(a, b)| Op::LoopEdge { a, b }),
        1 => any::<u8>().prop_map(|kf| Op::CullKeyframes { kf }),
        1 => any::<u8>().prop_map(|kf| Op::CullLandmarks { kf }),
        2 => (any::<u8>(), any::<i8>()).prop_map(|(kf, dz)| Op::RecordFrame { kf, dz }),
        1 => (any::<u8>(), 1u8..4).prop_map(|(first, scale)| Op::Correct { first, scale }),
        1 => (any::<u8>(), any::<i8>()).prop_map(|(landmark, dx)| Op::MovePoint { landmark, dx }),
    ]
}

fn new_kf(z: f64, salt: u64) -> NewKeyframe {
    let keypoints = (0..KEYPOINTS)
        .map(|i| Keypoint {
            x: 20.0 * i as f32,
            y: 10.0 + i as f32,
            level: (i % 3) as u8,
            angle: (i % 2 == 0).then_some(0.5),
        })
        .collect();
    let binary = (0..KEYPOINTS as u64)
        .map(|i| [i.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ salt, salt, i, 0])
        .collect();
    let mut k = NewKeyframe::new(
        (z * 1e9) as i64,
        Se3::new(
            UnitQuaternion::from_euler_angles(0.0, 0.01 * z, 0.0),
            Vector3::new(0.0, 0.0, z),
        ),
        synthetic_camera(),
        keypoints,
        binary,
    );
    k.pyramid = Pyramid {
        scale_factor: 1.2,
        levels: 4,
    };
    k
}

fn pick<T: Copy>(items: &[T], i: u8) -> Option<T> {
    (!items.is_empty()).then(|| items[usize::from(i) % items.len()])
}

fn apply(map: &mut Map, op: &Op) {
    let kfs: Vec<KeyframeId> = map.keyframe_ids().collect();
    let lms: Vec<LandmarkId> = map.landmark_ids().collect();
    // Errors are legitimate outcomes (a taken keypoint, a cycle); the invariants must hold
    // whatever happens.
    match op {
        Op::AddKeyframe { parent, z } => {
            let _ = map.add_keyframe(
                new_kf(f64::from(*z) * 0.1, kfs.len() as u64),
                pick(&kfs, *parent),
            );
        }
        Op::AddLandmark { kfs: obs } => {
            // Mostly the next free keypoint from a random start; now and then a bad index.
            let obs: Vec<(KeyframeId, u32)> = obs
                .iter()
                .filter_map(|&(k, kp)| {
                    let k = pick(&kfs, k)?;
                    let start = usize::from(kp) % (KEYPOINTS + 1);
                    if start == KEYPOINTS {
                        return Some((k, KEYPOINTS as u32));
                    }
                    let slots = map.keyframe(k)?.landmarks();
                    let free = (0..KEYPOINTS)
                        .map(|i| (start + i) % KEYPOINTS)
                        .find(|&i| slots[i].is_none());
                    Some((k, free.unwrap_or(start) as u32))
                })
                .collect();
            let _ = map.add_landmark(Vector3::new(0.5, -0.5, 12.0), &obs);
        }
        Op::AddObservation { landmark, kf, kp } => {
            if let (Some(l), Some(k)) = (pick(&lms, *landmark), pick(&kfs, *kf)) {
                let _ = map.add_observation(l, k, u32::from(*kp) % KEYPOINTS as u32);
            }
        }
        Op::EraseObservation { landmark, which } => {
            if let Some(l) = pick(&lms, *landmark) {
                let obs = map
                    .landmark(l)
                    .map(|x| x.observations().to_vec())
                    .unwrap_or_default();
                if let Some((k, _)) = pick(&obs, *which) {
                    map.erase_observation(l, k)
                        .expect("erasing an existing observation");
                }
            }
        }
        Op::RemoveLandmark { landmark } => {
            if let Some(l) = pick(&lms, *landmark) {
                map.remove_landmark(l)
                    .expect("removing an existing landmark");
            }
        }
        Op::Replace { old, new } => {
            if let (Some(a), Some(b)) = (pick(&lms, *old), pick(&lms, *new)) {
                let _ = map.replace_landmark(a, b);
            }
        }
        Op::RemoveKeyframe { kf } => {
            if let Some(k) = pick(&kfs, *kf) {
                let before = map.trajectory();
                if map.remove_keyframe(k).is_ok() {
                    // Frame poses survive the removal of their reference keyframe.
                    for ((_, a), (_, b)) in before.iter().zip(map.trajectory()) {
                        if let (Some(a), Some(b)) = (a, b) {
                            assert!((a.translation - b.translation).norm() < 1e-9);
                        }
                    }
                }
            }
        }
        Op::SetParent { child, parent } => {
            if let (Some(c), Some(p)) = (pick(&kfs, *child), pick(&kfs, *parent)) {
                let _ = map.set_parent(c, p);
            }
        }
        Op::ReparentBest { kf } => {
            if let Some(k) = pick(&kfs, *kf) {
                map.reparent_to_best_covisible(k)
                    .expect("existing keyframe");
            }
        }
        Op::LoopEdge { a, b } => {
            if let (Some(a), Some(b)) = (pick(&kfs, *a), pick(&kfs, *b)) {
                let _ = map.add_loop_edge(a, b);
            }
        }
        Op::CullKeyframes { kf } => {
            if let Some(k) = pick(&kfs, *kf) {
                map.cull_keyframes(k, &CullParams::default())
                    .expect("existing keyframe");
            }
        }
        Op::CullLandmarks { kf } => {
            if let Some(k) = pick(&kfs, *kf) {
                map.cull_recent_landmarks(k, &lms, &CullParams::default());
            }
        }
        Op::RecordFrame { kf, dz } => {
            if let Some(k) = pick(&kfs, *kf) {
                let pose = map
                    .keyframe(k)
                    .expect("kf")
                    .world_from_cam()
                    .compose(&Se3::new(
                        UnitQuaternion::identity(),
                        Vector3::new(0.0, 0.0, f64::from(*dz) * 0.01),
                    ));
                map.record_frame(1, &pose, k).expect("record");
            }
        }
        Op::Correct { first, scale } => {
            let s = Sim3::new(
                UnitQuaternion::from_euler_angles(0.0, 0.1, 0.0),
                Vector3::new(0.3, 0.0, 0.0),
                f64::from(*scale) * 0.5,
            );
            let corrected: BTreeMap<KeyframeId, Sim3> = kfs
                .iter()
                .skip(usize::from(*first) % kfs.len().max(1))
                .map(|&k| {
                    (
                        k,
                        s.compose(&Sim3::from_se3(
                            map.keyframe(k).expect("kf").world_from_cam(),
                        )),
                    )
                })
                .collect();
            map.apply_sim3_correction(&corrected)
                .expect("correction of existing keyframes");
        }
        Op::MovePoint { landmark, dx } => {
            if let Some(l) = pick(&lms, *landmark) {
                map.set_landmark_position(l, Vector3::new(f64::from(*dx) * 0.1, 0.0, 10.0))
                    .expect("move");
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 192, ..ProptestConfig::default() })]

    #[test]
    fn random_operations_keep_invariants(ops in prop::collection::vec(op(), 1..120)) {
        let mut map = Map::new();
        map.add_keyframe(new_kf(0.0, 99), None).expect("root");
        for op in &ops {
            apply(&mut map, op);
            if let Err(e) = map.check() {
                return Err(TestCaseError::fail(format!("after {op:?}: {e}")));
            }
        }
        let bytes = map.to_bytes();
        let loaded = Map::from_bytes(&bytes, "memory".as_ref()).expect("round trip");
        prop_assert!(loaded == map);
        prop_assert_eq!(loaded.to_bytes(), bytes);
    }
}
