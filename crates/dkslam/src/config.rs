//! The one configuration file of a run: extractor, tracker and loop closing, with a `version`
//! field, unknown fields refused and every default documented.

use std::path::PathBuf;

use dkslam_features::ExtractorConfig;
use dkslam_loop::LoopConfig;
use dkslam_track::TrackerConfig;
use serde::{Deserialize, Serialize};

use crate::slam::SlamError;

/// The configuration format version this build reads.
pub const SLAM_CONFIG_VERSION: u32 = 2;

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

/// Whether the work of a frame finishes before the next ([`Threading::mode`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// [`crate::Slam`]: everything finishes before the next frame (bit-reproducible). The
    /// default.
    #[default]
    Sync,
    /// [`crate::AsyncSlam`]: extraction, tracking, loop closing and the global BA on their
    /// own threads.
    Async,
}

/// Where an async run maps each keyframe.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LocalMapping {
    /// On the tracking thread between frames (the default). An async run without loop
    /// closures then gives exactly the sync run's results.
    #[default]
    InPlace,
    /// Each keyframe's local BA on a thread of its own
    /// (`dkslam_track::Tracker::set_local_ba_thread`). The BA then overlaps with loop closing,
    /// the observers and the wait for the next frame's features, and is written back before
    /// the next frame is tracked; results stay independent of timing but differ from sync
    /// mode's. On the 2-core reference machine it does not raise the frame rate
    /// (docs/benchmarks.md, "End to end").
    LocalBaThread,
    /// The whole local mapping (triangulation, fusion, culling, local BA) on a mapping thread
    /// while the next frames are tracked against a snapshot of the map, as ORB-SLAM's
    /// `LocalMapping` thread does (`dkslam_track::Tracker::set_mapping_thread`). A frame due
    /// to become a keyframe while the map is away is not made one unless tracking fades.
    /// Results depend on timing. On the 2-core reference machine, with the default keyframe
    /// rule, it lowers the frame rate and widens the error's spread; with ORB-SLAM's keyframe
    /// rule it restores the rate lost to local mapping in place, but is less accurate than the
    /// defaults over its start frames (docs/configs/orb-slam-mapping-thread.toml,
    /// docs/benchmarks.md "Mapping thread").
    MappingThread,
}

impl LocalMapping {
    /// `in-place`, `local-ba-thread` or `mapping-thread`.
    pub fn name(self) -> &'static str {
        match self {
            Self::InPlace => "in-place",
            Self::LocalBaThread => "local-ba-thread",
            Self::MappingThread => "mapping-thread",
        }
    }
}

/// How the work of a frame is scheduled: the `[threading]` table of the configuration. Only
/// the meaningful combinations can be written: the thread choices exist in async mode only.
///
/// ```toml
/// [threading]
/// kind = "async"                  # or "sync" (the default), with no other field
/// local_mapping = "mapping-thread" # "in-place" (default), "local-ba-thread"
/// loop_thread = true              # the default
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "ThreadingTable", into = "ThreadingTable")]
pub enum Threading {
    /// Everything on the caller's thread, in order ([`crate::Slam`]; bit-reproducible).
    #[default]
    Sync,
    /// Extraction, tracking, loop closing and the global BA on their own threads
    /// ([`crate::AsyncSlam`]).
    Async {
        /// Where each keyframe is mapped.
        local_mapping: LocalMapping,
        /// Verify loop candidates and solve the essential graph of a loop correction on a
        /// loop-closing thread (default true; [`dkslam_loop::LoopWorker`]), so that a loop
        /// closure does not stall tracking; the correction is written back some frames after
        /// its keyframe. Off, loop closing runs on the tracking thread after the keyframe, as
        /// in sync mode. The global BA after a loop runs on its own thread either way.
        loop_thread: bool,
    },
}

/// `[threading]` as written: the fields of the async mode are refused in sync mode.
#[derive(Clone, Copy, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ThreadingTable {
    kind: Mode,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    local_mapping: Option<LocalMapping>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    loop_thread: Option<bool>,
}

impl TryFrom<ThreadingTable> for Threading {
    type Error = String;
    fn try_from(t: ThreadingTable) -> Result<Self, String> {
        match t.kind {
            Mode::Sync => {
                let field = match (t.local_mapping, t.loop_thread) {
                    (Some(_), _) => Some("local_mapping"),
                    (None, Some(_)) => Some("loop_thread"),
                    (None, None) => None,
                };
                match field {
                    Some(f) => Err(format!(
                        "`threading.{f}` applies to kind = \"async\" only (sync mode runs \
                         everything on the caller's thread)"
                    )),
                    None => Ok(Self::Sync),
                }
            }
            Mode::Async => Ok(Self::Async {
                local_mapping: t.local_mapping.unwrap_or_default(),
                loop_thread: t.loop_thread.unwrap_or(true),
            }),
        }
    }
}

