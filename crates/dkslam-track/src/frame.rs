//! A tracked image: undistorted keypoints with descriptors, a grid for radius search, the
//! landmark matched to each keypoint, and the pose.

use dkslam_features::matcher::GridIndex;
use dkslam_features::{Features, ImageF32};
use dkslam_geom::{PinholeCamera, Se3};
use dkslam_map::{Descriptor256, Keypoint, LandmarkId, NewKeyframe, Pyramid};
use nalgebra::Vector2;

/// The map's description of the pyramid an extractor configuration builds.
pub fn pyramid_of(config: &dkslam_features::ExtractorConfig) -> Pyramid {
    Pyramid {
        scale_factor: config.scale_factor,
        levels: u8::try_from(config.levels).unwrap_or(u8::MAX),
    }
}

/// Grid cell of the keypoint index, pixels.
const GRID_CELL_PX: f32 = 16.0;

/// A frame being tracked.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Index in the input sequence.
    pub index: usize,
    /// Capture time, nanoseconds.
    pub timestamp_ns: i64,
    /// Undistorted keypoints at level 0.
    pub keypoints: Vec<Keypoint>,
    /// Binary descriptors, one per keypoint.
    pub binary: Vec<Descriptor256>,
    /// Float descriptors (may be empty).
    pub descriptors: Vec<f32>,
    /// Length of a float descriptor (0 when there are none).
    pub descriptor_dim: u16,
    /// The pyramid the keypoints come from.
    pub pyramid: Pyramid,
    /// The landmark matched to each keypoint.
    pub landmarks: Vec<Option<LandmarkId>>,
    /// Matches rejected by the last pose refinement.
    pub outliers: Vec<bool>,
    /// The pose, once estimated.
    pub world_from_cam: Se3,
    /// The image (for the photometric stage), in `[0, 1]`.
    pub image: ImageF32,
    grid: GridIndex,
}

impl Frame {
    /// A frame from extracted features: keypoints are undistorted with `camera`.
    pub fn new(
        index: usize,
        timestamp_ns: i64,
        features: Features,
        pyramid: Pyramid,
        camera: &PinholeCamera,
        image: ImageF32,
    ) -> Self {
        let undistort = camera.has_distortion();
        let keypoints: Vec<Keypoint> = features
            .keypoints
            .iter()
            .map(|k| {
                let (x, y) = if undistort {
                    let p = camera.undistort_point(&Vector2::new(f64::from(k.x), f64::from(k.y)));
                    (p.x as f32, p.y as f32)
                } else {
                    (k.x, k.y)
                };
                Keypoint {
                    x,
                    y,
                    level: k.level.min(pyramid.levels.saturating_sub(1)),
                    angle: k.angle,
                }
            })
            .collect();
        let points: Vec<(f32, f32)> = keypoints.iter().map(|k| (k.x, k.y)).collect();
        let grid = GridIndex::new(&points, camera.width, camera.height, GRID_CELL_PX);
        let n = keypoints.len();
        let descriptor_dim = if features.descriptors.is_empty() || n == 0 {
            0
        } else {
            (features.descriptors.len() / n) as u16
        };
        Self {
            index,
            timestamp_ns,
            keypoints,
            binary: features.binary.clone(),
            descriptors: if descriptor_dim == 0 {
                Vec::new()
            } else {
                features.descriptors
            },
            descriptor_dim,
            pyramid,
            landmarks: vec![None; n],
            outliers: vec![false; n],
            world_from_cam: Se3::identity(),
            image,
            grid,
        }
    }

    /// Number of keypoints.
    pub fn len(&self) -> usize {
        self.keypoints.len()
    }

    /// Whether it has no keypoints.
    pub fn is_empty(&self) -> bool {
        self.keypoints.is_empty()
    }

    /// Keypoints within `radius` of `(x, y)` whose level lies in `levels` (inclusive).
    pub fn within(&self, x: f32, y: f32, radius: f32, levels: (u8, u8)) -> Vec<usize> {
        let mut v = self.grid.within(x, y, radius);
        v.retain(|&i| {
            let l = self.keypoints[i].level;
            l >= levels.0 && l <= levels.1
        });
        v
    }

    /// Keypoints matched to a landmark and not rejected.
    pub fn tracked(&self) -> usize {
        self.landmarks
            .iter()
            .zip(&self.outliers)
            .filter(|(l, o)| l.is_some() && !**o)
            .count()
    }

    /// Forgets every match (landmark and outlier flag), as before matching.
    pub fn clear_matches(&mut self) {
        self.landmarks.iter_mut().for_each(|l| *l = None);
        self.outliers.iter_mut().for_each(|o| *o = false);
    }

    /// Drops the matches marked as outliers.
    pub fn drop_outliers(&mut self) {
        for (l, o) in self.landmarks.iter_mut().zip(self.outliers.iter_mut()) {
            if *o {
                *l = None;
                *o = false;
            }
        }
    }

    /// The keyframe this frame would become.
    pub fn to_keyframe(&self, camera: &PinholeCamera) -> NewKeyframe {
        let mut camera = *camera;
        camera.distortion = dkslam_geom::Distortion::None;
        NewKeyframe {
            timestamp_ns: self.timestamp_ns,
            world_from_cam: self.world_from_cam,
            camera,
            pyramid: self.pyramid,
            keypoints: self.keypoints.clone(),
            binary: self.binary.clone(),
            descriptors: self.descriptors.clone(),
            descriptor_dim: self.descriptor_dim,
            bow: None,
            bow_image: None,
        }
    }
}
