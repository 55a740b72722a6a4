//! What loop closing reports for each keyframe: a closed loop with its figures, or the typed
//! reason why not.

use std::time::Duration;

use dkslam_bow::NoLoopReason;
use dkslam_geom::Sim3;
use dkslam_map::KeyframeId;

/// Why a candidate keyframe was not accepted.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Rejection {
    /// The candidate or the current keyframe is no longer in the map.
    Gone,
    /// The candidate is covisible with the current keyframe (it is part of the local map, not
    /// a revisit).
    Covisible,
    /// GMS kept fewer matches than required.
    TooFewGmsInliers {
        /// GMS inliers.
        inliers: usize,
        /// Required (`min_gms_inliers`).
        required: usize,
    },
    /// Too few GMS matches have a landmark on both sides for a Sim(3).
    TooFewLandmarkMatches {
        /// Such matches.
        matches: usize,
        /// Required (`min_landmark_matches`).
        required: usize,
    },
    /// The Sim(3) RANSAC found too few inliers.
    Sim3Ransac {
        /// Best inlier count.
        inliers: usize,
        /// Required (`min_ransac_inliers`).
        required: usize,
    },
    /// Too few inliers after the Sim(3) optimisation.
    Sim3Optimisation {
        /// Inliers.
        inliers: usize,
        /// Required (`min_sim3_inliers`).
        required: usize,
    },
    /// Too few matches after projecting the loop neighbourhood with the corrected pose.
    TooFewProjectedMatches {
        /// Matches.
        matches: usize,
        /// Required (`min_total_matches`).
        required: usize,
    },
}

impl std::fmt::Display for Rejection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Gone => write!(f, "keyframe no longer in the map"),
            Self::Covisible => write!(f, "covisible with the current keyframe"),
            Self::TooFewGmsInliers { inliers, required } => {
                write!(f, "{inliers} GMS inliers, {required} required")
            }
            Self::TooFewLandmarkMatches { matches, required } => {
                write!(f, "{matches} matches with landmarks, {required} required")
            }
            Self::Sim3Ransac { inliers, required } => {
                write!(f, "Sim(3) RANSAC: {inliers} inliers, {required} required")
            }
            Self::Sim3Optimisation { inliers, required } => {
                write!(
                    f,
                    "Sim(3) optimisation: {inliers} inliers, {required} required"
                )
            }
            Self::TooFewProjectedMatches { matches, required } => {
                write!(f, "{matches} projected matches, {required} required")
            }
        }
    }
}

/// Time spent on one keyframe.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LoopTimings {
    /// Candidate selection.
    pub detect: Duration,
    /// Geometric verification of every candidate tried.
    pub verify: Duration,
    /// Correction: propagation, fusion, loop edge.
    pub correct: Duration,
    /// Essential-graph optimisation.
    pub essential_graph: Duration,
    /// Global BA.
    pub global_ba: Duration,
}

impl LoopTimings {
    /// The sum.
    pub fn total(&self) -> Duration {
        self.detect + self.verify + self.correct + self.essential_graph + self.global_ba
    }
}

/// A closed loop.
#[derive(Clone, Debug, PartialEq)]
pub struct LoopClosure {
    /// The new keyframe.
    pub current: KeyframeId,
    /// The old keyframe it closes on.
    pub loop_keyframe: KeyframeId,
    /// BoW score of the candidate.
    pub score: f64,
    /// GMS inliers.
    pub gms_inliers: usize,
    /// Sim(3) RANSAC inliers.
    pub ransac_inliers: usize,
    /// Sim(3) optimisation inliers.
    pub sim3_inliers: usize,
    /// Matched landmarks after the projection of the loop neighbourhood.
    pub matches: usize,
    /// The correction of the current keyframe: `world_from_cam` corrected composed with the
    /// inverse of the old one (scale = the drift the loop removes).
    pub correction: Sim3,
    /// Keyframes moved before the essential graph (the current one and its neighbours).
    pub corrected_keyframes: usize,
    /// Landmark fusions and new observations made.
    pub fused: usize,
    /// New covisibility links across the loop.
    pub loop_connections: usize,
    /// Keyframes in the essential graph.
    pub essential_keyframes: usize,
    /// Its edges.
    pub essential_edges: usize,
    /// Whether the global BA ran and was used.
    pub global_ba: bool,
    /// Whether the global BA was left to the caller ([`crate::LoopCloser::set_defer_global_ba`]).
    pub global_ba_deferred: bool,
    /// Times.
    pub timings: LoopTimings,
}

/// The loop outcome of one keyframe.
#[derive(Clone, Debug, PartialEq)]
pub enum LoopOutcome {
    /// Loop closing is switched off.
    Disabled,
    /// The BoW database found no consistent candidate.
    NoCandidate(NoLoopReason),
    /// Candidates were found and rejected: each with its reason.
    Rejected {
        /// `(candidate, reason)` in the order tried.
        candidates: Vec<(KeyframeId, Rejection)>,
        /// Times.
        timings: LoopTimings,
    },
    /// A loop was closed.
    Closed(Box<LoopClosure>),
}

impl LoopOutcome {
    /// The closure, if one was made.
    pub fn closure(&self) -> Option<&LoopClosure> {
        match self {
            Self::Closed(c) => Some(c),
            _ => None,
        }
    }

    /// The closure, if one was made, taken out of the outcome.
    pub fn into_closure(self) -> Option<Box<LoopClosure>> {
        match self {
            Self::Closed(c) => Some(c),
            _ => None,
        }
    }
}
