//! Models of the keypoint network: the ONNX writer, the two architectures, and the manifest
//! (ONNX `metadata_props`) that every model carries and that is checked on load.

pub mod arch;
pub mod onnx;

pub use arch::{
    build_model, build_model_with_weights, Architecture, LayerShape, LayerWeights, ARCH_VERSION,
};

/// Manifest keys in the ONNX metadata.
pub mod keys {
    /// Marks a dkslam keypoint model; value [`super::MODEL_FORMAT`].
    pub const FORMAT: &str = "dkslam.model_format";
    /// Architecture name (`superpoint-bn` or `lite`).
    pub const ARCHITECTURE: &str = "dkslam.architecture";
    /// Architecture version.
    pub const ARCH_VERSION: &str = "dkslam.architecture_version";
    /// What `semi` holds: `logits` or `probabilities`.
    pub const SEMI: &str = "dkslam.semi";
    /// The training run that made the weights (or `random(seed=N)`).
    pub const TRAINING_RUN: &str = "dkslam.training_run";
}

/// Value of the format key (version 1 of the model contract).
pub const MODEL_FORMAT: &str = "dkslam-keypoints-v1";

/// The manifest of a model.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Manifest {
    /// The architecture.
    pub architecture: Architecture,
    /// Its version.
    pub architecture_version: u32,
    /// Whether `semi` is logits (softmax needed) or probabilities.
    pub semi_is_logits: bool,
    /// The training run (or how random weights were drawn).
    pub training_run: String,
}

impl Manifest {
    /// The metadata entries of this manifest.
    pub fn entries(&self) -> Vec<(String, String)> {
        vec![
            (keys::FORMAT.into(), MODEL_FORMAT.into()),
            (keys::ARCHITECTURE.into(), self.architecture.name().into()),
            (
                keys::ARCH_VERSION.into(),
                self.architecture_version.to_string(),
            ),
            (
                keys::SEMI.into(),
                if self.semi_is_logits {
                    "logits"
                } else {
                    "probabilities"
                }
                .into(),
            ),
            (keys::TRAINING_RUN.into(), self.training_run.clone()),
        ]
    }
}

/// The default model, embedded in the crate so that a user needs no download.
///
/// The `lite` architecture trained by `dkslam-maml` on this machine's CPU: MagicPoint on
/// synthetic shapes, homographic-adaptation labels on real photographs and on the project's
/// synthetic scene families at 240x320, then joint detector/descriptor training with
/// first-order MAML, one environment per task: the run [`DEFAULT_MODEL_RUN`] under
/// `training/runs/`, whose configuration and log are in the repository (`training/configs/`,
/// report in `docs/training.md`). `cargo xtask fixtures` copies the run's chosen export here
/// and `--check` verifies the copy.
pub const DEFAULT_MODEL: &[u8] = include_bytes!("../../models/default.onnx");
/// The architecture of [`DEFAULT_MODEL`].
pub const DEFAULT_ARCHITECTURE: Architecture = Architecture::Lite;
/// The training run (`training/runs/<run>/`) that [`DEFAULT_MODEL`] comes from; its manifest's
/// training run names it.
pub const DEFAULT_MODEL_RUN: &str = "lite-6-maml-env";
/// The file in that run's folder that [`DEFAULT_MODEL`] is a copy of: the checkpoint chosen by
/// `cargo xtask eval features` and end to end (step 4500 of the run; docs/training.md), exported with
/// `dkslam-train --export`. (`model.onnx` is what the run writes at its end.)
pub const DEFAULT_MODEL_FILE: &str = "step-4500.onnx";

/// A model with weights drawn from `seed` and its manifest (for tests, and as the
/// random-weights floor in evaluations).
pub fn random_model(arch: Architecture, seed: u64) -> (Vec<u8>, Manifest) {
    let manifest = Manifest {
        architecture: arch,
        architecture_version: ARCH_VERSION,
        semi_is_logits: true,
        training_run: format!("random(seed={seed})"),
    };
    let (bytes, _) = build_model(arch, seed, &manifest.entries());
    (bytes, manifest)
}
