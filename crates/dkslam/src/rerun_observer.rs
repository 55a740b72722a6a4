//! [`RerunObserver`]: writes a run into a rerun recording (`.rrd`, open it with `rerun
//! FILE.rrd`), behind the `rerun` cargo feature.
//!
//! Entities, on the `frame` timeline (the input frame index):
//! - `world/camera`: the tracked camera (`world_from_cam`), with its pinhole and, below it,
//!   `world/camera/image` (the gray image) and `world/camera/image/keypoints`;
//! - `world/trajectory`: the camera path of the current map, as tracked;
//! - `world/keyframes` and `world/landmarks`: the map after each keyframe and loop closure;
//! - `log`: state changes and loop closures as text.
//!
//! Camera axes are the usual computer-vision ones (x right, y down, z forward).

use std::path::Path;

use dkslam_features::{Features, ImageF32};
use dkslam_geom::{PinholeCamera, Se3};
use dkslam_loop::LoopClosure;
use dkslam_map::{KeyframeId, Map};
use dkslam_track::TrackingState;

use crate::observer::Observer;
use crate::slam::FrameOutcome;

/// What can go wrong when the recording is opened.
#[derive(Debug, thiserror::Error)]
#[error("rerun recording {path}: {message}")]
pub struct RerunError {
    /// The file.
    pub path: String,
    /// What went wrong.
    pub message: String,
}

/// Writes what the SLAM does into a `.rrd` file.
pub struct RerunObserver {
    rec: rerun::RecordingStream,
    path: Vec<[f32; 3]>,
    /// Log the image every this many frames (1: every frame).
    image_every: usize,
}

impl std::fmt::Debug for RerunObserver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RerunObserver")
            .field("poses", &self.path.len())
            .finish()
    }
}

fn f32x3(v: &dkslam_geom::Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

fn transform(pose: &Se3) -> rerun::Transform3D {
    let q = pose.rotation.quaternion();
    rerun::Transform3D::from_translation_rotation(
        f32x3(&pose.translation),
        rerun::Quaternion::from_xyzw([q.i as f32, q.j as f32, q.k as f32, q.w as f32]),
    )
}

impl RerunObserver {
    /// A recording at `path` for images of `camera`; the image goes in every `image_every`-th
    /// frame (it dominates the file size: 1 keeps every one).
    ///
    /// # Errors
    /// [`RerunError`] when the file cannot be created.
    pub fn create(
        path: &Path,
        camera: &PinholeCamera,
        image_every: usize,
    ) -> Result<Self, RerunError> {
        let err = |e: &dyn std::fmt::Display| RerunError {
            path: path.display().to_string(),
            message: e.to_string(),
        };
        let rec = rerun::RecordingStreamBuilder::new("dkslam")
            .save(path)
            .map_err(|e| err(&e))?;
        let pinhole = rerun::Pinhole::new([
            [camera.fx as f32, 0.0, 0.0],
            [0.0, camera.fy as f32, 0.0],
            [camera.cx as f32, camera.cy as f32, 1.0],
        ])
        .with_resolution([camera.width as f32, camera.height as f32]);
        rec.log_static("world/camera", &pinhole)
            .map_err(|e| err(&e))?;
        Ok(Self {
            rec,
            path: Vec::new(),
            image_every: image_every.max(1),
        })
    }

    fn log_map(&self, map: &Map) {
        let kfs: Vec<[f32; 3]> = map
            .keyframes()
            .map(|k| f32x3(&k.center_in_world()))
            .collect();
        let lms: Vec<[f32; 3]> = map.landmarks().map(|l| f32x3(l.point_in_world())).collect();
        let r1 = self.rec.log(
            "world/keyframes",
            &rerun::Points3D::new(kfs)
                .with_colors([rerun::Color::from_rgb(255, 160, 0)])
                .with_radii([0.02f32]),
        );
        let r2 = self.rec.log(
            "world/landmarks",
            &rerun::Points3D::new(lms)
                .with_colors([rerun::Color::from_rgb(200, 200, 200)])
                .with_radii([0.005f32]),
        );
        for r in [r1, r2] {
            if let Err(e) = r {
                tracing::warn!(%e, "rerun: map not logged");
            }
        }
    }

    fn text(&self, text: String) {
        if let Err(e) = self.rec.log("log", &rerun::TextLog::new(text)) {
            tracing::warn!(%e, "rerun: text not logged");
        }
    }

    /// Writes everything still buffered to the file.
    pub fn flush(&self) {
        if let Err(e) = self.rec.flush_blocking() {
            tracing::warn!(%e, "rerun: flush failed");
        }
    }
}

impl Drop for RerunObserver {
    fn drop(&mut self) {
        self.flush();
    }
}

impl Observer for RerunObserver {
    fn frame_input(&mut self, index: usize, _t: i64, image: &ImageF32, features: &Features) {
        if !index.is_multiple_of(self.image_every) {
            return;
        }
        self.rec.set_time_sequence("frame", index as i64);
        let bytes: Vec<u8> = image
            .data
            .iter()
            .map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8)
            .collect();
        let img = rerun::Image::from_l8(bytes, [image.width as u32, image.height as u32]);
        let kps: Vec<[f32; 2]> = features.keypoints.iter().map(|k| [k.x, k.y]).collect();
        let r1 = self.rec.log("world/camera/image", &img);
        let r2 = self.rec.log(
            "world/camera/image/keypoints",
            &rerun::Points2D::new(kps)
                .with_colors([rerun::Color::from_rgb(0, 255, 0)])
                .with_radii([1.5f32]),
        );
        for r in [r1, r2] {
            if let Err(e) = r {
                tracing::warn!(%e, "rerun: image not logged");
            }
        }
    }

    fn frame(&mut self, outcome: &FrameOutcome) {
        self.rec
            .set_time_sequence("frame", outcome.report.index as i64);
        let Some(pose) = outcome.report.world_from_cam else {
            return;
        };
        self.path.push(f32x3(&pose.translation));
        let r1 = self.rec.log("world/camera", &transform(&pose));
        let r2 = self.rec.log(
            "world/trajectory",
            &rerun::LineStrips3D::new([self.path.clone()])
                .with_colors([rerun::Color::from_rgb(0, 160, 255)]),
        );
        for r in [r1, r2] {
            if let Err(e) = r {
                tracing::warn!(%e, "rerun: pose not logged");
            }
        }
    }

    fn keyframe_inserted(&mut self, _keyframe: KeyframeId, map: &Map) {
        self.log_map(map);
    }

    fn loop_closed(&mut self, c: &LoopClosure, map: &Map) {
        self.text(format!(
            "loop closed: {} -> {} ({} matches, scale {:.3})",
            c.current, c.loop_keyframe, c.matches, c.correction.scale
        ));
        // The path before the correction no longer matches the map.
        self.path.clear();
        self.log_map(map);
    }

    fn state_changed(&mut self, from: &TrackingState, to: &TrackingState) {
        if matches!(to, TrackingState::NotInitialised(_)) && from.is_tracked() {
            self.path.clear();
        }
        self.text(format!("tracking: {to:?}"));
    }
}
