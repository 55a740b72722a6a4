//! Local mapping of a new keyframe (ORB-SLAM's `LocalMapping`, run to completion in sync
//! mode): BoW vector, recent-landmark culling, triangulation of new landmarks with the best
//! covisible keyframes, fusion of duplicates, local BA, keyframe culling.

use dkslam_ba::CHI2_2DOF_95;
use dkslam_geom::{PinholeCamera, Se3};
use dkslam_map::LoopResult;
use dkslam_map::{
    hamming, map_ba_options, BaExport, BaExportOptions, BaSelection, CullParams, KeyframeId,
    LandmarkId, Map,
};
use nalgebra::{Matrix3, Vector2, Vector3};

use crate::config::TrackerConfig;
use crate::epipolar::EpipolarIndex;
use crate::error::Result;
use crate::two_view::{projection, triangulate};

/// Chi-square 95 % with 1 degree of freedom (epipolar distance).
const CHI2_1DOF_95: f64 = 3.841;
/// Rays closer than this `cos` of parallax are not triangulated (ORB-SLAM: 0.9998).
const COS_MAX_PARALLAX: f64 = 0.9998;
/// Ratio test of the triangulation matches among the candidates on the epipolar line.
const TRIANGULATION_RATIO: f32 = 0.9;
/// Search radius of the fusion, pixels at level 0 (ORB-SLAM: 3).
const FUSE_RADIUS_PX: f32 = 3.0;
/// Cell of the grid that finds the keypoints near an epipolar line, pixels.
const LINE_GRID_CELL_PX: f32 = 24.0;

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Runs local mapping for keyframe `kf` (just inserted, with its tracked observations);
/// `recent` are the landmarks created by the last keyframes. Returns the new recent list. With
/// `run_local_ba` false the local BA and the keyframe culling after it are left out (the
/// caller solves [`export_local_ba`]'s problem elsewhere, the mapping thread of an async run,
/// then calls [`cull_keyframes`]).
///
/// # Errors
/// Map or BA errors (bugs).
pub fn local_mapping(
    map: &mut Map,
    kf: KeyframeId,
    recent: Vec<LandmarkId>,
    config: &TrackerConfig,
    camera: &PinholeCamera,
    run_local_ba: bool,
) -> Result<(Vec<LandmarkId>, Option<LoopResult>)> {
    // BoW vector, and the database's loop result for loop closing.
    let loop_result = map.add_keyframe_to_bow(kf)?;
    let t = std::time::Instant::now();
    let cull = CullParams::default();
    let mut recent = map.cull_recent_landmarks(kf, &recent, &cull).still_recent;
    let recent_culled = t.elapsed();
    let (created, solves) = triangulate_new(map, kf, config, camera)?;
    let new_landmarks = created.len();
    recent.extend(created);
    let triangulated = t.elapsed();
    fuse(map, kf, config)?;
    let fused = t.elapsed();
    // `None` when the local BA goes to the mapping thread.
    let ba = if run_local_ba {
        local_ba(map, kf, config)?;
        let ba = t.elapsed();
        cull_keyframes(map, kf, config)?;
        Some(ba)
    } else {
        None
    };
    tracing::debug!(%kf, new_landmarks, ?recent_culled, ?triangulated, solves, ?fused, ?ba, total = ?t.elapsed(), "local mapping (cumulative times)");
    Ok((recent, loop_result))
}

/// The last step of local mapping, after the local BA: redundant keyframes of `kf`'s
/// neighbourhood are culled (when configured).
///
/// # Errors
/// Map errors (bugs).
pub fn cull_keyframes(map: &mut Map, kf: KeyframeId, config: &TrackerConfig) -> Result<()> {
    if config.mapping.cull_keyframes && map.keyframe(kf).is_some() {
        map.cull_keyframes(kf, &CullParams::default())?;
    }
    Ok(())
}

fn median_depth(map: &Map, kf: KeyframeId) -> Option<f64> {
    let k = map.keyframe(kf)?;
    let pose = k.cam_from_world();
    let mut d: Vec<f64> = k
        .landmarks()
        .iter()
        .flatten()
        .filter_map(|l| map.landmark(*l))
        .map(|l| pose.transform_point(l.point_in_world()).z)
        .collect();
    if d.is_empty() {
        return None;
    }
    d.sort_by(f64::total_cmp);
    Some(d[d.len() / 2])
}

