//! The tracker: initialisation, coarse-to-fine tracking, the keyframe decision and (in sync
//! mode) local mapping, frame by frame.
//!
//! [`Tracker`] runs the frame loop and holds the state between frames (the last frame, the
//! motion model, the reference keyframe, the mode). The jobs live in their own modules:
//! [`init`] (two-view initialisation), [`fine`] (the fine stage against the last frame and
//! the local map, on a read-only [`fine::View`] of the map), [`reloc`] (tracking by
//! keyframes and relocalisation), [`keyframes`] (the keyframe policy), and [`home`] (the map,
//! its mapping and local-BA threads, and every write into the map).

mod fine;
mod home;
mod init;
mod keyframes;
mod reloc;
mod report;
mod threads;

use std::time::Instant;

use dkslam_features::{FeatureExtractor, ImageF32};
use dkslam_geom::{PinholeCamera, Se3};
use dkslam_map::{KeyframeId, Map, Pyramid};
use image::GrayImage;

use crate::config::TrackerConfig;
use crate::error::{Result, TrackError};
use crate::frame::Frame;
use crate::photometric;

use fine::View;
pub use home::{ArchivedMap, Mapper};
use init::{InitStep, Initializer};
use keyframes::{KeyframeNeed, KeyframePolicy};
pub use report::{FrameReport, InitStatus, LostReason, PoseDifference, StageTimes, TrackingState};

/// What a tracker does with the map.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrackerMode {
    /// Builds the map: initialisation, keyframes, local mapping ([`Tracker::new`]).
    Mapping,
    /// Tracks against a fixed map without changing it ([`Tracker::localize_in`]).
    Localization,
    /// Relocalises in a loaded map, then maps in it ([`Tracker::continue_in`]); becomes
    /// [`TrackerMode::Mapping`] once the first frame is placed (or the map is given up).
    ContinuingInMap,
}

/// The mode with its state: the localised poses in localisation mode.
enum ModeState {
    Mapping,
    Localization(Vec<(i64, Option<Se3>)>),
    ContinuingInMap,
}

/// The monocular tracker. It holds what tracking keeps between frames (the last frame, the
/// motion model, the reference keyframe, the initialisation attempt, the keyframe spacing and
/// the mode); the map belongs to a [`Mapper`], which every call that tracks or touches the map
/// takes. Tracking reads the map through a read-only view and hands keyframes, frame records
/// and visibility counts to the mapper.
pub struct Tracker {
    config: TrackerConfig,
    camera: PinholeCamera,
    mode: ModeState,
    init: Initializer,
    keyframes: KeyframePolicy,
    last: Option<Frame>,
    /// `cur_from_last` per frame, from the last two tracked frames.
    velocity: Option<Se3>,
    reference: Option<KeyframeId>,
    lost_frames: usize,
    frames_seen: usize,
}

impl std::fmt::Debug for Tracker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tracker")
            .field("mode", &self.mode())
            .field("initialised", &self.last.is_some())
            .field("reference", &self.reference)
            .field("lost_frames", &self.lost_frames)
            .finish()
    }
}

/// Refuses a map that relocalisation cannot work in.
fn check_usable(map: &Map) -> Result<()> {
    if map.num_keyframes() == 0 {
        return Err(crate::TrackError::UnusableMap("it has no keyframes".into()));
    }
    if map.bow().is_none() {
        return Err(crate::TrackError::UnusableMap(
            "it has no BoW database (relocalisation needs one)".into(),
        ));
    }
    Ok(())
}

