//! Operations, invariants, corrections, BA round trips and save/load of the map store.

use std::collections::BTreeMap;
use std::path::Path;

use dkslam_ba::{solve, BaOptions, Gauge};
use dkslam_geom::{Se3, Sim3, UnitQuaternion};
use dkslam_map::synthetic::{synthetic_camera, synthetic_map, SyntheticMapSpec};
use dkslam_map::{
    BaExportOptions, BaSelection, CullParams, KeyframeId, Keypoint, LandmarkId, Map, MapError,
    NewKeyframe,
};
use nalgebra::Vector3;

fn small() -> Map {
    synthetic_map(&SyntheticMapSpec {
        keyframes: 12,
        landmarks: 600,
        keypoints_per_keyframe: 200,
        ..Default::default()
    })
    .expect("synthetic map")
}

fn kf(z: f64, n: usize) -> NewKeyframe {
    let kps = (0..n)
        .map(|i| Keypoint {
            x: 10.0 + i as f32,
            y: 20.0,
            level: 0,
            angle: None,
        })
        .collect();
    let bin = (0..n).map(|i| [i as u64, 0, 0, 0]).collect();
    NewKeyframe::new(
        (z * 1e9) as i64,
        Se3::new(UnitQuaternion::identity(), Vector3::new(0.0, 0.0, z)),
        synthetic_camera(),
        kps,
        bin,
    )
}

/// A map of `n` keyframes of `keypoints` keypoints in a chain (each the child of the one
/// before), keyframe `i` at `z = i * step`; and their ids.
fn chain(n: usize, step: f64, keypoints: usize) -> (Map, Vec<KeyframeId>) {
    let mut map = Map::new();
    let mut ids: Vec<KeyframeId> = Vec::new();
    for i in 0..n {
        let parent = ids.last().copied();
        ids.push(
            map.add_keyframe(kf(i as f64 * step, keypoints), parent)
                .expect("kf"),
        );
    }
    (map, ids)
}

fn mem() -> &'static Path {
    Path::new("memory")
}

#[test]
fn synthetic_map_keeps_invariants_and_has_structure() {
    let map = small();
    map.check().expect("invariants");
    assert_eq!(map.num_keyframes(), 12);
    assert!(map.num_landmarks() > 500, "{}", map.num_landmarks());
    let first = map.root().expect("root");
    let best = map.covisible_keyframes(first).expect("covisible");
    assert!(!best.is_empty());
    assert!(best.windows(2).all(|w| w[0].1 >= w[1].1));
    // Neighbouring keyframes share the most.
    assert_eq!(best[0].0, KeyframeId(1));
    // Weight equals the landmarks the two keyframes both observe.
    let shared = map
        .landmarks()
        .filter(|l| {
            l.observation_in(KeyframeId(0)).is_some() && l.observation_in(KeyframeId(1)).is_some()
        })
        .count() as u32;
    assert_eq!(
        map.covisibility_weight(KeyframeId(0), KeyframeId(1)),
        shared
    );
    assert_eq!(map.frames().len(), 36);
}

