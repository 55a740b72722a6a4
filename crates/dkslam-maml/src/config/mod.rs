//! The training configuration: one TOML file per run, versioned, unknown keys rejected.
//!
//! A run is one of three stages:
//!
//! * `detector`: the detector alone (MagicPoint) on images with exact corner labels (the
//!   synthetic shapes), loss `L_p`;
//! * `label`: homographic adaptation of a trained detector over a set of images, writing a
//!   pseudo-labelled pool (`index.tsv` and PNGs);
//! * `joint`: detector and descriptor on a pseudo-labelled pool with homographic pairs, loss
//!   `L_all = (L_p + L_wp) + λ L_d`, with first-order MAML (Algorithm 1) or plain training.
//!
//! Relative paths in the file are relative to the file's own folder.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::homography::HomographyParams;

#[cfg(test)]
mod tests;

/// The configuration format version this crate reads.
pub const CONFIG_VERSION: u32 = 1;

/// An error in a configuration file.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error(transparent)]
    Io(#[from] dkslam_base::fs::FileError),
    /// The TOML is malformed or has unknown or mistyped keys.
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message (with line and column).
        message: String,
    },
    /// A value is out of range or inconsistent with the stage.
    #[error("{path}: `{field}`: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The offending key.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
}

/// The training stage of a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    /// Detector only, on images with exact labels.
    Detector,
    /// Pseudo-label a pool of images with homographic adaptation.
    Label,
    /// Detector and descriptor on a pseudo-labelled pool.
    Joint,
}

/// Where training images come from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", tag = "kind", deny_unknown_fields)]
pub enum DataSource {
    /// The synthetic shapes with exact corners (detector stage).
    Shapes {
        /// Gaussian blur, pixels.
        #[serde(default = "default_blur")]
        blur_sigma: f32,
        /// Additive noise, gray levels.
        #[serde(default = "default_noise")]
        noise_sigma: f32,
    },
    /// Frames of `dkslam-data`'s synthetic sequences (label stage): every preset in
    /// `presets`, each with the scene seeds `seeds` (keep them apart from the seeds of the
    /// evaluation sequences).
    Synth {
        /// Preset names (`city-loop`, `room-orbit`, ...).
        presets: Vec<String>,
        /// Scene seeds.
        seeds: Vec<u64>,
    },
    /// Every JPEG/PNG under a folder, recursively (label stage): random crops resized to the
    /// training size.
    Folder {
        /// The folder.
        path: PathBuf,
    },
    /// A pseudo-labelled pool written by a `label` run (joint stage).
    Pool {
        /// The pool folder (holding `index.tsv`).
        path: PathBuf,
    },
    /// Several pools (joint stage), each one environment: one image source or one synthetic
    /// scene family. Images are drawn uniformly over all of them; with
    /// `[maml] task_by = "environment"` each MAML task draws its images from one pool.
    Pools {
        /// The pool folders.
        paths: Vec<PathBuf>,
    },
}

impl DataSource {
    /// The pool folders of a `pool` or `pools` source (one environment each); `None` for the
    /// other kinds.
    pub fn pool_paths(&self) -> Option<&[PathBuf]> {
        match self {
            Self::Pool { path } => Some(std::slice::from_ref(path)),
            Self::Pools { paths } => Some(paths),
            Self::Shapes { .. } | Self::Synth { .. } | Self::Folder { .. } => None,
        }
    }
}

fn default_blur() -> f32 {
    0.7
}
fn default_noise() -> f32 {
    3.0
}

/// Image size and source.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataConfig {
    /// Training image width, pixels (a multiple of 8).
    pub width: usize,
    /// Training image height, pixels (a multiple of 8).
    pub height: usize,
    /// The source.
    pub source: DataSource,
    /// Photometric augmentation of training images: brightness/contrast change and noise.
    #[serde(default = "yes")]
    pub augment: bool,
}

fn yes() -> bool {
    true
}

