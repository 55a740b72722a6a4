//! Geometric verification of a loop candidate (paper section III.C, ORB-SLAM's
//! `ComputeSim3`): GMS on brute-force Hamming matches, a seeded Sim(3) RANSAC on the matched
//! landmarks, Sim(3)-guided matching, the Sim(3) optimisation of `dkslam-ba`, and a final
//! projection of the loop neighbourhood into the current keyframe.

use std::collections::{BTreeMap, BTreeSet};

use dkslam_ba::{optimize_sim3, Intrinsics, Sim3Match, Sim3Options};
use dkslam_features::{
    gms_filter, match_brute_force, Descriptor256, GmsOptions, GridIndex, MatchOptions,
};
use dkslam_geom::rng::SplitMix64;
use dkslam_geom::{umeyama, AlignmentKind, Sim3};
use dkslam_map::{hamming, Keyframe, KeyframeId, LandmarkId, Map};
use nalgebra::{Vector2, Vector3};

use crate::config::LoopConfig;
use crate::outcome::Rejection;

/// A verified loop: what the correction needs.
#[derive(Clone, Debug, PartialEq)]
pub struct VerifiedLoop {
    /// The loop keyframe (old).
    pub loop_keyframe: KeyframeId,
    /// GMS inliers between the two keyframes.
    pub gms_inliers: usize,
    /// RANSAC inliers of the first Sim(3).
    pub ransac_inliers: usize,
    /// Inliers of the optimised Sim(3).
    pub sim3_inliers: usize,
    /// `S_cur_loop`: the loop keyframe's camera frame into the current one's.
    pub cur_from_loop: Sim3,
    /// The corrected `cam_from_world` of the current keyframe, a similarity.
    pub corrected_cam_from_world: Sim3,
    /// Current keypoint -> landmark of the loop neighbourhood, after the final projection.
    pub matches: BTreeMap<u32, LandmarkId>,
    /// The landmarks of the loop neighbourhood (for the fusion).
    pub loop_landmarks: Vec<LandmarkId>,
}

pub(crate) fn intrinsics(kf: &Keyframe) -> Intrinsics {
    let c = kf.camera();
    Intrinsics::Pinhole {
        fx: c.fx,
        fy: c.fy,
        cx: c.cx,
        cy: c.cy,
    }
}

pub(crate) fn project(kf: &Keyframe, pc: &Vector3<f64>) -> Option<Vector2<f64>> {
    if pc.z <= 1e-6 {
        return None;
    }
    let c = kf.camera();
    let px = Vector2::new(c.fx * pc.x / pc.z + c.cx, c.fy * pc.y / pc.z + c.cy);
    c.is_in_image(&px, 0.0).then_some(px)
}

fn pixel(kf: &Keyframe, i: usize) -> Vector2<f64> {
    let k = kf.keypoints()[i];
    Vector2::new(f64::from(k.x), f64::from(k.y))
}

fn level_variance(kf: &Keyframe, i: usize) -> f64 {
    let s = kf.pyramid().scale(kf.keypoints()[i].level);
    s * s
}

pub(crate) fn grid_of(kf: &Keyframe) -> GridIndex {
    let pts: Vec<(f32, f32)> = kf.keypoints().iter().map(|k| (k.x, k.y)).collect();
    let c = kf.camera();
    GridIndex::new(&pts, c.width, c.height, 16.0)
}

/// The best keypoint of `kf` for a landmark predicted at `px` in `kf`'s camera, at `pc`
/// (camera coordinates): radius scaled by the predicted level, that level or the one below,
/// Hamming distance at most `max_distance`, keypoints in `taken` skipped.
#[allow(clippy::too_many_arguments)]
pub(crate) fn search_one(
    map: &Map,
    kf: &Keyframe,
    grid: &GridIndex,
    landmark: LandmarkId,
    px: &Vector2<f64>,
    distance: f64,
    radius_px: f32,
    max_distance: u32,
    taken: &dyn Fn(usize) -> bool,
) -> Option<(usize, u32)> {
    let lm = map.landmark(landmark)?;
    let p = kf.pyramid();
    let level = lm.predict_level(distance, p.scale_factor, p.levels);
    let radius = radius_px * p.scale_factor.powi(i32::from(level));
    let mut best: Option<(usize, u32)> = None;
    for j in grid.within(px.x as f32, px.y as f32, radius) {
        let kl = kf.keypoints()[j].level;
        if kl + 1 < level || kl > level + 1 || taken(j) {
            continue;
        }
        let d = hamming(lm.descriptor(), &kf.binary_descriptors()[j]);
        if d <= max_distance && best.is_none_or(|(_, bd)| d < bd) {
            best = Some((j, d));
        }
    }
    best
}