#[test]
fn adding_checks_arguments_and_changes_nothing_on_error() {
    let mut map = Map::new();
    assert!(matches!(
        map.add_keyframe(kf(0.0, 3), Some(KeyframeId(7))),
        Err(MapError::UnknownKeyframe(_))
    ));
    let a = map.add_keyframe(kf(0.0, 3), None).expect("a");
    assert!(matches!(
        map.add_keyframe(kf(1.0, 3), None),
        Err(MapError::SpanningTree(_))
    ));
    let mut bad = kf(1.0, 3);
    bad.binary.pop();
    assert!(matches!(
        map.add_keyframe(bad, Some(a)),
        Err(MapError::InvalidKeyframe {
            field: "binary",
            ..
        })
    ));
    let mut bad = kf(1.0, 3);
    bad.keypoints[1].level = 9;
    assert!(matches!(
        map.add_keyframe(bad, Some(a)),
        Err(MapError::InvalidKeyframe {
            field: "keypoints",
            ..
        })
    ));
    let mut bad = kf(1.0, 3);
    bad.keypoints[2].angle = Some(f32::NAN);
    assert!(map.add_keyframe(bad, Some(a)).is_err());
    let mut bad = kf(1.0, 3);
    bad.descriptor_dim = 2;
    bad.descriptors = vec![0.0, 1.0, 0.5, f32::INFINITY, 0.0, 0.0];
    assert!(matches!(
        map.add_keyframe(bad, Some(a)),
        Err(MapError::InvalidKeyframe {
            field: "descriptors",
            ..
        })
    ));
    let b = map.add_keyframe(kf(1.0, 3), Some(a)).expect("b");
    let l = map
        .add_landmark(Vector3::new(0.0, 0.0, 9.0), &[(a, 0), (b, 0)])
        .expect("l");
    let before = map.to_bytes();
    let errors = [
        map.add_landmark(Vector3::new(0.0, 0.0, 9.0), &[(a, 1), (b, 0)]),
        map.add_landmark(Vector3::new(0.0, 0.0, 9.0), &[(a, 1), (a, 2)]),
        map.add_landmark(Vector3::new(0.0, 0.0, 9.0), &[(a, 3)]),
        map.add_landmark(Vector3::new(f64::NAN, 0.0, 9.0), &[(a, 1)]),
        map.add_landmark(Vector3::new(0.0, 0.0, 9.0), &[]),
    ];
    assert!(matches!(errors[0], Err(MapError::KeypointTaken { existing, .. }) if existing == l));
    assert!(matches!(errors[1], Err(MapError::AlreadyObserved { .. })));
    assert!(matches!(
        errors[2],
        Err(MapError::KeypointOutOfRange { len: 3, .. })
    ));
    assert!(matches!(errors[3], Err(MapError::InvalidValue { .. })));
    assert!(matches!(errors[4], Err(MapError::InvalidValue { .. })));
    assert!(matches!(
        map.add_observation(l, a, 2),
        Err(MapError::AlreadyObserved { index: 0, .. })
    ));
    assert_eq!(map.to_bytes(), before, "a failed operation changed the map");
    map.check().expect("invariants");
}

#[test]
fn observations_update_weights_reference_and_remove_empty_landmarks() {
    let (mut map, ids) = chain(3, 1.0, 4);
    let (a, b, c) = (ids[0], ids[1], ids[2]);
    let l0 = map
        .add_landmark(Vector3::new(0.0, 0.0, 10.0), &[(a, 0), (b, 0), (c, 0)])
        .expect("l0");
    let l1 = map
        .add_landmark(Vector3::new(1.0, 0.0, 10.0), &[(a, 1), (b, 1)])
        .expect("l1");
    assert_eq!(map.covisibility_weight(a, b), 2);
    assert_eq!(map.covisibility_weight(b, c), 1);
    assert_eq!(map.landmark(l0).expect("l0").reference(), a);
    assert!(!map.erase_observation(l0, a).expect("erase"));
    assert_eq!(map.landmark(l0).expect("l0").reference(), b);
    assert_eq!(map.covisibility_weight(a, b), 1);
    assert_eq!(map.keyframe(a).expect("a").landmark(0), None);
    map.check().expect("invariants");
    assert!(!map.erase_observation(l1, a).expect("erase"));
    assert!(
        map.erase_observation(l1, b).expect("erase"),
        "last observation removes it"
    );
    assert!(map.landmark(l1).is_none());
    assert_eq!(map.covisibility_weight(a, b), 0);
    assert!(matches!(
        map.erase_observation(l0, a),
        Err(MapError::UnknownKeyframe(_))
    ));
    map.add_observation(l0, a, 3).expect("re-add");
    assert_eq!(map.landmark(l0).expect("l0").observation_in(a), Some(3));
    map.check().expect("invariants");
}

#[test]
fn fusing_moves_observations_and_keeps_weights_exact() {
    let (mut map, ids) = chain(3, 1.0, 4);
    let (a, b, c) = (ids[0], ids[1], ids[2]);
    let keep = map
        .add_landmark(Vector3::new(0.0, 0.0, 10.0), &[(a, 0), (b, 0)])
        .expect("keep");
    let old = map
        .add_landmark(Vector3::new(0.0, 0.0, 10.1), &[(b, 1), (c, 1)])
        .expect("old");
    map.increase_visible(old, 4).expect("visible");
    let outcome = map.replace_landmark(old, keep).expect("replace");
    assert_eq!((outcome.moved, outcome.dropped), (1, 1));
    assert!(map.landmark(old).is_none());
    let lm = map.landmark(keep).expect("keep");
    assert_eq!(lm.observations(), &[(a, 0), (b, 0), (c, 1)]);
    assert_eq!(lm.visible(), 6);
    assert_eq!(map.keyframe(b).expect("b").landmark(1), None);
    assert_eq!(map.covisibility_weight(a, c), 1);
    assert_eq!(map.covisibility_weight(b, c), 1);
    map.check().expect("invariants");
    assert!(map.replace_landmark(keep, keep).is_err());
}

