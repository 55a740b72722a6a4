//! The keyframe policy: when a tracked frame should become a keyframe (ORB-SLAM's
//! `NeedNewKeyFrame`), from the spacing since the last keyframe and the share of the reference
//! keyframe's landmarks still tracked.

use dkslam_map::KeyframeId;

use super::fine::View;
use crate::frame::Frame;

/// Below this fraction of the reference keyframe's landmarks a keyframe is inserted at once.
const WEAK_TRACKING_RATIO: f64 = 0.5;

/// Whether a frame should become a keyframe.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum KeyframeNeed {
    No,
    /// By the spacing and ratio rules.
    Due,
    /// Tracking is fading (under [`WEAK_TRACKING_RATIO`] of the reference keyframe's).
    Urgent,
}

/// The last keyframe's frame index and time, which the spacing rules count from.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct KeyframePolicy {
    last_index: usize,
    last_ns: i64,
}

impl KeyframePolicy {
    /// `frame` became a keyframe (or the second keyframe of a new map).
    pub(crate) fn inserted(&mut self, frame: &Frame) {
        self.last_index = frame.index;
        self.last_ns = frame.timestamp_ns;
    }

    /// Whether `frame`, tracked with `reference` as its reference keyframe, should become a
    /// keyframe.
    pub(crate) fn need(
        &self,
        view: &View<'_>,
        frame: &Frame,
        reference: Option<KeyframeId>,
    ) -> KeyframeNeed {
        let p = &view.config.keyframes;
        let tracked = frame.tracked();
        if tracked < p.min_tracked {
            return KeyframeNeed::No;
        }
        let since = frame.index.saturating_sub(self.last_index);
        let by_count = since >= p.max_frames;
        let by_time =
            p.max_interval_ns > 0 && frame.timestamp_ns - self.last_ns >= p.max_interval_ns;
        // The two initial keyframes' landmarks have two observations each, so count those
        // until a third keyframe exists (as ORB-SLAM does); otherwise the ratio rules cannot
        // fire right after initialisation, when tracked landmarks fall fastest.
        let min_observations = if view.map.num_keyframes() <= 2 {
            p.min_observations.min(2)
        } else {
            p.min_observations
        };
        let reference_tracked = reference
            .and_then(|r| view.map.keyframe(r))
            .map(|kf| {
                kf.landmarks()
                    .iter()
                    .flatten()
                    .filter(|l| {
                        view.map
                            .landmark(**l)
                            .is_some_and(|lm| lm.num_observations() >= min_observations)
                    })
                    .count()
            })
            .unwrap_or(0);
        let by_ratio =
            since >= p.min_frames && (tracked as f64) < p.tracked_ratio * reference_tracked as f64;
        // Tracking is fading: insert now, whatever the spacing.
        let weak = since >= 1 && (tracked as f64) < WEAK_TRACKING_RATIO * reference_tracked as f64;
        if weak {
            KeyframeNeed::Urgent
        } else if by_count || by_time || by_ratio {
            KeyframeNeed::Due
        } else {
            KeyframeNeed::No
        }
    }
}