/// One match between a current keypoint and a loop keypoint, both with landmarks.
#[derive(Clone, Copy, Debug)]
struct Pair {
    cur: usize,
    cand: usize,
}

fn sim3_match(map: &Map, cur: &Keyframe, cand: &Keyframe, p: Pair) -> Option<Sim3Match> {
    let l1 = cur.landmarks()[p.cur]?;
    let l2 = cand.landmarks()[p.cand]?;
    let x1 = cur
        .cam_from_world()
        .transform_point(map.landmark(l1)?.point_in_world());
    let x2 = cand
        .cam_from_world()
        .transform_point(map.landmark(l2)?.point_in_world());
    Some(Sim3Match {
        point1: x1,
        point2: x2,
        pixel1: pixel(cur, p.cur),
        pixel2: pixel(cand, p.cand),
        information1: 1.0 / level_variance(cur, p.cur),
        information2: 1.0 / level_variance(cand, p.cand),
    })
}

/// Reprojection in both images within the chi-square, and the 3D points within
/// `max_relative_3d_error` of each other (relative to the depth): reprojection alone cannot see
/// the scale when the two camera centres are close, so a wrong-scale similarity could collect
/// reprojection inliers.
fn is_inlier(
    cur: &Keyframe,
    cand: &Keyframe,
    s12: &Sim3,
    s21: &Sim3,
    m: &Sim3Match,
    config: &LoopConfig,
) -> bool {
    let chi2 = config.ransac_chi2;
    let ok = |kf: &Keyframe, p: Vector3<f64>, obs: &Vector2<f64>, info: f64| {
        project(kf, &p).is_some_and(|u| info * (u - obs).norm_squared() <= chi2)
    };
    let p1 = s12.transform_point(&m.point2);
    (p1 - m.point1).norm() <= config.max_relative_3d_error * m.point1.norm()
        && ok(cur, p1, &m.pixel1, m.information1)
        && ok(
            cand,
            s21.transform_point(&m.point1),
            &m.pixel2,
            m.information2,
        )
}

/// Umeyama (Sim(3)) over the pairs marked in `use_`.
fn fit(matches: &[Sim3Match], use_: &[bool]) -> Option<Sim3> {
    let (src, dst): (Vec<Vector3<f64>>, Vec<Vector3<f64>>) = matches
        .iter()
        .zip(use_)
        .filter(|(_, u)| **u)
        .map(|(m, _)| (m.point2, m.point1))
        .unzip();
    let s = umeyama(&src, &dst, AlignmentKind::Sim3).ok()?.to_sim3();
    (s.scale.is_finite() && s.scale > 0.0).then_some(s)
}

/// Seeded RANSAC over minimal samples of 3 (Umeyama = Horn's closed form on 3 points).
fn ransac(
    cur: &Keyframe,
    cand: &Keyframe,
    matches: &[Sim3Match],
    config: &LoopConfig,
    seed: u64,
) -> Option<(Sim3, Vec<bool>)> {
    let n = matches.len();
    if n < 3 {
        return None;
    }
    let mut rng = SplitMix64::new(seed);
    let mut best: Option<(Sim3, Vec<bool>, usize)> = None;
    for _ in 0..config.ransac_iterations {
        let a = rng.below(n as u64) as usize;
        let mut b = rng.below(n as u64) as usize;
        let mut c = rng.below(n as u64) as usize;
        if b == a {
            b = (a + 1) % n;
        }
        while c == a || c == b {
            c = (c + 1) % n;
        }
        let src = [matches[a].point2, matches[b].point2, matches[c].point2];
        let dst = [matches[a].point1, matches[b].point1, matches[c].point1];
        let Ok(al) = umeyama(&src, &dst, AlignmentKind::Sim3) else {
            continue;
        };
        let s12 = al.to_sim3();
        if !(s12.scale.is_finite() && s12.scale > 0.0) {
            continue;
        }
        let s21 = s12.inverse();
        let inl: Vec<bool> = matches
            .iter()
            .map(|m| is_inlier(cur, cand, &s12, &s21, m, config))
            .collect();
        let count = inl.iter().filter(|v| **v).count();
        if best.as_ref().is_none_or(|b| count > b.2) {
            best = Some((s12, inl, count));
        }
    }
    let (s, inl, count) = best?;
    if count < 3 {
        return None;
    }
    // Refit on all inliers (the scale is best conditioned by the 3D spread of many points)
    // and keep the refit when it holds at least as many inliers.
    if let Some(r) = fit(matches, &inl) {
        let r21 = r.inverse();
        let rinl: Vec<bool> = matches
            .iter()
            .map(|m| is_inlier(cur, cand, &r, &r21, m, config))
            .collect();
        if rinl.iter().filter(|v| **v).count() >= count {
            return Some((r, rinl));
        }
    }
    Some((s, inl))
}