#[test]
fn removing_a_keyframe_reattaches_children_and_keeps_frame_poses() {
    let mut map = small();
    let victim = KeyframeId(4);
    let children = map.children(victim).expect("children");
    assert_eq!(children, vec![KeyframeId(5)]);
    let before = map.trajectory();
    let removed = map.remove_keyframe(victim).expect("remove");
    map.check().expect("invariants");
    assert!(map.keyframe(victim).is_none());
    // KF 5 shares most with KF 3 (the old parent) among the candidates.
    assert_eq!(
        map.parent(KeyframeId(5)).expect("parent"),
        Some(KeyframeId(3))
    );
    for l in removed {
        assert!(map.landmark(l).is_none());
    }
    let after = map.trajectory();
    assert_eq!(before.len(), after.len());
    for ((t0, p0), (t1, p1)) in before.iter().zip(&after) {
        assert_eq!(t0, t1);
        let (p0, p1) = (p0.expect("tracked"), p1.expect("tracked"));
        assert!((p0.translation - p1.translation).norm() < 1e-12);
        assert!(p0.rotation.angle_to(&p1.rotation) < 1e-12);
    }
    assert!(matches!(
        map.remove_keyframe(KeyframeId(0)),
        Err(MapError::SpanningTree(_))
    ));
}

#[test]
fn children_with_no_covisible_candidate_go_to_the_grandparent() {
    let (mut map, ids) = chain(3, 1.0, 4);
    let (a, b, c) = (ids[0], ids[1], ids[2]);
    let d = map.add_keyframe(kf(3.0, 4), Some(b)).expect("d");
    // c sees a landmark with d only; d with nobody else: d goes to a (no link), then c can
    // attach to d.
    map.add_landmark(Vector3::new(0.0, 0.0, 10.0), &[(c, 0), (d, 0), (b, 0)])
        .expect("l");
    map.add_landmark(Vector3::new(0.0, 0.0, 10.0), &[(d, 1), (a, 1)])
        .expect("l");
    map.remove_keyframe(b).expect("remove");
    map.check().expect("invariants");
    assert_eq!(map.parent(d).expect("d"), Some(a));
    assert_eq!(map.parent(c).expect("c"), Some(d));
}

#[test]
fn spanning_tree_refuses_cycles() {
    let mut map = small();
    assert!(matches!(
        map.set_parent(KeyframeId(3), KeyframeId(7)),
        Err(MapError::SpanningTree(_))
    ));
    assert!(matches!(
        map.set_parent(KeyframeId(0), KeyframeId(7)),
        Err(MapError::SpanningTree(_))
    ));
    map.set_parent(KeyframeId(7), KeyframeId(3))
        .expect("reparent");
    assert_eq!(
        map.children(KeyframeId(3)).expect("c"),
        vec![KeyframeId(4), KeyframeId(7)]
    );
    map.check().expect("invariants");
    // The best covisible keyframe of 11 is 10, its current parent.
    assert_eq!(
        map.reparent_to_best_covisible(KeyframeId(11))
            .expect("best"),
        Some(KeyframeId(10))
    );
}

#[test]
fn essential_graph_has_tree_strong_covisibility_and_loops() {
    let mut map = small();
    map.add_loop_edge(KeyframeId(0), KeyframeId(11))
        .expect("loop");
    assert!(map.add_loop_edge(KeyframeId(2), KeyframeId(2)).is_err());
    let strong = 40;
    let g = map.essential_graph(strong);
    let tree = map.spanning_tree_edges();
    for (c, p) in &tree {
        let key = ((*c).min(*p), (*c).max(*p));
        assert!(g
            .edges
            .iter()
            .any(|e| (e.0, e.1) == key && e.2.spanning_tree));
    }
    let loops: Vec<_> = g.edges.iter().filter(|e| e.2.loop_closure).collect();
    assert_eq!(loops.len(), 1);
    for (a, b, w) in map.all_covisibility_edges() {
        let present = g
            .edges
            .iter()
            .any(|e| (e.0, e.1) == (a, b) && e.2.covisibility == w);
        assert_eq!(present, w >= strong, "edge ({a}, {b}) weight {w}");
    }
    assert_eq!(g.graph.node_count(), map.num_keyframes());
    assert_eq!(g.graph.edge_count(), g.edges.len());
    // Loop keyframes are never culled.
    assert!(!map
        .is_redundant_keyframe(KeyframeId(11), &CullParams::default())
        .expect("r"));
}

