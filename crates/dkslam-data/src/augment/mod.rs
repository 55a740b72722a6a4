//! Homographic augmentation shared by the keypoint trainer (`dkslam-maml`) and the keypoint
//! evaluation (`cargo xtask eval features`): SuperPoint's homography sampler, a float image with
//! homographic warps, and the seeded generator they draw from. They live here, not in the
//! trainer, so that the evaluation and the demo build without the training stack.

mod homography;
mod map;
mod rng;

pub use homography::{sample_homography, warp_points, HomographyParams, SampledHomography};
pub use map::Map;
pub use rng::Rng;
