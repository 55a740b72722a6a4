//! Tracker configuration: every threshold with its documented default (`TrackerConfig::default`),
//! read from TOML with unknown fields refused.

use serde::{Deserialize, Serialize};

use crate::error::{Result, TrackError};
use crate::two_view::TwoViewParams;

/// The configuration format version this build reads.
pub const CONFIG_VERSION: u32 = 1;

/// Descriptor-matching thresholds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MatchParams {
    /// Strict Hamming threshold (initialisation, fusion, triangulation; ORB-SLAM: 50 of 256).
    pub th_low: u32,
    /// Loose Hamming threshold (projection matching; ORB-SLAM: 100).
    pub th_high: u32,
    /// Ratio test: best < ratio x second best (default 0.9; 0.8 for the local map).
    pub ratio: f32,
    /// Ratio test of the local-map search (default 0.8).
    pub local_map_ratio: f32,
    /// Projection search radius at level 0, pixels, scaled by the pyramid level (paper: 7).
    pub radius_px: f32,
    /// Search window of the initialisation matching, pixels (ORB-SLAM: 100).
    pub init_window_px: f32,
    /// Keep only matches in the three strongest bins of a rotation histogram (when keypoints
    /// have orientations).
    pub check_orientation: bool,
}

impl Default for MatchParams {
    fn default() -> Self {
        Self {
            th_low: 50,
            th_high: 100,
            ratio: 0.9,
            local_map_ratio: 0.8,
            radius_px: 7.0,
            init_window_px: 100.0,
            check_orientation: true,
        }
    }
}

/// Checks on the coarse stage's pose (`TrackerConfig::coarse_stage`): when one fails, the fine
/// stage starts from the constant-velocity prediction instead. Each is off at 0.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CoarseParams {
    /// The photometric cost at the stage's pose must be at most `1 - this` times the cost at
    /// the prediction.
    pub min_cost_reduction: f32,
    /// Largest rotation between the stage's pose and the prediction, degrees.
    pub max_rotation_change_deg: f64,
    /// Largest distance between the stage's camera centre and the predicted one, as a multiple
    /// of the predicted step (the distance the motion model moves the camera since the last
    /// frame), plus 0.01 map units.
    pub max_translation_change: f64,
    /// Align only this many patches, those with the strongest image gradients (0: all the
    /// last frame's tracked landmarks).
    pub patches: usize,
    /// After each coarse level, leave out of the finer levels the patches whose mean absolute
    /// residual is above this many times the median (and above the Huber threshold, 0.04).
    pub patch_outlier_factor: f32,
    /// Projection search radius on the last frame (level 0, pixels) when the fine stage
    /// starts from the stage's pose (0: `matching.radius_px`, as from the prediction).
    pub radius_px: f32,
    /// Let the features decide: when the fine stage on the last frame succeeds from the
    /// stage's pose, run it again from the constant-velocity prediction (at
    /// `matching.radius_px`) and keep the result with more pose inliers (the stage's on a
    /// tie); the frames where the prediction wins get the verdict `fewer_inliers`. Costs a
    /// second projection search and pose refinement per frame.
    pub compare_inliers: bool,
}

impl Default for CoarseParams {
    fn default() -> Self {
        Self {
            min_cost_reduction: 0.0,
            max_rotation_change_deg: 0.0,
            max_translation_change: 0.0,
            patches: 0,
            patch_outlier_factor: 0.0,
            radius_px: 0.0,
            compare_inliers: false,
        }
    }
}

impl CoarseParams {
    /// Whether a pose `from_prediction` away from the prediction breaks the motion-model
    /// bounds; `predicted` is the predicted `cur_from_last`.
    pub(crate) fn beyond_motion_model(
        &self,
        from_prediction: &crate::tracker::PoseDifference,
        predicted: &dkslam_geom::Se3,
    ) -> bool {
        let rotation = self.max_rotation_change_deg > 0.0
            && from_prediction.rotation_deg > self.max_rotation_change_deg;
        let step = predicted.inverse().translation.norm();
        let translation = self.max_translation_change > 0.0
            && from_prediction.translation > self.max_translation_change * step + 0.01;
        rotation || translation
    }
}