/// New landmarks from descriptor matches between `kf` and its best covisible keyframes that
/// agree with the epipolar geometry of their poses, and how many pairs went to the
/// triangulation solver (for the debug log: what a faster solver would save).
fn triangulate_new(
    map: &mut Map,
    kf: KeyframeId,
    config: &TrackerConfig,
    camera: &PinholeCamera,
) -> Result<(Vec<LandmarkId>, usize)> {
    let mut created = Vec::new();
    let mut solves = 0usize;
    let neighbours = map.best_covisible(kf, config.mapping.triangulation_neighbours)?;
    let k = camera.k_matrix();
    let Some(k_inv) = k.try_inverse() else {
        return Ok((created, solves));
    };
    for n in neighbours {
        let (Some(a), Some(b)) = (map.keyframe(kf), map.keyframe(n)) else {
            continue;
        };
        let baseline = (a.center_in_world() - b.center_in_world()).norm();
        let Some(depth) = median_depth(map, n) else {
            continue;
        };
        if baseline / depth < config.mapping.min_baseline_ratio {
            continue;
        }
        // F from a to b: x_b^T F x_a = 0, with b_from_a = (R, t).
        let a_cw = a.cam_from_world();
        let b_cw = b.cam_from_world();
        let b_from_a: Se3 = b_cw.compose(a.world_from_cam());
        let r = b_from_a.rotation_matrix();
        let t = b_from_a.translation;
        let f = k_inv.transpose() * skew(&t) * r * k_inv;
        let pa = projection(&k, &a_cw.rotation_matrix(), &a_cw.translation);
        let pb = projection(&k, &b_cw.rotation_matrix(), &b_cw.translation);
        let scale = f64::from(a.pyramid().scale_factor);
        let ratio_factor = 1.5 * scale;
        let free_b: Vec<usize> = (0..b.len())
            .filter(|&j| b.landmarks()[j].is_none())
            .collect();
        // Only the keypoints near the epipolar line can pass its test: an index over them
        // around the epipole (the centre of `a` seen from `b`) finds those (the same
        // candidates, in the same order, as a scan over all of them).
        let free_points: Vec<(f32, f32)> = free_b
            .iter()
            .map(|&j| (b.keypoints()[j].x, b.keypoints()[j].y))
            .collect();
        let e = k * t;
        let epipole = (e.z != 0.0).then(|| (e.x / e.z, e.y / e.z));
        let index = EpipolarIndex::new(
            &free_points,
            epipole,
            (camera.width, camera.height),
            LINE_GRID_CELL_PX,
        );
        let mut near = Vec::new();
        let mut taken = vec![false; b.len()];
        let mut new_points: Vec<(Vector3<f64>, u32, u32)> = Vec::new();
        for i in 0..a.len() {
            if a.landmarks()[i].is_some() {
                continue;
            }
            let kpa = a.keypoints()[i];
            let xa = Vector3::new(f64::from(kpa.x), f64::from(kpa.y), 1.0);
            let line = f * xa;
            let den = line.x * line.x + line.y * line.y;
            if den <= 0.0 {
                continue;
            }
            let da = &a.binary_descriptors()[i];
            // The widest band the test below allows (the coarsest level it accepts), a little
            // wider so rounding cannot drop a candidate.
            let widest = scale.powi(2 * (i32::from(kpa.level) + 1));
            let half_width = (CHI2_1DOF_95 * widest).sqrt() * 1.001 + 1e-6;
            index.near_line((line.x, line.y, line.z), half_width, &mut near);
            // Best and second best among the candidates on the epipolar line.
            let mut best = (usize::MAX, u32::MAX);
            let mut second = u32::MAX;
            for j in near.iter().map(|&c| free_b[c]) {
                if taken[j] {
                    continue;
                }
                let kpb = b.keypoints()[j];
                if kpb.level.abs_diff(kpa.level) > 1 {
                    continue;
                }
                let d = hamming(da, &b.binary_descriptors()[j]);
                if d >= second {
                    continue;
                }
                let xb = Vector3::new(f64::from(kpb.x), f64::from(kpb.y), 1.0);
                let sigma2 = scale.powi(2 * i32::from(kpb.level));
                if line.dot(&xb).powi(2) / den > CHI2_1DOF_95 * sigma2 {
                    continue;
                }
                if d < best.1 {
                    second = best.1;
                    best = (j, d);
                } else {
                    second = d;
                }
            }
            let (j, d) = best;
            if j == usize::MAX
                || d > config.matching.th_low
                || (second != u32::MAX && d as f32 >= TRIANGULATION_RATIO * second as f32)
            {
                continue;
            }
            let kpb = b.keypoints()[j];
            let pxa = Vector2::new(f64::from(kpa.x), f64::from(kpa.y));
            let pxb = Vector2::new(f64::from(kpb.x), f64::from(kpb.y));
            // Parallax of the rays.
            let ray_a = a.world_from_cam().rotation * (k_inv * xa);
            let ray_b = b.world_from_cam().rotation * (k_inv * Vector3::new(pxb.x, pxb.y, 1.0));
            let cos = ray_a.dot(&ray_b) / (ray_a.norm() * ray_b.norm());
            if !(cos > 0.0 && cos < COS_MAX_PARALLAX) {
                continue;
            }
            solves += 1;
            let Some(x) = triangulate(&pxa, &pxb, &pa, &pb) else {
                continue;
            };
            let xa_c = a_cw.transform_point(&x);
            let xb_c = b_cw.transform_point(&x);
            if xa_c.z <= 0.0 || xb_c.z <= 0.0 {
                continue;
            }
            let reproj = |pc: &Vector3<f64>, px: &Vector2<f64>| {
                (Vector2::new(
                    camera.fx * pc.x / pc.z + camera.cx,
                    camera.fy * pc.y / pc.z + camera.cy,
                ) - px)
                    .norm_squared()
            };
            let sa = scale.powi(2 * i32::from(kpa.level));
            let sb = scale.powi(2 * i32::from(kpb.level));
            if reproj(&xa_c, &pxa) > CHI2_2DOF_95 * sa || reproj(&xb_c, &pxb) > CHI2_2DOF_95 * sb {
                continue;
            }
            // Scale consistency of the distances and the pyramid levels.
            let dist_a = (x - a.center_in_world()).norm();
            let dist_b = (x - b.center_in_world()).norm();
            if dist_a == 0.0 || dist_b == 0.0 {
                continue;
            }
            let ratio_dist = dist_b / dist_a;
            let ratio_octave = scale.powi(i32::from(kpa.level) - i32::from(kpb.level));
            if ratio_dist * ratio_factor < ratio_octave || ratio_dist > ratio_octave * ratio_factor
            {
                continue;
            }
            taken[j] = true;
            new_points.push((x, i as u32, j as u32));
        }
        // Rotation consistency of the pair's matches (ORB-SLAM's orientation check).
        let diffs: Vec<Option<f32>> = new_points
            .iter()
            .map(|&(_, i, j)| {
                match (
                    a.keypoints()[i as usize].angle,
                    b.keypoints()[j as usize].angle,
                ) {
                    (Some(x), Some(y)) => Some(y - x),
                    _ => None,
                }
            })
            .collect();
        let keep = if config.matching.check_orientation {
            crate::matching::rotation_consistent(&diffs)
        } else {
            vec![true; new_points.len()]
        };
        for ((x, i, j), keep) in new_points.into_iter().zip(keep) {
            if !keep {
                continue;
            }
            if let Ok(l) = map.add_landmark(x, &[(kf, i), (n, j)]) {
                created.push(l);
            }
        }
    }
    Ok((created, solves))
}