impl From<Threading> for ThreadingTable {
    fn from(t: Threading) -> Self {
        match t {
            Threading::Sync => Self {
                kind: Mode::Sync,
                local_mapping: None,
                loop_thread: None,
            },
            Threading::Async {
                local_mapping,
                loop_thread,
            } => Self {
                kind: Mode::Async,
                local_mapping: Some(local_mapping),
                loop_thread: Some(loop_thread),
            },
        }
    }
}

impl Threading {
    /// Async with the defaults: mapping in place, the loop thread on.
    pub const ASYNC: Self = Self::Async {
        local_mapping: LocalMapping::InPlace,
        loop_thread: true,
    };

    /// Sync or async.
    pub fn mode(self) -> Mode {
        match self {
            Self::Sync => Mode::Sync,
            Self::Async { .. } => Mode::Async,
        }
    }

    /// The thread choices of an async run, `(local_mapping, loop_thread)`: the configured
    /// ones, or in sync mode the async defaults (in place, loop thread on), for a run made
    /// async by [`crate::AsyncSlam`] or a command-line flag.
    pub fn async_threads(self) -> (LocalMapping, bool) {
        match self {
            Self::Sync => (LocalMapping::InPlace, true),
            Self::Async {
                local_mapping,
                loop_thread,
            } => (local_mapping, loop_thread),
        }
    }

    /// Where keyframes are mapped: always in place in sync mode.
    pub fn local_mapping(self) -> LocalMapping {
        match self {
            Self::Sync => LocalMapping::InPlace,
            Self::Async { local_mapping, .. } => local_mapping,
        }
    }

    /// Whether loop closing has a thread of its own (never in sync mode).
    pub fn loop_thread(self) -> bool {
        matches!(
            self,
            Self::Async {
                loop_thread: true,
                ..
            }
        )
    }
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

/// The most extraction workers ([`ExtractorSettings::workers`]).
pub const MAX_EXTRACTION_WORKERS: usize = 16;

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
    /// Async mode: extraction workers, each with its own copy of the extractor (and its
    /// `threads`) on a thread of its own; consecutive frames go to the workers in turn and
    /// their features reach tracking in frame order, so the results are those of one worker.
    /// 0 (the default) picks: 2 for `learned` on a machine with two cores or more, where
    /// extraction is the slower stage (KITTI snippet, 2 cores: 7.6-8.3 -> 10.8-12.4 frames/s
    /// in float), else 1 (ORB: no gain, tracking is then as slow as extraction);
    /// `docs/benchmarks.md`, "Extraction workers". Sync mode always uses one.
    pub workers: usize,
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
            workers: 0,
            threshold: 0.015,
            min_threshold: 0.005,
        }
    }
}