/// Monocular initialisation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InitParams {
    /// Keypoints the first frame needs (ORB-SLAM: 100).
    pub min_keypoints: usize,
    /// Matches needed to attempt a reconstruction (ORB-SLAM: 100).
    pub min_matches: usize,
    /// Landmarks needed after the two-view BA (ORB-SLAM: 100).
    pub min_landmarks: usize,
    /// Frames after which a first frame that never initialised is replaced (default 30).
    pub max_frames_from_first: usize,
    /// Two-view reconstruction.
    pub two_view: TwoViewParams,
    /// Iterations of the two-view BA (ORB-SLAM: 20).
    pub ba_iterations: usize,
}

impl Default for InitParams {
    fn default() -> Self {
        Self {
            min_keypoints: 100,
            min_matches: 100,
            min_landmarks: 80,
            max_frames_from_first: 30,
            two_view: TwoViewParams::default(),
            ba_iterations: 20,
        }
    }
}

/// When a frame becomes a keyframe. A frame is inserted when
/// `frames since the last keyframe >= max_frames` or the time since it is at least
/// `max_interval_ns` (the paper's time interval), or when fewer than `tracked_ratio` of the
/// reference keyframe's well-observed landmarks are tracked and `min_frames` have passed;
/// never with fewer than `min_tracked` tracked landmarks.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KeyframeParams {
    /// Insert at least this often (frames; default 10).
    pub max_frames: usize,
    /// Insert at least this often (nanoseconds; default 0.5 s; 0 disables).
    pub max_interval_ns: i64,
    /// Frames before the ratio rule may fire (default 3).
    pub min_frames: usize,
    /// Ratio rule threshold (default 0.75; ORB-SLAM monocular: 0.9, with a busy local mapper
    /// holding insertions back).
    pub tracked_ratio: f64,
    /// Observations a reference landmark needs to count in the ratio (ORB-SLAM: 3).
    pub min_observations: usize,
    /// Never insert with fewer tracked landmarks (ORB-SLAM: 15).
    pub min_tracked: usize,
}

impl Default for KeyframeParams {
    fn default() -> Self {
        Self {
            max_frames: 10,
            max_interval_ns: 500_000_000,
            min_frames: 3,
            tracked_ratio: 0.75,
            min_observations: 3,
            min_tracked: 15,
        }
    }
}

/// Local mapping.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MappingParams {
    /// Covisible keyframes searched for new landmarks (ORB-SLAM monocular: 20).
    pub triangulation_neighbours: usize,
    /// Covisible keyframes searched for duplicates to fuse (default 10).
    pub fuse_neighbours: usize,
    /// Minimum baseline / median scene depth for triangulation (ORB-SLAM: 0.01).
    pub min_baseline_ratio: f64,
    /// Covisibility weight of the keyframes a local BA moves (default 1: all covisible).
    pub local_ba_min_weight: u32,
    /// Iterations of a local BA (default 25).
    pub local_ba_iterations: usize,
    /// Run keyframe culling after each keyframe.
    pub cull_keyframes: bool,
}

impl Default for MappingParams {
    fn default() -> Self {
        Self {
            triangulation_neighbours: 10,
            fuse_neighbours: 10,
            min_baseline_ratio: 0.01,
            local_ba_min_weight: 1,
            local_ba_iterations: 25,
            cull_keyframes: true,
        }
    }
}

/// Weak frames: a frame whose local map gives fewer inliers than
/// [`TrackerConfig::min_local_map_inliers`] still counts as tracked when it was tracked on the
/// last frame with the motion model and its refined pose agrees with the constant-velocity
/// prediction. Such a frame is where tracking passes a low-texture view (a bare wall) and the
/// keyframe it becomes maps what comes into view next; without it the frame is lost, and the
/// frames after it have only the last tracked frame's few landmarks to match. Measured in
/// docs/benchmarks.md, "Weak frames at the textureless wall".
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WeakTracking {
    /// Local-map inliers a weak frame needs at least (default 15); 0 turns weak frames off
    /// (every frame under `min_local_map_inliers` is lost, as in ORB-SLAM).
    pub min_inliers: usize,
    /// Largest distance between the weak pose's camera centre and the prediction's, as a
    /// multiple of the distance the motion model moves the camera over the frame (default 8:
    /// near a bare wall the velocity itself is noisy, so this bound is loose and the rotation
    /// bound does most of the work).
    pub max_translation_ratio: f64,
    /// Largest rotation between the weak pose and the prediction, degrees (default 2).
    pub max_rotation_deg: f64,
    /// Before a frame is lost while tracking, try the last frame's matches once more with
    /// `min_inliers` matches needed instead of `min_frame_matches`; the pose then counts only
    /// as a weak frame, through the same check (default false: on the room orbit it carries
    /// the one seed of five that still lost the wall through it, but on the city loop it
    /// raises the translation error; docs/benchmarks.md, "Weak frames at the textureless
    /// wall").
    pub relax_last_frame: bool,
}

