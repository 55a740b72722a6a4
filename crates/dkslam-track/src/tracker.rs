//! The tracker: initialisation, coarse-to-fine tracking, the keyframe decision and (in sync
//! mode) local mapping, frame by frame.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use dkslam_ba::{
    optimize_pose, solve, BaOptions, Gauge, Intrinsics, Observation, PoseMatch, PoseOnlyOptions,
    RobustKernel, CHI2_2DOF_95,
};
use dkslam_features::{FeatureExtractor, ImageF32};
use dkslam_geom::{PinholeCamera, Se3};
use dkslam_map::{
    BaExportOptions, BaImportReport, BaSelection, BaWorker, KeyframeId, LandmarkId, Map, MapBow,
    Pyramid,
};
use image::GrayImage;
use nalgebra::{Vector2, Vector3};

use crate::config::TrackerConfig;
use crate::error::{Result, TrackError};
use crate::frame::Frame;
use crate::mapping;
use crate::mapping_thread::{Mapped, MappingThread};
use crate::matching::{search_by_projection, search_for_initialization, Projected};
use crate::photometric;
use crate::two_view::{self, TwoViewFailure};

/// Below this fraction of the reference keyframe's landmarks a keyframe is inserted at once.
const WEAK_TRACKING_RATIO: f64 = 0.5;
/// RANSAC iterations of the relocalisation PnP.
const PNP_ITERATIONS: usize = 300;
/// BoW candidates tried when tracking has no motion prior.
const RELOCALISATION_CANDIDATES: usize = 5;
/// Ratio test of the descriptor-only matching (ORB-SLAM: 0.7 for the reference keyframe,
/// 0.75 for relocalisation).
const RELOCALISATION_RATIO: f32 = 0.75;
/// Covisible keyframes of the reference that may take over tracking while not lost.
const LOCAL_RETRACK_NEIGHBOURS: usize = 20;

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
    /// itself when mapping runs in [`Tracker::track`]; with the mapping thread
    /// ([`Tracker::set_mapping_thread`]), a keyframe of an earlier frame whose map came back
    /// during this one. Loop closing goes by this one, which has its BoW vector and its new
    /// landmarks.
    pub mapped: Option<KeyframeId>,
    /// The BoW database's loop result for [`FrameReport::mapped`] (for loop closing,
    /// `dkslam-loop`).
    pub loop_query: Option<dkslam_map::LoopResult>,
    /// With the mapping thread ([`Tracker::set_local_ba_thread`]): the local BA of an
    /// earlier keyframe written into the map before this frame was tracked.
    pub local_ba_merged: Option<BaImportReport>,
    /// Stage times.
    pub times: StageTimes,
}

/// The monocular tracker with synchronous local mapping.
pub struct Tracker {
    config: TrackerConfig,
    camera: PinholeCamera,
    map: Map,
    /// First frame of the current initialisation attempt, with the prior positions of its
    /// keypoints in the latest frame.
    first: Option<(Frame, Vec<(f32, f32)>)>,
    last: Option<Frame>,
    /// `cur_from_last` per frame, from the last two tracked frames.
    velocity: Option<Se3>,
    reference: Option<KeyframeId>,
    last_keyframe_index: usize,
    last_keyframe_ns: i64,
    recent_landmarks: Vec<LandmarkId>,
    lost_frames: usize,
    frames_seen: usize,
    pending_untracked: Vec<i64>,
    archived_maps: Vec<Map>,
    last_loop_result: Option<dkslam_map::LoopResult>,
    /// Localisation mode: the map is fixed, and the poses go here instead of into it.
    localization: Option<Vec<(i64, Option<Se3>)>>,
    /// Mapping in a loaded map ([`Tracker::continue_in`]) until the first frame is placed in it.
    relocalise_in_map: bool,
    /// The mapping thread that solves each keyframe's local BA
    /// ([`Tracker::set_local_ba_thread`]); `None`: local BA runs in [`Tracker::track`].
    local_ba: Option<BaWorker>,
    /// The keyframe whose local BA is in flight.
    local_ba_for: Option<KeyframeId>,
    /// The local-mapping thread ([`Tracker::set_mapping_thread`]).
    mapping_thread: Option<MappingThread>,
    /// While the map is on the mapping thread: what was written into the snapshot tracked
    /// against meanwhile, to replay on the map when it comes back.
    away: Option<Away>,
    /// Keyframes whose map came back without being reported yet (in [`Tracker::map_mut`],
    /// or later in a frame that already reports one), oldest first, for the next reports.
    unreported: std::collections::VecDeque<MappedKeyframe>,
    /// A failure of the mapping thread noticed in [`Tracker::map_mut`], for the next
    /// [`Tracker::track`].
    mapping_error: Option<TrackError>,
}

/// A keyframe whose local mapping finished, with its BoW loop result.
type MappedKeyframe = (KeyframeId, Option<dkslam_map::LoopResult>);

/// What the tracker wrote into the snapshot while the map was on the mapping thread.
struct Away {
    /// Frames of the snapshot's trajectory before it was taken.
    frames_before: usize,
    /// Visibility (`false`) and found (`true`) counts, landmark by landmark.
    counts: Vec<(LandmarkId, bool)>,
}

/// Whether a frame should become a keyframe.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum KeyframeNeed {
    No,
    /// By the spacing and ratio rules.
    Due,
    /// Tracking is fading (under [`WEAK_TRACKING_RATIO`] of the reference keyframe's).
    Urgent,
}

impl std::fmt::Debug for Tracker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tracker")
            .field("map", &self.map)
            .field("initialised", &self.last.is_some())
            .field("reference", &self.reference)
            .field("mapping_busy", &self.mapping_busy())
            .finish()
    }
}

fn intrinsics(camera: &PinholeCamera) -> Intrinsics {
    Intrinsics::Pinhole {
        fx: camera.fx,
        fy: camera.fy,
        cx: camera.cx,
        cy: camera.cy,
    }
}

impl Tracker {
    /// A tracker for images of `camera`.
    ///
    /// # Errors
    /// [`TrackError::Config`] from [`TrackerConfig::validate`].
    pub fn new(config: TrackerConfig, camera: PinholeCamera) -> Result<Self> {
        Self::with_map(config, camera, Self::fresh_map()?)
    }

