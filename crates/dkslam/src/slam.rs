//! [`Slam`]: images in, poses and a map out.

use std::path::Path;
use std::time::{Duration, Instant};

use dkslam_features::{
    FeatureExtractor, Features, ImageF32, ModelSource, NetworkExtractor, OrbExtractor,
};
use dkslam_geom::{PinholeCamera, Se3};
use dkslam_loop::{LoopCloser, LoopClosure, LoopOutcome, LoopWorker};
use dkslam_map::{BaImportReport, BaWorker, KeyframeId, Map, Pyramid};
use dkslam_track::{
    pyramid_of, ArchivedMap, FrameReport, LostReason, Mapper, Tracker, TrackingState,
};
use image::GrayImage;

use crate::pipeline::{merge_global_ba, start_global_ba};

use crate::config::{ExtractorKind, SlamConfig};
use crate::observer::Observer;

/// What can go wrong.
#[derive(Debug, thiserror::Error)]
pub enum SlamError {
    /// The configuration is invalid (the message names the file and field).
    #[error("configuration: {0}")]
    Config(String),
    /// An image does not fit the camera.
    #[error(
        "frame {index}: image is {width}x{height}, the camera is {camera_width}x{camera_height}"
    )]
    ImageSize {
        /// Frame index.
        index: usize,
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
        /// Camera width.
        camera_width: u32,
        /// Camera height.
        camera_height: u32,
    },
    /// Frames must come in increasing time.
    #[error(
        "frame {index}: timestamp {timestamp_ns} ns is not after the previous {previous_ns} ns"
    )]
    Timestamp {
        /// Frame index.
        index: usize,
        /// Its timestamp.
        timestamp_ns: i64,
        /// The previous one.
        previous_ns: i64,
    },
    /// Feature extraction failed (model, runtime).
    #[error(transparent)]
    Features(#[from] dkslam_features::FeatureError),
    /// Tracking or local mapping failed.
    #[error(transparent)]
    Track(#[from] dkslam_track::TrackError),
    /// Loop closing failed.
    #[error(transparent)]
    Loop(#[from] dkslam_loop::LoopError),
    /// The map refused an operation, or a map file could not be saved or loaded.
    #[error(transparent)]
    Map(#[from] dkslam_map::MapError),
    /// A thread of the async mode stopped (it panicked, or an earlier frame's error ended
    /// the pipeline).
    #[error("async mode: {0}")]
    Pipeline(String),
}

/// What happened to one frame: the tracker's report and the loop closer's result.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameOutcome {
    /// The tracker's report: index (0-based, in the order given), timestamp, state (with the
    /// reason when not tracked), pose when tracked (before any later correction;
    /// [`Slam::trajectory`] has the corrected one), keypoints, tracked landmarks, the keyframe
    /// made from this frame, and the stage times.
    pub report: FrameReport,
    /// The loop closed at this frame: at its keyframe in sync mode; in async mode with the
    /// loop thread ([`crate::Threading::Async`]'s `loop_thread`), the loop of an earlier keyframe
    /// ([`LoopClosure::current`]) written back before this frame was tracked.
    pub loop_closure: Option<Box<LoopClosure>>,
    /// Loop closing time on the tracking thread (detection, verification, correction; with
    /// the loop thread: detection, the map copy for the verification, the graph's export and
    /// its write-back).
    pub loop_time: Duration,
    /// Async mode: a global BA (solved on its own thread after an earlier loop closure) was
    /// merged into the map before this frame was tracked.
    pub global_ba_merged: Option<BaImportReport>,
    /// Keyframes in the current map after this frame.
    pub map_keyframes: usize,
    /// Landmarks in the current map after this frame.
    pub map_landmarks: usize,
    /// Maps given up so far (lost for too long, or soon after initialisation).
    pub archived_maps: usize,
    /// Loops closed so far.
    pub loops_closed: usize,
    /// From the moment the image was handed over ([`Slam::process`], [`crate::AsyncSlam::submit`])
    /// to the end of its tracking and mapping: in async mode it includes the time the frame
    /// waited in the queues, so a caller feeding frames faster than they are processed sees
    /// the delay grow here (zero for a skipped or dropped frame).
    pub latency: Duration,
}

/// Checks the frames given: the camera's size, increasing timestamps; counts them.
#[derive(Clone, Copy, Debug)]
pub(crate) struct InputCheck {
    width: u32,
    height: u32,
    frames: usize,
    last_timestamp: Option<i64>,
}

impl InputCheck {
    pub(crate) fn new(camera: &PinholeCamera) -> Self {
        Self {
            width: camera.width,
            height: camera.height,
            frames: 0,
            last_timestamp: None,
        }
    }

    /// The index of the next frame, if it can be taken.
    pub(crate) fn admit(
        &mut self,
        width: u32,
        height: u32,
        timestamp_ns: i64,
    ) -> crate::Result<usize> {
        let index = self.frames;
        if width != self.width || height != self.height {
            return Err(SlamError::ImageSize {
                index,
                width,
                height,
                camera_width: self.width,
                camera_height: self.height,
            });
        }
        self.admit_skipped(timestamp_ns)
    }

    /// The index of a frame that comes without a usable image ([`Slam::skip_frame`]): only
    /// its timestamp is checked.
    pub(crate) fn admit_skipped(&mut self, timestamp_ns: i64) -> crate::Result<usize> {
        let index = self.frames;
        if let Some(previous_ns) = self.last_timestamp.filter(|&p| timestamp_ns <= p) {
            return Err(SlamError::Timestamp {
                index,
                timestamp_ns,
                previous_ns,
            });
        }
        self.frames += 1;
        self.last_timestamp = Some(timestamp_ns);
        Ok(index)
    }

    pub(crate) fn frames(&self) -> usize {
        self.frames
    }
}

/// One image's features, extracted (on the caller's thread in sync mode, on the extraction
/// thread in async mode).
pub(crate) struct Extracted {
    pub(crate) index: usize,
    pub(crate) features: Features,
    pub(crate) image: ImageF32,
    pub(crate) timestamp_ns: i64,
    pub(crate) extract_time: Duration,
    /// When the caller handed the image over, for [`FrameOutcome::latency`].
    pub(crate) submitted: Instant,
}

/// Extracts one image's features.
pub(crate) fn extract(
    extractor: &mut dyn FeatureExtractor,
    index: usize,
    image: &GrayImage,
    timestamp_ns: i64,
) -> crate::Result<Extracted> {
    let t = Instant::now();
    let features = extractor.extract(image)?;
    Ok(Extracted {
        index,
        features,
        image: ImageF32::from_gray(image),
        timestamp_ns,
        extract_time: t.elapsed(),
        submitted: t,
    })
}

/// Everything after extraction: tracking with local mapping, loop closing, observers (the
/// tracking thread of the async mode).
pub(crate) struct Core {
    pub(crate) config: SlamConfig,
    pub(crate) camera: PinholeCamera,
    pyramid: Pyramid,
    tracker: Tracker,
    /// The map's owner: the map, local mapping and its threads.
    mapper: Mapper,
    closer: LoopCloser,
    observers: Vec<Box<dyn Observer>>,
    last_state: Option<TrackingState>,
    loops: Vec<(KeyframeId, KeyframeId)>,
    /// Async mode: the global BA's thread.
    global_ba: Option<BaWorker>,
    /// Async mode: the loop-closing thread.
    loop_worker: Option<LoopWorker>,
    /// Keyframes whose local mapping finished, with their loop results and the map (epoch)
    /// they belong to, waiting for the map to be back from the mapping thread (loop closing
    /// needs the map itself; in place, they are handled at once).
    mapped: std::collections::VecDeque<(KeyframeId, Option<dkslam_map::LoopResult>, usize)>,
}

impl Core {
    /// Tracks one frame and runs loop closing on its keyframe.
    pub(crate) fn process(&mut self, e: Extracted) -> crate::Result<FrameOutcome> {
        let epoch = self.mapper.epoch();
        // With the mapping thread, what needs the map itself waits until it is back.
        let home = self.tracker.take_map_back(&mut self.mapper)?;
        let global_ba_merged = match self.global_ba.as_mut() {
            Some(w) if home => {
                merge_global_ba(w, self.tracker.map_mut(&mut self.mapper), epoch, false)?
            }
            _ => None,
        };
        if global_ba_merged.is_some() {
            // Frames follow their keyframes; a local BA solved before the merge is dropped.
            self.tracker.map_corrected(&mut self.mapper, 1.0);
        }
        // Async mode: loops the loop thread has finished since the last frame are written back
        // before this frame is tracked.
        let mut loop_closure = None;
        let mut loop_time = Duration::ZERO;
        if let Some(w) = self.loop_worker.as_mut().filter(|_| home) {
            let t = Instant::now();
            let outcomes = w.poll(self.tracker.map_mut(&mut self.mapper), epoch, false)?;
            for c in outcomes.into_iter().filter_map(LoopOutcome::into_closure) {
                loop_closure = Some(self.loop_closed(c)?);
            }
            loop_time = t.elapsed();
        }
        if home {
            let (c, t) = self.handle_mapped()?;
            loop_closure = c.or(loop_closure);
            loop_time += t;
        }
        for o in &mut self.observers {
            o.frame_input(e.index, e.timestamp_ns, &e.image, &e.features);
        }
        let mut report = self.tracker.track_features(
            &mut self.mapper,
            e.features,
            e.image,
            e.timestamp_ns,
            self.pyramid,
        )?;
        report.times.extract = e.extract_time;
        let mut outcome = FrameOutcome {
            report,
            loop_closure,
            loop_time,
            global_ba_merged,
            map_keyframes: 0,
            map_landmarks: 0,
            archived_maps: 0,
            loops_closed: 0,
            latency: Duration::ZERO,
        };
        if let Some(kf) = outcome.report.mapped {
            let epoch = self.mapper.epoch();
            self.mapped
                .push_back((kf, outcome.report.loop_query, epoch));
        }
        if !self.mapper.mapping_busy() {
            let (c, t) = self.handle_mapped()?;
            if c.is_some() {
                outcome.loop_closure = c;
            }
            outcome.loop_time += t;
        }
        outcome.latency = e.submitted.elapsed();
        Ok(self.finish_frame(outcome))
    }

    /// The end of every frame: the state change and the frame go to the observers.
    fn finish_frame(&mut self, mut outcome: FrameOutcome) -> FrameOutcome {
        if self
            .last_state
            .as_ref()
            .is_none_or(|s| !same_kind(s, &outcome.report.state))
        {
            let from = self
                .last_state
                .clone()
                .unwrap_or(TrackingState::NotInitialised(
                    dkslam_track::InitStatus::FirstFrame { keypoints: 0 },
                ));
            for o in &mut self.observers {
                o.state_changed(&from, &outcome.report.state);
            }
        }
        self.last_state = Some(outcome.report.state.clone());
        outcome.map_keyframes = self.mapper.map().num_keyframes();
        outcome.map_landmarks = self.mapper.map().num_landmarks();
        outcome.archived_maps = self.mapper.archived_maps().len();
        outcome.loops_closed = self.loops.len();
        for o in &mut self.observers {
            o.frame(&outcome);
        }
        outcome
    }

    /// A frame whose image could not be used ([`Slam::skip_frame`]): untracked, in its place.
    pub(crate) fn skip(&mut self, timestamp_ns: i64, reason: LostReason) -> FrameOutcome {
        let report = self
            .tracker
            .skip_frame(&mut self.mapper, timestamp_ns, reason);
        self.finish_frame(FrameOutcome {
            report,
            loop_closure: None,
            loop_time: Duration::ZERO,
            global_ba_merged: None,
            map_keyframes: 0,
            map_landmarks: 0,
            archived_maps: 0,
            loops_closed: 0,
            latency: Duration::ZERO,
        })
    }

    /// Keyframes mapped (in place, or back from the mapping thread; the map must be here):
    /// the observers hear of them, loop closing takes their loop results. Returns the loop
    /// closed, if any, and the time loop closing took.
    fn handle_mapped(&mut self) -> crate::Result<(Option<Box<LoopClosure>>, Duration)> {
        let mut closed = None;
        let mut time = Duration::ZERO;
        let epoch = self.mapper.epoch();
        while let Some((kf, q, e)) = self.mapped.pop_front() {
            if e != epoch || self.mapper.map().keyframe(kf).is_none() {
                continue;
            }
            for o in &mut self.observers {
                o.keyframe_inserted(kf, self.mapper.map());
            }
            let Some(q) = q else { continue };
            let t = Instant::now();
            if let Some(w) = self.loop_worker.as_mut() {
                w.submit(self.mapper.map(), epoch, kf, &q)?;
            } else if let Some(c) = self
                .closer
                .process(self.tracker.map_mut(&mut self.mapper), kf, &q)?
                .into_closure()
            {
                closed = Some(self.loop_closed(c)?);
            }
            time += t.elapsed();
        }
        Ok((closed, time))
    }

    /// A loop was closed (in place, or written back by the loop thread): the deferred global
    /// BA goes to its thread, the tracker follows the correction, the observers hear of it.
    fn loop_closed(&mut self, c: Box<LoopClosure>) -> crate::Result<Box<LoopClosure>> {
        if c.global_ba_deferred {
            let iterations = self.config.loop_closing.global_ba_iterations;
            let epoch = self.mapper.epoch();
            if let Some(w) = self.global_ba.as_mut() {
                start_global_ba(w, self.mapper.map(), epoch, iterations)?;
            }
        }
        self.tracker
            .map_corrected(&mut self.mapper, c.correction.scale);
        self.loops.push((c.current, c.loop_keyframe));
        for o in &mut self.observers {
            o.loop_closed(&c, self.mapper.map());
        }
        Ok(c)
    }

    /// Async mode: verifies loops and solves their essential graph on a loop-closing thread
    /// from now on.
    pub(crate) fn run_loop_closing_on_a_thread(&mut self) -> crate::Result<()> {
        if self.loop_worker.is_none() {
            self.loop_worker = Some(LoopWorker::spawn(self.config.loop_closing)?);
        }
        Ok(())
    }

    /// Async mode: solves the global BA on its own thread from now on.
    pub(crate) fn run_global_ba_on_a_thread(&mut self) -> crate::Result<()> {
        if self.global_ba.is_none() {
            self.global_ba = Some(BaWorker::spawn("global BA")?);
            self.closer.set_defer_global_ba(true);
        }
        Ok(())
    }

    /// Async mode: solves each keyframe's local BA on a mapping thread from now on.
    pub(crate) fn run_local_ba_on_a_thread(&mut self) -> crate::Result<()> {
        Ok(self.tracker.set_local_ba_thread(&mut self.mapper, true)?)
    }

    /// Async mode: runs each keyframe's whole local mapping on a mapping thread from now on.
    pub(crate) fn run_local_mapping_on_a_thread(&mut self) -> crate::Result<()> {
        Ok(self.tracker.set_mapping_thread(&mut self.mapper, true)?)
    }

    /// Waits for the local and global BA in flight, merges them, and stops their threads (the
    /// end of an async run). Returns what the global BA's merge changed.
    pub(crate) fn finish_threads(&mut self) -> crate::Result<Option<BaImportReport>> {
        self.tracker.set_local_ba_thread(&mut self.mapper, false)?;
        let epoch = self.mapper.epoch();
        // The keyframe on the mapping thread, and one back but not reported yet.
        while let Some((kf, q)) = self.tracker.poll_mapping(&mut self.mapper, true)? {
            self.mapped.push_back((kf, q, epoch));
        }
        self.tracker.set_mapping_thread(&mut self.mapper, false)?;
        self.handle_mapped()?;
        if let Some(mut w) = self.loop_worker.take() {
            let outcomes = w.poll(self.tracker.map_mut(&mut self.mapper), epoch, true)?;
            for c in outcomes.into_iter().filter_map(LoopOutcome::into_closure) {
                self.loop_closed(c)?;
            }
        }
        let merged = match self.global_ba.as_mut() {
            Some(w) => merge_global_ba(w, self.tracker.map_mut(&mut self.mapper), epoch, true)?,
            None => None,
        };
        self.global_ba = None;
        self.closer.set_defer_global_ba(false);
        Ok(merged)
    }
}

/// The SLAM system, synchronous mode: [`Slam::process`] extracts, tracks, maps and closes
/// loops before it returns. [`crate::AsyncSlam`] runs the same on threads.
pub struct Slam {
    input: InputCheck,
    extractor: Box<dyn FeatureExtractor>,
    core: Core,
}

impl std::fmt::Debug for Slam {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Slam")
            .field("frames", &self.input.frames)
            .field("keyframes", &self.core.mapper.map().num_keyframes())
            .field("landmarks", &self.core.mapper.map().num_landmarks())
            .field("loops", &self.core.loops.len())
            .finish()
    }
}

fn same_kind(a: &TrackingState, b: &TrackingState) -> bool {
    std::mem::discriminant(a) == std::mem::discriminant(b)
}

/// The extractor a configuration names.
pub(crate) fn build_extractor(
    config: &SlamConfig,
    ex_config: dkslam_features::ExtractorConfig,
) -> crate::Result<Box<dyn FeatureExtractor>> {
    Ok(match config.extractor.kind {
        ExtractorKind::Orb => Box::new(OrbExtractor::new(ex_config)?),
        ExtractorKind::Learned => {
            let source = match &config.extractor.model {
                Some(p) => ModelSource::File(p.clone()),
                None => ModelSource::embedded_default(),
            };
            Box::new(NetworkExtractor::new(&source, ex_config)?)
        }
    })
}

impl Slam {
    /// A SLAM for images of `camera`.
    ///
    /// # Errors
    /// [`SlamError::Config`]; [`SlamError::Features`] when the extractor cannot be built (a
    /// missing or corrupt model, no ONNX Runtime for the learned extractor).
    pub fn new(config: SlamConfig, camera: PinholeCamera) -> crate::Result<Self> {
        config.validate()?;
        let tracker = Tracker::new(config.tracker, camera)?;
        Self::with_tracker(config, camera, tracker, Mapper::new()?)
    }

    /// Localisation only: loads the map saved at `map_path` (by [`Slam::save_map`] or `dkslam
    /// run`) and tracks against it without changing it (no initialisation, no new keyframes,
    /// no loop closing; frames that cannot be placed are relocalised through the map's BoW
    /// database). Poses are in the map's world frame. The camera and the extractor must be the
    /// ones the map was built with.
    ///
    /// # Errors
    /// As [`Slam::new`]; [`SlamError::Map`] for a map file that cannot be read;
    /// [`SlamError::Track`] for a map without keyframes or BoW database.
    pub fn localize_in(
        config: SlamConfig,
        camera: PinholeCamera,
        map_path: &Path,
    ) -> crate::Result<Self> {
        let map = dkslam_map::Map::load(map_path)?;
        let mut config = config;
        config.loop_closing.enabled = false;
        config.validate()?;
        let mapper = Mapper::from_map(map);
        let tracker = Tracker::localize_in(config.tracker, camera, &mapper)?;
        Self::with_tracker(config, camera, tracker, mapper)
    }

    /// Goes on mapping in the map saved at `path` (by [`Slam::save_map`] or `dkslam run`), with
    /// the camera of its keyframes: the first frame is relocalised in the map through its BoW
    /// database, and from then on new keyframes, landmarks and loop closures (also with the
    /// loaded keyframes) extend it, in its world frame. [`Slam::trajectory`] holds the loaded
    /// frames and the new ones. Should the first frames not be placed in the map for
    /// `tracker.reset_after_lost_frames` frames, the loaded map is archived and a new one
    /// started, as after a loss. The extractor must be the one the map was built with.
    ///
    /// # Errors
    /// As [`Slam::new`]; [`SlamError::Map`] for a map file that cannot be read;
    /// [`SlamError::Track`] for a map without keyframes or BoW database.
    pub fn load_map(path: &Path, config: SlamConfig) -> crate::Result<Self> {
        config.validate()?;
        let map = dkslam_map::Map::load(path)?;
        let camera = map.keyframes().next().map(|k| *k.camera()).ok_or_else(|| {
            SlamError::Track(dkslam_track::TrackError::UnusableMap(format!(
                "{}: it has no keyframes",
                path.display()
            )))
        })?;
        let mapper = Mapper::from_map(map);
        let tracker = Tracker::continue_in(config.tracker, camera, &mapper)?;
        Self::with_tracker(config, camera, tracker, mapper)
    }

    fn with_tracker(
        config: SlamConfig,
        camera: PinholeCamera,
        tracker: Tracker,
        mapper: Mapper,
    ) -> crate::Result<Self> {
        let ex_config = config
            .extractor
            .extractor_config(camera.width, camera.height);
        let extractor = build_extractor(&config, ex_config)?;
        let closer = LoopCloser::new(config.loop_closing)?;
        Ok(Self {
            input: InputCheck::new(&camera),
            extractor,
            core: Core {
                pyramid: pyramid_of(&ex_config),
                config,
                camera,
                tracker,
                mapper,
                closer,
                observers: Vec::new(),
                last_state: None,
                loops: Vec::new(),
                global_ba: None,
                loop_worker: None,
                mapped: std::collections::VecDeque::new(),
            },
        })
    }

    /// Takes the system apart for the async mode.
    pub(crate) fn into_parts(self) -> (InputCheck, Box<dyn FeatureExtractor>, Core) {
        (self.input, self.extractor, self.core)
    }

    /// Puts it back together.
    pub(crate) fn from_parts(
        input: InputCheck,
        extractor: Box<dyn FeatureExtractor>,
        core: Core,
    ) -> Self {
        Self {
            input,
            extractor,
            core,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &SlamConfig {
        &self.core.config
    }

    /// The camera.
    pub fn camera(&self) -> &PinholeCamera {
        &self.core.camera
    }

    /// The extractor's name (for reports).
    pub fn extractor_name(&self) -> String {
        self.extractor.name()
    }

    /// Adds an observer (called on the thread that tracks: the caller's in sync mode, the
    /// tracking thread in async mode).
    pub fn add_observer(&mut self, observer: Box<dyn Observer>) {
        self.core.observers.push(observer);
    }

    /// Processes one image (8-bit grayscale, the camera's size, timestamps increasing).
    ///
    /// # Errors
    /// [`SlamError::ImageSize`], [`SlamError::Timestamp`]; errors of extraction, tracking or
    /// loop closing (internal failures, not "lost": that is a [`TrackingState`]).
    pub fn process(&mut self, image: &GrayImage, timestamp_ns: i64) -> crate::Result<FrameOutcome> {
        let index = self
            .input
            .admit(image.width(), image.height(), timestamp_ns)?;
        let e = extract(self.extractor.as_mut(), index, image, timestamp_ns)?;
        self.core.process(e)
    }

    /// Records a frame whose image could not be used (a file that does not decode, half
    /// written, of the wrong size) so that the run goes on: the frame keeps its index and its
    /// place in the trajectory, untracked, with
    /// [`dkslam_track::LostReason::BadFrame`] and `reason` in its report. A frame that
    /// [`Slam::process`] refused (an error) may be given here instead; the `Slam` is unchanged
    /// by the refusal either way.
    ///
    /// # Errors
    /// [`SlamError::Timestamp`] when `timestamp_ns` is not after the previous frame's.
    pub fn skip_frame(&mut self, timestamp_ns: i64, reason: &str) -> crate::Result<FrameOutcome> {
        self.input.admit_skipped(timestamp_ns)?;
        let reason = LostReason::BadFrame {
            reason: reason.to_string(),
        };
        Ok(self.core.skip(timestamp_ns, reason))
    }

    /// Every frame of the current map, `(timestamp, world_from_cam)` (`None` when not tracked),
    /// with loop corrections applied; in localisation mode every frame processed, in the
    /// loaded map's world frame.
    pub fn trajectory(&self) -> Vec<(i64, Option<Se3>)> {
        self.core.tracker.trajectory(&self.core.mapper)
    }

    /// The keyframes of the current map, `(timestamp, world_from_cam)`.
    pub fn keyframe_trajectory(&self) -> Vec<(i64, Se3)> {
        self.core.mapper.map().keyframe_trajectory()
    }

    /// The current map.
    pub fn map(&self) -> &Map {
        self.core.mapper.map()
    }

    /// Maps given up after tracking was lost for too long (oldest first): the trajectory and
    /// sizes of each, and the newest `tracker.archived_maps_kept_whole` maps whole.
    pub fn archived_maps(&self) -> &[ArchivedMap] {
        self.core.mapper.archived_maps()
    }

    /// Loops closed, `(current, loop keyframe)`.
    pub fn loops(&self) -> &[(KeyframeId, KeyframeId)] {
        &self.core.loops
    }

    /// Frames processed.
    pub fn frames(&self) -> usize {
        self.input.frames()
    }

    /// Saves the current map (atomic: a complete file or none).
    ///
    /// # Errors
    /// [`SlamError::Map`] naming the file.
    pub fn save_map(&self, path: &Path) -> crate::Result<()> {
        Ok(self.core.mapper.map().save(path)?)
    }

    /// Ends the run and returns the map.
    pub fn shutdown(self) -> Map {
        self.core.mapper.into_map()
    }
}