impl Default for WeakTracking {
    fn default() -> Self {
        Self {
            min_inliers: 15,
            max_translation_ratio: 8.0,
            max_rotation_deg: 2.0,
            relax_last_frame: false,
        }
    }
}

/// Everything the tracker reads.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerConfig {
    /// Format version; must be [`CONFIG_VERSION`].
    pub version: u32,
    /// Seed of every random choice (RANSAC).
    pub seed: u64,
    /// Use the coarse photometric stage before projection matching (the paper's method); when
    /// false, the constant-velocity prediction alone seeds the fine stage (the paper's "Ours1").
    /// Default false for now: on the synthetic room orbit the coarse stage measurably loses
    /// track sooner (docs/benchmarks.md, "Tracking"), so it stays opt-in until that is fixed.
    pub coarse_stage: bool,
    /// Checks on the coarse stage's pose.
    pub coarse: CoarseParams,
    /// Matches after the last-frame search needed to go on (ORB-SLAM: 20, then a wider search).
    pub min_frame_matches: usize,
    /// Inliers after the pose refinement on the last frame (ORB-SLAM: 10).
    pub min_frame_inliers: usize,
    /// Inliers after the local-map refinement for the frame to count as tracked (ORB-SLAM: 30).
    pub min_local_map_inliers: usize,
    /// Frames under `min_local_map_inliers` that still count as tracked.
    pub weak: WeakTracking,
    /// Keyframes in the local map (ORB-SLAM: up to 80).
    pub local_map_keyframes: usize,
    /// Frames lost in a row after which the map is reset and initialisation starts again.
    pub reset_after_lost_frames: usize,
    /// A map of at most this many keyframes is reset at the first lost frame, without waiting
    /// for relocalisation (ORB-SLAM2's "track lost soon after initialisation": 5). A young map
    /// lost so soon was most likely initialised badly, and starting again beats relocalising
    /// against it. 0 turns the rule off.
    pub reset_young_map_keyframes: usize,
    /// Of the maps given up after tracking was lost, how many of the newest stay whole in
    /// [`crate::Mapper::archived_maps`]; older ones keep only their trajectories and sizes.
    /// Each whole map costs megabytes (about 4 MB for a 30-keyframe map at 640x480), so a long
    /// run that keeps losing track would otherwise grow without bound.
    pub archived_maps_kept_whole: usize,
    /// Matching thresholds.
    pub matching: MatchParams,
    /// Initialisation.
    pub init: InitParams,
    /// Keyframe decision.
    pub keyframes: KeyframeParams,
    /// Local mapping.
    pub mapping: MappingParams,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            version: CONFIG_VERSION,
            seed: 1,
            coarse_stage: false,
            coarse: CoarseParams::default(),
            min_frame_matches: 20,
            min_frame_inliers: 10,
            min_local_map_inliers: 30,
            weak: WeakTracking::default(),
            local_map_keyframes: 40,
            reset_after_lost_frames: 30,
            reset_young_map_keyframes: 5,
            archived_maps_kept_whole: 1,
            matching: MatchParams::default(),
            init: InitParams::default(),
            keyframes: KeyframeParams::default(),
            mapping: MappingParams::default(),
        }
    }
}

