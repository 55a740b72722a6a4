//! The training side of DK-SLAM's keypoint network (paper section III.A, Algorithm 1).
//!
//! * data: synthetic shapes with exact corner labels ([`shapes`]), SuperPoint-style homography
//!   sampling ([`homography`]), homographic adaptation for pseudo-labels ([`adaptation`]),
//!   image sources, pools and homographic pairs ([`data`]), a seeded generator ([`rng`]);
//! * the network: both architectures as burn modules built from the model contract's layer
//!   tables ([`model`]), and the ONNX export into that contract ([`export`]);
//! * training: the losses of eqs. 6-9 ([`loss`]), first-order MAML as Algorithm 1 and the
//!   plain step ([`maml`]), runs with checkpoints, resume, CSV log and loss plot ([`train`]),
//!   configured by one TOML file ([`config`]). The `dkslam-train` binary (and
//!   `cargo xtask train --config FILE`) runs a configuration.
//!
//! Its output is the `model.onnx` that `dkslam_features::NetworkExtractor` runs; the SLAM
//! itself does not link this crate.
//!
//! Depends on `dkslam-geom`, `dkslam-data` (the homography sampler, the seeded generator, the
//! synthetic sequences as an image source, atomic writes) and `dkslam-features` (the ONNX model
//! contract) in the workspace; externally on
//! `burn` (CPU backend; `cuda` and `wgpu` features for GPUs), `image`, `serde` with
//! `serde_json` and `toml`, `plotters` with `dejavu` (the loss plot), `clap` (the binary) and
//! `thiserror`.
//!
//! # Examples
//!
//! Synthetic shapes with exact corner labels, the detector's first training data:
//!
//! ```
//! use dkslam_maml::rng::Rng;
//! use dkslam_maml::shapes::{render, ShapeKind, ShapesParams};
//!
//! let params = ShapesParams::default(); // 160x120
//! let mut rng = Rng::new(7);
//! for kind in ShapeKind::ALL {
//!     let shape = render(kind, &params, &mut rng);
//!     assert_eq!((shape.image.width(), shape.image.height()), (160, 120));
//!     // Labels lie inside the image; ellipses have none (negative examples).
//!     assert!(shape.corners.iter().all(|c| c.x >= 0.0 && c.y >= 0.0 && c.x <= 159.0 && c.y <= 119.0));
//!     if kind == ShapeKind::Ellipses {
//!         assert!(shape.corners.is_empty());
//!     }
//! }
//! ```
//!
//! A homography for homographic adaptation and the descriptor pairs:
//!
//! ```
//! use dkslam_maml::homography::{sample_homography, HomographyParams};
//! use dkslam_maml::rng::Rng;
//!
//! let s = sample_homography(320, 240, &HomographyParams::default(), &mut Rng::new(7)).unwrap();
//! // Every corner of the sampled quad lies inside the source image.
//! assert!(s.quad.iter().all(|c| c.x >= 0.0 && c.x <= 320.0 && c.y >= 0.0 && c.y <= 240.0));
//! ```

pub mod adaptation;
/// SuperPoint's homography sampler (in `dkslam-data`, shared with the keypoint evaluation).
pub mod homography {
    pub use dkslam_data::augment::{
        sample_homography, warp_points, HomographyParams, SampledHomography,
    };
}
/// The seeded generator of the training data (in `dkslam-data`).
pub mod rng {
    pub use dkslam_data::augment::Rng;
}
pub mod config;
pub mod data;
pub mod export;
pub mod loss;
pub mod maml;
pub mod model;
pub mod plot;
pub mod shapes;
pub mod train;

use std::path::{Path, PathBuf};

/// Errors of training runs.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The configuration.
    #[error(transparent)]
    Config(#[from] config::ConfigError),
    /// A file could not be read or written.
    #[error(transparent)]
    Io(#[from] dkslam_base::fs::FileError),
    /// A malformed line of a data or state file.
    #[error("{path}: line {line}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// Weights or optimiser state could not be saved or loaded.
    #[error("checkpoint: {0}")]
    Store(String),
    /// Data or setup problems, with the file or value named in the message.
    #[error("{0}")]
    Data(String),
    /// The loss became NaN or infinite.
    #[error("training diverged at step {step}: {terms}")]
    Diverged {
        /// The step.
        step: usize,
        /// The loss terms.
        terms: String,
    },
}

impl TrainError {
    fn io(path: &Path, source: std::io::Error) -> Self {
        Self::Io(dkslam_base::fs::FileError::new(path, source))
    }
}
