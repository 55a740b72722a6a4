//! Sim(3) corrections of keyframes and their landmarks (loop closing).

use std::collections::BTreeMap;

use dkslam_geom::{Se3, Sim3};

use crate::error::{MapError, Result};
use crate::ids::{KeyframeId, LandmarkId};
use crate::map::Map;

/// What [`Map::apply_sim3_correction`] changed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CorrectionReport {
    /// Keyframes moved.
    pub keyframes: usize,
    /// Landmarks moved.
    pub landmarks: usize,
}

impl Map {
    /// Applies corrected poses to a set of keyframes and carries their landmarks along.
    ///
    /// `corrected` maps keyframes to their corrected `world_from_cam` as a similarity (what a
    /// Sim(3) pose graph gives, scale included). Each landmark observed by one of them moves
    /// rigidly with one keyframe: its reference keyframe when that is in the set, else the
    /// lowest-id observer in the set. It is taken into that keyframe's camera frame with the
    /// old pose and back into the world with the corrected similarity, so a scale correction
    /// scales its depth. Each keyframe's new pose is the similarity's rotation and translation
    /// (its camera centre and orientation; the scale is absorbed by the landmarks). Viewing
    /// directions and distance ranges are updated. Frames that refer to these keyframes follow
    /// them (see [`Map::trajectory`]), their offsets from the keyframe scaled by the correction's
    /// scale so they keep their place in the corrected scene.
    ///
    /// # Errors
    /// [`MapError::UnknownKeyframe`] (checked before anything changes);
    /// [`MapError::InvalidValue`] for a non-finite or non-positive-scale similarity.
    pub fn apply_sim3_correction(
        &mut self,
        corrected: &BTreeMap<KeyframeId, Sim3>,
    ) -> Result<CorrectionReport> {
        for (&k, s) in corrected {
            if self.keyframe(k).is_none() {
                return Err(MapError::UnknownKeyframe(k));
            }
            let finite = s.translation.iter().all(|v| v.is_finite())
                && s.rotation.coords.iter().all(|v| v.is_finite())
                && s.scale.is_finite();
            if !finite || s.scale <= 0.0 {
                return Err(MapError::InvalidValue {
                    field: "corrected",
                    reason: format!("the similarity of {k} is not finite with positive scale"),
                });
            }
        }
        // Which keyframe carries each landmark: its reference keyframe when that is corrected,
        // else its lowest-id corrected observer (a landmark without one stays).
        let carrier: Vec<(LandmarkId, KeyframeId)> = self
            .landmarks
            .iter()
            .filter_map(|(&l, lm)| {
                if corrected.contains_key(&lm.reference()) {
                    return Some((l, lm.reference()));
                }
                lm.observations()
                    .iter()
                    .map(|o| o.0)
                    .filter(|k| corrected.contains_key(k))
                    .min()
                    .map(|k| (l, k))
            })
            .collect();
        // Old-to-new maps per keyframe, from the poses before any change.
        let moves: BTreeMap<KeyframeId, Sim3> = corrected
            .iter()
            .filter_map(|(&k, s)| {
                self.keyframe(k)
                    .map(|kf| (k, s.compose(&Sim3::from_se3(&kf.cam_from_world()))))
            })
            .collect();
        let mut report = CorrectionReport::default();
        for (l, k) in &carrier {
            if let (Some(m), Some(lm)) = (moves.get(k), self.landmarks.get_mut(l)) {
                lm.point_in_world = m.transform_point(&lm.point_in_world);
                report.landmarks += 1;
            }
        }
        for (&k, s) in corrected {
            if let Some(kf) = self.keyframes.get_mut(&k) {
                kf.data.world_from_cam = Se3::new(s.rotation, s.translation);
                report.keyframes += 1;
            }
        }
        // Every landmark a corrected keyframe observes has a carrier.
        for (l, _) in carrier {
            self.refresh_geometry(l);
        }
        // Frames keep their place in the corrected scene: their offsets from the reference
        // keyframe scale with it.
        for f in &mut self.frames {
            if let Some(p) = &mut f.pose {
                if let Some(s) = corrected.get(&p.reference) {
                    p.reference_from_cam.translation *= s.scale;
                }
            }
        }
        Ok(report)
    }
}