    fn with_map(config: TrackerConfig, camera: PinholeCamera, map: Map) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            config,
            camera,
            map,
            first: None,
            last: None,
            velocity: None,
            reference: None,
            last_keyframe_index: 0,
            last_keyframe_ns: 0,
            recent_landmarks: Vec::new(),
            lost_frames: 0,
            frames_seen: 0,
            pending_untracked: Vec::new(),
            archived_maps: Vec::new(),
            last_loop_result: None,
            localization: None,
            relocalise_in_map: false,
            local_ba: None,
            local_ba_for: None,
            mapping_thread: None,
            away: None,
            unreported: std::collections::VecDeque::new(),
            mapping_error: None,
        })
    }

    /// A tracker in localisation mode: it tracks against `map` (a map saved by an earlier run,
    /// in the same camera's units) without changing it: no initialisation (the first frame and
    /// every frame after a loss is relocalised against the map's keyframes through its BoW
    /// database), no new keyframes or landmarks, no new map when lost. Poses are in the map's
    /// world frame; [`Tracker::trajectory`] gives them.
    ///
    /// # Errors
    /// [`TrackError::Config`] for an invalid configuration; [`TrackError::UnusableMap`] for a
    /// map without keyframes or without a BoW database.
    pub fn localize_in(config: TrackerConfig, camera: PinholeCamera, map: Map) -> Result<Self> {
        if map.num_keyframes() == 0 {
            return Err(crate::TrackError::UnusableMap("it has no keyframes".into()));
        }
        if map.bow().is_none() {
            return Err(crate::TrackError::UnusableMap(
                "it has no BoW database (relocalisation needs one)".into(),
            ));
        }
        let mut t = Self::with_map(config, camera, map)?;
        t.localization = Some(Vec::new());
        Ok(t)
    }

    /// A tracker that goes on mapping in `map` (saved by an earlier run, same camera): the
    /// first frame is relocalised against the map's keyframes through its BoW database instead
    /// of initialising, and from then on tracking, new keyframes, local mapping (and loop
    /// closing, for the caller) work as in a new run, in the map's world frame. Should
    /// relocalisation fail for [`TrackerConfig::reset_after_lost_frames`] frames, the loaded
    /// map is archived ([`Tracker::archived_maps`]) and a new one initialised, as after a loss.
    ///
    /// # Errors
    /// As [`Tracker::localize_in`].
    pub fn continue_in(config: TrackerConfig, camera: PinholeCamera, map: Map) -> Result<Self> {
        let mut t = Self::localize_in(config, camera, map)?;
        t.localization = None;
        t.relocalise_in_map = true;
        t.frames_seen = 0;
        Ok(t)
    }

    /// Whether the tracker is in localisation mode ([`Tracker::localize_in`]).
    pub fn is_localization(&self) -> bool {
        self.localization.is_some()
    }

    /// Every frame, `(timestamp, world_from_cam)` (`None` when not tracked): the map's
    /// trajectory, or in localisation mode the frames localised in it.
    pub fn trajectory(&self) -> Vec<(i64, Option<Se3>)> {
        match &self.localization {
            Some(l) => l.clone(),
            None => self.map.trajectory(),
        }
    }

    fn fresh_map() -> Result<Map> {
        let mut map = Map::new();
        map.set_bow(Some(
            MapBow::new(dkslam_map::BowParams::default()).map_err(dkslam_map::MapError::from)?,
        ));
        Ok(map)
    }

    /// The configuration.
    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }
    /// The camera.
    pub fn camera(&self) -> &PinholeCamera {
        &self.camera
    }
    /// The map. While the map is on the mapping thread ([`Tracker::mapping_busy`]), the
    /// snapshot tracked against meanwhile: the map as it was when the keyframe being mapped
    /// was inserted, without its BoW database, plus the frames tracked since.
    pub fn map(&self) -> &Map {
        &self.map
    }
    /// The map, for a loop closer (`dkslam-loop`) or another back end that corrects it in
    /// place. After changing keyframe poses call [`Tracker::map_corrected`] so that tracking
    /// goes on from the corrected last frame. With the mapping thread, this waits for the
    /// map to come back (the keyframe it mapped is reported with the next frame, as is a
    /// failure of the thread).
    pub fn map_mut(&mut self) -> &mut Map {
        if let Err(e) = self.bring_map_back(true) {
            self.mapping_error = Some(e);
        }
        &mut self.map
    }

    /// Whether the map is on the mapping thread ([`Tracker::set_mapping_thread`]).
    pub fn mapping_busy(&self) -> bool {
        self.mapping_thread
            .as_ref()
            .is_some_and(MappingThread::busy)
    }

    /// Runs the whole of each keyframe's local mapping on a mapping thread when `on` (the
    /// `mapping_thread` of `dkslam`'s async mode, ORB-SLAM's `LocalMapping` thread): the map
    /// goes to the thread with the new keyframe (BoW vector, culling, triangulation, fusion,
    /// local BA, keyframe culling), and the frames that come meanwhile are tracked against a
    /// snapshot of the map as it was at the keyframe ([`Map::snapshot`]). When the map comes
    /// back (checked at each frame, [`Tracker::poll_mapping`]), the frames tracked meanwhile
    /// go into its trajectory relative to their reference keyframes, so they follow the local
    /// BA, and the keyframe is reported as [`FrameReport::mapped`] with its loop result.
    /// A frame that should become a keyframe while the map is away is not made one, unless
    /// tracking is fading, when it waits for the map; a lost frame also waits for it (to
    /// relocalise with the BoW database). Results then depend on timing. It supersedes
    /// [`Tracker::set_local_ba_thread`]. Off (the default), local mapping runs in
    /// [`Tracker::track`]; switching it off waits for the map.
    ///
    /// # Errors
    /// [`dkslam_map::MapError::Thread`] when the thread cannot be started or has stopped;
    /// errors of the local mapping that was in flight.
    pub fn set_mapping_thread(&mut self, on: bool) -> Result<()> {
        match (on, self.mapping_thread.is_some()) {
            (true, false) => {
                self.merge_local_ba()?;
                self.mapping_thread = Some(MappingThread::spawn(self.config, self.camera)?);
            }
            (false, true) => {
                self.bring_map_back(true)?;
                self.mapping_thread = None;
            }
            _ => {}
        }
        Ok(())
    }

    /// Takes the map back from the mapping thread if it is done with it (`wait`: waiting for
    /// it), replays on it what was tracked meanwhile, and returns the keyframe it mapped with
    /// that keyframe's loop result (also when it came back in [`Tracker::map_mut`] since the
    /// last report). `None` without the thread or while it still works.
    ///
    /// # Errors
    /// [`dkslam_map::MapError::Thread`] when the thread has stopped (its map is lost; tracking
    /// goes on in the snapshot); an error of the local mapping itself, after the map is back.
    pub fn poll_mapping(&mut self, wait: bool) -> Result<Option<MappedKeyframe>> {
        if let Some(e) = self.mapping_error.take() {
            return Err(e);
        }
        if let Some(m) = self.unreported.pop_front() {
            return Ok(Some(m));
        }
        self.collect_map(wait)
    }

    /// The map back from the thread when it is done with it (`wait`: waiting for it), with
    /// the keyframe it mapped; `None` without the thread, or while it works and `wait` is
    /// false.
    fn collect_map(&mut self, wait: bool) -> Result<Option<MappedKeyframe>> {
        let Some(thread) = self.mapping_thread.as_mut() else {
            return Ok(None);
        };
        match thread.poll(wait) {
            Ok(Some(m)) => self.map_back(m),
            Ok(None) => Ok(None),
            Err(e) => {
                self.away = None;
                Err(e)
            }
        }
    }

    /// The map back from the thread (`wait`: waiting for it), its keyframe kept for the next
    /// report.
    fn bring_map_back(&mut self, wait: bool) -> Result<()> {
        if let Some(m) = self.collect_map(wait)? {
            self.unreported.push_back(m);
        }
        Ok(())
    }

    /// The map back from the thread later in a frame (`wait`: waiting for it): its keyframe
    /// goes into `mapped`, this frame's report, unless that report already has one
    /// (`reported`, or `mapped` already set), when the next report has it.
    fn collect_map_in_frame(
        &mut self,
        wait: bool,
        mapped: &mut Option<MappedKeyframe>,
        reported: bool,
    ) -> Result<()> {
        if let Some(m) = self.collect_map(wait)? {
            if reported || mapped.is_some() {
                self.unreported.push_back(m);
            } else {
                *mapped = Some(m);
            }
        }
        Ok(())
    }

    fn map_back(&mut self, m: Mapped) -> Result<Option<MappedKeyframe>> {
        let snapshot = std::mem::replace(&mut self.map, *m.map);
        let away = self.away.take();
        if let Some(a) = away {
            for record in snapshot.frames().iter().skip(a.frames_before) {
                match self.map.append_frame_record(*record) {
                    Ok(()) => {}
                    Err(dkslam_map::MapError::UnknownKeyframe(_)) => {
                        // Its reference keyframe was culled on the thread: record it against
                        // the keyframe just mapped (or the newest), at its tracked pose.
                        let world = snapshot.world_from_frame(record);
                        let reference = Some(m.keyframe)
                            .filter(|k| self.map.keyframe(*k).is_some())
                            .or_else(|| self.map.last_keyframe().map(|k| k.id()));
                        match (world, reference) {
                            (Some(w), Some(r)) => {
                                self.map.record_frame(record.timestamp_ns, &w, r)?;
                            }
                            _ => self.map.record_lost_frame(record.timestamp_ns),
                        }
                    }
                    Err(e) => return Err(e.into()),
                }
            }
            for (l, found) in a.counts {
                let _ = if found {
                    self.map.increase_found(l, 1)
                } else {
                    self.map.increase_visible(l, 1)
                };
            }
        }
        if let Some(e) = m.error {
            return Err(e);
        }
        self.recent_landmarks = m.recent;
        tracing::debug!(keyframe = %m.keyframe, time = ?m.time, "local mapping back from its thread");
        // The keyframe's frame, when it is still the last one, takes its new matches (as after
        // local mapping in place).
        if let (Some(last), Some(k)) = (self.last.as_mut(), self.map.keyframe(m.keyframe)) {
            if last.timestamp_ns == k.timestamp_ns() && last.landmarks.len() == k.len() {
                last.landmarks = k.landmarks().to_vec();
            }
        }
        self.reread_last_frame();
        Ok(Some((m.keyframe, m.loop_result)))
    }

    /// Takes the map back from the mapping thread if it is done with it, without waiting;
    /// the keyframe it mapped is reported with the next frame. Returns whether the map is here
    /// (always, without the thread).
    ///
    /// # Errors
    /// As [`Tracker::poll_mapping`].
    pub fn take_map_back(&mut self) -> Result<bool> {
        self.bring_map_back(false)?;
        Ok(!self.mapping_busy())
    }

    /// Counts a landmark as visible (`found` false) or found in a frame, also for the map on
    /// the mapping thread.
    fn count(&mut self, l: LandmarkId, found: bool) {
        let r = if found {
            self.map.increase_found(l, 1)
        } else {
            self.map.increase_visible(l, 1)
        };
        if r.is_ok() {
            if let Some(a) = self.away.as_mut() {
                a.counts.push((l, found));
            }
        }
    }

    /// Re-reads the last frame's pose from the map's trajectory (frames are stored relative to
    /// their reference keyframe, so a correction of the keyframes moves them), forgets the
    /// landmarks that the correction fused away, and scales the constant-velocity model's
    /// translation by `scale`, the scale of the correction at the current keyframe (a loop
    /// closure's `correction.scale`; 1 for a rigid correction): the scene around the camera
    /// grew or shrank by it, and so does the motion between frames.
    /// A local BA in flight on the mapping thread is dropped: it was solved on the map before
    /// the correction.
    pub fn map_corrected(&mut self, scale: f64) {
        if let Some(v) = self.velocity.as_mut() {
            if scale.is_finite() && scale > 0.0 {
                v.translation *= scale;
            }
        }
        if let Some(w) = self.local_ba.as_mut() {
            w.invalidate();
        }
        self.reread_last_frame();
    }

    /// The last frame's pose from the map's trajectory, without the landmarks removed since.
    fn reread_last_frame(&mut self) {
        let Some(last) = self.last.as_mut() else {
            return;
        };
        if let Some((t, Some(pose))) = self.map.last_frame() {
            if t == last.timestamp_ns {
                last.world_from_cam = pose;
            }
        }
        for l in last.landmarks.iter_mut() {
            if l.is_some_and(|id| self.map.landmark(id).is_none()) {
                *l = None;
            }
        }
        if self
            .reference
            .is_some_and(|r| self.map.keyframe(r).is_none())
        {
            self.reference = self.live_reference();
        }
    }

    /// Solves each new keyframe's local BA on a mapping thread when `on` (the async mode of
    /// `dkslam`): local mapping triangulates, fuses and culls as before, exports the local BA
    /// and hands it to the thread, and [`Tracker::track`] returns; the solution is written
    /// back ([`Map::import_ba`]) when the next frame comes, before it is tracked (waiting for
    /// it if needed), so the BA overlaps with what the caller does between frames (loop
    /// closing, observers, the next extraction) and the results do not depend on timing.
    /// (Writing it back later, while frames go on being tracked against the landmarks it
    /// will move, lost the scale on the KITTI 06 snippet: 0.13 m ATE became 1.2-8 m.)
    /// A loop correction ([`Tracker::map_corrected`]) or a new map drops the one in flight.
    /// Off (the default), local BA runs before [`Tracker::track`] returns; switching it off
    /// writes back the one in flight first.
    ///
    /// # Errors
    /// [`dkslam_map::MapError::Thread`] when the thread cannot be started or has stopped;
    /// map errors from the write-back.
    pub fn set_local_ba_thread(&mut self, on: bool) -> Result<()> {
        match (on, self.local_ba.is_some()) {
            (true, false) => self.local_ba = Some(BaWorker::spawn("local BA")?),
            (false, true) => {
                self.merge_local_ba()?;
                self.local_ba = None;
            }
            _ => {}
        }
        Ok(())
    }

    /// Writes the mapping thread's local BA into the map, waiting for it if it is still in
    /// flight, then culls the keyframe's neighbourhood (as local mapping does after an
    /// in-place BA; also when the BA was dropped or not usable) and re-reads the last frame's
    /// pose from the map's trajectory.
    fn merge_local_ba(&mut self) -> Result<Option<BaImportReport>> {
        let epoch = self.archived_maps.len();
        let solved = match self.local_ba.as_mut() {
            Some(w) => w.finished(epoch, true)?,
            None => None,
        };
        let report = match solved {
            Some(s) => Some(
                self.map
                    .import_ba(&s.export, &s.problem, &s.report.outliers)?,
            ),
            None => None,
        };
        let culled = match self.local_ba_for.take() {
            Some(kf) => {
                mapping::cull_keyframes(&mut self.map, kf, &self.config)?;
                true
            }
            None => false,
        };
        if report.is_some() || culled {
            self.reread_last_frame();
        }
        Ok(report)
    }

    /// Maps given up after tracking was lost for too long (oldest first).
    pub fn archived_maps(&self) -> &[Map] {
        &self.archived_maps
    }
    /// Takes the map out (the tracker starts again from scratch), waiting for the mapping
    /// thread to give it back (should that thread have failed, the snapshot tracked against).
    pub fn into_map(mut self) -> Map {
        if let Err(e) = self.bring_map_back(true) {
            tracing::warn!(%e, "local mapping failed at the end");
        }
        std::mem::take(&mut self.map)
    }

    /// Extracts features from `image` and tracks it.
    ///
    /// # Errors
    /// [`TrackError::ImageSize`] for an image that does not match the camera; extraction errors.
    pub fn track_image(
        &mut self,
        extractor: &mut dyn FeatureExtractor,
        image: &GrayImage,
        timestamp_ns: i64,
        pyramid: Pyramid,
    ) -> Result<FrameReport> {
        if image.width() != self.camera.width || image.height() != self.camera.height {
            return Err(TrackError::ImageSize {
                width: image.width(),
                height: image.height(),
                camera_width: self.camera.width,
                camera_height: self.camera.height,
            });
        }
        let t = Instant::now();
        let features = extractor.extract(image)?;
        let extract = t.elapsed();
        let mut report =
            self.track_features(features, ImageF32::from_gray(image), timestamp_ns, pyramid)?;
        report.times.extract = extract;
        Ok(report)
    }

    /// Tracks an image whose features were extracted elsewhere (the extraction thread of the
    /// async mode): `image` is the same image as `ImageF32::from_gray` gives, for the coarse
    /// stage. The frame gets the next index, as in [`Tracker::track_image`]; the report's
    /// extraction time is zero.
    ///
    /// # Errors
    /// [`TrackError::ImageSize`] for an image that does not match the camera; as
    /// [`Tracker::track`].
    pub fn track_features(
        &mut self,
        features: dkslam_features::Features,
        image: ImageF32,
        timestamp_ns: i64,
        pyramid: Pyramid,
    ) -> Result<FrameReport> {
        if image.width != self.camera.width as usize || image.height != self.camera.height as usize
        {
            return Err(TrackError::ImageSize {
                width: image.width as u32,
                height: image.height as u32,
                camera_width: self.camera.width,
                camera_height: self.camera.height,
            });
        }
        let frame = Frame::new(
            self.frames_seen,
            timestamp_ns,
            features,
            pyramid,
            &self.camera,
            image,
        );
        self.track(frame)
    }

    /// Tracks a frame whose features were extracted by the caller.
    ///
    /// # Errors
    /// Only on internal failures of the map or BA (bugs); tracking failures are states.
    pub fn track(&mut self, mut frame: Frame) -> Result<FrameReport> {
        self.frames_seen += 1;
        // The previous keyframe's local BA goes in before this frame is tracked: tracking
        // against landmarks that a local BA will move two or more frames later loses the
        // scale on the KITTI snippet (docs/benchmarks.md, "End to end").
        let local_ba_merged = self.merge_local_ba()?;
        // The mapping thread's map, when it is back. A frame after a lost one waits for it:
        // relocalisation needs the BoW database, which the snapshot has not.
        if self.lost_frames > 0 || self.last.is_none() {
            self.bring_map_back(true)?;
        }
        let mapped_before = self.poll_mapping(false)?;
        // Back later during this frame (it waited for the map); should one be back already,
        // the next report has it.
        let mut mapped = None;
        let mut times = StageTimes::default();
        let keypoints = frame.len();
        let index = frame.index;
        let timestamp_ns = frame.timestamp_ns;
        let report = |state, pose, tracked, keyframe, times| {
            let (mapped, loop_query) = match mapped_before {
                Some((k, q)) => (Some(k), q),
                None => (None, None),
            };
            FrameReport {
                index,
                timestamp_ns,
                state,
                world_from_cam: pose,
                keypoints,
                tracked,
                keyframe,
                mapped,
                loop_query,
                local_ba_merged,
                times,
            }
        };
        if self.last.is_none() && (self.localization.is_some() || self.relocalise_in_map) {
            let t = Instant::now();
            let tracked = self
                .track_by_keyframes(&mut frame, None)
                .and_then(|pose| self.track_local_map(&mut frame, &pose).ok());
            times.fine = t.elapsed();
            return Ok(match tracked {
                Some(cam_from_world) => {
                    frame.world_from_cam = cam_from_world.inverse();
                    let pose = frame.world_from_cam;
                    if let Some(log) = self.localization.as_mut() {
                        log.push((timestamp_ns, Some(pose)));
                    } else if let Some(r) = self.live_reference() {
                        self.map.record_frame(timestamp_ns, &pose, r)?;
                        self.relocalise_in_map = false;
                    }
                    let n = frame.tracked();
                    self.lost_frames = 0;
                    self.velocity = None;
                    self.last = Some(frame);
                    report(TrackingState::Ok, Some(pose), n, None, times)
                }
                None => {
                    if let Some(log) = self.localization.as_mut() {
                        log.push((timestamp_ns, None));
                    } else {
                        self.map.record_lost_frame(timestamp_ns);
                        self.lost_frames += 1;
                        if self.lost_frames >= self.config.reset_after_lost_frames {
                            self.relocalise_in_map = false;
                            self.reset()?;
                        }
                    }
                    report(
                        TrackingState::Lost(LostReason::NotRelocalised),
                        None,
                        0,
                        None,
                        times,
                    )
                }
            });
        }
        if self.last.is_none() {
            let t = Instant::now();
            let state = self.initialise(frame)?;
            times.init = t.elapsed();
            let (pose, tracked) = match (&state, &self.last) {
                (TrackingState::Initialised, Some(l)) => (Some(l.world_from_cam), l.tracked()),
                _ => (None, 0),
            };
            let kf = matches!(state, TrackingState::Initialised)
                .then(|| self.map.last_keyframe().map(|k| k.id()))
                .flatten();
            // The initial map is made (and bundle adjusted) in place.
            let mut r = report(state, pose, tracked, kf, times);
            r.mapped = r.mapped.or(kf);
            return Ok(r);
        }
        let Some(last) = self.last.take() else {
            return Ok(report(
                TrackingState::Lost(LostReason::StillLost),
                None,
                0,
                None,
                times,
            ));
        };
        // Constant velocity, over as many frames as separate this one from the last tracked.
        let gap = frame.index.saturating_sub(last.index).max(1) as f64;
        let predicted_cam_from_world = match &self.velocity {
            Some(v) => Se3::exp(&(v.log() * gap)).compose(&last.world_from_cam.inverse()),
            None => last.world_from_cam.inverse(),
        };
        // Coarse stage.
        let t = Instant::now();
        let coarse = if self.config.coarse_stage {
            photometric::align(
                &self.map,
                &last,
                &frame,
                &self.camera,
                &predicted_cam_from_world,
            )
        } else {
            None
        };
        times.coarse = t.elapsed();
        // Fine stage on the last frame, from the coarse pose; should that fail, from the
        // constant-velocity prediction.
        let t = Instant::now();
        let start = coarse.as_ref().unwrap_or(&predicted_cam_from_world);
        let mut fine = self.track_last_frame(&last, &mut frame, start);
        if fine.is_err() && coarse.is_some() {
            frame.landmarks.iter_mut().for_each(|l| *l = None);
            frame.outliers.iter_mut().for_each(|o| *o = false);
            fine = self.track_last_frame(&last, &mut frame, &predicted_cam_from_world);
        }
        if fine.is_err() {
            // No usable motion prior (a sharp turn, or lost): match against keyframes by
            // descriptor alone, the reference keyframe first, then BoW candidates.
            frame.landmarks.iter_mut().for_each(|l| *l = None);
            frame.outliers.iter_mut().for_each(|o| *o = false);
            if self.mapping_busy() {
                // The BoW candidates need the map itself, not the snapshot.
                self.collect_map_in_frame(true, &mut mapped, mapped_before.is_some())?;
            }
            if let Some(pose) = self.track_by_keyframes(&mut frame, Some(&last)) {
                fine = match self.implausible_jump(&pose, &predicted_cam_from_world, gap) {
                    Some(reason) => Err(reason),
                    None => Ok(pose),
                };
            }
        }
        times.fine = t.elapsed();
        let state = match fine {
            Err(reason) => Err(reason),
            Ok(pose) => {
                let t = Instant::now();
                let mut r = self.track_local_map(&mut frame, &pose);
                if r.is_err() && self.mapping_busy() {
                    // Against the snapshot, without the landmarks the mapping thread is
                    // adding: once more against the map itself.
                    self.collect_map_in_frame(true, &mut mapped, mapped_before.is_some())?;
                    r = self.track_local_map(&mut frame, &pose);
                }
                times.local_map = t.elapsed();
                r
            }
        };
        match state {
            Err(reason) => {
                self.lost_frames += 1;
                if let Some(log) = self.localization.as_mut() {
                    // the map stays; relocalise against it from the next frame on
                    log.push((timestamp_ns, None));
                    if self.lost_frames < self.config.reset_after_lost_frames {
                        self.last = Some(last);
                    } else {
                        self.velocity = None;
                    }
                    return Ok(report(TrackingState::Lost(reason), None, 0, None, times));
                }
                self.map.record_lost_frame(timestamp_ns);
                if self.lost_frames >= self.config.reset_after_lost_frames {
                    self.reset()?;
                } else {
                    self.last = Some(last);
                }
                Ok(report(TrackingState::Lost(reason), None, 0, None, times))
            }
            Ok(cam_from_world) => {
                self.lost_frames = 0;
                frame.world_from_cam = cam_from_world.inverse();
                let motion = cam_from_world.compose(&last.world_from_cam);
                self.velocity = Some(Se3::exp(&(motion.log() / gap)));
                let t = Instant::now();
                let need = if self.localization.is_none() {
                    self.need_keyframe(&frame)
                } else {
                    KeyframeNeed::No
                };
                if need != KeyframeNeed::No && self.mapping_busy() {
                    // The map is away: a keyframe only when tracking fades, after waiting for
                    // it (ORB-SLAM does not insert while local mapping is busy).
                    self.collect_map_in_frame(
                        need == KeyframeNeed::Urgent,
                        &mut mapped,
                        mapped_before.is_some(),
                    )?;
                    tracing::debug!(
                        frame = index,
                        ?need,
                        back = !self.mapping_busy(),
                        "keyframe due while the map is on the mapping thread"
                    );
                }
                let keyframe = if need != KeyframeNeed::No && !self.mapping_busy() {
                    Some(self.insert_keyframe(&mut frame)?)
                } else {
                    None
                };
                times.keyframe = t.elapsed();
                // The trajectory stores the pose relative to the reference keyframe; a frame
                // that became a keyframe is its own reference (as in ORB-SLAM), so it follows
                // whatever local BA, loop correction or global BA does to that keyframe.
                if let Some(log) = self.localization.as_mut() {
                    log.push((timestamp_ns, Some(frame.world_from_cam)));
                } else if let Some(r) = keyframe
                    .filter(|k| self.map.keyframe(*k).is_some())
                    .or_else(|| self.live_reference())
                {
                    self.map
                        .record_frame(timestamp_ns, &frame.world_from_cam, r)?;
                }
                let pose = frame.world_from_cam;
                let tracked = frame.tracked();
                self.last = Some(frame);
                let mut r = report(TrackingState::Ok, Some(pose), tracked, keyframe, times);
                if let Some((k, q)) = mapped {
                    // came back from the mapping thread during this frame
                    (r.mapped, r.loop_query) = (Some(k), q);
                } else if keyframe.is_some() && self.mapping_thread.is_none() {
                    r.mapped = keyframe;
                    r.loop_query = self.last_loop_result.take();
                }
                Ok(r)
            }
        }
    }

    /// Gives up the map (kept in [`Tracker::archived_maps`]) and starts initialising again.
    fn reset(&mut self) -> Result<()> {
        // The map on the mapping thread comes back first, to be archived whole; what it
        // mapped is not reported (loop closing starts again in the new map).
        self.bring_map_back(true)?;
        self.unreported.clear();
        tracing::warn!(
            frames = self.lost_frames,
            "tracking lost for too long: new map"
        );
        let old = std::mem::replace(&mut self.map, Self::fresh_map()?);
        self.archived_maps.push(old);
        self.first = None;
        self.last = None;
        self.velocity = None;
        self.last_loop_result = None;
        self.reference = None;
        self.recent_landmarks.clear();
        self.lost_frames = 0;
        if let Some(w) = self.local_ba.as_mut() {
            w.invalidate();
        }
        self.local_ba_for = None;
        Ok(())
    }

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

    /// Refines the pose on the frame's current matches and marks outliers; returns the pose and
    /// the number of inliers.
    fn refine_pose(&self, frame: &mut Frame, cam_from_world: &Se3) -> (Se3, usize) {
        let (idx, matches) = self.pose_matches(frame, cam_from_world);
        let options = PoseOnlyOptions::default();
        match optimize_pose(
            &intrinsics(&self.camera),
            cam_from_world,
            &matches,
            &options,
        ) {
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

    fn project(&self, cam_from_world: &Se3, p: &Vector3<f64>) -> Option<Vector2<f64>> {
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

    fn track_last_frame(
        &self,
        last: &Frame,
        frame: &mut Frame,
        cam_from_world: &Se3,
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
                m.radius_px * widen,
                1,
                m.th_high,
                m.ratio,
                m.check_orientation,
                false,
            );
            if found.len() >= self.config.min_frame_matches {
                break;
            }
        }
        if found.len() < self.config.min_frame_matches {
            return Err(LostReason::TooFewMatches {
                matches: found.len(),
                required: self.config.min_frame_matches,
            });
        }
        for &(i, k) in &found {
            frame.landmarks[k] = last.landmarks[i];
        }
        let (pose, inliers) = self.refine_pose(frame, cam_from_world);
        log_stage(
            "last frame",
            frame.index,
            projected.len(),
            found.len(),
            inliers,
            cam_from_world,
            &pose,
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

    /// After lost frames, a pose found again by descriptor matching alone must lie near where
    /// the constant-velocity model puts the camera: within three times the distance it
    /// predicts travelled since the last tracked frame, plus 0.05 map units (the map's scale is
    /// set to a median depth of 1 at initialisation). Far points constrain the rotation well
    /// and the position badly, and a position found from them can be tens of metres off (the
    /// open-field turn of the city loop), which new keyframes would then build on.
    fn implausible_jump(&self, pose: &Se3, predicted: &Se3, gap: f64) -> Option<LostReason> {
        if self.lost_frames == 0 {
            return None;
        }
        let v = self.velocity.as_ref()?;
        let allowed = 3.0 * gap * v.translation.norm() + 0.05;
        let jump = (pose.inverse().translation - predicted.inverse().translation).norm();
        (jump > allowed).then_some(LostReason::ImplausibleJump { jump, allowed })
    }

    /// ORB-SLAM's `TrackReferenceKeyFrame` and relocalisation without a motion prior: the
    /// frame's keypoints are matched by descriptor (strict threshold, ratio test, rotation
    /// check) to the landmarks of the reference keyframe, then to those of the best BoW
    /// candidates, and the pose is refined from the last pose or the candidate's.
    fn track_by_keyframes(&self, frame: &mut Frame, last: Option<&Frame>) -> Option<Se3> {
        // (keyframe, start pose; None: estimate it by PnP RANSAC)
        let mut candidates: Vec<(KeyframeId, Option<Se3>)> = Vec::new();
        if let (Some(r), Some(last)) = (self.live_reference(), last) {
            // Right after the last frame the camera is still near its pose; after lost frames
            // it may have turned far from it, so the pose comes from PnP RANSAC instead.
            let start = (self.lost_frames == 0).then(|| last.world_from_cam.inverse());
            candidates.push((r, start));
        }
        // While tracking (the last frame was tracked) only keyframes near the reference may
        // take over: an old keyframe of a revisited place would pull the pose onto the drifted
        // old map without a loop correction, and hide the loop from loop closing (it would be
        // covisible). Once lost, every BoW candidate may relocalise.
        let local: Option<std::collections::BTreeSet<KeyframeId>> =
            (self.lost_frames == 0 && last.is_some()).then(|| {
                self.live_reference()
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
            frame.landmarks.iter_mut().for_each(|l| *l = None);
            frame.outliers.iter_mut().for_each(|o| *o = false);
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

    /// The local keyframes of a frame: those observing its matched landmarks (the one with
    /// most becomes the reference) and their best covisible neighbours.
    fn local_keyframes(&self, frame: &Frame) -> Vec<KeyframeId> {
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

    fn track_local_map(
        &mut self,
        frame: &mut Frame,
        cam_from_world: &Se3,
    ) -> std::result::Result<Se3, LostReason> {
        let local = self.local_keyframes(frame);
        if let Some(&r) = local.first() {
            self.reference = Some(r);
        }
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
        for &l in &ids {
            self.count(l, false);
        }
        for &l in &already {
            self.count(l, false);
        }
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
        let (pose, inliers) = self.refine_pose(frame, cam_from_world);
        log_stage(
            "local map",
            frame.index,
            projected.len(),
            found.len(),
            inliers,
            cam_from_world,
            &pose,
        );
        let found: Vec<LandmarkId> = frame
            .landmarks
            .iter()
            .zip(&frame.outliers)
            .filter_map(|(l, o)| l.filter(|_| !*o))
            .collect();
        for l in found {
            self.count(l, true);
        }
        frame.drop_outliers();
        if inliers < self.config.min_local_map_inliers {
            return Err(LostReason::LocalMap {
                inliers,
                required: self.config.min_local_map_inliers,
            });
        }
        Ok(pose)
    }

    fn need_keyframe(&self, frame: &Frame) -> KeyframeNeed {
        let p = &self.config.keyframes;
        let tracked = frame.tracked();
        if tracked < p.min_tracked {
            return KeyframeNeed::No;
        }
        let since = frame.index.saturating_sub(self.last_keyframe_index);
        let by_count = since >= p.max_frames;
        let by_time = p.max_interval_ns > 0
            && frame.timestamp_ns - self.last_keyframe_ns >= p.max_interval_ns;
        // The two initial keyframes' landmarks have two observations each, so count those
        // until a third keyframe exists (as ORB-SLAM does); otherwise the ratio rules cannot
        // fire right after initialisation, when tracked landmarks fall fastest.
        let min_observations = if self.map.num_keyframes() <= 2 {
            p.min_observations.min(2)
        } else {
            p.min_observations
        };
        let reference_tracked = self
            .reference
            .and_then(|r| self.map.keyframe(r))
            .map(|kf| {
                kf.landmarks()
                    .iter()
                    .flatten()
                    .filter(|l| {
                        self.map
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

    /// The reference keyframe if it is still in the map (local mapping may have culled it),
    /// else the newest keyframe.
    fn live_reference(&self) -> Option<KeyframeId> {
        self.reference
            .filter(|r| self.map.keyframe(*r).is_some())
            .or_else(|| self.map.last_keyframe().map(|k| k.id()))
    }

    fn insert_keyframe(&mut self, frame: &mut Frame) -> Result<KeyframeId> {
        let parent = self.live_reference();
        let kf = self
            .map
            .add_keyframe(frame.to_keyframe(&self.camera), parent)?;
        for (i, l) in frame.landmarks.iter().enumerate() {
            if let Some(l) = l {
                if self.map.landmark(*l).is_some() {
                    let _ = self.map.add_observation(*l, kf, i as u32);
                }
            }
        }
        self.map.reparent_to_best_covisible(kf)?;
        self.last_keyframe_index = frame.index;
        self.last_keyframe_ns = frame.timestamp_ns;
        let recent = std::mem::take(&mut self.recent_landmarks);
        if let Some(thread) = self.mapping_thread.as_mut() {
            // The map goes to the thread; tracking goes on in a snapshot of it.
            let snapshot = self.map.snapshot();
            let frames_before = snapshot.frames().len();
            let map = std::mem::replace(&mut self.map, snapshot);
            if let Err(map) = thread.start(Box::new(map), kf, recent) {
                self.map = *map;
                return Err(crate::mapping_thread::stopped());
            }
            self.away = Some(Away {
                frames_before,
                counts: Vec::new(),
            });
            self.last_loop_result = None;
            self.reference = Some(kf);
            return Ok(kf);
        }
        let (recent, loop_result) = mapping::local_mapping(
            &mut self.map,
            kf,
            recent,
            &self.config,
            &self.camera,
            self.local_ba.is_none(),
        )?;
        if let Some(w) = self.local_ba.as_mut() {
            if self.map.keyframe(kf).is_some() {
                let export = mapping::export_local_ba(&self.map, kf, &self.config)?;
                if export.problem.points.is_empty() {
                    mapping::cull_keyframes(&mut self.map, kf, &self.config)?;
                } else {
                    self.local_ba_for = Some(kf);
                }
                w.start(
                    export,
                    self.archived_maps.len(),
                    dkslam_map::map_ba_options(self.config.mapping.local_ba_iterations),
                )?;
            }
        }
        self.recent_landmarks = recent;
        self.last_loop_result = loop_result;
        // The frame's matches follow fusions and removals made by local mapping.
        if let Some(k) = self.map.keyframe(kf) {
            frame.landmarks = k.landmarks().to_vec();
            frame.world_from_cam = *k.world_from_cam();
        }
        self.reference = Some(kf);
        Ok(kf)
    }

    /// Makes `frame` the first frame of a new initialisation attempt (its keypoints are the
    /// prior positions for the next frame's matches) and reports `status` for it.
    fn restart_initialisation(&mut self, frame: Frame, status: InitStatus) -> TrackingState {
        let prior = frame.keypoints.iter().map(|k| (k.x, k.y)).collect();
        self.pending_untracked.push(frame.timestamp_ns);
        self.first = Some((frame, prior));
        TrackingState::NotInitialised(status)
    }

    fn initialise(&mut self, frame: Frame) -> Result<TrackingState> {
        let p = self.config.init;
        if frame.len() < p.min_keypoints {
            self.pending_untracked.push(frame.timestamp_ns);
            return Ok(TrackingState::NotInitialised(InitStatus::TooFewKeypoints {
                keypoints: frame.len(),
                required: p.min_keypoints,
            }));
        }
        let too_old = self
            .first
            .as_ref()
            .is_some_and(|(f, _)| frame.index - f.index > p.max_frames_from_first);
        let Some((first, mut prior)) = self.first.take().filter(|_| !too_old) else {
            let n = frame.len();
            return Ok(self.restart_initialisation(frame, InitStatus::FirstFrame { keypoints: n }));
        };
        let m = &self.config.matching;
        let pairs = search_for_initialization(
            &first,
            &frame,
            &prior,
            m.init_window_px,
            m.th_low,
            m.ratio,
            m.check_orientation,
        );
        if pairs.len() < p.min_matches {
            let status = InitStatus::TooFewMatches {
                matches: pairs.len(),
                required: p.min_matches,
            };
            return Ok(self.restart_initialisation(frame, status));
        }
        for &(i, j) in &pairs {
            prior[i] = (frame.keypoints[j].x, frame.keypoints[j].y);
        }
        let to_px = |f: &Frame, i: usize| {
            Vector2::new(f64::from(f.keypoints[i].x), f64::from(f.keypoints[i].y))
        };
        let p1: Vec<Vector2<f64>> = pairs.iter().map(|&(i, _)| to_px(&first, i)).collect();
        let p2: Vec<Vector2<f64>> = pairs.iter().map(|&(_, j)| to_px(&frame, j)).collect();
        let seed = self.config.seed ^ (frame.index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let sf = f64::from(frame.pyramid.scale_factor);
        let scale: Vec<f64> = pairs
            .iter()
            .map(|&(i, j)| {
                sf.powi(i32::from(
                    first.keypoints[i].level.max(frame.keypoints[j].level),
                ))
            })
            .collect();
        match two_view::reconstruct(&p1, &p2, &scale, &self.camera.k_matrix(), &p.two_view, seed) {
            Err(e @ two_view::TwoViewFailure::FewInliers { .. }) => {
                // The matches with the first frame have degraded: start again from this one.
                Ok(self.restart_initialisation(frame, InitStatus::TwoView(e)))
            }
            Err(e) => {
                self.pending_untracked.push(frame.timestamp_ns);
                self.first = Some((first, prior));
                Ok(TrackingState::NotInitialised(InitStatus::TwoView(e)))
            }
            Ok(view) => self.create_initial_map(first, frame, &pairs, &view, prior),
        }
    }

    fn create_initial_map(
        &mut self,
        mut first: Frame,
        mut frame: Frame,
        pairs: &[(usize, usize)],
        view: &two_view::TwoView,
        prior: Vec<(f32, f32)>,
    ) -> Result<TrackingState> {
        let mut map = Self::fresh_map()?;
        first.world_from_cam = Se3::identity();
        let cam2_from_cam1 = Se3::from_rotation_matrix(&view.rotation, view.translation);
        frame.world_from_cam = cam2_from_cam1.inverse();
        let k1 = map.add_keyframe(first.to_keyframe(&self.camera), None)?;
        let k2 = map.add_keyframe(frame.to_keyframe(&self.camera), Some(k1))?;
        for (m, &(i, j)) in pairs.iter().enumerate() {
            if let Some(x) = view.points[m] {
                map.add_landmark(x, &[(k1, i as u32), (k2, j as u32)])?;
            }
        }
        // Two-view BA with the first pose and the scale fixed.
        let selection = BaSelection {
            variable: [k1, k2].into_iter().collect(),
            fixed: Default::default(),
            fix_other_observers: false,
        };
        let export = map.export_ba(&selection, &BaExportOptions::default())?;
        let mut problem = export.problem.clone();
        let options = BaOptions {
            max_iterations: self.config.init.ba_iterations,
            gauge: Gauge::FixFirstPoseAndScale,
            kernel: RobustKernel::Huber {
                delta: CHI2_2DOF_95.sqrt(),
            },
            ..Default::default()
        };
        let report = solve(&mut problem, &options)?;
        map.import_ba(&export, &problem, &report.outliers)?;
        // Refuse maps with points behind the cameras, too few points, or a degenerate depth.
        let k1_pose = map
            .keyframe(k1)
            .map(|k| k.cam_from_world())
            .unwrap_or_default();
        let k2_pose = map
            .keyframe(k2)
            .map(|k| k.cam_from_world())
            .unwrap_or_default();
        let mut depths = Vec::new();
        let mut in_front = 0usize;
        for lm in map.landmarks() {
            let d1 = k1_pose.transform_point(lm.point_in_world()).z;
            let d2 = k2_pose.transform_point(lm.point_in_world()).z;
            if d1 > 0.0 && d2 > 0.0 {
                in_front += 1;
            }
            depths.push(d1);
        }
        let n = depths.len();
        let front = if n == 0 {
            0.0
        } else {
            in_front as f64 / n as f64
        };
        depths.sort_by(f64::total_cmp);
        let median = depths.get(n / 2).copied().unwrap_or(0.0);
        let tracked_in_2 = map.keyframe(k2).map_or(0, |k| k.tracked_landmarks());
        if n < self.config.init.min_landmarks
            || tracked_in_2 < self.config.init.min_landmarks
            || front < 0.9
            || median <= 0.0
        {
            self.pending_untracked.push(frame.timestamp_ns);
            self.first = Some((first, prior));
            return Ok(TrackingState::NotInitialised(InitStatus::BadMap {
                landmarks: n,
                in_front: front,
            }));
        }
        // Median depth 1.
        let s = 1.0 / median;
        if let Some(kf) = map.keyframe(k2) {
            let mut pose = *kf.world_from_cam();
            pose.translation *= s;
            map.set_keyframe_pose(k2, pose)?;
        }
        let ids: Vec<LandmarkId> = map.landmark_ids().collect();
        for l in ids {
            if let Some(p) = map.landmark(l).map(|lm| *lm.point_in_world()) {
                map.set_landmark_position(l, p * s)?;
            }
        }
        // BoW vectors of the two keyframes.
        for k in [k1, k2] {
            let descriptors = map
                .keyframe(k)
                .map(|kf| kf.binary_descriptors().to_vec())
                .unwrap_or_default();
            if let Some(bow) = map.bow_mut() {
                let out = bow.add_image(&descriptors);
                let v = bow
                    .bow_vector(out.image)
                    .map(<[_]>::to_vec)
                    .unwrap_or_default();
                map.set_keyframe_bow(k, out.image, v)?;
            }
        }
        // Trajectory: frames before the first are untracked, the two keyframes tracked.
        for &ts in self
            .pending_untracked
            .iter()
            .filter(|&&t| t < first.timestamp_ns)
        {
            map.record_lost_frame(ts);
        }
        map.record_frame(first.timestamp_ns, &Se3::identity(), k1)?;
        for &ts in self
            .pending_untracked
            .iter()
            .filter(|&&t| t > first.timestamp_ns)
        {
            map.record_lost_frame(ts);
        }
        self.pending_untracked.clear();
        let kf2 = map
            .keyframe(k2)
            .ok_or(dkslam_map::MapError::UnknownKeyframe(k2))?;
        frame.world_from_cam = *kf2.world_from_cam();
        frame.landmarks = kf2.landmarks().to_vec();
        frame.outliers = vec![false; frame.len()];
        map.record_frame(frame.timestamp_ns, &frame.world_from_cam, k2)?;
        // Constant velocity over the frames between the two keyframes.
        let gap = (frame.index - first.index).max(1) as f64;
        let cam2_from_cam1 = frame.world_from_cam.inverse();
        self.velocity = Some(Se3::exp(&(cam2_from_cam1.log() / gap)));
        tracing::info!(
            model = ?view.model,
            landmarks = map.num_landmarks(),
            parallax_deg = view.parallax_deg,
            "map initialised"
        );
        self.map = map;
        self.reference = Some(k2);
        self.last_keyframe_index = frame.index;
        self.last_keyframe_ns = frame.timestamp_ns;
        self.recent_landmarks.clear();
        self.last = Some(frame);
        Ok(TrackingState::Initialised)
    }
}

/// Debug log of one fine-stage step: the stage (`last frame` or `local map`), the landmarks
/// projected, the matches found, the inliers kept, and the start and refined camera centres.
fn log_stage(
    stage: &str,
    frame: usize,
    projected: usize,
    matches: usize,
    inliers: usize,
    start: &Se3,
    refined: &Se3,
) {
    tracing::debug!(
        stage,
        frame,
        projected,
        matches,
        inliers,
        start = ?start.inverse().translation.as_slice(),
        refined = ?refined.inverse().translation.as_slice(),
        "tracked"
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use dkslam_geom::Distortion;
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn a_scaled_correction_scales_the_motion_model() {
        let camera = PinholeCamera::new(500.0, 500.0, 320.0, 240.0, 640, 480, Distortion::None)
            .expect("camera");
        let mut tracker = Tracker::new(TrackerConfig::default(), camera).expect("tracker");
        let rotation = UnitQuaternion::from_euler_angles(0.01, 0.02, 0.0);
        tracker.velocity = Some(Se3::new(rotation, Vector3::new(0.1, 0.0, 0.5)));
        tracker.map_corrected(2.0);
        let v = tracker.velocity.expect("velocity kept");
        assert!((v.translation - Vector3::new(0.2, 0.0, 1.0)).norm() < 1e-12);
        assert!(v.rotation.angle_to(&rotation) < 1e-12);
        // A scale that is not a positive number leaves it alone.
        tracker.map_corrected(f64::NAN);
        tracker.map_corrected(0.0);
        let w = tracker.velocity.expect("velocity kept");
        assert!((w.translation - v.translation).norm() < 1e-12);
    }

    #[test]
    fn a_pose_found_again_far_from_the_prediction_is_refused() {
        let camera = PinholeCamera::new(500.0, 500.0, 320.0, 240.0, 640, 480, Distortion::None)
            .expect("camera");
        let mut tracker = Tracker::new(TrackerConfig::default(), camera).expect("tracker");
        // 0.02 map units per frame forward; 9 frames since the last tracked one.
        tracker.velocity = Some(Se3::new(
            UnitQuaternion::identity(),
            Vector3::new(0.0, 0.0, -0.02),
        ));
        let predicted = Se3::new(UnitQuaternion::identity(), Vector3::new(0.0, 0.0, -0.18));
        let at = |z: f64| Se3::new(UnitQuaternion::identity(), Vector3::new(0.0, 0.0, z));
        // While tracking (no lost frame) nothing is refused.
        assert!(tracker
            .implausible_jump(&at(-5.0), &predicted, 9.0)
            .is_none());
        tracker.lost_frames = 9;
        // allowed: 3 * 9 * 0.02 + 0.05 = 0.59
        assert!(tracker
            .implausible_jump(&at(-0.6), &predicted, 9.0)
            .is_none());
        match tracker.implausible_jump(&at(-1.0), &predicted, 9.0) {
            Some(LostReason::ImplausibleJump { jump, allowed }) => {
                assert!((jump - 0.82).abs() < 1e-9, "{jump}");
                assert!((allowed - 0.59).abs() < 1e-9, "{allowed}");
            }
            other => panic!("{other:?}"),
        }
        // Without a motion model there is no prediction to compare with.
        tracker.velocity = None;
        assert!(tracker
            .implausible_jump(&at(-1.0), &predicted, 9.0)
            .is_none());
    }

    #[test]
    fn localisation_needs_a_map_with_keyframes() {
        let camera = PinholeCamera::new(500.0, 500.0, 320.0, 240.0, 640, 480, Distortion::None)
            .expect("camera");
        let e = match Tracker::localize_in(TrackerConfig::default(), camera, Map::new()) {
            Ok(_) => panic!("an empty map is refused"),
            Err(e) => e.to_string(),
        };
        assert!(e.contains("no keyframes"), "{e}");
        let t = Tracker::new(TrackerConfig::default(), camera).expect("tracker");
        assert!(!t.is_localization());
        assert!(t.trajectory().is_empty());
    }
}
