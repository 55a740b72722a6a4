//! [`Slam`]: images in, poses and a map out.

use std::path::Path;
use std::time::{Duration, Instant};

use dkslam_features::{FeatureExtractor, ModelSource, NetworkExtractor, OrbExtractor};
use dkslam_geom::{PinholeCamera, Se3};
use dkslam_loop::{LoopCloser, LoopClosure, LoopOutcome};
use dkslam_map::{KeyframeId, Map, Pyramid};
use dkslam_track::{pyramid_of, FrameReport, Tracker, TrackingState};
use image::GrayImage;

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
}

/// What happened to one frame: the tracker's report and the loop closer's result.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameOutcome {
    /// The tracker's report: index (0-based, in the order given), timestamp, state (with the
    /// reason when not tracked), pose when tracked (before any later correction;
    /// [`Slam::trajectory`] has the corrected one), keypoints, tracked landmarks, the keyframe
    /// made from this frame, and the stage times.
    pub report: FrameReport,
    /// The loop closed at this frame's keyframe.
    pub loop_closure: Option<Box<LoopClosure>>,
    /// Loop closing time (detection, verification, correction).
    pub loop_time: Duration,
}

/// The SLAM system (synchronous mode).
pub struct Slam {
    config: SlamConfig,
    camera: PinholeCamera,
    extractor: Box<dyn FeatureExtractor>,
    pyramid: Pyramid,
    tracker: Tracker,
    closer: LoopCloser,
    observers: Vec<Box<dyn Observer>>,
    frames: usize,
    last_timestamp: Option<i64>,
    last_state: Option<TrackingState>,
    loops: Vec<(KeyframeId, KeyframeId)>,
}

impl std::fmt::Debug for Slam {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Slam")
            .field("frames", &self.frames)
            .field("keyframes", &self.tracker.map().num_keyframes())
            .field("landmarks", &self.tracker.map().num_landmarks())
            .field("loops", &self.loops.len())
            .finish()
    }
}

fn same_kind(a: &TrackingState, b: &TrackingState) -> bool {
    std::mem::discriminant(a) == std::mem::discriminant(b)
}

impl Slam {
    /// A SLAM for images of `camera`.
    ///
    /// # Errors
    /// [`SlamError::Config`]; [`SlamError::Features`] when the extractor cannot be built (a
    /// missing or corrupt model, no ONNX Runtime for the learned extractor).
    pub fn new(config: SlamConfig, camera: PinholeCamera) -> crate::Result<Self> {
        config.validate()?;
        let ex_config = config
            .extractor
            .extractor_config(camera.width, camera.height);
        let extractor: Box<dyn FeatureExtractor> = match config.extractor.kind {
            ExtractorKind::Orb => Box::new(OrbExtractor::new(ex_config)?),
            ExtractorKind::Learned => {
                let source = match &config.extractor.model {
                    Some(p) => ModelSource::File(p.clone()),
                    None => ModelSource::embedded_default(),
                };
                Box::new(NetworkExtractor::new(&source, ex_config)?)
            }
        };
        let tracker = Tracker::new(config.tracker, camera)?;
        Self::with_tracker(config, camera, extractor, ex_config, tracker)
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
        let slam = Self::new(config, camera)?;
        let tracker = Tracker::localize_in(slam.config.tracker, camera, map)?;
        Ok(Self { tracker, ..slam })
    }