/// Sim(3)-guided matching (ORB-SLAM's `SearchBySim3`): landmarks of each keyframe not yet
/// matched are transformed into the other and searched around their projection; pairs found
/// from both sides are kept.
fn guided(
    map: &Map,
    cur: &Keyframe,
    cand: &Keyframe,
    s12: &Sim3,
    known: &[Pair],
    config: &LoopConfig,
) -> Vec<Pair> {
    let s21 = s12.inverse();
    let cur_taken: BTreeSet<usize> = known.iter().map(|p| p.cur).collect();
    let cand_taken: BTreeSet<usize> = known.iter().map(|p| p.cand).collect();
    let (g1, g2) = (grid_of(cur), grid_of(cand));
    let cw1 = cur.cam_from_world();
    let cw2 = cand.cam_from_world();
    // candidate landmark -> current keypoint
    let mut forward: BTreeMap<usize, usize> = BTreeMap::new();
    for (j, l) in cand.landmarks().iter().enumerate() {
        let Some(l) = *l else { continue };
        if cand_taken.contains(&j) {
            continue;
        }
        let Some(lm) = map.landmark(l) else { continue };
        let p1 = s12.transform_point(&cw2.transform_point(lm.point_in_world()));
        let Some(px) = project(cur, &p1) else {
            continue;
        };
        // The landmark's distance range is in world units; the similarity's scale maps it.
        let dist = p1.norm() / s12.scale;
        if let Some((k, _)) = search_one(
            map,
            cur,
            &g1,
            l,
            &px,
            dist,
            config.guided_radius_px,
            config.guided_max_distance,
            &|k| cur_taken.contains(&k) || cur.landmarks()[k].is_none(),
        ) {
            forward.insert(j, k);
        }
    }
    let mut out = Vec::new();
    for (&j, &k) in &forward {
        let Some(l) = cur.landmarks()[k] else {
            continue;
        };
        let Some(lm) = map.landmark(l) else { continue };
        let p2 = s21.transform_point(&cw1.transform_point(lm.point_in_world()));
        let Some(px) = project(cand, &p2) else {
            continue;
        };
        let dist = p2.norm() * s12.scale;
        let back = search_one(
            map,
            cand,
            &g2,
            l,
            &px,
            dist,
            config.guided_radius_px,
            config.guided_max_distance,
            &|q| cand_taken.contains(&q) || cand.landmarks()[q].is_none(),
        );
        if back.is_some_and(|(q, _)| q == j) {
            out.push(Pair { cur: k, cand: j });
        }
    }
    out
}