#[test]
fn local_map_is_the_keyframe_its_best_neighbours_and_their_landmarks() {
    let map = small();
    let local = map.local_map(KeyframeId(6), 3).expect("local");
    assert_eq!(local.keyframes.len(), 3);
    assert_eq!(local.keyframes[0], KeyframeId(6));
    let best = map.best_covisible(KeyframeId(6), 2).expect("best");
    assert_eq!(&local.keyframes[1..], &best[..]);
    assert!(local.landmarks.windows(2).all(|w| w[0] < w[1]));
    for l in &local.landmarks {
        let lm = map.landmark(*l).expect("landmark");
        assert!(lm
            .observations()
            .iter()
            .any(|o| local.keyframes.contains(&o.0)));
    }
    let above = map.covisible_above(KeyframeId(6), 50).expect("above");
    for k in above {
        assert!(map.covisibility_weight(KeyframeId(6), k) >= 50);
    }
}

#[test]
fn landmark_culling_follows_the_rules() {
    let (mut map, ids) = chain(5, 1.0, 4);
    let p = Vector3::new(0.0, 0.0, 20.0);
    let poor = map
        .add_landmark(p, &[(ids[0], 0), (ids[1], 0), (ids[2], 0)])
        .expect("l");
    map.increase_visible(poor, 10).expect("v"); // found 1 / visible 11
    let weak = map.add_landmark(p, &[(ids[0], 1), (ids[1], 1)]).expect("l");
    let good = map
        .add_landmark(p, &[(ids[0], 2), (ids[1], 2), (ids[2], 2)])
        .expect("l");
    let young = map.add_landmark(p, &[(ids[1], 3), (ids[2], 3)]).expect("l");
    let params = CullParams::default();
    let out =
        map.cull_recent_landmarks(ids[2], &[poor, weak, good, young, LandmarkId(99)], &params);
    assert_eq!(out.removed, vec![poor, weak]);
    assert_eq!(out.still_recent, vec![good, young]);
    assert_eq!(out.gone, 1);
    let out = map.cull_recent_landmarks(ids[3], &[good, young], &params);
    assert_eq!(
        out.removed,
        vec![young],
        "two keyframes on, two observations is too few"
    );
    assert_eq!(out.settled, 1);
    map.check().expect("invariants");
}

#[test]
fn redundant_keyframes_are_culled() {
    let (mut map, ids) = chain(6, 0.1, 10);
    // Keyframe 2's ten landmarks are all seen by 1, 3 and 4 as well; keyframe 5 sees three.
    for j in 0..10u32 {
        map.add_landmark(
            Vector3::new(f64::from(j), 0.0, 20.0),
            &[(ids[2], j), (ids[1], j), (ids[3], j), (ids[4], j)],
        )
        .expect("l");
    }
    for j in 0..3u32 {
        map.add_landmark(
            Vector3::new(0.0, f64::from(j), 20.0),
            &[(ids[5], j), (ids[0], j)],
        )
        .expect("l");
    }
    let params = CullParams::default();
    assert!(map.is_redundant_keyframe(ids[2], &params).expect("r"));
    assert!(!map.is_redundant_keyframe(ids[5], &params).expect("r"));
    assert!(!map.is_redundant_keyframe(ids[0], &params).expect("root"));
    let removed = map.cull_keyframes(ids[4], &params).expect("cull");
    // 1, 2 and 3 are each redundant while the others remain; the first removed changes the
    // counts for the rest (a landmark then has fewer than 4 observers).
    assert_eq!(removed.len(), 1);
    map.check().expect("invariants");
}

