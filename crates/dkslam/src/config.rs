//! The one configuration file of a run: extractor, tracker and loop closing, with a `version`
//! field, unknown fields refused and every default documented.

use std::path::PathBuf;

use dkslam_features::ExtractorConfig;
use dkslam_loop::LoopConfig;
use dkslam_track::TrackerConfig;
use serde::{Deserialize, Serialize};

use crate::slam::SlamError;

/// The configuration format version this build reads.
pub const SLAM_CONFIG_VERSION: u32 = 1;

/// Which keypoint extractor.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ExtractorKind {
    /// ORB (FAST + rotated BRIEF) of `dkslam-features`. The default for now: the shipped
    /// learned model is below ORB on real images (docs/training.md).
    #[default]
    Orb,
    /// The learned SuperPoint-like network (the bundled model, or `model`), on ONNX Runtime.
    Learned,
}

/// How the work of a frame is scheduled.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// [`crate::Slam`]: everything finishes before the next frame (bit-reproducible). The
    /// default.
    #[default]
    Sync,
    /// [`crate::AsyncSlam`]: extraction, tracking, loop closing and the global BA on their
    /// own threads (and each keyframe's local BA too with [`SlamConfig::local_ba_thread`]).
    Async,
}

impl Mode {
    /// `sync` or `async`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Sync => "sync",
            Self::Async => "async",
        }
    }
}

/// Keypoint extraction.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExtractorSettings {
    /// The extractor (default `orb`).
    pub kind: ExtractorKind,
    /// A model file for `learned` (default: the model bundled into `dkslam-features`).
    pub model: Option<PathBuf>,
    /// Keypoints per image; 0 (the default) picks by image size as ORB-SLAM's example
    /// settings do: 500 below 120k pixels, 1000 below 400k (TUM, EuRoC), else 2000 (KITTI).
    pub max_keypoints: usize,
    /// Pyramid levels (default 8).
    pub levels: usize,
    /// Pyramid scale factor (default 1.2).
    pub scale_factor: f32,
    /// Extraction threads (default 1; the other core runs mapping in async mode).
    pub threads: usize,
    /// `learned`: the detector's probability threshold (default 0.015, SuperPoint's).
    pub threshold: f32,
    /// `learned`: the fallback threshold for pyramid levels where fewer keypoints than their
    /// quota pass `threshold` (`dkslam_features::ExtractorConfig::min_threshold`; default
    /// 0.005; equal to `threshold`: no fallback), like ORB's per-cell FAST fallback: it keeps
    /// low-texture views of the built-in room orbit tracked in one map, while the KITTI snippet
    /// meets every level's quota at the threshold and is unchanged; lower values lost the
    /// scale (measured in docs/benchmarks.md, "End to end").
    pub min_threshold: f32,
}

impl Default for ExtractorSettings {
    fn default() -> Self {
        Self {
            kind: ExtractorKind::Orb,
            model: None,
            max_keypoints: 0,
            levels: 8,
            scale_factor: 1.2,
            threads: 1,
            threshold: 0.015,
            min_threshold: 0.005,
        }
    }
}

impl ExtractorSettings {
    /// The extractor configuration for images of `width x height`.
    pub fn extractor_config(&self, width: u32, height: u32) -> ExtractorConfig {
        let pixels = u64::from(width) * u64::from(height);
        let auto = match pixels {
            0..120_000 => 500,
            120_000..400_000 => 1000,
            _ => 2000,
        };
        ExtractorConfig {
            levels: self.levels,
            scale_factor: self.scale_factor,
            max_keypoints: if self.max_keypoints == 0 {
                auto
            } else {
                self.max_keypoints
            },
            threads: self.threads,
            threshold: self.threshold,
            min_threshold: self.min_threshold,
            ..ExtractorConfig::default()
        }
    }
}

/// Everything a run reads.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlamConfig {
    /// Format version; must be [`SLAM_CONFIG_VERSION`].
    pub version: u32,
    /// `sync` (default) or `async`; what `dkslam run` uses ([`Mode`]).
    pub mode: Mode,
    /// Async mode: solve each keyframe's local BA on a mapping thread (default false; see
    /// `dkslam_track::Tracker::set_local_ba_thread`). The BA then overlaps with loop closing,
    /// the observers and the wait for the next frame's features, and is written back before
    /// the next frame is tracked; results stay independent of timing but differ from sync
    /// mode's. Off, an async run without loop closures gives exactly the sync run's results.
    /// On the 2-core reference machine it does not raise the frame rate (docs/benchmarks.md,
    /// "End to end"), hence off by default. Sync mode ignores it.
    pub local_ba_thread: bool,
    /// Async mode: run each keyframe's whole local mapping (triangulation, fusion, culling,
    /// local BA) on a mapping thread while the next frames are tracked against a snapshot of
    /// the map, as ORB-SLAM's `LocalMapping` thread does (default false; see
    /// `dkslam_track::Tracker::set_mapping_thread`). A frame due to become a keyframe while
    /// the map is away is not made one unless tracking fades. Results depend on timing. It
    /// supersedes `local_ba_thread`. Off by default: on the 2-core reference machine, with
    /// the default keyframe rule, it lowers the frame rate and widens the error's spread; with
    /// ORB-SLAM's keyframe rule it restores the rate lost to local mapping in place, but is
    /// less accurate than the defaults over its start frames
    /// (docs/configs/orb-slam-mapping-thread.toml, docs/benchmarks.md "Mapping thread"). Sync
    /// mode ignores it.
    pub mapping_thread: bool,
    /// Async mode: verify loop candidates and solve the essential graph of a loop correction
    /// on a loop-closing thread (default true; [`dkslam_loop::LoopWorker`]), so that a loop
    /// closure does not stall tracking; the correction is written back some frames after its
    /// keyframe. Off, loop closing runs on the tracking thread after the keyframe, as in sync
    /// mode. The global BA after a loop runs on its own thread either way. Sync mode ignores
    /// it.
    pub loop_thread: bool,
    /// Keypoint extraction.
    pub extractor: ExtractorSettings,
    /// Tracking and local mapping (see [`TrackerConfig`]).
    pub tracker: TrackerConfig,
    /// Loop closing (see [`LoopConfig`]; `enabled = false` switches it off).
    pub loop_closing: LoopConfig,
}

