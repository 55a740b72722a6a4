//! Turning part of the map into a [`dkslam_ba::BaProblem`] and the solution back.

use std::collections::{BTreeMap, BTreeSet};

use dkslam_ba::{BaProblem, Camera, CameraIndex, Intrinsics, Observation, PointIndex};
use nalgebra::Vector2;

use crate::error::{MapError, Result};
use crate::ids::{KeyframeId, LandmarkId};
use crate::map::Map;

/// Which keyframes a bundle adjustment moves and which it only uses.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct BaSelection {
    /// Keyframes whose poses are optimised. Their landmarks are the problem's points.
    pub variable: BTreeSet<KeyframeId>,
    /// Keyframes whose poses are held fixed (gauge, or the ring around a local BA).
    pub fixed: BTreeSet<KeyframeId>,
    /// Add every other keyframe that observes one of the points as a fixed camera (ORB-SLAM's
    /// local BA). When false, their observations are left out.
    pub fix_other_observers: bool,
}

impl BaSelection {
    /// ORB-SLAM's local BA around `keyframe`: it and its covisible keyframes of weight `>=
    /// min_weight` are variable, the other observers of their landmarks fixed. The root stays
    /// fixed when it is among them (gauge).
    ///
    /// # Errors
    /// [`MapError::UnknownKeyframe`].
    pub fn local(map: &Map, keyframe: KeyframeId, min_weight: u32) -> Result<Self> {
        let mut variable: BTreeSet<KeyframeId> = map
            .covisible_above(keyframe, min_weight.max(1))?
            .into_iter()
            .collect();
        variable.insert(keyframe);
        let mut fixed = BTreeSet::new();
        if let Some(root) = map.root() {
            if variable.remove(&root) {
                fixed.insert(root);
            }
        }
        Ok(Self {
            variable,
            fixed,
            fix_other_observers: true,
        })
    }

    /// Global BA: every keyframe variable but the root, which is fixed. A monocular map keeps a
    /// free scale: solve with [`dkslam_ba::Gauge::FixFirstPoseAndScale`] or fix a second pose.
    pub fn global(map: &Map) -> Self {
        let mut variable: BTreeSet<KeyframeId> = map.keyframe_ids().collect();
        let mut fixed = BTreeSet::new();
        if let Some(root) = map.root() {
            variable.remove(&root);
            fixed.insert(root);
        }
        Self {
            variable,
            fixed,
            fix_other_observers: false,
        }
    }
}

/// Options of [`Map::export_ba`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaExportOptions {
    /// Landmarks with fewer observations in the problem are left out (default 2: a single view
    /// does not constrain a point).
    pub min_observations: usize,
}

impl Default for BaExportOptions {
    fn default() -> Self {
        Self {
            min_observations: 2,
        }
    }
}

/// A BA problem built from the map, with the ids behind its indices.
#[derive(Clone, Debug)]
pub struct BaExport {
    /// The problem: cameras in keyframe-id order (variable and fixed mixed), points in
    /// landmark-id order, observations grouped by point.
    pub problem: BaProblem,
    /// Keyframe of each camera.
    pub cameras: Vec<KeyframeId>,
    /// Landmark of each point.
    pub points: Vec<LandmarkId>,
    /// `(keyframe, keypoint)` of each observation.
    pub observations: Vec<(KeyframeId, u32)>,
}

/// What [`Map::import_ba`] changed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BaImportReport {
    /// Keyframe poses written back.
    pub keyframes: usize,
    /// Landmark positions written back.
    pub landmarks: usize,
    /// Outlier observations erased.
    pub erased_observations: usize,
    /// Landmarks removed because their last observation was erased.
    pub removed_landmarks: usize,
    /// Cameras, points or observations whose keyframe, landmark or association was gone by
    /// the time of the import (async mapping); they were skipped.
    pub skipped: usize,
}

