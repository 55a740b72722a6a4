//! Observers: callbacks for viewers and loggers, every method a no-op by default.

use dkslam_features::{Features, ImageF32};
use dkslam_loop::LoopClosure;
use dkslam_map::{KeyframeId, Map};
use dkslam_track::TrackingState;

use crate::slam::FrameOutcome;

/// Receives what the SLAM does, in order, on the thread that tracks: the one that calls [`crate::Slam::process`],
/// or the tracking thread of [`crate::AsyncSlam`].
pub trait Observer: Send {
    /// Before a frame is tracked: its index, timestamp, image (gray values in [0, 1]) and
    /// features (keypoints at level-0 pixels).
    fn frame_input(
        &mut self,
        index: usize,
        timestamp_ns: i64,
        image: &ImageF32,
        features: &Features,
    ) {
        let _ = (index, timestamp_ns, image, features);
    }
    /// After every frame.
    fn frame(&mut self, outcome: &FrameOutcome) {
        let _ = outcome;
    }
    /// After a keyframe was inserted and local mapping ran (the map as it is then).
    fn keyframe_inserted(&mut self, keyframe: KeyframeId, map: &Map) {
        let _ = (keyframe, map);
    }
    /// After a loop was closed and the map corrected.
    fn loop_closed(&mut self, closure: &LoopClosure, map: &Map) {
        let _ = (closure, map);
    }
    /// When the tracking state changes kind (not initialised, tracked, lost).
    fn state_changed(&mut self, from: &TrackingState, to: &TrackingState) {
        let _ = (from, to);
    }
}

/// Logs state changes and loop closures through `tracing`.
#[derive(Debug, Default)]
pub struct LogObserver;

impl Observer for LogObserver {
    fn loop_closed(&mut self, c: &LoopClosure, _map: &Map) {
        tracing::info!(current = %c.current, loop_keyframe = %c.loop_keyframe, matches = c.matches, "loop closed");
    }
    fn state_changed(&mut self, from: &TrackingState, to: &TrackingState) {
        tracing::info!(?from, ?to, "tracking state");
    }
}
