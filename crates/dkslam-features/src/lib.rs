//! Keypoints for dkslam (DK-SLAM section III.A): image pyramids with ORB-SLAM's per-level
//! quotas, the decoding of a SuperPoint-like network's outputs (softmax, dustbin, depth-to-space,
//! threshold, non-maximum suppression, border removal), an even spread over a grid, float
//! descriptors sampled from the coarse map and their 256-bit sign binarisation, and the matchers
//! that tracking and loop closing use (brute-force Hamming, radius search, GMS).
//!
//! Two extractors implement the [`FeatureExtractor`] trait: [`OrbExtractor`] (FAST-9,
//! intensity-centroid orientation, rotated BRIEF; binary descriptors only) and
//! [`NetworkExtractor`] (the learned model, the embedded `models/default.onnx` or a file, run on
//! ONNX Runtime, which is loaded at run time: see [`runtime`]). [`model`] is the ONNX model
//! contract that the trainer (`dkslam-maml`) exports into.
//!
//! Depends on `dkslam-base` in the workspace (the Hamming distance and the seeded generator);
//! externally on `image`, `ort` with `ndarray` (ONNX Runtime, `load-dynamic`), `rayon` and
//! `thiserror`.
//!
//! Frames and units: keypoint positions are level-0 pixels with pixel centres at integer
//! coordinates (x right, y down); scales are `scale_factor^level`.
//!
//! # Examples
//!
//! ORB on a small generated image: the corners of a bright square are FAST corners.
//!
//! ```
//! use dkslam_features::{ExtractorConfig, FeatureExtractor, OrbExtractor};
//!
//! let image = image::GrayImage::from_fn(120, 100, |x, y| {
//!     let inside = (40..80).contains(&x) && (30..70).contains(&y);
//!     image::Luma([if inside { 200 } else { 40 }])
//! });
//! let config = ExtractorConfig { levels: 1, max_keypoints: 50, ..ExtractorConfig::default() };
//! let mut orb = OrbExtractor::new(config).unwrap();
//! let features = orb.extract(&image).unwrap();
//! assert_eq!(features.keypoints.len(), features.binary.len());
//! assert!(features.descriptors.is_empty()); // ORB has no float descriptors
//! assert!(features.keypoints.iter().any(|k| (k.x - 40.0).abs() <= 2.0 && (k.y - 30.0).abs() <= 2.0));
//! ```
//!
//! Brute-force matching of 256-bit descriptors (mutual nearest neighbours by Hamming
//! distance):
//!
//! ```
//! use dkslam_features::{match_brute_force, Descriptor256, DescriptorBits, MatchOptions};
//!
//! let a = vec![Descriptor256::from_signs(&[1.0; 256]), Descriptor256::from_signs(&[-1.0; 256])];
//! let b = vec![a[1], a[0]];
//! let m = match_brute_force(&a, &b, &MatchOptions::default());
//! assert_eq!((m[0].query, m[0].train, m[0].distance), (0, 1, 0));
//! ```

pub mod describe;
pub mod descriptor;
pub mod detect;
mod error;
pub mod extractor;
pub mod keypoint;
pub mod matcher;
pub mod model;
pub mod network;
pub mod orb;
pub mod pyramid;
pub mod runtime;

pub use descriptor::{BinaryDescriptor, Descriptor256, DescriptorBits, DESCRIPTOR_DIM};
pub use error::{FeatureError, Result};
pub use extractor::{ExtractorConfig, FeatureExtractor, StageTimes};
pub use keypoint::{Features, Keypoint};
pub use matcher::{
    gms_filter, match_brute_force, match_in_radius, GmsOptions, GridIndex, Match, MatchOptions,
};
pub use network::{ModelSource, NetworkExtractor};
pub use orb::OrbExtractor;
pub use pyramid::{level_quotas, Image, ImageF32, Pyramid};