impl Map {
    /// Builds a BA problem for `selection`: cameras for the variable and fixed keyframes
    /// (pinhole, fixed intrinsics), points for the landmarks seen by the variable keyframes
    /// with at least [`BaExportOptions::min_observations`] observations from the chosen
    /// cameras, and one observation per association with information `1/sigma^2` from the
    /// keypoint's pyramid level.
    ///
    /// # Errors
    /// [`MapError::UnknownKeyframe`] for a selected keyframe not in the map.
    pub fn export_ba(
        &self,
        selection: &BaSelection,
        options: &BaExportOptions,
    ) -> Result<BaExport> {
        for &k in selection.variable.iter().chain(&selection.fixed) {
            if self.keyframe(k).is_none() {
                return Err(MapError::UnknownKeyframe(k));
            }
        }
        let variable: Vec<KeyframeId> = selection.variable.iter().copied().collect();
        let landmarks = self.landmarks_seen_by(&variable)?;
        let mut cameras_in: BTreeSet<KeyframeId> = selection.variable.clone();
        cameras_in.extend(selection.fixed.iter().copied());
        if selection.fix_other_observers {
            for &l in &landmarks {
                if let Some(lm) = self.landmark(l) {
                    cameras_in.extend(lm.observations().iter().map(|o| o.0));
                }
            }
        }
        let mut problem = BaProblem::new();
        let mut cameras = Vec::with_capacity(cameras_in.len());
        let mut camera_index: BTreeMap<KeyframeId, CameraIndex> = BTreeMap::new();
        for &k in &cameras_in {
            let Some(kf) = self.keyframe(k) else { continue };
            let cam = kf.camera();
            let mut camera = Camera::new(
                kf.cam_from_world(),
                Intrinsics::Pinhole {
                    fx: cam.fx,
                    fy: cam.fy,
                    cx: cam.cx,
                    cy: cam.cy,
                },
            );
            camera.pose_fixed = !selection.variable.contains(&k);
            camera_index.insert(k, problem.add_camera(camera));
            cameras.push(k);
        }
        let mut points = Vec::new();
        let mut observations = Vec::new();
        for &l in &landmarks {
            let Some(lm) = self.landmark(l) else { continue };
            let in_problem: Vec<(KeyframeId, u32, CameraIndex)> = lm
                .observations()
                .iter()
                .filter_map(|&(k, i)| camera_index.get(&k).map(|&c| (k, i, c)))
                .collect();
            if in_problem.len() < options.min_observations.max(1) {
                continue;
            }
            let p: PointIndex = problem.add_point(*lm.point_in_world());
            points.push(l);
            for (k, i, c) in in_problem {
                let Some(kf) = self.keyframe(k) else { continue };
                let kp = kf.keypoints()[i as usize];
                let information = Observation::information_at_level(
                    u32::from(kp.level),
                    f64::from(kf.pyramid().scale_factor),
                );
                problem.add_weighted_observation(
                    c,
                    p,
                    Vector2::new(f64::from(kp.x), f64::from(kp.y)),
                    information,
                );
                observations.push((k, i));
            }
        }
        Ok(BaExport {
            problem,
            cameras,
            points,
            observations,
        })
    }

    /// Writes a solved problem back: the poses of its non-fixed cameras, the positions of its
    /// non-fixed points, and erases the observations listed in `outliers` (indices into the
    /// problem's observations, as [`dkslam_ba::BaReport::outliers`] gives them). Keyframes,
    /// landmarks or associations that changed since the export are skipped and counted.
    ///
    /// # Errors
    /// [`MapError::BaMismatch`] when `problem` does not have the export's shape (checked before
    /// anything changes).
    pub fn import_ba(
        &mut self,
        export: &BaExport,
        problem: &BaProblem,
        outliers: &[usize],
    ) -> Result<BaImportReport> {
        if problem.cameras.len() != export.cameras.len()
            || problem.points.len() != export.points.len()
            || problem.observations.len() != export.observations.len()
        {
            return Err(MapError::BaMismatch(format!(
                "problem has {}/{}/{} cameras/points/observations, the export {}/{}/{}",
                problem.cameras.len(),
                problem.points.len(),
                problem.observations.len(),
                export.cameras.len(),
                export.points.len(),
                export.observations.len()
            )));
        }
        if let Some(&bad) = outliers.iter().find(|&&o| o >= problem.observations.len()) {
            return Err(MapError::BaMismatch(format!(
                "outlier {bad} of {} observations",
                problem.observations.len()
            )));
        }
        let mut report = BaImportReport::default();
        let mut touched = BTreeSet::new();
        for (camera, &k) in problem.cameras.iter().zip(&export.cameras) {
            if camera.pose_fixed {
                continue;
            }
            match self.keyframes.get_mut(&k) {
                Some(kf) => {
                    kf.data.world_from_cam = camera.cam_from_world.inverse();
                    touched.extend(kf.landmarks.iter().flatten().copied());
                    report.keyframes += 1;
                }
                None => report.skipped += 1,
            }
        }
        for (point, &l) in problem.points.iter().zip(&export.points) {
            if point.fixed {
                continue;
            }
            let finite = point.point_in_world.iter().all(|v| v.is_finite());
            match self.landmarks.get_mut(&l) {
                Some(lm) if finite => {
                    lm.point_in_world = point.point_in_world;
                    touched.insert(l);
                    report.landmarks += 1;
                }
                _ => report.skipped += 1,
            }
        }
        for &o in outliers {
            let (k, i) = export.observations[o];
            let Some(&l) = export.points.get(problem.observations[o].point.0) else {
                report.skipped += 1;
                continue;
            };
            let still = self
                .landmark(l)
                .is_some_and(|lm| lm.observation_in(k) == Some(i));
            if !still {
                report.skipped += 1;
                continue;
            }
            report.erased_observations += 1;
            if self.erase_observation(l, k)? {
                report.removed_landmarks += 1;
            }
        }
        for l in touched {
            self.refresh_geometry(l);
        }
        Ok(report)
    }
}
