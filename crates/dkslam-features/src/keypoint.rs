//! Keypoints and the per-frame feature set.

use crate::descriptor::{Descriptor256, DESCRIPTOR_DIM};

/// A keypoint with its pyramid level.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keypoint {
    /// Position at level 0 (pixels; pixel centres at integers), x to the right.
    pub x: f32,
    /// Position at level 0 (pixels), y down.
    pub y: f32,
    /// Pyramid level it was detected on.
    pub level: u8,
    /// Scale of that level relative to level 0 (`scale_factor^level`).
    pub scale: f32,
    /// Detector response (probability for the network, FAST/Harris score for ORB).
    pub score: f32,
    /// Orientation in radians, where the detector gives one (ORB); `None` for the network.
    pub angle: Option<f32>,
}

impl Keypoint {
    /// A keypoint detected at pixel `(x, y)` of pyramid `level`, whose scale relative to level
    /// 0 is `scale`: its position is moved from the level's pixel centre to level 0's (the
    /// area-resampling convention of the pyramid) by `factors`, the level's actual resampling
    /// factors in x and y (level 0's width and height over the level's: the sizes are rounded
    /// to whole pixels, so these differ from `scale` by up to a few tenths of a percent).
    pub fn at_level(
        x: u32,
        y: u32,
        level: usize,
        scale: f32,
        factors: (f32, f32),
        score: f32,
        angle: Option<f32>,
    ) -> Self {
        Self {
            x: (x as f32 + 0.5) * factors.0 - 0.5,
            y: (y as f32 + 0.5) * factors.1 - 0.5,
            level: level as u8,
            scale,
            score,
            angle,
        }
    }
}

/// Keypoints of one image with their descriptors (same order).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Features {
    /// The keypoints.
    pub keypoints: Vec<Keypoint>,
    /// Float descriptors, `DESCRIPTOR_DIM` per keypoint, L2-normalised; empty for extractors that
    /// only have binary descriptors (ORB).
    pub descriptors: Vec<f32>,
    /// 256-bit binary descriptors, one per keypoint.
    pub binary: Vec<Descriptor256>,
}

impl Features {
    /// Number of keypoints.
    pub fn len(&self) -> usize {
        self.keypoints.len()
    }

    /// Whether there are no keypoints.
    pub fn is_empty(&self) -> bool {
        self.keypoints.is_empty()
    }

    /// The float descriptor of keypoint `i`, if float descriptors are present.
    pub fn descriptor(&self, i: usize) -> Option<&[f32]> {
        self.descriptors
            .get(i * DESCRIPTOR_DIM..(i + 1) * DESCRIPTOR_DIM)
    }
}
