//! The fine stage of frame tracking, against a read-only view of the map: projection
//! matching on the last frame, the local keyframes and local-map tracking, and pose-only
//! refinement. Nothing here writes into the map: local-map tracking returns the visibility
//! counts it owes the landmarks ([`Count`]) for the map's owner to apply.

use std::collections::BTreeMap;

use dkslam_ba::{optimize_pose, Intrinsics, Observation, PoseMatch, PoseOnlyOptions};
use dkslam_geom::{PinholeCamera, Se3};
use dkslam_map::{KeyframeId, LandmarkId, Map};
use nalgebra::{Vector2, Vector3};

use super::report::LostReason;
use crate::config::TrackerConfig;
use crate::frame::Frame;
use crate::matching::{search_by_projection, Projected};

/// A landmark seen (`found` false: predicted visible; true: matched as an inlier) by a frame,
/// for its visible and found counters.
pub(crate) type Count = (LandmarkId, bool);

/// What tracking reads: the map (or the snapshot tracked against while the map is on the
/// mapping thread), the camera and the configuration.
#[derive(Clone, Copy)]
pub(crate) struct View<'a> {
    pub(crate) map: &'a Map,
    pub(crate) camera: &'a PinholeCamera,
    pub(crate) config: &'a TrackerConfig,
}

/// The result of local-map tracking: the pose or why it failed, the reference keyframe it
/// chose (the local keyframe with most votes), and the counts to apply.
pub(crate) struct LocalMapResult {
    pub(crate) pose: std::result::Result<Se3, LostReason>,
    /// The refined pose whatever the inliers (with `pose` an error: what a weak frame may
    /// still use, [`crate::config::WeakTracking`]).
    pub(crate) refined: Se3,
    pub(crate) reference: Option<KeyframeId>,
    pub(crate) counts: Vec<Count>,
}

pub(crate) fn intrinsics(camera: &PinholeCamera) -> Intrinsics {
    Intrinsics::Pinhole {
        fx: camera.fx,
        fy: camera.fy,
        cx: camera.cx,
        cy: camera.cy,
    }
}