impl Default for SlamConfig {
    fn default() -> Self {
        Self {
            version: SLAM_CONFIG_VERSION,
            mode: Mode::Sync,
            local_ba_thread: false,
            mapping_thread: false,
            loop_thread: true,
            extractor: ExtractorSettings::default(),
            tracker: TrackerConfig::default(),
            loop_closing: LoopConfig::default(),
        }
    }
}

impl SlamConfig {
    /// Checks the version and the sections.
    ///
    /// # Errors
    /// [`SlamError::Config`] naming the field.
    pub fn validate(&self) -> Result<(), SlamError> {
        if self.version != SLAM_CONFIG_VERSION {
            return Err(SlamError::Config(format!(
                "`version` is {} (this build reads {SLAM_CONFIG_VERSION})",
                self.version
            )));
        }
        let e = &self.extractor;
        if e.levels == 0 || !(e.scale_factor > 1.0 && e.scale_factor.is_finite()) {
            return Err(SlamError::Config(
                "`extractor.levels` must be >= 1 and `extractor.scale_factor` > 1".into(),
            ));
        }
        if e.threads == 0 {
            return Err(SlamError::Config("`extractor.threads` must be >= 1".into()));
        }
        if !(0.0..1.0).contains(&e.threshold) {
            return Err(SlamError::Config(format!(
                "`extractor.threshold` is {} (expected in [0, 1))",
                e.threshold
            )));
        }
        if !(e.min_threshold >= 0.0 && e.min_threshold <= e.threshold) {
            return Err(SlamError::Config(format!(
                "`extractor.min_threshold` is {} (expected in [0, extractor.threshold = {}])",
                e.min_threshold, e.threshold
            )));
        }
        self.tracker
            .validate()
            .map_err(|err| SlamError::Config(format!("[tracker]: {err}")))?;
        self.loop_closing
            .validate()
            .map_err(|err| SlamError::Config(format!("[loop_closing]: {err}")))?;
        Ok(())
    }

    /// Parses TOML (unknown fields refused) and validates; `source` names the file in errors.
    ///
    /// # Errors
    /// [`SlamError::Config`].
    pub fn from_toml(text: &str, source: &str) -> Result<Self, SlamError> {
        let c: Self =
            toml::from_str(text).map_err(|e| SlamError::Config(format!("{source}: {e}")))?;
        c.validate()
            .map_err(|e| SlamError::Config(format!("{source}: {e}")))?;
        Ok(c)
    }

    /// Reads and parses a file.
    ///
    /// # Errors
    /// [`SlamError::Config`] naming the file.
    pub fn from_file(path: &std::path::Path) -> Result<Self, SlamError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| SlamError::Config(format!("{}: {e}", path.display())))?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// The configuration as TOML, every field written.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_round_trip_and_typos_are_named() {
        let c = SlamConfig::default();
        c.validate().unwrap();
        assert_eq!(SlamConfig::from_toml(&c.to_toml(), "defaults").unwrap(), c);
        let e = SlamConfig::from_toml(
            "version = 1\n[tracker]\nmin_frame_matchez = 3\n",
            "run.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("run.toml") && e.contains("min_frame_matchez"),
            "{e}"
        );
        let e = SlamConfig::from_toml("version = 3\n", "run.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("version"), "{e}");
        let e = SlamConfig::from_toml("[extractor]\nkind = \"sift\"\n", "run.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("sift"), "{e}");
    }

    #[test]
    fn keypoints_scale_with_the_image() {
        let s = ExtractorSettings::default();
        assert_eq!(s.extractor_config(320, 240).max_keypoints, 500);
        assert_eq!(s.extractor_config(640, 480).max_keypoints, 1000);
        assert_eq!(s.extractor_config(752, 480).max_keypoints, 1000);
        assert_eq!(s.extractor_config(1241, 376).max_keypoints, 2000);
    }
}
