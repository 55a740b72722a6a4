//! The feature extractor trait and its configuration.

use std::time::{Duration, Instant};

use image::GrayImage;

use crate::{FeatureError, Features, Result};

/// Anything that turns an image into keypoints with descriptors: the learned network and the
/// handcrafted baseline implement it, so tracking, mapping and loop closing work with either.
pub trait FeatureExtractor: Send {
    /// Extracts keypoints and descriptors from an 8-bit grayscale image.
    ///
    /// # Errors
    /// Inference errors, or an image too small for the pyramid.
    fn extract(&mut self, image: &GrayImage) -> Result<Features>;

    /// A short name for logs and reports (`network:lite`, `orb`).
    fn name(&self) -> String;
}

/// The time of each stage of one extraction (`extract_timed` of [`crate::OrbExtractor`] and
/// [`crate::NetworkExtractor`]), summed over the pyramid levels, in the order the stages first
/// ran. `cargo xtask bench features` prints them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StageTimes(Vec<(&'static str, Duration)>);

impl StageTimes {
    /// The stages and their times.
    pub fn iter(&self) -> impl Iterator<Item = (&'static str, Duration)> + '_ {
        self.0.iter().copied()
    }

    /// The time of a stage (zero when it did not run).
    pub fn get(&self, stage: &str) -> Duration {
        self.iter()
            .find(|(s, _)| *s == stage)
            .map_or(Duration::ZERO, |(_, d)| d)
    }

    /// The sum of the stages.
    pub fn total(&self) -> Duration {
        self.iter().map(|(_, d)| d).sum()
    }
}

/// Times the stages of an extraction: each [`Stopwatch::lap`] adds the time since the last one
/// to its stage.
#[derive(Debug)]
pub(crate) struct Stopwatch {
    clock: Instant,
    times: StageTimes,
}

impl Stopwatch {
    pub fn start() -> Self {
        Self {
            clock: Instant::now(),
            times: StageTimes::default(),
        }
    }

    pub fn lap(&mut self, stage: &'static str) {
        let now = Instant::now();
        let d = now - self.clock;
        self.clock = now;
        match self.times.0.iter_mut().find(|(s, _)| *s == stage) {
            Some((_, t)) => *t += d,
            None => self.times.0.push((stage, d)),
        }
    }

    pub fn finish(self) -> StageTimes {
        self.times
    }
}

/// Pyramid and keypoint-selection parameters shared by the extractors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExtractorConfig {
    /// Pyramid levels (the paper's experiments: 3).
    pub levels: usize,
    /// Scale between levels.
    pub scale_factor: f32,
    /// Total keypoint budget over all levels (the paper: 3000).
    pub max_keypoints: usize,
    /// Detector probability threshold (SuperPoint: 0.015).
    pub threshold: f32,
    /// Fallback detector threshold of the network extractor: at a pyramid level where fewer
    /// keypoints than the level's quota pass `threshold` (after non-maximum suppression), the
    /// candidates down to this threshold are taken instead, and the even spread keeps the
    /// strongest of each cell, so the strong keypoints stay and weak ones fill the cells
    /// without any (ORB-SLAM's FAST threshold falls back per cell the same way, for
    /// low-texture views). Equal to `threshold` (the default): no fallback.
    pub min_threshold: f32,
    /// Non-maximum suppression radius, pixels at each level.
    pub nms_radius: usize,
    /// Keypoints closer than this to the image border are dropped, pixels at each level.
    pub border: usize,
    /// Cell size of the even spread, pixels at each level.
    pub cell_px: usize,
    /// Inference threads (0: all cores).
    pub threads: usize,
}

impl Default for ExtractorConfig {
    fn default() -> Self {
        Self {
            levels: 3,
            scale_factor: 1.2,
            max_keypoints: 3000,
            threshold: 0.015,
            min_threshold: 0.015,
            nms_radius: 4,
            border: 8,
            cell_px: 32,
            threads: 0,
        }
    }
}

impl ExtractorConfig {
    /// Checks every field.
    ///
    /// # Errors
    /// [`FeatureError::Config`] naming the field.
    pub fn validate(&self) -> Result<()> {
        let bad =
            |field: &'static str, message: String| Err(FeatureError::Config { field, message });
        if self.levels == 0 || self.levels > 16 {
            return bad("levels", format!("{} (expected 1..=16)", self.levels));
        }
        if !(self.scale_factor > 1.0 && self.scale_factor <= 4.0) {
            return bad(
                "scale_factor",
                format!("{} (expected > 1 and <= 4)", self.scale_factor),
            );
        }
        if self.max_keypoints == 0 {
            return bad("max_keypoints", "0 (expected at least 1)".into());
        }
        if !(self.threshold >= 0.0 && self.threshold < 1.0) {
            return bad(
                "threshold",
                format!("{} (expected in [0, 1))", self.threshold),
            );
        }
        if !(self.min_threshold >= 0.0 && self.min_threshold <= self.threshold) {
            return bad(
                "min_threshold",
                format!(
                    "{} (expected in [0, threshold = {}])",
                    self.min_threshold, self.threshold
                ),
            );
        }
        if self.cell_px == 0 {
            return bad("cell_px", "0 (expected at least 1)".into());
        }
        Ok(())
    }
}
