//! The training side of DK-SLAM's keypoint network (paper section III.A, Algorithm 1).
//!
//! This first part holds the data the self-supervised training needs and that do not depend on
//! the learning framework: synthetic shapes with exact corner labels ([`shapes`]),
//! SuperPoint-style homography sampling ([`homography`]), homographic adaptation for
//! pseudo-labels ([`adaptation`]) and a seeded generator ([`rng`]); and both architectures as
//! burn modules built from the model contract's layer tables ([`model`]). The losses,
//! first-order MAML, checkpoints and ONNX export follow (issue 5).
//!
//! # Example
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
pub mod homography;
pub mod model;
pub mod rng;
pub mod shapes;
