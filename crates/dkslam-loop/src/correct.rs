//! Loop correction (ORB-SLAM's `CorrectLoop`): the verified Sim(3) is propagated to the
//! current keyframe's covisible neighbourhood, the loop landmarks are fused into it, the new
//! covisibility links across the loop become loop connections, the essential graph is
//! optimised in Sim(3) with the loop keyframe fixed, every keyframe and landmark follows its
//! optimised similarity, the loop edge is added, and a global BA finishes.
//!
//! The steps are separate functions so that the loop-closing thread of the async mode
//! ([`crate::LoopWorker`]) can run the essential graph off the tracking thread: there the
//! fusion is only searched (to predict the loop connections) before the graph, and applied
//! after the optimised poses are written back.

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

/// Step 1: the current keyframe's neighbourhood and its poses corrected by the verified
/// Sim(3).
pub(crate) struct Propagation {
    /// Every keyframe's `world_from_cam` before the correction.
    pub(crate) uncorrected: BTreeMap<KeyframeId, Se3>,
    /// The current keyframe and its covisible keyframes (without the loop keyframe), with
    /// their corrected `world_from_cam`.
    pub(crate) corrected: BTreeMap<KeyframeId, Sim3>,
    /// The neighbourhood, current keyframe first.
    pub(crate) connected: Vec<KeyframeId>,
}

/// Step 1 on `map` as it is now; `None` when the current keyframe is no longer in it.
pub(crate) fn propagate(
    map: &Map,
    current: KeyframeId,
    v: &VerifiedLoop,
    config: &LoopConfig,
) -> Result<Option<Propagation>> {
    let uncorrected: BTreeMap<KeyframeId, Se3> = map
        .keyframes()
        .map(|k| (k.id(), *k.world_from_cam()))
        .collect();
    let Some(&world_from_cur) = uncorrected.get(&current) else {
        return Ok(None);
    };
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
    Ok(Some(Propagation {
        uncorrected,
        corrected,
        connected,
    }))
}

/// The loop landmarks of `v` that project into keyframe `k` (at `world_from_k`) and match one
/// of its keypoints there: `(keypoint, landmark)`.
fn projected_fusions(
    map: &Map,
    v: &VerifiedLoop,
    config: &LoopConfig,
    k: KeyframeId,
    world_from_k: &Sim3,
) -> Vec<(u32, LandmarkId)> {
    let cam_from_world = world_from_k.inverse();
    let center = world_from_k.translation;
    let Some(kf) = map.keyframe(k) else {
        return Vec::new();
    };
    let grid = grid_of(kf);
    let mut taken: BTreeSet<usize> = BTreeSet::new();
    let mut out = Vec::new();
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
            out.push((j as u32, l));
        }
    }
    out
}

/// The fusions step 2 would make on `map` as it is: `(keyframe, keypoint, loop landmark)` for
/// the current keyframe's loop matches, then for the loop landmarks projected into every
/// keyframe of `poses` (their `world_from_cam`).
pub(crate) fn fusion_actions(
    map: &Map,
    current: KeyframeId,
    v: &VerifiedLoop,
    config: &LoopConfig,
    poses: &BTreeMap<KeyframeId, Sim3>,
) -> Vec<(KeyframeId, u32, LandmarkId)> {
    let mut out: Vec<(KeyframeId, u32, LandmarkId)> =
        v.matches.iter().map(|(&kp, &l)| (current, kp, l)).collect();
    for (&k, pose) in poses {
        out.extend(
            projected_fusions(map, v, config, k, pose)
                .into_iter()
                .map(|(j, l)| (k, j, l)),
        );
    }
    out
}

/// Step 2: fuses the loop landmarks into the current keyframe (its loop matches first) and
/// into each keyframe of `poses` (each searched after the earlier keyframes' fusions). Returns
/// the fusions made.
pub(crate) fn fuse(
    map: &mut Map,
    current: KeyframeId,
    v: &VerifiedLoop,
    config: &LoopConfig,
    poses: &BTreeMap<KeyframeId, Sim3>,
) -> Result<usize> {
    let mut fused = 0;
    for (&kp, &l) in &v.matches {
        fused += usize::from(fuse_one(map, current, kp, l)?);
    }
    for (&k, pose) in poses {
        for (j, l) in projected_fusions(map, v, config, k, pose) {
            fused += usize::from(fuse_one(map, k, j, l)?);
        }
    }
    Ok(fused)
}

/// Step 3 after a fusion: links from the neighbourhood to keyframes outside it that were not
/// there before (`before`: each neighbourhood keyframe's neighbours), and the loop pair.
fn connections_after_fusion(
    map: &Map,
    before: &BTreeMap<KeyframeId, BTreeSet<KeyframeId>>,
    loop_pair: (KeyframeId, KeyframeId),
) -> BTreeSet<(KeyframeId, KeyframeId)> {
    let mut connections: BTreeSet<(KeyframeId, KeyframeId)> = BTreeSet::new();
    for (&k, old) in before {
        for n in neighbours(map, k) {
            if !old.contains(&n) && !before.contains_key(&n) {
                connections.insert((k.min(n), k.max(n)));
            }
        }
    }
    connections.insert(loop_pair);
    connections
}