impl Tracker {
    /// A tracker for images of `camera`, building a new map in a [`Mapper::new`].
    ///
    /// # Errors
    /// [`TrackError::Config`] from [`TrackerConfig::validate`].
    pub fn new(config: TrackerConfig, camera: PinholeCamera) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            config,
            camera,
            mode: ModeState::Mapping,
            init: Initializer::default(),
            keyframes: KeyframePolicy::default(),
            last: None,
            velocity: None,
            reference: None,
            lost_frames: 0,
            frames_seen: 0,
        })
    }

    /// The read-only view tracking works on.
    fn view<'a>(&'a self, home: &'a Mapper) -> View<'a> {
        View {
            map: &home.map,
            camera: &self.camera,
            config: &self.config,
        }
    }

    /// A tracker in localisation mode: it tracks against the mapper's map (a map saved by an
    /// earlier run, in the same camera's units, given to [`Mapper::from_map`]) without changing
    /// it: no initialisation (the first frame and every frame after a loss is relocalised
    /// against the map's keyframes through its BoW database), no new keyframes or landmarks,
    /// no new map when lost. Poses are in the map's world frame; [`Tracker::trajectory`] gives
    /// them.
    ///
    /// # Errors
    /// [`TrackError::Config`] for an invalid configuration; [`TrackError::UnusableMap`] for a
    /// map without keyframes or without a BoW database.
    pub fn localize_in(
        config: TrackerConfig,
        camera: PinholeCamera,
        home: &Mapper,
    ) -> Result<Self> {
        Self::in_map(config, camera, home, ModeState::Localization(Vec::new()))
    }

    /// A tracker that goes on mapping in the mapper's map (saved by an earlier run, same
    /// camera): the first frame is relocalised against the map's keyframes through its BoW
    /// database instead of initialising, and from then on tracking, new keyframes, local
    /// mapping (and loop closing, for the caller) work as in a new run, in the map's world
    /// frame. Should relocalisation fail for [`TrackerConfig::reset_after_lost_frames`]
    /// frames, the loaded map is archived ([`Mapper::archived_maps`]) and a new one
    /// initialised, as after a loss.
    ///
    /// # Errors
    /// As [`Tracker::localize_in`].
    pub fn continue_in(
        config: TrackerConfig,
        camera: PinholeCamera,
        home: &Mapper,
    ) -> Result<Self> {
        Self::in_map(config, camera, home, ModeState::ContinuingInMap)
    }

    /// A tracker in `mode` in the mapper's map, refused unless relocalisation can work there.
    fn in_map(
        config: TrackerConfig,
        camera: PinholeCamera,
        home: &Mapper,
        mode: ModeState,
    ) -> Result<Self> {
        check_usable(&home.map)?;
        let mut t = Self::new(config, camera)?;
        t.mode = mode;
        Ok(t)
    }

    /// Whether the tracker is in localisation mode ([`Tracker::localize_in`]).
    pub fn is_localization(&self) -> bool {
        matches!(self.mode, ModeState::Localization(_))
    }

    /// What the tracker does with the map.
    pub fn mode(&self) -> TrackerMode {
        match self.mode {
            ModeState::Mapping => TrackerMode::Mapping,
            ModeState::Localization(_) => TrackerMode::Localization,
            ModeState::ContinuingInMap => TrackerMode::ContinuingInMap,
        }
    }

    /// Every frame, `(timestamp, world_from_cam)` (`None` when not tracked): the map's
    /// trajectory, or in localisation mode the frames localised in it.
    pub fn trajectory(&self, home: &Mapper) -> Vec<(i64, Option<Se3>)> {
        match &self.mode {
            ModeState::Localization(l) => l.clone(),
            _ => home.map.trajectory(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }
    /// The camera.
    pub fn camera(&self) -> &PinholeCamera {
        &self.camera
    }
    /// The map, for a loop closer (`dkslam-loop`) or another back end that corrects it in
    /// place. After changing keyframe poses call [`Tracker::map_corrected`] so that tracking
    /// goes on from the corrected last frame. With the mapping thread, this waits for the
    /// map to come back (the keyframe it mapped is reported with the next frame, as is a
    /// failure of the thread).
    pub fn map_mut<'a>(&mut self, home: &'a mut Mapper) -> &'a mut Map {
        if let Err(e) = self.bring_map_back(home, true) {
            home.mapping_error = Some(e);
        }
        &mut home.map
    }

    /// Re-reads the last frame's pose from the map's trajectory (frames are stored relative to
    /// their reference keyframe, so a correction of the keyframes moves them), forgets the
    /// landmarks that the correction fused away, and scales the constant-velocity model's
    /// translation by `scale`, the scale of the correction at the current keyframe (a loop
    /// closure's `correction.scale`; 1 for a rigid correction): the scene around the camera
    /// grew or shrank by it, and so does the motion between frames.
    /// A local BA in flight on the mapping thread is dropped: it was solved on the map before
    /// the correction.
    pub fn map_corrected(&mut self, home: &mut Mapper, scale: f64) {
        if let Some(v) = self.velocity.as_mut() {
            if scale.is_finite() && scale > 0.0 {
                v.translation *= scale;
            }
        }
        if let Some(w) = home.local_ba.as_mut() {
            w.invalidate();
        }
        self.reread_last_frame(home);
    }

    /// The last frame's pose from the map's trajectory, without the landmarks removed since.
    fn reread_last_frame(&mut self, home: &Mapper) {
        let Some(last) = self.last.as_mut() else {
            return;
        };
        if let Some((t, Some(pose))) = home.map.last_frame() {
            if t == last.timestamp_ns {
                last.world_from_cam = pose;
            }
        }
        for l in last.landmarks.iter_mut() {
            if l.is_some_and(|id| home.map.landmark(id).is_none()) {
                *l = None;
            }
        }
        if self
            .reference
            .is_some_and(|r| home.map.keyframe(r).is_none())
        {
            self.reference = self.view(home).live_reference(self.reference);
        }
    }

    /// Extracts features from `image` and tracks it.
    ///
    /// # Errors
    /// [`TrackError::ImageSize`] for an image that does not match the camera; extraction errors.
    pub fn track_image(
        &mut self,
        home: &mut Mapper,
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
        let mut report = self.track_features(
            home,
            features,
            ImageF32::from_gray(image),
            timestamp_ns,
            pyramid,
        )?;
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
        home: &mut Mapper,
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
        self.track(home, frame)
    }

    /// Tracks a frame whose features were extracted by the caller.
    ///
    /// # Errors
    /// Only on internal failures of the map or BA (bugs); tracking failures are states.
    pub fn track(&mut self, home: &mut Mapper, frame: Frame) -> Result<FrameReport> {
        let mut report = self.track_frame(home, frame)?;
        report.times.handover = std::mem::take(&mut home.handover);
        Ok(report)
    }

    /// [`Tracker::track`] but for the map's hand-over time.
    fn track_frame(&mut self, home: &mut Mapper, mut frame: Frame) -> Result<FrameReport> {
        self.frames_seen += 1;
        // The previous keyframe's local BA goes in before this frame is tracked: tracking
        // against landmarks that a local BA will move two or more frames later loses the
        // scale on the KITTI snippet (docs/benchmarks.md, "End to end").
        let local_ba_merged = self.merge_local_ba(home)?;
        // The mapping thread's map, when it is back. A frame after a lost one waits for it:
        // relocalisation needs the BoW database, which the snapshot has not.
        if self.lost_frames > 0 || self.last.is_none() {
            self.bring_map_back(home, true)?;
        }
        let mapped_before = self.poll_mapping(home, false)?;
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
                coarse: None,
                weak: None,
                times,
            }
        };
        if self.last.is_none() && !matches!(self.mode, ModeState::Mapping) {
            let t = Instant::now();
            let found = self.view(home).track_by_keyframes(
                &mut frame,
                None,
                self.reference,
                self.lost_frames,
            );
            let tracked =
                found.and_then(|pose| self.track_local_map(home, &mut frame, &pose).0.ok());
            times.fine = t.elapsed();
            return Ok(match tracked {
                Some(cam_from_world) => {
                    frame.world_from_cam = cam_from_world.inverse();
                    let pose = frame.world_from_cam;
                    if let ModeState::Localization(log) = &mut self.mode {
                        log.push((timestamp_ns, Some(pose)));
                    } else if let Some(r) = self.view(home).live_reference(self.reference) {
                        home.map.record_frame(timestamp_ns, &pose, r)?;
                        self.mode = ModeState::Mapping;
                    }
                    let n = frame.tracked();
                    self.lost_frames = 0;
                    self.velocity = None;
                    self.last = Some(frame);
                    report(TrackingState::Ok, Some(pose), n, None, times)
                }
                None => {
                    if let ModeState::Localization(log) = &mut self.mode {
                        log.push((timestamp_ns, None));
                    } else {
                        home.map.record_lost_frame(timestamp_ns);
                        self.lost_frames += 1;
                        if self.lost_frames >= self.config.reset_after_lost_frames {
                            self.mode = ModeState::Mapping;
                            self.reset(home)?;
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
            let state = match self.init.step(frame, &self.config, &self.camera)? {
                InitStep::Pending(state) => state,
                InitStep::Done(initial) => {
                    let init::InitialMap {
                        map,
                        frame,
                        velocity,
                        reference,
                    } = *initial;
                    home.install(map);
                    self.velocity = Some(velocity);
                    self.reference = Some(reference);
                    self.keyframes.inserted(&frame);
                    self.last = Some(frame);
                    TrackingState::Initialised
                }
            };
            times.init = t.elapsed();
            let (pose, tracked) = match (&state, &self.last) {
                (TrackingState::Initialised, Some(l)) => (Some(l.world_from_cam), l.tracked()),
                _ => (None, 0),
            };
            let kf = matches!(state, TrackingState::Initialised)
                .then(|| home.map.last_keyframe().map(|k| k.id()))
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
        let (coarse, coarse_estimate, mut coarse_report) = if self.config.coarse_stage {
            let a = photometric::align(
                &home.map,
                &last,
                &frame,
                &self.camera,
                &predicted_cam_from_world,
                &self.config.coarse,
            );
            (a.pose, a.estimate, Some(a.report))
        } else {
            (None, None, None)
        };
        times.coarse = t.elapsed();
        // Fine stage on the last frame, from the coarse pose; should that fail, from the
        // constant-velocity prediction.
        let t = Instant::now();
        let start = coarse.as_ref().unwrap_or(&predicted_cam_from_world);
        let radius = match coarse {
            Some(_) if self.config.coarse.radius_px > 0.0 => self.config.coarse.radius_px,
            _ => self.config.matching.radius_px,
        };
        let mut fine = self
            .view(home)
            .track_last_frame(&last, &mut frame, start, radius);
        if fine.is_ok() && coarse.is_some() && self.config.coarse.compare_inliers {
            // The features decide between the stage's pose and the prediction.
            let from_stage = (frame.landmarks.clone(), frame.outliers.clone());
            let stage_inliers = frame.tracked();
            frame.clear_matches();
            let from_prediction = self.view(home).track_last_frame(
                &last,
                &mut frame,
                &predicted_cam_from_world,
                self.config.matching.radius_px,
            );
            if from_prediction.is_ok() && frame.tracked() > stage_inliers {
                fine = from_prediction;
                if let Some(r) = &mut coarse_report {
                    r.verdict = photometric::CoarseVerdict::FewerInliers;
                }
            } else {
                (frame.landmarks, frame.outliers) = from_stage;
            }
        }
        if fine.is_err() && coarse.is_some() {
            frame.clear_matches();
            fine = self.view(home).track_last_frame(
                &last,
                &mut frame,
                &predicted_cam_from_world,
                self.config.matching.radius_px,
            );
        }
        // Whether the fine stage's pose came from the motion model (matches with the last
        // frame), not from the keyframes' descriptors.
        let mut by_motion = true;
        if fine.is_err() {
            // No usable motion prior (a sharp turn, or lost): match against keyframes by
            // descriptor alone, the reference keyframe first, then BoW candidates.
            frame.clear_matches();
            if home.mapping_busy() {
                // The BoW candidates need the map itself, not the snapshot.
                self.collect_map_in_frame(home, true, &mut mapped, mapped_before.is_some())?;
            }
            let found = self.view(home).track_by_keyframes(
                &mut frame,
                Some(&last),
                self.reference,
                self.lost_frames,
            );
            if let Some(pose) = found {
                by_motion = false;
                let jump = reloc::implausible_jump(
                    self.lost_frames,
                    self.velocity.as_ref(),
                    &pose,
                    &predicted_cam_from_world,
                    gap,
                );
                fine = match jump {
                    Some(reason) => Err(reason),
                    None => Ok(pose),
                };
            }
        }
        // Last try before the frame is lost, while tracking (a bare wall ahead): the last
        // frame's matches with the weak frames' floor instead of `min_frame_matches`; only a
        // weak frame's check against the prediction can then accept the pose.
        let mut relaxed = None;
        if let Err(reason) = &fine {
            let w = &self.config.weak;
            if w.relax_last_frame
                && w.min_inliers > 0
                && self.lost_frames == 0
                && w.min_inliers < self.config.min_frame_matches
            {
                frame.clear_matches();
                let r = self.view(home).track_last_frame_with(
                    &last,
                    &mut frame,
                    &predicted_cam_from_world,
                    self.config.matching.radius_px,
                    w.min_inliers,
                );
                if r.is_ok() {
                    relaxed = Some(reason.clone());
                    by_motion = true;
                    fine = r;
                } else {
                    frame.clear_matches();
                }
            }
        }
        times.fine = t.elapsed();
        let mut weak = None;
        let state = match fine {
            Err(reason) => Err(reason),
            Ok(pose) => {
                let t = Instant::now();
                let (mut r, mut refined) = self.track_local_map(home, &mut frame, &pose);
                if r.is_err() && home.mapping_busy() {
                    // Against the snapshot, without the landmarks the mapping thread is
                    // adding: once more against the map itself.
                    self.collect_map_in_frame(home, true, &mut mapped, mapped_before.is_some())?;
                    (r, refined) = self.track_local_map(home, &mut frame, &pose);
                }
                if let Err(LostReason::LocalMap { inliers, .. }) = r {
                    if by_motion
                        && self.is_weak_frame(
                            index,
                            inliers,
                            &refined,
                            &predicted_cam_from_world,
                            gap,
                        )
                    {
                        weak = Some(inliers);
                        r = Ok(refined);
                    }
                } else if let (Some(_), Ok(p)) = (&relaxed, &r) {
                    // From the relaxed last-frame matches: the check against the prediction
                    // holds whatever the local map gave.
                    let inliers = frame.tracked();
                    if self.is_weak_frame(index, inliers, p, &predicted_cam_from_world, gap) {
                        weak = Some(inliers);
                    } else {
                        r = Err(LostReason::LocalMap {
                            inliers,
                            required: self.config.min_local_map_inliers,
                        });
                    }
                }
                if weak.is_none() {
                    if let (Some(reason), Err(_)) = (&relaxed, &r) {
                        // Lost for the reason the normal path gave.
                        r = Err(reason.clone());
                    }
                }
                times.local_map = t.elapsed();
                r
            }
        };
        match state {
            Err(reason) => {
                self.lost_frames += 1;
                if let ModeState::Localization(log) = &mut self.mode {
                    // the map stays; relocalise against it from the next frame on
                    log.push((timestamp_ns, None));
                    if self.lost_frames < self.config.reset_after_lost_frames {
                        self.last = Some(last);
                    } else {
                        self.velocity = None;
                    }
                    let mut r = report(TrackingState::Lost(reason), None, 0, None, times);
                    r.coarse = coarse_report;
                    return Ok(r);
                }
                home.map.record_lost_frame(timestamp_ns);
                let young =
                    self.view(home).map.num_keyframes() <= self.config.reset_young_map_keyframes;
                if young || self.lost_frames >= self.config.reset_after_lost_frames {
                    self.reset(home)?;
                } else {
                    self.last = Some(last);
                }
                let mut r = report(TrackingState::Lost(reason), None, 0, None, times);
                r.coarse = coarse_report;
                Ok(r)
            }
            Ok(cam_from_world) => {
                if let Some(c) = &mut coarse_report {
                    let to_final = |p: &Se3| PoseDifference::between(p, &cam_from_world);
                    c.error = coarse_estimate.as_ref().map(to_final);
                    c.prediction_error = Some(to_final(&predicted_cam_from_world));
                    c.motion = Some(to_final(&last.world_from_cam.inverse()));
                }
                self.lost_frames = 0;
                frame.world_from_cam = cam_from_world.inverse();
                let motion = cam_from_world.compose(&last.world_from_cam);
                self.velocity = Some(Se3::exp(&(motion.log() / gap)));
                let t = Instant::now();
                let need = if !self.is_localization() {
                    self.keyframes
                        .need(&self.view(home), &frame, self.reference)
                } else {
                    KeyframeNeed::No
                };
                if need != KeyframeNeed::No && home.mapping_busy() {
                    // The map is away: a keyframe only when tracking fades, after waiting for
                    // it (ORB-SLAM does not insert while local mapping is busy).
                    self.collect_map_in_frame(
                        home,
                        need == KeyframeNeed::Urgent,
                        &mut mapped,
                        mapped_before.is_some(),
                    )?;
                    tracing::debug!(
                        frame = index,
                        ?need,
                        back = !home.mapping_busy(),
                        "keyframe due while the map is on the mapping thread"
                    );
                }
                let keyframe = if need != KeyframeNeed::No && !home.mapping_busy() {
                    Some(self.insert_keyframe(home, &mut frame)?)
                } else {
                    None
                };
                times.keyframe = t.elapsed();
                // The trajectory stores the pose relative to the reference keyframe; a frame
                // that became a keyframe is its own reference (as in ORB-SLAM), so it follows
                // whatever local BA, loop correction or global BA does to that keyframe.
                if let ModeState::Localization(log) = &mut self.mode {
                    log.push((timestamp_ns, Some(frame.world_from_cam)));
                } else if let Some(r) = keyframe
                    .filter(|k| home.map.keyframe(*k).is_some())
                    .or_else(|| self.view(home).live_reference(self.reference))
                {
                    home.map
                        .record_frame(timestamp_ns, &frame.world_from_cam, r)?;
                }
                let pose = frame.world_from_cam;
                let tracked = frame.tracked();
                self.last = Some(frame);
                let mut r = report(TrackingState::Ok, Some(pose), tracked, keyframe, times);
                r.coarse = coarse_report;
                r.weak = weak;
                if let Some((k, q)) = mapped {
                    // came back from the mapping thread during this frame
                    (r.mapped, r.loop_query) = (Some(k), q);
                } else if keyframe.is_some() && home.mapping_thread.is_none() {
                    r.mapped = keyframe;
                    r.loop_query = home.last_loop_result.take();
                }
                Ok(r)
            }
        }
    }

    /// A frame whose image could not be used (an unreadable file in the middle of a
    /// sequence, [`LostReason::BadFrame`]) or that was never handed over
    /// ([`LostReason::Dropped`]), with that `reason`: it takes the next frame index and its place in the trajectory as an
    /// untracked frame, so that the motion model spans the gap and the KITTI trajectory keeps
    /// one line per frame. It does not count as lost for [`TrackerConfig::reset_after_lost_frames`]:
    /// nothing was tried.
    pub fn skip_frame(
        &mut self,
        home: &mut Mapper,
        timestamp_ns: i64,
        reason: LostReason,
    ) -> FrameReport {
        let index = self.frames_seen;
        self.frames_seen += 1;
        match &mut self.mode {
            ModeState::Localization(log) => log.push((timestamp_ns, None)),
            _ if self.last.is_none() && home.map.is_empty() => {
                self.init.skipped(timestamp_ns);
            }
            _ => home.map.record_lost_frame(timestamp_ns),
        }
        FrameReport {
            index,
            timestamp_ns,
            state: TrackingState::Lost(reason),
            world_from_cam: None,
            keypoints: 0,
            tracked: 0,
            keyframe: None,
            mapped: None,
            loop_query: None,
            local_ba_merged: None,
            coarse: None,
            weak: None,
            times: StageTimes::default(),
        }
    }

    /// Local-map tracking ([`View::track_local_map`]); its reference keyframe and its counts
    /// go into the tracker and the map.
    fn track_local_map(
        &mut self,
        home: &mut Mapper,
        frame: &mut Frame,
        cam_from_world: &Se3,
    ) -> (std::result::Result<Se3, LostReason>, Se3) {
        let r = self.view(home).track_local_map(frame, cam_from_world);
        if let Some(k) = r.reference {
            self.reference = Some(k);
        }
        for (l, found) in r.counts {
            home.count(l, found);
        }
        (r.pose, r.refined)
    }

    /// Whether a frame that the local map refused with `inliers` (fewer than
    /// `min_local_map_inliers`) is a weak frame ([`crate::config::WeakTracking`]): enough
    /// inliers for it, and its refined pose `cam_from_world` within the configured distance and
    /// rotation of the constant-velocity prediction over `gap` frames.
    fn is_weak_frame(
        &self,
        index: usize,
        inliers: usize,
        cam_from_world: &Se3,
        predicted: &Se3,
        gap: f64,
    ) -> bool {
        let w = &self.config.weak;
        let Some(v) = &self.velocity else {
            return false;
        };
        // A weak frame only carries tracking on: the frame before it was tracked.
        if w.min_inliers == 0 || inliers < w.min_inliers || self.lost_frames > 0 {
            return false;
        }
        let step = gap * v.translation.norm();
        let d = PoseDifference::between(cam_from_world, predicted);
        let ratio = d.translation / step;
        let weak = ratio <= w.max_translation_ratio && d.rotation_deg <= w.max_rotation_deg;
        tracing::debug!(
            frame = index,
            inliers,
            translation_ratio = ratio,
            rotation_deg = d.rotation_deg,
            weak,
            "too few local-map inliers: against the prediction"
        );
        weak
    }

    /// Makes `frame` a keyframe and maps it ([`home::MapHome::insert_keyframe`]); it becomes
    /// the reference.
    fn insert_keyframe(&mut self, home: &mut Mapper, frame: &mut Frame) -> Result<KeyframeId> {
        let parent = self.view(home).live_reference(self.reference);
        self.keyframes.inserted(frame);
        let kf = home.insert_keyframe(frame, parent, &self.camera, &self.config)?;
        self.reference = Some(kf);
        Ok(kf)
    }

    /// Gives up the map (kept in [`Mapper::archived_maps`]) and starts initialising again.
    fn reset(&mut self, home: &mut Mapper) -> Result<()> {
        // The map on the mapping thread comes back first, to be archived whole; what it
        // mapped is not reported (loop closing starts again in the new map).
        self.bring_map_back(home, true)?;
        home.unreported.clear();
        let keyframes = self.view(home).map.num_keyframes();
        if self.lost_frames >= self.config.reset_after_lost_frames {
            tracing::warn!(
                frames = self.lost_frames,
                "tracking lost for too long: new map"
            );
        } else {
            tracing::warn!(
                keyframes,
                "tracking lost soon after initialisation: new map"
            );
        }
        home.archive(self.config.archived_maps_kept_whole)?;
        self.init.clear_first();
        self.last = None;
        self.velocity = None;
        self.reference = None;
        self.lost_frames = 0;
        Ok(())
    }
}

#[cfg(test)]
mod tests;
