//! Loop correction (ORB-SLAM's `CorrectLoop`): the verified Sim(3) is propagated to the
//! current keyframe's covisible neighbourhood, the loop landmarks are fused into it, the new
//! covisibility links across the loop become loop connections, the essential graph is
//! optimised in Sim(3) with the loop keyframe fixed, every keyframe and landmark follows its
//! optimised similarity, the loop edge is added, and a global BA finishes.

use std::collections::{BTreeMap, BTreeSet};
use std::time::Instant;

use dkslam_ba::{PoseGraphOptions, Sim3PoseGraph};
use dkslam_geom::{Se3, Sim3};
use dkslam_map::{map_ba_options, BaSelection, KeyframeId, LandmarkId, Map};
use nalgebra::SMatrix;

use crate::config::LoopConfig;
use crate::error::Result;
use crate::outcome::LoopClosure;
use crate::verify::{grid_of, project, search_one, VerifiedLoop};

/// Makes `l` the landmark of keypoint `kp` of `kf`: replaces the keypoint's own landmark by it,
/// or adds the observation. Returns whether anything changed.
fn fuse_one(map: &mut Map, kf: KeyframeId, kp: u32, l: LandmarkId) -> Result<bool> {
    let Some(lm) = map.landmark(l) else {
        return Ok(false);
    };
    if lm.observation_in(kf).is_some() {
        return Ok(false);
    }
    let own = map.keyframe(kf).and_then(|k| k.landmark(kp));
    match own.filter(|e| map.landmark(*e).is_some()) {
        Some(e) if e == l => Ok(false),
        Some(e) => {
            map.replace_landmark(e, l)?;
            Ok(true)
        }
        None => {
            map.add_observation(l, kf, kp)?;
            Ok(true)
        }
    }
}

fn neighbours(map: &Map, k: KeyframeId) -> BTreeSet<KeyframeId> {
    map.covisible_keyframes(k)
        .unwrap_or_default()
        .into_iter()
        .map(|(n, _)| n)
        .collect()
}