impl TrackerConfig {
    /// Checks the version and the ranges.
    ///
    /// # Errors
    /// [`TrackError::Config`] naming the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field, reason: String| Err(TrackError::Config { field, reason });
        if self.version != CONFIG_VERSION {
            return bad(
                "version",
                format!("{} (this build reads {CONFIG_VERSION})", self.version),
            );
        }
        let m = &self.matching;
        if !(m.ratio > 0.0 && m.ratio <= 1.0) {
            return bad(
                "matching.ratio",
                format!("{} (expected 0 < r <= 1)", m.ratio),
            );
        }
        if !(m.local_map_ratio > 0.0 && m.local_map_ratio <= 1.0) {
            return bad(
                "matching.local_map_ratio",
                format!("{} (expected 0 < r <= 1)", m.local_map_ratio),
            );
        }
        if !(m.radius_px > 0.0 && m.radius_px.is_finite()) {
            return bad(
                "matching.radius_px",
                format!("{} (expected > 0)", m.radius_px),
            );
        }
        if m.th_low > 256 || m.th_high > 256 {
            return bad("matching.th_low/th_high", "at most 256 bits".into());
        }
        let t = &self.init.two_view;
        if !(t.sigma_px > 0.0 && t.sigma_px.is_finite()) {
            return bad(
                "init.two_view.sigma_px",
                format!("{} (expected > 0)", t.sigma_px),
            );
        }
        if !(0.0..=1.0).contains(&t.homography_ratio) {
            return bad(
                "init.two_view.homography_ratio",
                format!("{} (expected 0..=1)", t.homography_ratio),
            );
        }
        if self.init.min_matches < 8 {
            return bad(
                "init.min_matches",
                format!("{} (at least 8)", self.init.min_matches),
            );
        }
        if self.min_frame_inliers < dkslam_ba::MIN_POSE_MATCHES {
            return bad(
                "min_frame_inliers",
                format!(
                    "{} (at least {})",
                    self.min_frame_inliers,
                    dkslam_ba::MIN_POSE_MATCHES
                ),
            );
        }
        if !(self.keyframes.tracked_ratio > 0.0 && self.keyframes.tracked_ratio <= 1.0) {
            return bad(
                "keyframes.tracked_ratio",
                format!("{} (expected 0 < r <= 1)", self.keyframes.tracked_ratio),
            );
        }
        let c = &self.coarse;
        if !(0.0..1.0).contains(&c.min_cost_reduction) {
            return bad(
                "coarse.min_cost_reduction",
                format!("{} (expected 0 <= x < 1)", c.min_cost_reduction),
            );
        }
        if !(c.radius_px >= 0.0 && c.radius_px.is_finite()) {
            return bad(
                "coarse.radius_px",
                format!("{} (expected >= 0; 0 is matching.radius_px)", c.radius_px),
            );
        }
        if !(c.patch_outlier_factor >= 0.0 && c.patch_outlier_factor.is_finite()) {
            return bad(
                "coarse.patch_outlier_factor",
                format!("{} (expected >= 0; 0 is off)", c.patch_outlier_factor),
            );
        }
        for (field, v) in [
            ("coarse.max_rotation_change_deg", c.max_rotation_change_deg),
            ("coarse.max_translation_change", c.max_translation_change),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(field, format!("{v} (expected >= 0; 0 is off)"));
            }
        }
        if self.local_map_keyframes == 0 {
            return bad("local_map_keyframes", "at least 1".into());
        }
        let w = &self.weak;
        if w.min_inliers > self.min_local_map_inliers {
            return bad(
                "weak.min_inliers",
                format!(
                    "{} (expected at most min_local_map_inliers, {}; 0 is off)",
                    w.min_inliers, self.min_local_map_inliers
                ),
            );
        }
        for (field, v) in [
            ("weak.max_translation_ratio", w.max_translation_ratio),
            ("weak.max_rotation_deg", w.max_rotation_deg),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(field, format!("{v} (expected a finite value >= 0)"));
            }
        }
        Ok(())
    }

    /// Parses TOML (unknown fields refused) and validates; `source` names the file in errors.
    ///
    /// # Errors
    /// [`TrackError::Config`].
    pub fn from_toml(text: &str, source: &str) -> Result<Self> {
        let c: Self = toml_from_str(text).map_err(|e| TrackError::Config {
            field: "toml",
            reason: format!("{source}: {e}"),
        })?;
        c.validate()?;
        Ok(c)
    }
}

fn toml_from_str(text: &str) -> std::result::Result<TrackerConfig, String> {
    toml::from_str(text).map_err(|e| e.to_string())
}
