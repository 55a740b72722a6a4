//! Turning part of the map into a [`dkslam_ba::BaProblem`] and the solution back.

use std::collections::{BTreeMap, BTreeSet};

use dkslam_ba::{
    solve, BaError, BaOptions, BaProblem, BaReport, Camera, CameraIndex, Gauge, Intrinsics,
    Observation, PointIndex, RobustKernel, CHI2_2DOF_95,
};
use dkslam_geom::Se3;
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

/// The options the tracker's local BA and the loop closer's global BA use: poses fixed as the
/// selection marks them, the scale held when only the root is fixed
/// ([`Gauge::AsMarkedHoldScale`]), Huber at the 95 % chi-square bound of a 2-D
/// residual, `max_iterations` Levenberg-Marquardt iterations.
pub fn map_ba_options(max_iterations: usize) -> BaOptions {
    BaOptions {
        max_iterations,
        gauge: Gauge::AsMarkedHoldScale,
        kernel: RobustKernel::Huber {
            delta: CHI2_2DOF_95.sqrt(),
        },
        ..Default::default()
    }
}

/// What [`Map::bundle_adjust`] did.
#[derive(Debug)]
pub enum BundleAdjustment {
    /// The selection had no landmark with enough observations; nothing was solved.
    Empty,
    /// Solved and written back.
    Applied {
        /// The solver's report.
        report: BaReport,
        /// What the write-back changed.
        import: BaImportReport,
    },
    /// Solved, but the result is not usable ([`BaReport::is_usable`]); the map is unchanged.
    NotUsable(BaReport),
    /// The solver refused the problem or the options; the map is unchanged.
    Refused(BaError),
}

impl BundleAdjustment {
    /// True when the solution was written back.
    pub fn is_applied(&self) -> bool {
        matches!(self, Self::Applied { .. })
    }
}

impl Map {
    /// Export, solve, import: one bundle adjustment of `selection` with `options`
    /// ([`BaExportOptions::default`]). A solver that refuses the problem or returns an unusable
    /// result leaves the map unchanged and says so in the outcome (logged as a warning).
    ///
    /// # Errors
    /// [`MapError::UnknownKeyframe`] for a selected keyframe not in the map.
    pub fn bundle_adjust(
        &mut self,
        selection: &BaSelection,
        options: &BaOptions,
    ) -> Result<BundleAdjustment> {
        let export = self.export_ba(selection, &BaExportOptions::default())?;
        if export.problem.points.is_empty() {
            return Ok(BundleAdjustment::Empty);
        }
        let mut problem = export.problem.clone();
        Ok(match solve(&mut problem, options) {
            Ok(report) if report.is_usable() => {
                let import = self.import_ba(&export, &problem, &report.outliers)?;
                BundleAdjustment::Applied { report, import }
            }
            Ok(report) => {
                tracing::warn!(?report.termination, "bundle adjustment not usable; map unchanged");
                BundleAdjustment::NotUsable(report)
            }
            Err(e) => {
                tracing::warn!(%e, "bundle adjustment refused its problem; map unchanged");
                BundleAdjustment::Refused(e)
            }
        })
    }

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

    /// [`Map::import_ba`] for a BA that was solved while the map went on changing (the async
    /// global BA): the exported keyframes and landmarks take the BA's values, and what was not
    /// in the problem (keyframes and landmarks created since the export) moves with it as ORB-
    /// SLAM merges its global BA. A keyframe not in the problem follows the correction of its
    /// nearest ancestor in the spanning tree that is (`world_from_cam` left-multiplied by that
    /// ancestor's `new * current^-1`); a landmark not in the problem follows its reference
    /// keyframe's correction. On a map that did not change since the export this is exactly
    /// [`Map::import_ba`] plus the landmarks the export left out.
    ///
    /// # Errors
    /// As [`Map::import_ba`].
    pub fn import_ba_merged(
        &mut self,
        export: &BaExport,
        problem: &BaProblem,
        outliers: &[usize],
    ) -> Result<BaImportReport> {
        // Each solved keyframe's correction, from its pose now (local BA may have moved it).
        let mut delta: BTreeMap<KeyframeId, Se3> = BTreeMap::new();
        for (camera, &k) in problem.cameras.iter().zip(&export.cameras) {
            if let Some(kf) = self.keyframes.get(&k) {
                let d = if camera.pose_fixed {
                    Se3::identity()
                } else {
                    camera
                        .cam_from_world
                        .inverse()
                        .compose(&kf.data.world_from_cam.inverse())
                };
                delta.insert(k, d);
            }
        }
        let solved: BTreeSet<KeyframeId> = delta.keys().copied().collect();
        let solved_points: BTreeSet<LandmarkId> = problem
            .points
            .iter()
            .zip(&export.points)
            .filter(|(p, _)| !p.fixed)
            .map(|(_, l)| *l)
            .collect();
        // The others take their nearest solved ancestor's (identity when there is none).
        let others: Vec<KeyframeId> = self
            .keyframes
            .keys()
            .copied()
            .filter(|k| !solved.contains(k))
            .collect();
        self.inherit_from_ancestors(&mut delta);
        for &k in &others {
            delta.entry(k).or_insert_with(Se3::identity);
        }
        let moved_points: Vec<(LandmarkId, Se3)> = self
            .landmarks
            .iter()
            .filter(|(l, _)| !solved_points.contains(l))
            .filter_map(|(l, lm)| {
                let d = delta
                    .get(&lm.reference())
                    .or_else(|| lm.observations().first().and_then(|o| delta.get(&o.0)))?;
                Some((*l, *d))
            })
            .collect();
        let mut report = self.import_ba(export, problem, outliers)?;
        for k in others {
            if let (Some(d), Some(kf)) = (delta.get(&k), self.keyframes.get_mut(&k)) {
                kf.data.world_from_cam = d.compose(&kf.data.world_from_cam);
                report.keyframes += 1;
            }
        }
        for (l, d) in moved_points {
            if let Some(lm) = self.landmarks.get_mut(&l) {
                lm.point_in_world = d.transform_point(&lm.point_in_world);
                report.landmarks += 1;
                self.refresh_geometry(l);
            }
        }
        Ok(report)
    }
}