/// Iterations, batch, learning rate and checkpoints.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduleConfig {
    /// Training iterations (outer iterations for MAML).
    pub steps: usize,
    /// Images per iteration. With MAML, half are the support set and half the query set.
    pub batch: usize,
    /// Learning rate of the (outer) optimiser: Adam's, or `alpha_2` of Algorithm 1.
    pub lr: f64,
    /// Write a checkpoint every this many steps (and at the end).
    pub checkpoint_every: usize,
    /// Write a CSV row (mean loss terms) every this many steps.
    pub log_every: usize,
    /// Keep this many most recent checkpoints (older ones are deleted).
    #[serde(default = "default_keep")]
    pub keep_checkpoints: usize,
    /// Steps after which the learning rate is multiplied by `lr_gamma` (a step decay, as
    /// PyTorch's `MultiStepLR`): the steps after milestone `m` run at `lr * lr_gamma^k`, `k` the
    /// number of milestones at or below the step count. Increasing; empty (the default): a
    /// constant rate. A run resumed from a checkpoint follows the same schedule.
    #[serde(default)]
    pub lr_milestones: Vec<usize>,
    /// The factor of each milestone, in (0, 1].
    #[serde(default = "default_gamma")]
    pub lr_gamma: f64,
}

fn default_keep() -> usize {
    3
}

fn default_gamma() -> f64 {
    0.1
}

impl ScheduleConfig {
    /// The (outer) learning rate of the step that follows `done` completed steps.
    pub fn lr_at(&self, done: usize) -> f64 {
        let k = self.lr_milestones.iter().filter(|&&m| m <= done).count();
        self.lr * self.lr_gamma.powi(k as i32)
    }
}

/// The loss weights (eqs. 8-9).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossConfig {
    /// `λ`, the weight of the descriptor loss.
    #[serde(default = "default_lambda")]
    pub lambda: f64,
    /// `z`, the hinge margin on squared distances of unit descriptors (range 0..4).
    #[serde(default = "default_margin")]
    pub margin: f64,
    /// `M`, non-matched positions per keypoint.
    #[serde(default = "default_negatives")]
    pub negatives: usize,
    /// Distance range of the non-matched positions from the matched one, pixels.
    #[serde(default = "default_negative_distance")]
    pub negative_distance: [f64; 2],
    /// At most this many keypoint pairs per image (`N`), drawn at random.
    #[serde(default = "default_max_pairs")]
    pub max_pairs: usize,
    /// Weight of the hardest-negative term added to the paper's sparse loss (0: off, the
    /// paper's loss alone). For each anchor, the nearest positive of another keypoint (in its
    /// own warped image, and with `hard_across_images` in the other warped images of the batch)
    /// is the negative: `max(0, hard_margin + |d - d+|² - min_j |d - d_j|²)`. The paper's
    /// negatives lie 8-32 px from the match; matching searches the whole image, so this term
    /// shows the descriptor the negatives that matching meets.
    #[serde(default)]
    pub hard_negative_weight: f64,
    /// The margin of the hardest-negative term (squared distances of unit descriptors).
    #[serde(default = "default_margin")]
    pub hard_margin: f64,
    /// Keypoints closer than this to the anchor's match (pixels, same warped image) are not
    /// negatives.
    #[serde(default = "default_hard_min_distance")]
    pub hard_min_distance: f64,
    /// Negatives also come from the other images of the batch.
    #[serde(default = "yes")]
    pub hard_across_images: bool,
}

fn default_hard_min_distance() -> f64 {
    8.0
}

fn default_lambda() -> f64 {
    1.0
}
fn default_margin() -> f64 {
    1.0
}
fn default_negatives() -> usize {
    8
}
fn default_negative_distance() -> [f64; 2] {
    [8.0, 32.0]
}
fn default_max_pairs() -> usize {
    64
}

impl Default for LossConfig {
    fn default() -> Self {
        Self {
            lambda: default_lambda(),
            margin: default_margin(),
            negatives: default_negatives(),
            negative_distance: default_negative_distance(),
            max_pairs: default_max_pairs(),
            hard_negative_weight: 0.0,
            hard_margin: default_margin(),
            hard_min_distance: default_hard_min_distance(),
            hard_across_images: true,
        }
    }
}

/// Which parameters the inner loop starts from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InnerStart {
    /// Every task adapts a fresh copy of `theta_b` (standard first-order MAML).
    Task,
    /// `theta_a` is copied from `theta_b` once, at the start, and keeps adapting across tasks
    /// and iterations (the literal reading of Algorithm 1's line 1).
    Once,
}

/// The outer optimiser.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OuterOptimizer {
    /// `theta_b <- theta_b - alpha_2 g` (Algorithm 1 as written).
    Sgd,
    /// Adam with learning rate `alpha_2` (MAML's usual meta-optimiser).
    Adam,
}

