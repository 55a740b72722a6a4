//! What the tracker reports for each frame: its typed state, why initialisation refused or
//! tracking was lost, and the stage times.

use std::time::Duration;

use dkslam_geom::Se3;
use dkslam_map::{BaImportReport, KeyframeId};

use crate::two_view::TwoViewFailure;

/// Where initialisation stands.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum InitStatus {
    /// This frame became the first frame of an initialisation attempt.
    FirstFrame {
        /// Its keypoints.
        keypoints: usize,
    },
    /// The frame has too few keypoints to start (textureless view).
    TooFewKeypoints {
        /// Keypoints found.
        keypoints: usize,
        /// Keypoints needed.
        required: usize,
    },
    /// Too few matches with the first frame; this frame becomes the new first frame.
    TooFewMatches {
        /// Matches found.
        matches: usize,
        /// Matches needed.
        required: usize,
    },
    /// The two-view reconstruction refused (static camera, pure rotation, ambiguity, ...).
    TwoView(TwoViewFailure),
    /// The reconstruction was refused after the two-view BA.
    BadMap {
        /// Landmarks left.
        landmarks: usize,
        /// Fraction of them in front of both cameras.
        in_front: f64,
    },
}

/// Why a frame was not tracked.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum LostReason {
    /// Too few matches with the last frame, even with the wider search.
    TooFewMatches {
        /// Matches found.
        matches: usize,
        /// Matches needed.
        required: usize,
    },
    /// Too few inliers after the pose refinement.
    TooFewInliers {
        /// Inliers left.
        inliers: usize,
        /// Inliers needed.
        required: usize,
    },
    /// Too few inliers after tracking the local map.
    LocalMap {
        /// Inliers left.
        inliers: usize,
        /// Inliers needed.
        required: usize,
    },
    /// After lost frames, the pose found again is too far from where the motion model puts
    /// the camera (map units).
    ImplausibleJump {
        /// Distance from the predicted camera centre.
        jump: f64,
        /// Distance allowed.
        allowed: f64,
    },
    /// An earlier frame was lost and tracking has not recovered.
    StillLost,
    /// Localisation mode: no keyframe of the map matched the frame well enough.
    NotRelocalised,
    /// The frame's image could not be used (unreadable or corrupt file, wrong size): it was
    /// skipped ([`crate::Tracker::skip_frame`]) and keeps its place in the trajectory,
    /// untracked.
    BadFrame {
        /// Why, as the reader said it.
        reason: String,
    },
    /// The frame was dropped before tracking: the async pipeline was busy when it came
    /// (`dkslam::AsyncSlam::try_submit`). It keeps its place in the trajectory, untracked.
    Dropped,
}

/// The tracking state after a frame.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum TrackingState {
    /// No map yet.
    NotInitialised(InitStatus),
    /// The map was created with this frame.
    Initialised,
    /// Tracked.
    Ok,
    /// Not tracked.
    Lost(LostReason),
}

impl TrackingState {
    /// Whether the frame has a pose.
    pub fn is_tracked(&self) -> bool {
        matches!(self, Self::Ok | Self::Initialised)
    }
}

/// How far apart two camera poses are: the rotation between them and the distance between
/// their centres (map units).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PoseDifference {
    /// Angle of the relative rotation, degrees.
    pub rotation_deg: f64,
    /// Distance between the camera centres, map units.
    pub translation: f64,
}

impl PoseDifference {
    /// The difference between two `cam_from_world` poses.
    pub fn between(a: &Se3, b: &Se3) -> Self {
        let relative = a.compose(&b.inverse());
        let (ca, cb) = (a.inverse().translation, b.inverse().translation);
        Self {
            rotation_deg: relative.angle().to_degrees(),
            translation: (ca - cb).norm(),
        }
    }
}

/// Time spent in each stage of one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimes {
    /// Feature extraction.
    pub extract: Duration,
    /// Initialisation attempt.
    pub init: Duration,
    /// Coarse photometric alignment.
    pub coarse: Duration,
    /// Projection matching on the last frame and pose refinement.
    pub fine: Duration,
    /// Local-map tracking.
    pub local_map: Duration,
    /// Keyframe insertion and local mapping.
    pub keyframe: Duration,
    /// Handing the map over with the mapping thread: taking the snapshot tracked against when
    /// the map goes to the thread, and, when it comes back, replaying on it what was tracked
    /// meanwhile and freeing the snapshot. Zero without the mapping thread. Also counted in
    /// the stage it happened in (mostly [`StageTimes::keyframe`]).
    pub handover: Duration,
}

/// What happened to one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameReport {
    /// Index in the input.
    pub index: usize,
    /// Capture time, nanoseconds.
    pub timestamp_ns: i64,
    /// The state.
    pub state: TrackingState,
    /// The pose, when tracked.
    pub world_from_cam: Option<Se3>,
    /// Keypoints extracted.
    pub keypoints: usize,
    /// Landmarks matched (inliers).
    pub tracked: usize,
    /// The keyframe made from this frame.
    pub keyframe: Option<KeyframeId>,
    /// The keyframe whose local mapping finished with this frame: [`FrameReport::keyframe`]
    /// itself when mapping runs in [`crate::Tracker::track`]; with the mapping thread
    /// ([`crate::Tracker::set_mapping_thread`]), a keyframe of an earlier frame whose map came back
    /// during this one. Loop closing goes by this one, which has its BoW vector and its new
    /// landmarks.
    pub mapped: Option<KeyframeId>,
    /// The BoW database's loop result for [`FrameReport::mapped`] (for loop closing,
    /// `dkslam-loop`).
    pub loop_query: Option<dkslam_map::LoopResult>,
    /// With the mapping thread ([`crate::Tracker::set_local_ba_thread`]): the local BA of an
    /// earlier keyframe written into the map before this frame was tracked.
    pub local_ba_merged: Option<BaImportReport>,
    /// What the coarse stage did, when it ran ([`crate::TrackerConfig::coarse_stage`]); its
    /// errors against the final pose are filled in when the frame was tracked.
    pub coarse: Option<crate::CoarseReport>,
    /// A weak frame ([`crate::config::WeakTracking`]): tracked with this many local-map
    /// inliers, fewer than `min_local_map_inliers`, because its pose agrees with the motion
    /// model.
    pub weak: Option<usize>,
    /// Stage times.
    pub times: StageTimes,
}
