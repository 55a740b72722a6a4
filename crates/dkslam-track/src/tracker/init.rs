//! The initialiser: two-view initialisation of a new map (ORB-SLAM's monocular
//! initialiser). The first usable frame is kept; later frames are matched to it, a homography
//! and a fundamental matrix are estimated, the motion is recovered and the matches
//! triangulated, and the two keyframes are bundle adjusted and scaled to a median depth of 1.

use dkslam_ba::{solve, BaOptions, Gauge, RobustKernel, CHI2_2DOF_95};
use dkslam_geom::{PinholeCamera, Se3};
use dkslam_map::{BaExportOptions, BaSelection, KeyframeId, LandmarkId, Map};
use nalgebra::Vector2;

use super::home::fresh_map;
use super::report::{InitStatus, TrackingState};
use crate::config::TrackerConfig;
use crate::error::Result;
use crate::frame::Frame;
use crate::matching::search_for_initialization;
use crate::two_view;

/// The state of the current initialisation attempt.
#[derive(Default)]
pub(crate) struct Initializer {
    /// First frame of the current attempt, with the prior positions of its keypoints in the
    /// latest frame.
    first: Option<(Frame, Vec<(f32, f32)>)>,
    /// Frames seen before the map exists, recorded as untracked once it does.
    pending_untracked: Vec<i64>,
}

/// A new map, made from two frames.
pub(crate) struct InitialMap {
    /// The map: two keyframes, their landmarks and BoW vectors, the frames so far.
    pub(crate) map: Map,
    /// The second keyframe's frame, to track the next frame from.
    pub(crate) frame: Frame,
    /// Constant velocity over the frames between the two keyframes.
    pub(crate) velocity: Se3,
    /// The second keyframe.
    pub(crate) reference: KeyframeId,
}

/// What one frame did to the initialisation.
pub(crate) enum InitStep {
    /// Not initialised yet: why.
    Pending(TrackingState),
    /// A new map.
    Done(Box<InitialMap>),
}

impl Initializer {
    /// A frame skipped before the map exists: recorded as untracked once it does.
    pub(crate) fn skipped(&mut self, timestamp_ns: i64) {
        self.pending_untracked.push(timestamp_ns);
    }

    /// Forgets the attempt (after a reset).
    pub(crate) fn clear_first(&mut self) {
        self.first = None;
    }

    /// Makes `frame` the first frame of a new initialisation attempt (its keypoints are the
    /// prior positions for the next frame's matches) and reports `status` for it.
    fn restart(&mut self, frame: Frame, status: InitStatus) -> InitStep {
        let prior = frame.keypoints.iter().map(|k| (k.x, k.y)).collect();
        self.pending_untracked.push(frame.timestamp_ns);
        self.first = Some((frame, prior));
        InitStep::Pending(TrackingState::NotInitialised(status))
    }

    /// One frame of initialisation.
    ///
    /// # Errors
    /// Map and BA failures (bugs); refusals are [`InitStep::Pending`] states.
    pub(crate) fn step(
        &mut self,
        frame: Frame,
        config: &TrackerConfig,
        camera: &PinholeCamera,
    ) -> Result<InitStep> {
        let p = config.init;
        if frame.len() < p.min_keypoints {
            self.pending_untracked.push(frame.timestamp_ns);
            return Ok(InitStep::Pending(TrackingState::NotInitialised(
                InitStatus::TooFewKeypoints {
                    keypoints: frame.len(),
                    required: p.min_keypoints,
                },
            )));
        }
        let too_old = self
            .first
            .as_ref()
            .is_some_and(|(f, _)| frame.index - f.index > p.max_frames_from_first);
        let Some((first, mut prior)) = self.first.take().filter(|_| !too_old) else {
            let n = frame.len();
            return Ok(self.restart(frame, InitStatus::FirstFrame { keypoints: n }));
        };
        let m = &config.matching;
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
            return Ok(self.restart(frame, status));
        }
        for &(i, j) in &pairs {
            prior[i] = (frame.keypoints[j].x, frame.keypoints[j].y);
        }
        let to_px = |f: &Frame, i: usize| {
            Vector2::new(f64::from(f.keypoints[i].x), f64::from(f.keypoints[i].y))
        };
        let p1: Vec<Vector2<f64>> = pairs.iter().map(|&(i, _)| to_px(&first, i)).collect();
        let p2: Vec<Vector2<f64>> = pairs.iter().map(|&(_, j)| to_px(&frame, j)).collect();
        let seed = config.seed ^ (frame.index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let sf = f64::from(frame.pyramid.scale_factor);
        let scale: Vec<f64> = pairs
            .iter()
            .map(|&(i, j)| {
                sf.powi(i32::from(
                    first.keypoints[i].level.max(frame.keypoints[j].level),
                ))
            })
            .collect();
        match two_view::reconstruct(&p1, &p2, &scale, &camera.k_matrix(), &p.two_view, seed) {
            Err(e @ two_view::TwoViewFailure::FewInliers { .. }) => {
                // The matches with the first frame have degraded: start again from this one.
                Ok(self.restart(frame, InitStatus::TwoView(e)))
            }
            Err(e) => {
                self.pending_untracked.push(frame.timestamp_ns);
                self.first = Some((first, prior));
                Ok(InitStep::Pending(TrackingState::NotInitialised(
                    InitStatus::TwoView(e),
                )))
            }
            Ok(view) => self.create_initial_map(first, frame, &pairs, &view, prior, config, camera),
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn create_initial_map(
        &mut self,
        mut first: Frame,
        mut frame: Frame,
        pairs: &[(usize, usize)],
        view: &two_view::TwoView,
        prior: Vec<(f32, f32)>,
        config: &TrackerConfig,
        camera: &PinholeCamera,
    ) -> Result<InitStep> {
        let mut map = fresh_map()?;
        first.world_from_cam = Se3::identity();
        let cam2_from_cam1 = Se3::from_rotation_matrix(&view.rotation, view.translation);
        frame.world_from_cam = cam2_from_cam1.inverse();
        let k1 = map.add_keyframe(first.to_keyframe(camera), None)?;
        let k2 = map.add_keyframe(frame.to_keyframe(camera), Some(k1))?;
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
            max_iterations: config.init.ba_iterations,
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
        if n < config.init.min_landmarks
            || tracked_in_2 < config.init.min_landmarks
            || front < 0.9
            || median <= 0.0
        {
            self.pending_untracked.push(frame.timestamp_ns);
            self.first = Some((first, prior));
            return Ok(InitStep::Pending(TrackingState::NotInitialised(
                InitStatus::BadMap {
                    landmarks: n,
                    in_front: front,
                },
            )));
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
            map.add_keyframe_to_bow(k)?;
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
        let velocity = Se3::exp(&(cam2_from_cam1.log() / gap));
        tracing::info!(
            model = ?view.model,
            landmarks = map.num_landmarks(),
            parallax_deg = view.parallax_deg,
            "map initialised"
        );
        Ok(InitStep::Done(Box::new(InitialMap {
            map,
            frame,
            velocity,
            reference: k2,
        })))
    }
}
