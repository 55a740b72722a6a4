//! Culling rules for landmarks and keyframes (ORB-SLAM's `MapPointCulling` and
//! `KeyFrameCulling`, monocular settings).

use crate::error::Result;
use crate::ids::{KeyframeId, LandmarkId};
use crate::map::Map;

/// The culling thresholds, with ORB-SLAM's monocular values as defaults.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct CullParams {
    /// A recent landmark matched in fewer than this fraction of the frames it was predicted in
    /// view is removed (default 0.25).
    pub min_found_ratio: f64,
    /// Once `observation_grace` keyframes were created after it, a recent landmark needs more
    /// than this many observations (default 2).
    pub max_weak_observations: usize,
    /// Keyframes created after a landmark before the observation rule applies (default 2).
    pub observation_grace: u64,
    /// Keyframes created after a landmark after which it leaves the recent list (default 3).
    pub settle_after: u64,
    /// A keyframe is redundant when more than this fraction of its landmarks are redundant
    /// (default 0.9).
    pub keyframe_redundancy: f64,
    /// A landmark of a keyframe is redundant when at least this many other keyframes observe it
    /// at the same or a finer scale (default 3).
    pub redundant_observers: usize,
    /// "The same or a finer scale": the other observation's level is at most the keyframe's
    /// level plus this (default 1).
    pub scale_tolerance_levels: u8,
}

impl Default for CullParams {
    fn default() -> Self {
        Self {
            min_found_ratio: 0.25,
            max_weak_observations: 2,
            observation_grace: 2,
            settle_after: 3,
            keyframe_redundancy: 0.9,
            redundant_observers: 3,
            scale_tolerance_levels: 1,
        }
    }
}

/// What [`Map::cull_recent_landmarks`] did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct LandmarkCull {
    /// Landmarks removed, in the order of the input.
    pub removed: Vec<LandmarkId>,
    /// Landmarks still under probation (the new recent list), in the order of the input.
    pub still_recent: Vec<LandmarkId>,
    /// Landmarks that passed probation and left the list.
    pub settled: usize,
    /// Ids in the input that were no longer in the map.
    pub gone: usize,
}

impl Map {
    /// Applies the recent-landmark rules (in this order) to `recent`, the landmarks created in
    /// the last keyframes, given the newest keyframe `current`:
    /// 1. found/visible below [`CullParams::min_found_ratio`]: removed;
    /// 2. at least [`CullParams::observation_grace`] keyframes created since its first keyframe
    ///    and at most [`CullParams::max_weak_observations`] observations: removed;
    /// 3. at least [`CullParams::settle_after`] keyframes since: kept and settled;
    /// 4. otherwise kept on probation.
    pub fn cull_recent_landmarks(
        &mut self,
        current: KeyframeId,
        recent: &[LandmarkId],
        params: &CullParams,
    ) -> LandmarkCull {
        let mut out = LandmarkCull::default();
        for &id in recent {
            let Some(lm) = self.landmark(id) else {
                out.gone += 1;
                continue;
            };
            let age = current.0.saturating_sub(lm.first_keyframe().0);
            let remove = lm.found_ratio() < params.min_found_ratio
                || (age >= params.observation_grace
                    && lm.num_observations() <= params.max_weak_observations);
            if remove {
                // The landmark exists, so removal cannot fail.
                let _ = self.remove_landmark(id);
                out.removed.push(id);
            } else if age >= params.settle_after {
                out.settled += 1;
            } else {
                out.still_recent.push(id);
            }
        }
        out
    }

    /// Whether a keyframe is redundant under the keyframe rule: more than
    /// [`CullParams::keyframe_redundancy`] of the landmarks it observes are each observed by at
    /// least [`CullParams::redundant_observers`] other keyframes at the same or a finer scale.
    /// The root and keyframes with loop edges are never redundant.
    ///
    /// # Errors
    /// [`crate::MapError::UnknownKeyframe`].
    pub fn is_redundant_keyframe(&self, id: KeyframeId, params: &CullParams) -> Result<bool> {
        if Some(id) == self.root() || !self.loop_edges(id)?.is_empty() {
            return Ok(false);
        }
        let kf = self
            .keyframe(id)
            .ok_or(crate::error::MapError::UnknownKeyframe(id))?;
        let observed = self.observed(id);
        if observed.is_empty() {
            return Ok(false);
        }
        let mut redundant = 0usize;
        for &(i, l) in &observed {
            let Some(lm) = self.landmark(l) else { continue };
            if lm.num_observations() <= params.redundant_observers {
                continue;
            }
            let level = kf.keypoints()[i as usize].level;
            let limit = level.saturating_add(params.scale_tolerance_levels);
            let finer = lm
                .observations()
                .iter()
                .filter(|&&(k, j)| {
                    k != id
                        && self
                            .keyframe(k)
                            .and_then(|o| o.keypoints().get(j as usize))
                            .is_some_and(|kp| kp.level <= limit)
                })
                .count();
            if finer >= params.redundant_observers {
                redundant += 1;
            }
        }
        Ok(redundant as f64 > params.keyframe_redundancy * observed.len() as f64)
    }

    /// Removes the redundant keyframes ([`Map::is_redundant_keyframe`]) among the covisible
    /// keyframes of `current` (never `current` itself), in order of decreasing covisibility.
    /// Returns the removed keyframes.
    ///
    /// # Errors
    /// [`crate::MapError::UnknownKeyframe`] for `current`.
    pub fn cull_keyframes(
        &mut self,
        current: KeyframeId,
        params: &CullParams,
    ) -> Result<Vec<KeyframeId>> {
        let mut removed = Vec::new();
        for (k, _) in self.covisible_keyframes(current)? {
            if self.keyframe(k).is_some() && self.is_redundant_keyframe(k, params)? {
                self.remove_keyframe(k)?;
                removed.push(k);
            }
        }
        if !removed.is_empty() {
            tracing::debug!(?removed, "culled redundant keyframes");
        }
        Ok(removed)
    }
}