/// Applies the verified loop `v` closed by `closure.current` (see the module docs) and fills
/// the correction's figures and times into `closure`.
pub(crate) fn correct(
    map: &mut Map,
    v: &VerifiedLoop,
    config: &LoopConfig,
    closure: &mut LoopClosure,
) -> Result<()> {
    let t0 = Instant::now();
    let current = closure.current;
    // Poses before any change.
    let uncorrected: BTreeMap<KeyframeId, Se3> = map
        .keyframes()
        .map(|k| (k.id(), *k.world_from_cam()))
        .collect();
    let Some(&world_from_cur) = uncorrected.get(&current) else {
        return Ok(());
    };
    // 1. The corrected poses of the current keyframe's neighbourhood.
    let mut connected: Vec<KeyframeId> = vec![current];
    connected.extend(
        map.covisible_above(current, config.min_neighbour_weight.max(1))?
            .into_iter()
            .filter(|k| *k != v.loop_keyframe),
    );
    let world_from_cur_corrected = v.corrected_cam_from_world.inverse();
    let cur_from_world = Sim3::from_se3(&world_from_cur.inverse());
    let corrected: BTreeMap<KeyframeId, Sim3> = connected
        .iter()
        .filter_map(|k| {
            let w = uncorrected.get(k)?;
            Some((
                *k,
                world_from_cur_corrected
                    .compose(&cur_from_world)
                    .compose(&Sim3::from_se3(w)),
            ))
        })
        .collect();
    closure.corrected_keyframes = corrected.len();
    let connected_set: BTreeSet<KeyframeId> = connected.iter().copied().collect();
    let before: BTreeMap<KeyframeId, BTreeSet<KeyframeId>> =
        connected.iter().map(|&k| (k, neighbours(map, k))).collect();
    // 2. Fusion: the current keyframe's loop matches, then the loop landmarks projected into
    // every corrected keyframe.
    for (&kp, &l) in &v.matches {
        closure.fused += usize::from(fuse_one(map, current, kp, l)?);
    }
    for (&k, world_from_k) in &corrected {
        let cam_from_world = world_from_k.inverse();
        let center = world_from_k.translation;
        let mut actions: Vec<(u32, LandmarkId)> = Vec::new();
        {
            let Some(kf) = map.keyframe(k) else { continue };
            let grid = grid_of(kf);
            let mut taken: BTreeSet<usize> = BTreeSet::new();
            for &l in &v.loop_landmarks {
                let Some(lm) = map.landmark(l) else { continue };
                if lm.observation_in(k).is_some() {
                    continue;
                }
                let pc = cam_from_world.transform_point(lm.point_in_world());
                let Some(px) = project(kf, &pc) else { continue };
                let ray = lm.point_in_world() - center;
                let dist = ray.norm();
                if lm.normal().dot(&ray) < 0.5 * dist {
                    continue;
                }
                if let Some((j, _)) = search_one(
                    map,
                    kf,
                    &grid,
                    l,
                    &px,
                    dist,
                    config.fuse_radius_px,
                    config.fuse_max_distance,
                    &|j| taken.contains(&j),
                ) {
                    taken.insert(j);
                    actions.push((j as u32, l));
                }
            }
        }
        for (j, l) in actions {
            closure.fused += usize::from(fuse_one(map, k, j, l)?);
        }
    }
    // 3. Loop connections: links that the fusion created from the neighbourhood to elsewhere.
    let mut connections: BTreeSet<(KeyframeId, KeyframeId)> = BTreeSet::new();
    for (&k, old) in &before {
        for n in neighbours(map, k) {
            if !old.contains(&n) && !connected_set.contains(&n) {
                connections.insert((k.min(n), k.max(n)));
            }
        }
    }
    let loop_pair = (current.min(v.loop_keyframe), current.max(v.loop_keyframe));
    connections.insert(loop_pair);
    closure.loop_connections = connections.len();
    closure.timings.correct += t0.elapsed();
    // 4. The essential graph in Sim(3).
    let t1 = Instant::now();
    let ids: Vec<KeyframeId> = uncorrected.keys().copied().collect();
    let index: BTreeMap<KeyframeId, usize> = ids.iter().enumerate().map(|(i, k)| (*k, i)).collect();
    let mut graph = Sim3PoseGraph::new();
    for k in &ids {
        let init = corrected
            .get(k)
            .copied()
            .unwrap_or_else(|| Sim3::from_se3(&uncorrected[k]));
        graph.add_node(init);
    }
    if let Some(&i) = index.get(&v.loop_keyframe) {
        graph.fixed[i] = true;
    }
    let info = SMatrix::<f64, 7, 7>::identity();
    let essential = map.essential_graph(config.essential_min_weight);
    for (a, b, _) in &essential.edges {
        if connections.contains(&(*a, *b)) {
            continue;
        }
        let (Some(&ia), Some(&ib)) = (index.get(a), index.get(b)) else {
            continue;
        };
        let z = Sim3::from_se3(&uncorrected[a].inverse().compose(&uncorrected[b]));
        graph.add_edge(ia, ib, z, info);
    }
    for (a, b) in &connections {
        let (Some(&ia), Some(&ib)) = (index.get(a), index.get(b)) else {
            continue;
        };
        let z = graph.nodes[ia].inverse().compose(&graph.nodes[ib]);
        graph.add_edge(ia, ib, z, info);
    }
    closure.essential_keyframes = graph.nodes.len();
    closure.essential_edges = graph.edges.len();
    let options = PoseGraphOptions {
        max_iterations: config.essential_iterations,
        ..Default::default()
    };
    match graph.optimize(&options) {
        Ok(report) => tracing::debug!(?report, "essential graph"),
        Err(e) => tracing::warn!(%e, "essential graph refused; using the propagated poses"),
    }
    let all: BTreeMap<KeyframeId, Sim3> = ids
        .iter()
        .zip(&graph.nodes)
        .filter(|(_, s)| s.scale.is_finite() && s.scale > 0.0)
        .map(|(k, s)| (*k, *s))
        .collect();
    map.apply_sim3_correction(&all)?;
    map.add_loop_edge(current, v.loop_keyframe)?;
    closure.timings.essential_graph += t1.elapsed();
    // 5. Global BA.
    if config.global_ba {
        let t2 = Instant::now();
        let outcome = map.bundle_adjust(
            &BaSelection::global(map),
            &map_ba_options(config.global_ba_iterations),
        )?;
        closure.global_ba = outcome.is_applied();
        closure.timings.global_ba += t2.elapsed();
    }
    Ok(())
}