#[test]
fn sim3_correction_of_every_keyframe_moves_the_whole_map() {
    let mut map = small();
    let s = Sim3::new(
        UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3),
        Vector3::new(1.0, 2.0, -3.0),
        1.7,
    );
    let before = map.to_bytes();
    let old = Map::from_bytes(&before, mem()).expect("copy");
    let corrected: BTreeMap<KeyframeId, Sim3> = map
        .keyframes()
        .map(|k| (k.id(), s.compose(&Sim3::from_se3(k.world_from_cam()))))
        .collect();
    let report = map.apply_sim3_correction(&corrected).expect("correct");
    assert_eq!(report.keyframes, map.num_keyframes());
    assert_eq!(report.landmarks, map.num_landmarks());
    for lm in map.landmarks() {
        let expected = s.transform_point(old.landmark(lm.id()).expect("old").point_in_world());
        assert!((lm.point_in_world() - expected).norm() < 1e-9 * expected.norm().max(1.0));
    }
    for k in map.keyframes() {
        let o = old.keyframe(k.id()).expect("old");
        let expected = s.transform_point(&o.center_in_world());
        assert!((k.center_in_world() - expected).norm() < 1e-9 * expected.norm().max(1.0));
        // Every observation reprojects where it did (the scene moved as one similarity).
        for (i, l) in map.keyframe_observations(k.id()).expect("obs") {
            let project = |m: &Map, kf: &dkslam_map::Keyframe| {
                let pc = kf
                    .cam_from_world()
                    .transform_point(m.landmark(l).expect("l").point_in_world());
                kf.camera().project(&pc).expect("in front")
            };
            let _ = i;
            assert!((project(&map, k) - project(&old, o)).norm() < 1e-6);
        }
    }
    map.check().expect("invariants");
    // Frames follow their keyframes.
    for ((_, a), (_, b)) in old.trajectory().iter().zip(map.trajectory()) {
        let expected = s.transform_point(&a.expect("t").translation);
        assert!((b.expect("t").translation - expected).norm() < 1e-6);
    }
}

#[test]
fn sim3_correction_of_a_subset_carries_only_their_landmarks() {
    let mut map = small();
    let old = Map::from_bytes(&map.to_bytes(), mem()).expect("copy");
    let shift = Sim3::new(UnitQuaternion::identity(), Vector3::new(0.0, 5.0, 0.0), 1.0);
    let set: Vec<KeyframeId> = (8..12).map(KeyframeId).collect();
    let corrected: BTreeMap<_, _> = set
        .iter()
        .map(|&k| {
            let kf = map.keyframe(k).expect("kf");
            (k, shift.compose(&Sim3::from_se3(kf.world_from_cam())))
        })
        .collect();
    map.apply_sim3_correction(&corrected).expect("correct");
    for lm in map.landmarks() {
        let o = old.landmark(lm.id()).expect("old");
        let carried = lm.observations().iter().any(|ob| set.contains(&ob.0));
        let moved = (lm.point_in_world() - o.point_in_world()).norm();
        if carried {
            assert!((moved - 5.0).abs() < 1e-9, "{moved}");
        } else {
            assert_eq!(moved, 0.0);
        }
    }
    assert!(matches!(
        map.apply_sim3_correction(&BTreeMap::from([(KeyframeId(99), Sim3::identity())])),
        Err(MapError::UnknownKeyframe(_))
    ));
}

/// RMS reprojection error over the landmarks with at least two observations and one of them
/// outside the first two keyframes (the ones the BA below moves).
fn reprojection_rms(map: &Map) -> f64 {
    let mut sum = 0.0;
    let mut n = 0usize;
    let moved = |l: &&dkslam_map::Landmark| {
        l.num_observations() >= 2 && l.observations().iter().any(|o| o.0 .0 >= 2)
    };
    for lm in map.landmarks().filter(moved) {
        for &(k, i) in lm.observations() {
            let kf = map.keyframe(k).expect("kf");
            let pc = kf.cam_from_world().transform_point(lm.point_in_world());
            if let Some(px) = kf.camera().project(&pc) {
                let kp = kf.keypoints()[i as usize];
                sum +=
                    (px - nalgebra::Vector2::new(f64::from(kp.x), f64::from(kp.y))).norm_squared();
                n += 1;
            }
        }
    }
    (sum / n as f64).sqrt()
}