/// Step 3 before a fusion (the async mode): the links the fusions `actions` would create
/// from the neighbourhood (`connected`) to keyframes outside it: each fused keyframe gets the
/// loop landmark's observers as neighbours; and the loop pair.
pub(crate) fn predicted_connections(
    map: &Map,
    actions: &[(KeyframeId, u32, LandmarkId)],
    connected: &[KeyframeId],
    loop_pair: (KeyframeId, KeyframeId),
) -> BTreeSet<(KeyframeId, KeyframeId)> {
    let set: BTreeSet<KeyframeId> = connected.iter().copied().collect();
    let before: BTreeMap<KeyframeId, BTreeSet<KeyframeId>> =
        connected.iter().map(|&k| (k, neighbours(map, k))).collect();
    let mut connections: BTreeSet<(KeyframeId, KeyframeId)> = BTreeSet::new();
    for (k, _, l) in actions {
        let (Some(old), Some(lm)) = (before.get(k), map.landmark(*l)) else {
            continue;
        };
        for (n, _) in lm.observations() {
            if !old.contains(n) && !set.contains(n) {
                connections.insert(((*k).min(*n), (*k).max(*n)));
            }
        }
    }
    connections.insert(loop_pair);
    connections
}

/// Step 4's problem: every keyframe of `uncorrected` (the neighbourhood at its corrected pose),
/// the loop keyframe fixed, the essential graph's edges measured before the correction, and the
/// loop connections measured between the initial poses.
pub(crate) fn essential_graph_problem(
    map: &Map,
    loop_keyframe: KeyframeId,
    config: &LoopConfig,
    p: &Propagation,
    connections: &BTreeSet<(KeyframeId, KeyframeId)>,
) -> (Vec<KeyframeId>, Sim3PoseGraph) {
    let ids: Vec<KeyframeId> = p.uncorrected.keys().copied().collect();
    let index: BTreeMap<KeyframeId, usize> = ids.iter().enumerate().map(|(i, k)| (*k, i)).collect();
    let mut graph = Sim3PoseGraph::new();
    for k in &ids {
        let init = p
            .corrected
            .get(k)
            .copied()
            .unwrap_or_else(|| Sim3::from_se3(&p.uncorrected[k]));
        graph.add_node(init);
    }
    if let Some(&i) = index.get(&loop_keyframe) {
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
        let z = Sim3::from_se3(&p.uncorrected[a].inverse().compose(&p.uncorrected[b]));
        graph.add_edge(ia, ib, z, info);
    }
    for (a, b) in connections {
        let (Some(&ia), Some(&ib)) = (index.get(a), index.get(b)) else {
            continue;
        };
        let z = graph.nodes[ia].inverse().compose(&graph.nodes[ib]);
        graph.add_edge(ia, ib, z, info);
    }
    (ids, graph)
}

/// Step 4's solve: the optimised similarity of each keyframe (the propagated poses when the
/// optimiser refuses the graph).
pub(crate) fn solve_essential_graph(
    ids: &[KeyframeId],
    mut graph: Sim3PoseGraph,
    iterations: usize,
) -> BTreeMap<KeyframeId, Sim3> {
    let options = PoseGraphOptions {
        max_iterations: iterations,
        ..Default::default()
    };
    match graph.optimize(&options) {
        Ok(report) => tracing::debug!(?report, "essential graph"),
        Err(e) => tracing::warn!(%e, "essential graph refused; using the propagated poses"),
    }
    ids.iter()
        .zip(&graph.nodes)
        .filter(|(_, s)| s.scale.is_finite() && s.scale > 0.0)
        .map(|(k, s)| (*k, *s))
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
    // 1. The corrected poses of the current keyframe's neighbourhood.
    let Some(p) = propagate(map, current, v, config)? else {
        return Ok(());
    };
    closure.corrected_keyframes = p.corrected.len();
    let before: BTreeMap<KeyframeId, BTreeSet<KeyframeId>> = p
        .connected
        .iter()
        .map(|&k| (k, neighbours(map, k)))
        .collect();
    // 2. Fusion: the current keyframe's loop matches, then the loop landmarks projected into
    // every corrected keyframe.
    closure.fused = fuse(map, current, v, config, &p.corrected)?;
    // 3. Loop connections: links that the fusion created from the neighbourhood to elsewhere.
    let loop_pair = (current.min(v.loop_keyframe), current.max(v.loop_keyframe));
    let connections = connections_after_fusion(map, &before, loop_pair);
    closure.loop_connections = connections.len();
    closure.timings.correct += t0.elapsed();
    // 4. The essential graph in Sim(3).
    let t1 = Instant::now();
    let (ids, graph) = essential_graph_problem(map, v.loop_keyframe, config, &p, &connections);
    closure.essential_keyframes = graph.nodes.len();
    closure.essential_edges = graph.edges.len();
    let all = solve_essential_graph(&ids, graph, config.essential_iterations);
    map.apply_sim3_correction(&all)?;
    map.add_loop_edge(current, v.loop_keyframe)?;
    closure.timings.essential_graph += t1.elapsed();
    // 5. Global BA.
    if config.global_ba {
        global_ba(map, config, closure)?;
    }
    Ok(())
}

/// Step 5: a global BA of `map` in place, after the correction of `closure` (whose figures
/// and times it fills in).
pub(crate) fn global_ba(
    map: &mut Map,
    config: &LoopConfig,
    closure: &mut LoopClosure,
) -> Result<()> {
    let t = Instant::now();
    let outcome = map.bundle_adjust(
        &BaSelection::global(map),
        &map_ba_options(config.global_ba_iterations),
    )?;
    closure.global_ba = outcome.is_applied();
    closure.timings.global_ba += t.elapsed();
    Ok(())
}