    fn with_tracker(
        config: SlamConfig,
        camera: PinholeCamera,
        extractor: Box<dyn FeatureExtractor>,
        ex_config: dkslam_features::ExtractorConfig,
        tracker: Tracker,
    ) -> crate::Result<Self> {
        let closer = LoopCloser::new(config.loop_closing)?;
        Ok(Self {
            pyramid: pyramid_of(&ex_config),
            config,
            camera,
            extractor,
            tracker,
            closer,
            observers: Vec::new(),
            frames: 0,
            last_timestamp: None,
            last_state: None,
            loops: Vec::new(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &SlamConfig {
        &self.config
    }

    /// The camera.
    pub fn camera(&self) -> &PinholeCamera {
        &self.camera
    }

    /// The extractor's name (for reports).
    pub fn extractor_name(&self) -> String {
        self.extractor.name()
    }

    /// Adds an observer.
    pub fn add_observer(&mut self, observer: Box<dyn Observer>) {
        self.observers.push(observer);
    }

    /// Processes one image (8-bit grayscale, the camera's size, timestamps increasing).
    ///
    /// # Errors
    /// [`SlamError::ImageSize`], [`SlamError::Timestamp`]; errors of extraction, tracking or
    /// loop closing (internal failures, not "lost": that is a [`TrackingState`]).
    pub fn process(&mut self, image: &GrayImage, timestamp_ns: i64) -> crate::Result<FrameOutcome> {
        let index = self.frames;
        if image.width() != self.camera.width || image.height() != self.camera.height {
            return Err(SlamError::ImageSize {
                index,
                width: image.width(),
                height: image.height(),
                camera_width: self.camera.width,
                camera_height: self.camera.height,
            });
        }
        if let Some(previous_ns) = self.last_timestamp.filter(|&p| timestamp_ns <= p) {
            return Err(SlamError::Timestamp {
                index,
                timestamp_ns,
                previous_ns,
            });
        }
        self.frames += 1;
        self.last_timestamp = Some(timestamp_ns);
        let report =
            self.tracker
                .track_image(self.extractor.as_mut(), image, timestamp_ns, self.pyramid)?;
        let mut outcome = FrameOutcome {
            report,
            loop_closure: None,
            loop_time: Duration::ZERO,
        };
        if let Some(kf) = outcome.report.keyframe {
            for o in &mut self.observers {
                o.keyframe_inserted(kf, self.tracker.map());
            }
            if let Some(q) = outcome.report.loop_query.as_ref() {
                let t = Instant::now();
                let result = self.closer.process(self.tracker.map_mut(), kf, q)?;
                outcome.loop_time = t.elapsed();
                if let LoopOutcome::Closed(c) = result {
                    self.tracker.map_corrected(c.correction.scale);
                    self.loops.push((c.current, c.loop_keyframe));
                    for o in &mut self.observers {
                        o.loop_closed(&c, self.tracker.map());
                    }
                    outcome.loop_closure = Some(c);
                }
            }
        }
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
        for o in &mut self.observers {
            o.frame(&outcome);
        }
        Ok(outcome)
    }

    /// Every frame of the current map, `(timestamp, world_from_cam)` (`None` when not tracked),
    /// with loop corrections applied; in localisation mode every frame processed, in the
    /// loaded map's world frame.
    pub fn trajectory(&self) -> Vec<(i64, Option<Se3>)> {
        self.tracker.trajectory()
    }

    /// The keyframes of the current map, `(timestamp, world_from_cam)`.
    pub fn keyframe_trajectory(&self) -> Vec<(i64, Se3)> {
        self.tracker.map().keyframe_trajectory()
    }

    /// The current map.
    pub fn map(&self) -> &Map {
        self.tracker.map()
    }

    /// Maps given up after tracking was lost for too long (oldest first).
    pub fn archived_maps(&self) -> &[Map] {
        self.tracker.archived_maps()
    }

    /// Loops closed, `(current, loop keyframe)`.
    pub fn loops(&self) -> &[(KeyframeId, KeyframeId)] {
        &self.loops
    }

    /// Frames processed.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Saves the current map (atomic: a complete file or none).
    ///
    /// # Errors
    /// [`SlamError::Map`] naming the file.
    pub fn save_map(&self, path: &Path) -> crate::Result<()> {
        Ok(self.tracker.map().save(path)?)
    }

    /// Ends the run and returns the map.
    pub fn shutdown(self) -> Map {
        self.tracker.into_map()
    }
}