#[test]
fn global_ba_round_trip_recovers_a_perturbed_map() {
    let mut map = small();
    let clean = reprojection_rms(&map);
    // Perturb every landmark and every keyframe but the first two.
    let mut rng = dkslam_geom::rng::SplitMix64::new(5);
    let mut noise = |s: f64| (rng.next_u64() as f64 / u64::MAX as f64 * 2.0 - 1.0) * s;
    let ids: Vec<LandmarkId> = map.landmark_ids().collect();
    for l in ids {
        let p = *map.landmark(l).expect("l").point_in_world();
        map.set_landmark_position(l, p + Vector3::new(noise(0.2), noise(0.2), noise(0.2)))
            .expect("move");
    }
    for k in 2..12 {
        let id = KeyframeId(k);
        let pose = *map.keyframe(id).expect("kf").world_from_cam();
        let moved = Se3::exp(&nalgebra::Vector6::new(
            noise(0.05),
            noise(0.05),
            noise(0.05),
            noise(0.005),
            noise(0.005),
            noise(0.005),
        ))
        .compose(&pose);
        map.set_keyframe_pose(id, moved).expect("pose");
    }
    let perturbed = reprojection_rms(&map);
    assert!(perturbed > 5.0 * clean, "{perturbed} vs {clean}");
    let mut selection = BaSelection::global(&map);
    selection.variable.remove(&KeyframeId(1));
    selection.fixed.insert(KeyframeId(1));
    let export = map
        .export_ba(&selection, &BaExportOptions::default())
        .expect("export");
    assert_eq!(export.cameras.len(), 12);
    assert_eq!(export.problem.observations.len(), export.observations.len());
    let mut problem = export.problem.clone();
    let options = BaOptions {
        gauge: Gauge::AsMarked,
        max_iterations: 30,
        ..Default::default()
    };
    let report = solve(&mut problem, &options).expect("solve");
    assert!(report.final_cost < 0.1 * report.initial_cost, "{report:?}");
    let imported = map
        .import_ba(&export, &problem, &report.outliers)
        .expect("import");
    assert_eq!(imported.keyframes, 10);
    map.check().expect("invariants");
    let after = reprojection_rms(&map);
    assert!(after < 1.1 * clean, "rms {after} px, noise-free {clean} px");
    // A problem of another shape is refused.
    let mut wrong = export.problem.clone();
    wrong.points.pop();
    assert!(matches!(
        map.import_ba(&export, &wrong, &[]),
        Err(MapError::BaMismatch(_))
    ));
}

#[test]
fn a_merged_import_moves_what_came_after_the_export_with_it() {
    // A BA over keyframes 0..=8 that comes back with all of them moved by one rigid
    // correction, while keyframes 9..=11 (and the landmarks only they see) were not in it, as
    // if inserted during an async global BA.
    let mut map = small();
    let solved: std::collections::BTreeSet<KeyframeId> = (1..=8).map(KeyframeId).collect();
    let selection = BaSelection {
        variable: solved.clone(),
        fixed: [KeyframeId(0)].into(),
        fix_other_observers: false,
    };
    let export = map
        .export_ba(&selection, &BaExportOptions::default())
        .expect("export");
    assert!(!export.cameras.contains(&KeyframeId(9)));
    let correction = Se3::exp(&nalgebra::Vector6::new(0.3, -0.1, 0.2, 0.01, -0.02, 0.015));
    let mut problem = export.problem.clone();
    for c in problem.cameras.iter_mut().filter(|c| !c.pose_fixed) {
        c.cam_from_world = correction.compose(&c.cam_from_world.inverse()).inverse();
    }
    for p in problem.points.iter_mut().filter(|p| !p.fixed) {
        p.point_in_world = correction.transform_point(&p.point_in_world);
    }
    let before = small();
    let mut plain = small();
    plain.import_ba(&export, &problem, &[]).expect("import");
    map.import_ba_merged(&export, &problem, &[])
        .expect("merged import");
    map.check().expect("invariants");
    let close = |a: &Se3, b: &Se3| (a.inverse().compose(b)).log().norm() < 1e-9;
    for k in 0..12 {
        let id = KeyframeId(k);
        let old = *before.keyframe(id).expect("kf").world_from_cam();
        let new = *map.keyframe(id).expect("kf").world_from_cam();
        let expected = if k == 0 {
            old
        } else {
            correction.compose(&old)
        };
        assert!(close(&new, &expected), "keyframe {k}");
        // the plain import leaves the later keyframes where they were
        let plain_pose = *plain.keyframe(id).expect("kf").world_from_cam();
        if k >= 9 {
            assert!(close(&plain_pose, &old), "plain import moved keyframe {k}");
        }
    }
    let exported: std::collections::BTreeSet<LandmarkId> = export.points.iter().copied().collect();
    let mut later = 0;
    for lm in before.landmarks() {
        let now = *map.landmark(lm.id()).expect("landmark").point_in_world();
        let reference_moved = lm.reference() != KeyframeId(0);
        let expected = if exported.contains(&lm.id()) || reference_moved {
            correction.transform_point(lm.point_in_world())
        } else {
            *lm.point_in_world()
        };
        later += usize::from(!exported.contains(&lm.id()));
        assert!((now - expected).norm() < 1e-9, "landmark {}", lm.id());
    }
    assert!(later > 0, "some landmarks were not in the problem");
}