/// Projects the landmarks of `from` into `into` and fuses or adds them (ORB-SLAM's `Fuse`).
fn fuse_into(map: &mut Map, from: KeyframeId, into: KeyframeId, th: u32) -> Result<()> {
    let Some(target) = map.keyframe(into) else {
        return Ok(());
    };
    let landmarks: Vec<LandmarkId> = match map.keyframe(from) {
        Some(k) => k.landmarks().iter().flatten().copied().collect(),
        None => return Ok(()),
    };
    let cw = target.cam_from_world();
    let center = target.center_in_world();
    let cam = *target.camera();
    let pyramid = *target.pyramid();
    let mut actions: Vec<(LandmarkId, u32, Option<LandmarkId>)> = Vec::new();
    for l in landmarks {
        let Some(lm) = map.landmark(l) else { continue };
        if lm.observation_in(into).is_some() {
            continue;
        }
        let pc = cw.transform_point(lm.point_in_world());
        if pc.z <= 0.0 {
            continue;
        }
        let px = Vector2::new(cam.fx * pc.x / pc.z + cam.cx, cam.fy * pc.y / pc.z + cam.cy);
        if !cam.is_in_image(&px, 0.0) {
            continue;
        }
        let ray = lm.point_in_world() - center;
        let dist = ray.norm();
        if !lm.in_distance_range(dist) || lm.normal().dot(&ray) < 0.5 * dist {
            continue;
        }
        let level = lm.predict_level(dist, pyramid.scale_factor, pyramid.levels);
        let radius = FUSE_RADIUS_PX * pyramid.scale_factor.powi(i32::from(level));
        let mut best: Option<(u32, u32)> = None;
        for (j, kp) in target.keypoints().iter().enumerate() {
            if kp.level + 1 < level || kp.level > level {
                continue;
            }
            let dx = f64::from(kp.x) - px.x;
            let dy = f64::from(kp.y) - px.y;
            if (dx * dx + dy * dy).sqrt() > f64::from(radius) {
                continue;
            }
            let sigma2 = f64::from(pyramid.scale_factor).powi(2 * i32::from(kp.level));
            if dx * dx + dy * dy > CHI2_2DOF_95 * sigma2 {
                continue;
            }
            let d = hamming(lm.descriptor(), &target.binary_descriptors()[j]);
            if d <= th && best.is_none_or(|(_, bd)| d < bd) {
                best = Some((j as u32, d));
            }
        }
        if let Some((j, _)) = best {
            actions.push((l, j, target.landmark(j)));
        }
    }
    for (l, j, existing) in actions {
        if map.landmark(l).is_none() {
            continue;
        }
        match existing.filter(|e| map.landmark(*e).is_some()) {
            Some(e) if e != l => {
                let (ne, nl) = (
                    map.landmark(e).map_or(0, |x| x.num_observations()),
                    map.landmark(l).map_or(0, |x| x.num_observations()),
                );
                if ne >= nl {
                    map.replace_landmark(l, e)?;
                } else {
                    map.replace_landmark(e, l)?;
                }
            }
            Some(_) => {}
            None => {
                if map.keyframe(into).is_some_and(|k| k.landmark(j).is_none()) {
                    let _ = map.add_observation(l, into, j);
                }
            }
        }
    }
    Ok(())
}