impl View<'_> {
    fn pose_matches(&self, frame: &Frame, cam_from_world: &Se3) -> (Vec<usize>, Vec<PoseMatch>) {
        let _ = cam_from_world;
        let mut idx = Vec::new();
        let mut matches = Vec::new();
        for (i, l) in frame.landmarks.iter().enumerate() {
            let Some(lm) = l.and_then(|l| self.map.landmark(l)) else {
                continue;
            };
            let kp = frame.keypoints[i];
            idx.push(i);
            matches.push(PoseMatch {
                point_in_world: *lm.point_in_world(),
                pixel: Vector2::new(f64::from(kp.x), f64::from(kp.y)),
                information: Observation::information_at_level(
                    u32::from(kp.level),
                    f64::from(frame.pyramid.scale_factor),
                ),
            });
        }
        (idx, matches)
    }

    /// [`Self::refine_pose`] for a tracking stage, logging the stage's counts and both poses
    /// (`tracing` debug).
    fn refine_logged(
        &self,
        stage: &str,
        frame: &mut Frame,
        projected: usize,
        matches: usize,
        cam_from_world: &Se3,
    ) -> (Se3, usize) {
        let (pose, inliers) = self.refine_pose(frame, cam_from_world);
        tracing::debug!(
            stage,
            frame = frame.index,
            projected,
            matches,
            inliers,
            start = ?cam_from_world.inverse().translation.as_slice(),
            refined = ?pose.inverse().translation.as_slice(),
            "tracked"
        );
        (pose, inliers)
    }

    /// Refines the pose on the frame's current matches and marks outliers; returns the pose and
    /// the number of inliers.
    pub(crate) fn refine_pose(&self, frame: &mut Frame, cam_from_world: &Se3) -> (Se3, usize) {
        let (idx, matches) = self.pose_matches(frame, cam_from_world);
        let options = PoseOnlyOptions::default();
        match optimize_pose(&intrinsics(self.camera), cam_from_world, &matches, &options) {
            Ok(rep) => {
                tracing::trace!(
                    matches = matches.len(),
                    inliers = rep.num_inliers,
                    rounds = rep.rounds,
                    iterations = rep.iterations,
                    initial_cost = rep.initial_inlier_cost,
                    final_cost = rep.final_inlier_cost,
                    optimised = rep.optimised,
                    "pose refinement"
                );
                for (k, &i) in idx.iter().enumerate() {
                    frame.outliers[i] = !rep.inliers[k];
                }
                (rep.cam_from_world, rep.num_inliers)
            }
            Err(_) => (*cam_from_world, 0),
        }
    }

    pub(crate) fn project(&self, cam_from_world: &Se3, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        let pc = cam_from_world.transform_point(p);
        if pc.z <= 0.0 {
            return None;
        }
        let px = Vector2::new(
            self.camera.fx * pc.x / pc.z + self.camera.cx,
            self.camera.fy * pc.y / pc.z + self.camera.cy,
        );
        self.camera.is_in_image(&px, 0.0).then_some(px)
    }

    /// Matches the last frame's landmarks, projected from `cam_from_world`, within `radius`
    /// pixels at level 0 (doubled when too few match) and refines the pose.
    pub(crate) fn track_last_frame(
        &self,
        last: &Frame,
        frame: &mut Frame,
        cam_from_world: &Se3,
        radius: f32,
    ) -> std::result::Result<Se3, LostReason> {
        let min_matches = self.config.min_frame_matches;
        self.track_last_frame_with(last, frame, cam_from_world, radius, min_matches)
    }

    /// [`View::track_last_frame`] with `min_matches` matches needed instead of
    /// `min_frame_matches` (a weak frame's last try).
    pub(crate) fn track_last_frame_with(
        &self,
        last: &Frame,
        frame: &mut Frame,
        cam_from_world: &Se3,
        radius: f32,
        min_matches: usize,
    ) -> std::result::Result<Se3, LostReason> {
        let m = &self.config.matching;
        let mut projected = Vec::new();
        for (i, l) in last.landmarks.iter().enumerate() {
            if last.outliers[i] {
                continue;
            }
            let Some(lm) = l.and_then(|l| self.map.landmark(l)) else {
                continue;
            };
            let Some(px) = self.project(cam_from_world, lm.point_in_world()) else {
                continue;
            };
            let kp = last.keypoints[i];
            projected.push(Projected {
                item: i,
                x: px.x as f32,
                y: px.y as f32,
                level: kp.level,
                descriptor: *lm.descriptor(),
                angle: kp.angle,
            });
        }
        let mut found = Vec::new();
        for widen in [1.0, 2.0] {
            found = search_by_projection(
                frame,
                &projected,
                radius * widen,
                1,
                m.th_high,
                m.ratio,
                m.check_orientation,
                false,
            );
            if found.len() >= min_matches {
                break;
            }
        }
        if found.len() < min_matches {
            return Err(LostReason::TooFewMatches {
                matches: found.len(),
                required: min_matches,
            });
        }
        for &(i, k) in &found {
            frame.landmarks[k] = last.landmarks[i];
        }
        let (pose, inliers) = self.refine_logged(
            "last frame",
            frame,
            projected.len(),
            found.len(),
            cam_from_world,
        );
        if inliers < self.config.min_frame_inliers {
            return Err(LostReason::TooFewInliers {
                inliers,
                required: self.config.min_frame_inliers,
            });
        }
        frame.drop_outliers();
        Ok(pose)
    }

    /// The local keyframes of a frame: those observing its matched landmarks (the one with
    /// most becomes the reference) and their best covisible neighbours.
    pub(crate) fn local_keyframes(&self, frame: &Frame) -> Vec<KeyframeId> {
        let mut votes: BTreeMap<KeyframeId, usize> = BTreeMap::new();
        for l in frame.landmarks.iter().flatten() {
            if let Some(lm) = self.map.landmark(*l) {
                for &(k, _) in lm.observations() {
                    *votes.entry(k).or_insert(0) += 1;
                }
            }
        }
        let mut ordered: Vec<(KeyframeId, usize)> = votes.into_iter().collect();
        ordered.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        let max = self.config.local_map_keyframes;
        let mut out: Vec<KeyframeId> = ordered.iter().take(max).map(|x| x.0).collect();
        for &(k, _) in ordered.iter().take(max) {
            if out.len() >= max {
                break;
            }
            for n in self.map.best_covisible(k, 10).unwrap_or_default() {
                if out.len() >= max {
                    break;
                }
                if !out.contains(&n) {
                    out.push(n);
                }
            }
        }
        out
    }

    /// Tracks the local map: the landmarks of the local keyframes that pass the viewing
    /// direction and distance checks are projected and matched, and the pose is refined again.
    pub(crate) fn track_local_map(
        &self,
        frame: &mut Frame,
        cam_from_world: &Se3,
    ) -> LocalMapResult {
        let local = self.local_keyframes(frame);
        let reference = local.first().copied();
        let mut counts = Vec::new();
        let landmarks = self.map.landmarks_seen_by(&local).unwrap_or_default();
        let center = cam_from_world.inverse().translation;
        let already: std::collections::BTreeSet<LandmarkId> =
            frame.landmarks.iter().flatten().copied().collect();
        let mut projected = Vec::new();
        let mut ids = Vec::new();
        let scale = frame.pyramid.scale_factor;
        for l in landmarks {
            if already.contains(&l) {
                continue;
            }
            let Some(lm) = self.map.landmark(l) else {
                continue;
            };
            let Some(px) = self.project(cam_from_world, lm.point_in_world()) else {
                continue;
            };
            let ray = lm.point_in_world() - center;
            let dist = ray.norm();
            if !lm.in_distance_range(dist) || lm.normal().dot(&ray) < 0.5 * dist {
                continue;
            }
            let level = lm.predict_level(dist, scale, frame.pyramid.levels);
            projected.push(Projected {
                item: ids.len(),
                x: px.x as f32,
                y: px.y as f32,
                level,
                descriptor: *lm.descriptor(),
                angle: None,
            });
            ids.push(l);
        }
        counts.extend(ids.iter().map(|&l| (l, false)));
        counts.extend(already.iter().map(|&l| (l, false)));
        let m = &self.config.matching;
        let found = search_by_projection(
            frame,
            &projected,
            m.radius_px,
            1,
            m.th_high,
            m.local_map_ratio,
            false,
            true,
        );
        for &(item, k) in &found {
            frame.landmarks[k] = Some(ids[item]);
        }
        let (pose, inliers) = self.refine_logged(
            "local map",
            frame,
            projected.len(),
            found.len(),
            cam_from_world,
        );
        let found: Vec<LandmarkId> = frame
            .landmarks
            .iter()
            .zip(&frame.outliers)
            .filter_map(|(l, o)| l.filter(|_| !*o))
            .collect();
        counts.extend(found.into_iter().map(|l| (l, true)));
        frame.drop_outliers();
        let refined = pose;
        let pose = if inliers < self.config.min_local_map_inliers {
            Err(LostReason::LocalMap {
                inliers,
                required: self.config.min_local_map_inliers,
            })
        } else {
            Ok(pose)
        };
        LocalMapResult {
            pose,
            refined,
            reference,
            counts,
        }
    }
}