#[test]
fn local_ba_selection_fixes_the_ring() {
    let map = small();
    let sel = BaSelection::local(&map, KeyframeId(6), 1).expect("local");
    assert!(sel.variable.contains(&KeyframeId(6)));
    let export = map
        .export_ba(&sel, &BaExportOptions::default())
        .expect("export");
    for (c, k) in export.problem.cameras.iter().zip(&export.cameras) {
        assert_eq!(c.pose_fixed, !sel.variable.contains(k), "{k}");
    }
    // Every point is seen by a variable keyframe.
    for (o, &(k, _)) in export.problem.observations.iter().zip(&export.observations) {
        let l = export.points[o.point.0];
        assert!(map.landmark(l).expect("l").observation_in(k).is_some());
    }
    assert!(
        export.cameras.len() > sel.variable.len(),
        "observers outside are fixed cameras"
    );
}

#[test]
fn save_load_round_trip_is_exact_with_float_descriptors_bow_and_loops() {
    let mut map = synthetic_map(&SyntheticMapSpec {
        keyframes: 8,
        landmarks: 300,
        keypoints_per_keyframe: 100,
        descriptor_dim: 16,
        ..Default::default()
    })
    .expect("map");
    let mut bow = dkslam_map::MapBow::new(dkslam_bow::BowParams::default()).expect("bow");
    let ids: Vec<KeyframeId> = map.keyframe_ids().collect();
    for k in &ids {
        let d = map.keyframe(*k).expect("kf").binary_descriptors().to_vec();
        let out = bow.add_image(&d);
        let v = bow.bow_vector(out.image).expect("vector").to_vec();
        map.set_keyframe_bow(*k, out.image, v).expect("bow");
    }
    map.set_bow(Some(bow));
    map.add_loop_edge(ids[0], ids[7]).expect("loop");
    map.record_lost_frame(999);
    let l = map.landmark_ids().nth(3).expect("l");
    map.remove_landmark(l).expect("remove");
    let image = map
        .keyframe(ids[3])
        .and_then(|k| k.bow_image())
        .expect("image");
    let before = map.bow().expect("bow").stats();
    map.remove_keyframe(ids[3]).expect("remove kf");
    map.check().expect("invariants");
    // The culled keyframe left the BoW database too.
    let after = map.bow().expect("bow").stats();
    assert_eq!(after.images_with_words + 1, before.images_with_words);
    assert_eq!(map.bow().and_then(|b| b.bow_vector(image)), Some(&[][..]));
    let d = map
        .keyframe(ids[2])
        .expect("kf")
        .binary_descriptors()
        .to_vec();
    assert!(map
        .bow()
        .expect("bow")
        .query(&d, 100)
        .iter()
        .all(|s| s.image != image));
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("map.dkmap");
    map.save(&path).expect("save");
    let loaded = Map::load(&path).expect("load");
    assert!(loaded == map);
    assert_eq!(loaded.to_bytes(), map.to_bytes(), "bit-exact round trip");
    assert_eq!(loaded.keyframe_of_bow_image(0), Some(ids[0]));
    assert_eq!(loaded.next_landmark_id(), map.next_landmark_id());
    // A snapshot is the map without its BoW database.
    let snapshot = map.snapshot();
    assert!(snapshot.bow().is_none() && map.bow().is_some());
    let mut without_bow = Map::load(&path).expect("load");
    without_bow.set_bow(None);
    assert!(snapshot == without_bow);
    assert!(snapshot != map);
    assert_eq!(snapshot.keyframe_of_bow_image(0), Some(ids[0]));
    snapshot.check().expect("invariants");
    // No temporary file is left behind.
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .expect("dir")
        .map(|e| e.expect("entry").file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("map.dkmap")]);
}

#[test]
fn saving_over_a_map_replaces_it_and_a_failed_save_keeps_the_old_one() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("map.dkmap");
    let a = small();
    a.save(&path).expect("save a");
    // A crash mid-save leaves only a stray temporary file: the map is untouched.
    std::fs::write(dir.path().join(".map.dkmap.tmp"), b"DKSLMMAP partial").expect("tmp");
    assert!(Map::load(&path).expect("load") == a);
    let mut b = small();
    b.remove_landmark(LandmarkId(0)).expect("remove");
    b.save(&path).expect("save b");
    assert!(Map::load(&path).expect("load") == b);
    // A save that cannot write (missing directory) fails with the path and changes nothing.
    let err = b
        .save(&dir.path().join("missing/map.dkmap"))
        .expect_err("no dir");
    assert!(err.to_string().contains("missing"), "{err}");
    assert!(Map::load(&path).expect("load") == b);
}