/// How the images of a MAML task are drawn.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TaskBy {
    /// Any images of the pool (the batch is drawn at random and split into tasks).
    #[default]
    Image,
    /// One environment per task: its support and query images come from one pool of a
    /// `pools` source.
    Environment,
}

/// First-order MAML (Algorithm 1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MamlConfig {
    /// `false`: plain training with the same losses (the paper's "Ours2").
    pub enabled: bool,
    /// `n`, tasks per iteration: the support and query halves of the batch are split into `n`
    /// minibatches (the paper: 4 tasks of 1 image each at batch 8).
    #[serde(default = "default_tasks")]
    pub tasks: usize,
    /// `m`, inner updates per task.
    #[serde(default = "default_inner_steps")]
    pub inner_steps: usize,
    /// `alpha_1`, the inner (SGD) learning rate.
    #[serde(default = "default_inner_lr")]
    pub inner_lr: f64,
    /// Where the inner loop starts.
    #[serde(default = "default_inner_start")]
    pub inner_start: InnerStart,
    /// The outer optimiser.
    #[serde(default = "default_outer")]
    pub outer_optimizer: OuterOptimizer,
    /// How a task's images are drawn.
    #[serde(default)]
    pub task_by: TaskBy,
}

fn default_tasks() -> usize {
    4
}
fn default_inner_steps() -> usize {
    4
}
fn default_inner_lr() -> f64 {
    0.01
}
fn default_inner_start() -> InnerStart {
    InnerStart::Task
}
fn default_outer() -> OuterOptimizer {
    OuterOptimizer::Adam
}

/// Homographic adaptation (label stage).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabelConfig {
    /// The detector: a checkpoint (`.safetensors`) of a detector or joint run.
    pub teacher: PathBuf,
    /// Images to label.
    pub images: usize,
    /// Warps averaged per image (SuperPoint: 100).
    #[serde(default = "default_warps")]
    pub warps: usize,
    /// Probability threshold on the aggregated heatmap.
    #[serde(default = "default_threshold")]
    pub threshold: f32,
    /// Non-maximum suppression radius, pixels.
    #[serde(default = "default_nms")]
    pub nms_radius: usize,
    /// At most this many keypoints per image (best first).
    #[serde(default = "default_max_keypoints")]
    pub max_keypoints: usize,
}

fn default_warps() -> usize {
    24
}
fn default_threshold() -> f32 {
    0.015
}
fn default_nms() -> usize {
    4
}
fn default_max_keypoints() -> usize {
    300
}

/// SuperPoint-style homography bounds (see [`HomographyParams`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HomographyConfig {
    /// Initial patch side, fraction of the image.
    pub patch_ratio: f64,
    /// Perspective displacement (standard deviation, fraction of the patch).
    pub perspective: f64,
    /// Scale change (standard deviation).
    pub scaling: f64,
    /// Largest rotation, degrees.
    pub max_angle_deg: f64,
    /// Allow translation.
    pub translation: bool,
}

impl Default for HomographyConfig {
    fn default() -> Self {
        let p = HomographyParams::default();
        Self {
            patch_ratio: p.patch_ratio,
            perspective: p.perspective,
            scaling: p.scaling,
            max_angle_deg: p.max_angle.to_degrees(),
            translation: p.translation,
        }
    }
}

impl HomographyConfig {
    /// As sampler parameters.
    pub fn params(&self) -> HomographyParams {
        HomographyParams {
            patch_ratio: self.patch_ratio,
            perspective: self.perspective,
            scaling: self.scaling,
            max_angle: self.max_angle_deg.to_radians(),
            translation: self.translation,
            tries: HomographyParams::default().tries,
        }
    }
}