/// Verifies `candidate` against `current` (see the module docs).
pub fn verify(
    map: &Map,
    current: KeyframeId,
    candidate: KeyframeId,
    config: &LoopConfig,
) -> std::result::Result<VerifiedLoop, Rejection> {
    let (Some(cur), Some(cand)) = (map.keyframe(current), map.keyframe(candidate)) else {
        return Err(Rejection::Gone);
    };
    // 1. Brute-force Hamming matches, mutual, filtered by GMS.
    let d1: &[Descriptor256] = cur.binary_descriptors();
    let d2: &[Descriptor256] = cand.binary_descriptors();
    let raw = match_brute_force(
        d1,
        d2,
        &MatchOptions {
            max_distance: config.match_max_distance,
            ratio: None,
            cross_check: true,
        },
    );
    let p1: Vec<(f32, f32)> = cur.keypoints().iter().map(|k| (k.x, k.y)).collect();
    let p2: Vec<(f32, f32)> = cand.keypoints().iter().map(|k| (k.x, k.y)).collect();
    let size = |kf: &Keyframe| (kf.camera().width, kf.camera().height);
    let gms = gms_filter(
        &raw,
        &p1,
        &p2,
        size(cur),
        size(cand),
        &GmsOptions {
            grid: config.gms_grid,
            alpha: config.gms_alpha,
        },
    );
    if gms.len() < config.min_gms_inliers {
        return Err(Rejection::TooFewGmsInliers {
            inliers: gms.len(),
            required: config.min_gms_inliers,
        });
    }
    // 2. Matches with a landmark on both sides.
    let pairs: Vec<Pair> = gms
        .iter()
        .map(|&i| Pair {
            cur: raw[i].query,
            cand: raw[i].train,
        })
        .filter(|p| {
            cur.landmarks()[p.cur].is_some_and(|l| map.landmark(l).is_some())
                && cand.landmarks()[p.cand].is_some_and(|l| map.landmark(l).is_some())
        })
        .collect();
    if pairs.len() < config.min_landmark_matches {
        return Err(Rejection::TooFewLandmarkMatches {
            matches: pairs.len(),
            required: config.min_landmark_matches,
        });
    }
    let sm: Vec<Sim3Match> = pairs
        .iter()
        .filter_map(|&p| sim3_match(map, cur, cand, p))
        .collect();
    // 3. RANSAC.
    let seed = config.seed ^ current.0.rotate_left(32) ^ candidate.0;
    let Some((s12, inl)) = ransac(cur, cand, &sm, config, seed) else {
        return Err(Rejection::Sim3Ransac {
            inliers: 0,
            required: config.min_ransac_inliers,
        });
    };
    let ransac_inliers = inl.iter().filter(|v| **v).count();
    if ransac_inliers < config.min_ransac_inliers {
        return Err(Rejection::Sim3Ransac {
            inliers: ransac_inliers,
            required: config.min_ransac_inliers,
        });
    }
    // 4. Guided matching with the RANSAC similarity, then the optimisation on all matches.
    let mut all: Vec<Pair> = pairs
        .iter()
        .zip(&inl)
        .filter(|(_, i)| **i)
        .map(|(p, _)| *p)
        .collect();
    let extra = guided(map, cur, cand, &s12, &all, config);
    all.extend(extra);
    let sm: Vec<Sim3Match> = all
        .iter()
        .filter_map(|&p| sim3_match(map, cur, cand, p))
        .collect();
    let mut opt = optimize_sim3(
        &intrinsics(cur),
        &intrinsics(cand),
        &s12,
        &sm,
        &Sim3Options::default(),
    )
    .map_err(|_| Rejection::Sim3Optimisation {
        inliers: 0,
        required: config.min_sim3_inliers,
    })?;
    // The optimisation sees only reprojections; its inliers must also agree in 3D. When they
    // do not (the scale drifted: nearly coincident camera centres leave it unobserved), it is
    // run again with the scale of the 3D fit held.
    let agreement = |o: &dkslam_ba::Sim3Report| {
        let o21 = o.s12.inverse();
        sm.iter()
            .zip(&o.inliers)
            .filter(|(m, i)| **i && is_inlier(cur, cand, &o.s12, &o21, m, config))
            .count()
    };
    let mut agreeing = agreement(&opt);
    if agreeing < config.min_sim3_inliers {
        let fixed = Sim3Options {
            fix_scale: true,
            ..Default::default()
        };
        if let Ok(o) = optimize_sim3(&intrinsics(cur), &intrinsics(cand), &s12, &sm, &fixed) {
            let a = agreement(&o);
            if a > agreeing {
                agreeing = a;
                opt = o;
            }
        }
    }
    if agreeing < config.min_sim3_inliers {
        return Err(Rejection::Sim3Optimisation {
            inliers: agreeing,
            required: config.min_sim3_inliers,
        });
    }
    let cur_from_loop = opt.s12;
    let corrected = cur_from_loop.compose(&Sim3::from_se3(&cand.cam_from_world()));
    // 5. Project the loop neighbourhood into the current keyframe with the corrected pose.
    let mut neighbourhood = vec![candidate];
    neighbourhood.extend(
        map.best_covisible(candidate, config.loop_neighbours.saturating_sub(1))
            .unwrap_or_default(),
    );
    let loop_landmarks = map.landmarks_seen_by(&neighbourhood).unwrap_or_default();
    let mut matches: BTreeMap<u32, LandmarkId> = BTreeMap::new();
    for (p, &ok) in all.iter().zip(&opt.inliers) {
        if let (true, Some(l)) = (ok, cand.landmarks()[p.cand]) {
            matches.insert(p.cur as u32, l);
        }
    }
    let already: BTreeSet<LandmarkId> = matches.values().copied().collect();
    let grid = grid_of(cur);
    let center = corrected.inverse().translation;
    for &l in &loop_landmarks {
        if already.contains(&l) {
            continue;
        }
        let Some(lm) = map.landmark(l) else { continue };
        let pc = corrected.transform_point(lm.point_in_world());
        let Some(px) = project(cur, &pc) else {
            continue;
        };
        let ray = lm.point_in_world() - center;
        let dist = ray.norm();
        if lm.normal().dot(&ray) < 0.5 * dist {
            continue;
        }
        if let Some((k, _)) = search_one(
            map,
            cur,
            &grid,
            l,
            &px,
            dist,
            config.projection_radius_px,
            config.guided_max_distance,
            &|k| matches.contains_key(&(k as u32)),
        ) {
            matches.insert(k as u32, l);
        }
    }
    if matches.len() < config.min_total_matches {
        return Err(Rejection::TooFewProjectedMatches {
            matches: matches.len(),
            required: config.min_total_matches,
        });
    }
    Ok(VerifiedLoop {
        loop_keyframe: candidate,
        gms_inliers: gms.len(),
        ransac_inliers,
        sim3_inliers: opt.num_inliers,
        cur_from_loop,
        corrected_cam_from_world: corrected,
        matches,
        loop_landmarks,
    })
}