impl ExtractorSettings {
    /// The extraction workers of an async run: [`Self::workers`], or what 0 picks.
    pub fn extraction_workers(&self) -> usize {
        match self.workers {
            0 => {
                let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
                if self.kind == ExtractorKind::Learned && cores >= 2 {
                    2
                } else {
                    1
                }
            }
            n => n,
        }
    }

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
    /// How the work is scheduled (`[threading]`; sync by default).
    pub threading: Threading,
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
            threading: Threading::Sync,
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
        if e.workers > MAX_EXTRACTION_WORKERS {
            return Err(SlamError::Config(format!(
                "`extractor.workers` is {} (expected 0 to pick, or 1 to {MAX_EXTRACTION_WORKERS})",
                e.workers
            )));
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
        let table: toml::Table =
            toml::from_str(text).map_err(|e| SlamError::Config(format!("{source}: {e}")))?;
        let c: Self =
            match upgrade_v1(table).map_err(|e| SlamError::Config(format!("{source}: {e}")))? {
                // A version-1 file, rewritten (its line numbers are gone from later errors).
                Some(upgraded) => upgraded
                    .try_into()
                    .map_err(|e| SlamError::Config(format!("{source}: {e}")))?,
                None => {
                    toml::from_str(text).map_err(|e| SlamError::Config(format!("{source}: {e}")))?
                }
            };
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

/// The scheduling keys of version 1, which `[threading]` replaced in version 2.
const V1_THREADING_KEYS: [&str; 4] = ["mode", "local_ba_thread", "mapping_thread", "loop_thread"];

/// A version-1 configuration rewritten as version 2 (`mode`, `local_ba_thread`,
/// `mapping_thread` and `loop_thread` become `[threading]`, with version 1's meaning: the
/// thread flags did nothing in sync mode, and the mapping thread superseded the local-BA
/// thread); `None` for a file that needs no rewriting.
fn upgrade_v1(mut t: toml::Table) -> Result<Option<toml::Table>, String> {
    let version = t.get("version").and_then(toml::Value::as_integer);
    let has_v1_keys = V1_THREADING_KEYS.iter().any(|k| t.contains_key(*k));
    if version != Some(1) {
        if has_v1_keys {
            let key = V1_THREADING_KEYS
                .iter()
                .find(|k| t.contains_key(**k))
                .copied()
                .unwrap_or("mode");
            return Err(format!(
                "`{key}` is a version-1 key: version {SLAM_CONFIG_VERSION} schedules threads in \
                 [threading] (kind = \"sync\" or \"async\", local_mapping, loop_thread)"
            ));
        }
        return Ok(None);
    }
    let flag = |t: &mut toml::Table, key: &str, default: bool| -> Result<bool, String> {
        match t.remove(key) {
            None => Ok(default),
            Some(toml::Value::Boolean(b)) => Ok(b),
            Some(v) => Err(format!("`{key}` is {v} (expected true or false)")),
        }
    };
    let local_ba_thread = flag(&mut t, "local_ba_thread", false)?;
    let mapping_thread = flag(&mut t, "mapping_thread", false)?;
    let loop_thread = flag(&mut t, "loop_thread", true)?;
    let threading = match t.remove("mode") {
        None => Threading::Sync,
        Some(toml::Value::String(m)) if m == "sync" => Threading::Sync,
        Some(toml::Value::String(m)) if m == "async" => Threading::Async {
            local_mapping: if mapping_thread {
                LocalMapping::MappingThread
            } else if local_ba_thread {
                LocalMapping::LocalBaThread
            } else {
                LocalMapping::InPlace
            },
            loop_thread,
        },
        Some(v) => return Err(format!("`mode` is {v} (expected \"sync\" or \"async\")")),
    };
    let value = toml::Value::try_from(threading).map_err(|e| e.to_string())?;
    t.insert("threading".into(), value);
    t.insert(
        "version".into(),
        toml::Value::Integer(i64::from(SLAM_CONFIG_VERSION)),
    );
    Ok(Some(t))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The message of a configuration that is refused.
    fn refused(text: &str, file: &str) -> String {
        SlamConfig::from_toml(text, file).unwrap_err().to_string()
    }

    #[test]
    fn defaults_round_trip_and_typos_are_named() {
        let c = SlamConfig::default();
        c.validate().unwrap();
        assert_eq!(SlamConfig::from_toml(&c.to_toml(), "defaults").unwrap(), c);
        let e = refused(
            "version = 1\n[tracker]\nmin_frame_matchez = 3\n",
            "run.toml",
        );
        assert!(
            e.contains("run.toml") && e.contains("min_frame_matchez"),
            "{e}"
        );
        let e = refused("version = 9\n", "run.toml");
        assert!(e.contains("version"), "{e}");
        let e = refused("[extractor]\nkind = \"sift\"\n", "run.toml");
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

    #[test]
    fn threading_takes_only_meaningful_combinations() {
        let c = SlamConfig::from_toml(
            "version = 2\n[threading]\nkind = \"async\"\nlocal_mapping = \"mapping-thread\"\n",
            "run.toml",
        )
        .unwrap();
        assert_eq!(
            c.threading,
            Threading::Async {
                local_mapping: LocalMapping::MappingThread,
                loop_thread: true
            }
        );
        assert_eq!(SlamConfig::from_toml(&c.to_toml(), "again").unwrap(), c);
        // A thread choice in sync mode means nothing and is refused, naming the field.
        let e = refused(
            "version = 2\n[threading]\nkind = \"sync\"\nloop_thread = false\n",
            "run.toml",
        );
        assert!(e.contains("run.toml") && e.contains("loop_thread"), "{e}");
        let e = refused(
            "version = 2\n[threading]\nkind = \"async\"\nlocal_mapping = \"thread\"\n",
            "run.toml",
        );
        assert!(e.contains("thread"), "{e}");
        // Version-1 keys in a version-2 file are named.
        let e = refused("version = 2\nmode = \"async\"\n", "run.toml");
        assert!(e.contains("`mode`") && e.contains("[threading]"), "{e}");
    }

    #[test]
    fn version_1_files_keep_their_meaning() {
        let v1 = |text: &str| SlamConfig::from_toml(text, "old.toml").unwrap().threading;
        assert_eq!(v1("version = 1\n"), Threading::Sync);
        assert_eq!(
            v1("version = 1\nmode = \"sync\"\nmapping_thread = true\n"),
            Threading::Sync
        );
        assert_eq!(v1("version = 1\nmode = \"async\"\n"), Threading::ASYNC);
        assert_eq!(
            v1("version = 1\nmode = \"async\"\nlocal_ba_thread = true\nmapping_thread = true\nloop_thread = false\n"),
            Threading::Async {
                local_mapping: LocalMapping::MappingThread,
                loop_thread: false
            }
        );
        assert_eq!(
            v1("version = 1\nmode = \"async\"\nlocal_ba_thread = true\n[tracker]\nseed = 3\n"),
            Threading::Async {
                local_mapping: LocalMapping::LocalBaThread,
                loop_thread: true
            }
        );
        let e = refused("version = 1\nmode = \"fast\"\n", "old.toml");
        assert!(e.contains("old.toml") && e.contains("`mode`"), "{e}");
        let e = refused("version = 1\n[tracker]\nsed = 3\n", "old.toml");
        assert!(e.contains("sed"), "{e}");
    }
}
