//! The relocaliser: tracking without a usable motion prior (ORB-SLAM's
//! `TrackReferenceKeyFrame` and `Relocalization`). The frame is matched by descriptor alone
//! against the reference keyframe and the best BoW candidates, a pose comes from the last
//! pose or from seeded PnP RANSAC, and a pose found again after lost frames must lie near the
//! constant-velocity prediction.

use dkslam_ba::CHI2_2DOF_95;
use dkslam_geom::Se3;
use dkslam_map::{KeyframeId, LandmarkId};
use nalgebra::Vector2;

use super::fine::View;
use super::report::LostReason;
use crate::frame::Frame;

/// RANSAC iterations of the relocalisation PnP.
const PNP_ITERATIONS: usize = 300;
/// BoW candidates tried when tracking has no motion prior.
const RELOCALISATION_CANDIDATES: usize = 5;
/// Ratio test of the descriptor-only matching (ORB-SLAM: 0.7 for the reference keyframe,
/// 0.75 for relocalisation).
const RELOCALISATION_RATIO: f32 = 0.75;
/// Covisible keyframes of the reference that may take over tracking while not lost.
const LOCAL_RETRACK_NEIGHBOURS: usize = 20;

/// After lost frames, a pose found again by descriptor matching alone must lie near where
/// the constant-velocity model puts the camera: within three times the distance it
/// predicts travelled since the last tracked frame, plus 0.05 map units (the map's scale is
/// set to a median depth of 1 at initialisation). Far points constrain the rotation well
/// and the position badly, and a position found from them can be tens of metres off (the
/// open-field turn of the city loop), which new keyframes would then build on.
pub(crate) fn implausible_jump(
    lost_frames: usize,
    velocity: Option<&Se3>,
    pose: &Se3,
    predicted: &Se3,
    gap: f64,
) -> Option<LostReason> {
    if lost_frames == 0 {
        return None;
    }
    let v = velocity?;
    let allowed = 3.0 * gap * v.translation.norm() + 0.05;
    let jump = (pose.inverse().translation - predicted.inverse().translation).norm();
    (jump > allowed).then_some(LostReason::ImplausibleJump { jump, allowed })
}

