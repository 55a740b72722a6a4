//! An online binary bag-of-words for loop detection, in the spirit of iBoW-LCD / obindex2, that
//! learns its vocabulary from the sequence itself. Standalone: it takes plain `[u64; W]` binary
//! descriptors (`W = 4` for 256-bit ORB or sign-binarised learned descriptors, `W = 8` for BRISK)
//! and image ids, and knows nothing about maps or keyframes.
//!
//! - [`BinaryIndex`]: the vocabulary, `t` randomised `k`-ary trees with leaves of at most `s`
//!   words, best-bin-first search with a ratio test, merging of matched descriptors into their
//!   word ([`MergePolicy`]), new words for unmatched ones, rebuilds as it grows (on a worker
//!   thread, swapped in deterministically), purging of words seen in too few images.
//! - [`BowDatabase`]: per-image tf-idf vectors, an inverted index, L1 scoring, a recent-image
//!   window, temporal islands and temporal consistency, with a typed [`LoopResult`].
//! - Save/load of the whole database ([`BowDatabase::save`], versioned and checksummed).
//! - All parameters with their defaults in one [`BowParams`].
//!
//! In dkslam, the map's database (`dkslam_map::MapBow`, which is `BowDatabase<4>`) gets each
//! new keyframe's descriptors; the [`LoopResult`] it returns feeds loop closing
//! (`dkslam-loop`), and [`BowDatabase::query`] gives the tracker's relocalisation candidates.
//!
//! Depends on `dkslam-base` in the workspace (the Hamming distance, the seeded generator, the
//! atomic file write); externally on `thiserror`, and on `serde` with the `serde` feature. The
//! crate's [README](https://github.com/dkslam/dkslam/blob/main/crates/dkslam-bow/README.md)
//! (`crates/dkslam-bow/README.md`) describes the index and the database and gives the timings.
//!
//! ```
//! use dkslam_bow::{BowDatabase, BowParams, LoopResult};
//!
//! let params = BowParams { recent_window: 2, consistent_images: 1, ..Default::default() };
//! let mut db = BowDatabase::<4>::new(params).unwrap();
//! // Three "places" with 200 random descriptors each, then a revisit of place 0.
//! let mut seed = 7u64;
//! let mut next = || { seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407); seed };
//! let places: Vec<Vec<[u64; 4]>> = (0..4)
//!     .map(|_| (0..200).map(|_| [next(), next(), next(), next()]).collect())
//!     .collect();
//! for p in &places {
//!     db.add_image(p);
//! }
//! let revisit = db.add_image(&places[0]);
//! match revisit.result {
//!     LoopResult::Loop(c) => assert_eq!(c.image, 0),
//!     other => panic!("expected a loop, got {other:?}"),
//! }
//! ```

mod database;
mod error;
mod hamming;
mod index;
mod io;
mod params;
pub mod synthetic;
mod temporal;

pub use database::{
    AddOutcome, BowDatabase, BowStats, ImageId, LoopCandidate, LoopResult, NoLoopReason, Scored,
};
pub use error::{BowError, Result};
pub use hamming::{hamming, Descriptor256, Descriptor512};
pub use index::{BinaryIndex, Neighbours, UpkeepTimes, WordId};
pub use io::FORMAT_VERSION;
pub use params::{BowParams, MergePolicy};