#[test]
fn corrupt_or_truncated_files_are_errors_not_panics() {
    let map = synthetic_map(&SyntheticMapSpec {
        keyframes: 4,
        landmarks: 60,
        keypoints_per_keyframe: 30,
        frames_per_keyframe: 1,
        ..Default::default()
    })
    .expect("map");
    let bytes = map.to_bytes();
    // Every prefix.
    for n in 0..bytes.len() {
        let err = Map::from_bytes(&bytes[..n], mem()).expect_err("truncated");
        assert!(err.to_string().starts_with("memory: "), "{err}");
    }
    // Any flipped byte (header fields or checksum).
    for i in (0..bytes.len()).step_by(7) {
        let mut b = bytes.clone();
        b[i] ^= 0x40;
        assert!(Map::from_bytes(&b, mem()).is_err(), "flip at {i} accepted");
    }
    let mut v = bytes.clone();
    v[8] = 9;
    let err = Map::from_bytes(&v, mem()).expect_err("version");
    assert!(err.to_string().contains("format version 9"), "{err}");
    let err =
        Map::from_bytes(b"this is not a map at all, clearly not one", mem()).expect_err("magic");
    assert!(err.to_string().contains("magic"), "{err}");
    // Corruptions behind a valid checksum reach the parser and the invariant check.
    let payload = dkslam_map::fuzzing::payload(&bytes)
        .expect("payload")
        .to_vec();
    let mut rejected = 0;
    for i in (0..payload.len()).step_by(3) {
        let mut p = payload.clone();
        p[i] = p[i].wrapping_add(0x35);
        let wrapped = dkslam_map::fuzzing::wrap(&p, false);
        if let Ok(m) = Map::from_bytes(&wrapped, mem()) {
            m.check().expect("a loaded map always passes its check");
        } else {
            rejected += 1;
        }
    }
    assert!(rejected > 0);
    let err = Map::load(Path::new("/nonexistent/map.dkmap")).expect_err("missing");
    assert!(err.to_string().contains("/nonexistent/map.dkmap"), "{err}");
}

#[test]
fn memory_usage_counts_keyframes_and_landmarks() {
    let map = small();
    let m = map.memory_usage();
    let kp = map.keyframes().map(|k| k.len()).sum::<usize>();
    // A keypoint costs at least its keypoint, descriptor and slot.
    assert!(m.keyframes >= kp * (12 + 32 + 16), "{m:?}");
    assert!(m.landmarks >= map.num_landmarks() * std::mem::size_of::<dkslam_map::Landmark>());
    assert!(m.graphs > 0 && m.frames > 0);
    assert_eq!(m.total(), m.keyframes + m.landmarks + m.graphs + m.frames);
}

#[test]
fn the_ba_worker_solves_on_its_thread_and_drops_superseded_results() {
    use dkslam_map::{map_ba_options, BaWorker};
    let mut map = small();
    let export = map
        .export_ba(&BaSelection::global(&map), &BaExportOptions::default())
        .expect("export");
    assert!(!export.problem.points.is_empty());
    let mut worker = BaWorker::spawn("test BA").expect("spawn");
    // A job dropped by an invalidation, then one that comes back.
    worker
        .start(export.clone(), 0, map_ba_options(5))
        .expect("start");
    worker.invalidate();
    assert!(worker.finished(0, true).expect("finished").is_none());
    assert_eq!(worker.in_flight(), 0);
    worker
        .start(export.clone(), 0, map_ba_options(5))
        .expect("start");
    // A result for another map (epoch) is dropped too.
    assert!(worker.finished(1, true).expect("finished").is_none());
    worker
        .start(export.clone(), 0, map_ba_options(5))
        .expect("start");
    let solved = worker.finished(0, true).expect("finished").expect("solved");
    assert_eq!(solved.epoch, 0);
    assert!(solved.report.is_usable());
    assert!(solved.report.final_cost <= solved.report.initial_cost);
    // It goes back into the map like an in-place BA.
    let r = map
        .import_ba(&solved.export, &solved.problem, &solved.report.outliers)
        .expect("import");
    assert!(r.landmarks > 0);
    assert_eq!(r.skipped, 0);
}