impl View<'_> {
    /// The reference keyframe if it is still in the map (local mapping may have culled it),
    /// else the newest keyframe.
    pub(crate) fn live_reference(&self, reference: Option<KeyframeId>) -> Option<KeyframeId> {
        reference
            .filter(|r| self.map.keyframe(*r).is_some())
            .or_else(|| self.map.last_keyframe().map(|k| k.id()))
    }

    /// ORB-SLAM's `TrackReferenceKeyFrame` and relocalisation without a motion prior: the
    /// frame's keypoints are matched by descriptor (strict threshold, ratio test, rotation
    /// check) to the landmarks of the reference keyframe, then to those of the best BoW
    /// candidates, and the pose is refined from the last pose or the candidate's.
    /// `reference` is the tracker's reference keyframe, `lost_frames` the frames lost since
    /// the last tracked one.
    pub(crate) fn track_by_keyframes(
        &self,
        frame: &mut Frame,
        last: Option<&Frame>,
        reference: Option<KeyframeId>,
        lost_frames: usize,
    ) -> Option<Se3> {
        // (keyframe, start pose; None: estimate it by PnP RANSAC)
        let mut candidates: Vec<(KeyframeId, Option<Se3>)> = Vec::new();
        if let (Some(r), Some(last)) = (self.live_reference(reference), last) {
            // Right after the last frame the camera is still near its pose; after lost frames
            // it may have turned far from it, so the pose comes from PnP RANSAC instead.
            let start = (lost_frames == 0).then(|| last.world_from_cam.inverse());
            candidates.push((r, start));
        }
        // While tracking (the last frame was tracked) only keyframes near the reference may
        // take over: an old keyframe of a revisited place would pull the pose onto the drifted
        // old map without a loop correction, and hide the loop from loop closing (it would be
        // covisible). Once lost, every BoW candidate may relocalise.
        let local: Option<std::collections::BTreeSet<KeyframeId>> =
            (lost_frames == 0 && last.is_some()).then(|| {
                self.live_reference(reference)
                    .map(|r| {
                        let mut s: std::collections::BTreeSet<KeyframeId> = self
                            .map
                            .best_covisible(r, LOCAL_RETRACK_NEIGHBOURS)
                            .unwrap_or_default()
                            .into_iter()
                            .collect();
                        s.insert(r);
                        s
                    })
                    .unwrap_or_default()
            });
        if let Some(bow) = self.map.bow() {
            for s in bow.query(&frame.binary, RELOCALISATION_CANDIDATES) {
                if let Some(k) = self.map.keyframe_of_bow_image(s.image) {
                    let allowed = local.as_ref().is_none_or(|l| l.contains(&k));
                    if allowed
                        && self.map.keyframe(k).is_some()
                        && !candidates.iter().any(|c| c.0 == k)
                    {
                        candidates.push((k, None));
                    }
                }
            }
        }
        let m = &self.config.matching;
        for (k, start) in candidates {
            let Some(kf) = self.map.keyframe(k) else {
                continue;
            };
            let mut projected = Vec::new();
            let mut ids = Vec::new();
            for (i, l) in kf.landmarks().iter().enumerate() {
                let Some(lm) = l.and_then(|l| self.map.landmark(l)) else {
                    continue;
                };
                projected.push((i, *lm.descriptor(), kf.keypoints()[i].angle));
                ids.push(lm.id());
            }
            let matches = crate::matching::search_by_descriptor(
                frame,
                &projected,
                m.th_low,
                RELOCALISATION_RATIO,
                m.check_orientation,
            );
            if matches.len() < self.config.min_frame_matches {
                continue;
            }
            let start = match start {
                Some(s) => s,
                None => {
                    let Some((pose, inl)) = self.pnp_start(frame, &matches, &ids) else {
                        continue;
                    };
                    let mut kept = Vec::with_capacity(matches.len());
                    for (m, ok) in matches.iter().zip(inl) {
                        if ok {
                            kept.push(*m);
                        }
                    }
                    for &(item, kp) in &kept {
                        frame.landmarks[kp] = Some(ids[item]);
                    }
                    pose
                }
            };
            if frame.landmarks.iter().all(Option::is_none) {
                for &(item, kp) in &matches {
                    frame.landmarks[kp] = Some(ids[item]);
                }
            }
            let (pose, inliers) = self.refine_pose(frame, &start);
            if inliers >= self.config.min_frame_inliers {
                frame.drop_outliers();
                return Some(pose);
            }
            frame.clear_matches();
        }
        None
    }

    /// A pose from descriptor matches `(item, keypoint)` to landmarks `ids[item]` by seeded PnP
    /// RANSAC, with the inlier flags of the matches.
    fn pnp_start(
        &self,
        frame: &Frame,
        matches: &[(usize, usize)],
        ids: &[LandmarkId],
    ) -> Option<(Se3, Vec<bool>)> {
        let c = &self.camera;
        let mut points = Vec::with_capacity(matches.len());
        let mut normalised = Vec::with_capacity(matches.len());
        let mut threshold = Vec::with_capacity(matches.len());
        let sf = f64::from(frame.pyramid.scale_factor);
        for &(item, kp) in matches {
            let lm = self.map.landmark(ids[item])?;
            let k = frame.keypoints[kp];
            points.push(*lm.point_in_world());
            normalised.push(Vector2::new(
                (f64::from(k.x) - c.cx) / c.fx,
                (f64::from(k.y) - c.cy) / c.fy,
            ));
            threshold.push(CHI2_2DOF_95.sqrt() * sf.powi(i32::from(k.level)) / c.fx);
        }
        let seed = self.config.seed ^ (frame.index as u64).wrapping_mul(0xD1B5_4A32_D192_ED03);
        let (pose, inl) =
            crate::pnp::pnp_ransac(&points, &normalised, &threshold, PNP_ITERATIONS, seed)?;
        (inl.iter().filter(|&&b| b).count() >= self.config.min_frame_inliers).then_some((pose, inl))
    }
}