/// One training run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Must be [`CONFIG_VERSION`].
    pub version: u32,
    /// The run's name (recorded in checkpoints and in the exported model's manifest).
    pub name: String,
    /// The stage.
    pub stage: Stage,
    /// `lite` or `superpoint-bn`.
    pub architecture: String,
    /// Seed of every random choice (initial weights, data, warps).
    pub seed: u64,
    /// Output folder of the run (checkpoints, log, plot, model).
    pub output: PathBuf,
    /// Start from these weights (a `.safetensors` checkpoint); `None`: random initialisation.
    #[serde(default)]
    pub init: Option<PathBuf>,
    /// The data.
    pub data: DataConfig,
    /// Iterations and checkpoints (detector and joint stages).
    #[serde(default)]
    pub schedule: Option<ScheduleConfig>,
    /// Loss weights (joint stage).
    #[serde(default)]
    pub loss: LossConfig,
    /// MAML (joint stage); absent: plain training.
    #[serde(default)]
    pub maml: Option<MamlConfig>,
    /// Homographic adaptation (label stage).
    #[serde(default)]
    pub label: Option<LabelConfig>,
    /// Homography bounds for the training pairs and for adaptation.
    #[serde(default)]
    pub homography: HomographyConfig,
}

impl TrainConfig {
    /// Reads and validates `path`; relative paths in it are resolved against its folder.
    ///
    /// # Errors
    /// [`ConfigError`] naming the file and, for bad values, the key.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = dkslam_base::fs::read_to_string(path)?;
        let mut cfg = Self::parse(&text, path)?;
        let base = path.parent().unwrap_or(Path::new("."));
        cfg.resolve_paths(base);
        Ok(cfg)
    }

    /// Parses and validates TOML `text` (`path` only names it in errors; paths stay as
    /// written).
    ///
    /// # Errors
    /// [`ConfigError::Parse`] or [`ConfigError::Invalid`].
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let cfg: TrainConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        cfg.validate(path)?;
        Ok(cfg)
    }

    fn resolve_paths(&mut self, base: &Path) {
        let fix = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        };
        fix(&mut self.output);
        if let Some(p) = &mut self.init {
            fix(p);
        }
        match &mut self.data.source {
            DataSource::Folder { path } | DataSource::Pool { path } => fix(path),
            DataSource::Pools { paths } => paths.iter_mut().for_each(fix),
            DataSource::Shapes { .. } | DataSource::Synth { .. } => {}
        }
        if let Some(l) = &mut self.label {
            fix(&mut l.teacher);
        }
    }

    /// The architecture.
    pub fn arch(&self) -> dkslam_features::model::Architecture {
        dkslam_features::model::Architecture::from_name(&self.architecture)
            .unwrap_or(dkslam_features::model::Architecture::Lite)
    }

    /// Checks every value; the error names the key.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`].
    pub fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let bad = |field: &'static str, message: String| ConfigError::Invalid {
            path: path.to_path_buf(),
            field,
            message,
        };
        if self.version != CONFIG_VERSION {
            return Err(bad(
                "version",
                format!(
                    "version {} is not supported (this build reads version {CONFIG_VERSION})",
                    self.version
                ),
            ));
        }
        if self.name.is_empty() || self.name.contains(['/', '\\', '\n']) {
            return Err(bad(
                "name",
                "must be non-empty, without slashes or newlines".into(),
            ));
        }
        if dkslam_features::model::Architecture::from_name(&self.architecture).is_none() {
            return Err(bad(
                "architecture",
                format!(
                    "unknown architecture {:?} (expected \"lite\" or \"superpoint-bn\")",
                    self.architecture
                ),
            ));
        }
        let d = &self.data;
        if d.width < 16
            || d.height < 16
            || !d.width.is_multiple_of(8)
            || !d.height.is_multiple_of(8)
        {
            return Err(bad(
                "data.width",
                format!(
                    "the image size {}x{} must be at least 16x16 and a multiple of 8",
                    d.width, d.height
                ),
            ));
        }
        let source_ok = matches!(
            (&self.stage, &d.source),
            (Stage::Detector, DataSource::Shapes { .. })
                | (
                    Stage::Label,
                    DataSource::Synth { .. } | DataSource::Folder { .. }
                )
                | (
                    Stage::Joint,
                    DataSource::Pool { .. } | DataSource::Pools { .. }
                )
        );
        if !source_ok {
            return Err(bad(
                "data.source.kind",
                "the detector stage trains on \"shapes\", the label stage reads \"synth\" or \
                 \"folder\", the joint stage reads a \"pool\" or \"pools\""
                    .into(),
            ));
        }
        if let DataSource::Pools { paths } = &d.source {
            if paths.is_empty() {
                return Err(bad("data.source.paths", "give at least one pool".into()));
            }
        }
        if let DataSource::Synth { presets, seeds } = &d.source {
            if presets.is_empty() || seeds.is_empty() {
                return Err(bad(
                    "data.source.presets",
                    "give at least one preset and one seed".into(),
                ));
            }
            for p in presets {
                if p.parse::<dkslam_data::synth::Preset>().is_err() {
                    return Err(bad("data.source.presets", format!("unknown preset {p:?}")));
                }
            }
        }
        match self.stage {
            Stage::Detector | Stage::Joint => {
                let Some(s) = &self.schedule else {
                    return Err(bad(
                        "schedule",
                        "the detector and joint stages need a [schedule] table".into(),
                    ));
                };
                if s.steps == 0 || s.batch == 0 {
                    return Err(bad(
                        "schedule.steps",
                        "steps and batch must be positive".into(),
                    ));
                }
                if !(s.lr > 0.0 && s.lr.is_finite()) {
                    return Err(bad(
                        "schedule.lr",
                        format!("{} is not a positive rate", s.lr),
                    ));
                }
                if !(s.lr_gamma > 0.0 && s.lr_gamma <= 1.0) {
                    return Err(bad(
                        "schedule.lr_gamma",
                        format!("{} is not in (0, 1]", s.lr_gamma),
                    ));
                }
                if let Some(w) = s.lr_milestones.windows(2).find(|w| w[0] >= w[1]) {
                    return Err(bad(
                        "schedule.lr_milestones",
                        format!("must increase, but {} comes before {}", w[0], w[1]),
                    ));
                }
                if s.checkpoint_every == 0 || s.log_every == 0 || s.keep_checkpoints == 0 {
                    return Err(bad(
                        "schedule.checkpoint_every",
                        "checkpoint_every, log_every and keep_checkpoints must be positive".into(),
                    ));
                }
                if let (Stage::Joint, Some(m)) = (self.stage, &self.maml) {
                    if m.enabled {
                        if !s.batch.is_multiple_of(2)
                            || m.tasks == 0
                            || !(s.batch / 2).is_multiple_of(m.tasks)
                        {
                            return Err(bad(
                                "maml.tasks",
                                format!(
                                    "half the batch ({}) must split into {} equal tasks",
                                    s.batch / 2,
                                    m.tasks
                                ),
                            ));
                        }
                        if m.task_by == TaskBy::Environment
                            && !matches!(d.source, DataSource::Pools { .. })
                        {
                            return Err(bad(
                                "maml.task_by",
                                "\"environment\" needs a \"pools\" source (one pool per \
                                 environment)"
                                    .into(),
                            ));
                        }
                        if m.inner_steps == 0 || !(m.inner_lr > 0.0 && m.inner_lr.is_finite()) {
                            return Err(bad(
                                "maml.inner_steps",
                                "inner_steps and inner_lr must be positive".into(),
                            ));
                        }
                    }
                }
            }
            Stage::Label => {
                let Some(l) = &self.label else {
                    return Err(bad("label", "the label stage needs a [label] table".into()));
                };
                if l.images == 0 {
                    return Err(bad("label.images", "must be positive".into()));
                }
                if !(l.threshold > 0.0 && l.threshold < 1.0) {
                    return Err(bad("label.threshold", "must be in (0, 1)".into()));
                }
            }
        }
        if self.stage == Stage::Joint {
            let l = &self.loss;
            if !(l.lambda >= 0.0 && l.margin >= 0.0) || l.negatives == 0 || l.max_pairs == 0 {
                return Err(bad(
                    "loss.lambda",
                    "lambda and margin must be non-negative, negatives and max_pairs positive"
                        .into(),
                ));
            }
            if !(l.hard_negative_weight >= 0.0
                && l.hard_margin >= 0.0
                && l.hard_min_distance >= 0.0)
            {
                return Err(bad(
                    "loss.hard_negative_weight",
                    "hard_negative_weight, hard_margin and hard_min_distance must be \
                     non-negative"
                        .into(),
                ));
            }
            let [lo, hi] = l.negative_distance;
            if !(lo >= 0.0 && hi > lo) {
                return Err(bad(
                    "loss.negative_distance",
                    format!("[{lo}, {hi}] is not an increasing range"),
                ));
            }
        }
        let h = &self.homography;
        if !(h.patch_ratio > 0.0 && h.patch_ratio <= 1.0) {
            return Err(bad(
                "homography.patch_ratio",
                format!("{} is not in (0, 1]", h.patch_ratio),
            ));
        }
        Ok(())
    }
}