fn fuse(map: &mut Map, kf: KeyframeId, config: &TrackerConfig) -> Result<()> {
    let neighbours = map.best_covisible(kf, config.mapping.fuse_neighbours)?;
    for &n in &neighbours {
        fuse_into(map, kf, n, config.matching.th_low)?;
        fuse_into(map, n, kf, config.matching.th_low)?;
    }
    Ok(())
}

/// The local BA of keyframe `kf` as [`local_mapping`] solves it, exported (the keyframes it
/// moves and those it holds fixed, as [`BaSelection::local`] chooses them).
///
/// # Errors
/// Map errors (an unknown keyframe).
pub fn export_local_ba(map: &Map, kf: KeyframeId, config: &TrackerConfig) -> Result<BaExport> {
    Ok(map.export_ba(
        &local_selection(map, kf, config)?,
        &BaExportOptions::default(),
    )?)
}

fn local_selection(map: &Map, kf: KeyframeId, config: &TrackerConfig) -> Result<BaSelection> {
    Ok(BaSelection::local(
        map,
        kf,
        config.mapping.local_ba_min_weight,
    )?)
}

fn local_ba(map: &mut Map, kf: KeyframeId, config: &TrackerConfig) -> Result<()> {
    let selection = local_selection(map, kf, config)?;
    map.bundle_adjust(
        &selection,
        &map_ba_options(config.mapping.local_ba_iterations),
    )?;
    Ok(())
}
