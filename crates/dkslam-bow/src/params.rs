//! Every parameter of the index and the image database, with its default.

use crate::error::{BowError, Result};

/// How a descriptor that matched a word changes the word.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum MergePolicy {
    /// The word becomes the bitwise majority of its members (ties keep the current bit). Each
    /// word with two or more members keeps one 8-bit counter per bit; when a counter would pass
    /// 255 all counters and the member count are halved, so long-lived words weigh recent
    /// members more.
    #[default]
    Majority,
    /// Bitwise AND of the word and the new member (obindex2's `MERGE_POLICY_AND`).
    And,
    /// The word keeps its first descriptor.
    Keep,
}

/// Parameters of [`crate::BinaryIndex`] and [`crate::BowDatabase`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct BowParams {
    /// Branching factor `k` of the trees (default 16).
    pub branching: usize,
    /// A leaf holding more than `s` words is split (default 64).
    pub leaf_size: usize,
    /// Number of randomised trees `t` (default 4).
    pub trees: usize,
    /// Words compared per nearest-neighbour search, over all trees (default 64).
    pub max_checks: usize,
    /// A match needs `best < ratio * second best` (default 0.8).
    pub ratio: f64,
    /// A match needs at most this Hamming distance, in bits (default 50 of 256).
    pub max_match_distance: u32,
    /// The temporal shortcut (see `temporal.rs`): a descriptor within this many bits of an
    /// unambiguous descriptor of the previous image takes that descriptor's word without a tree
    /// search (default 24; 0 disables it). Found for sure below 16 bits (256-bit descriptors).
    pub temporal_max_distance: u32,
    /// How a matched descriptor changes its word (default majority).
    pub merge_policy: MergePolicy,
    /// Trees are rebuilt from scratch when the number of live words has grown by this factor
    /// since the last build (default 2.0): incremental splits keep search fast between builds.
    pub rebuild_factor: f64,
    /// Words seen in fewer images than this are purged once they are old (default 2; 0 or 1
    /// never purges).
    pub min_word_images: u32,
    /// A word is old when it has not been seen in this many images (default 10).
    pub purge_age: u32,
    /// The most recent images skipped when looking for loops (`p`, default 50).
    pub recent_window: usize,
    /// Candidates whose image indices are at most this far apart form one island (default 3).
    pub island_gap: usize,
    /// Candidates below this similarity (L1 score in [0, 1]) are ignored (default 0.05).
    pub min_score: f64,
    /// A loop is reported once the best island has been consistent for this many consecutive
    /// images (default 2; 1 reports the first detection).
    pub consistent_images: usize,
    /// The best island is consistent when its index range, widened by this many images,
    /// overlaps one of the previous image's islands (default 5).
    pub consistency_tolerance: usize,
    /// Seed of the random centre choice (default 1).
    pub seed: u64,
}

impl Default for BowParams {
    fn default() -> Self {
        Self {
            branching: 16,
            leaf_size: 64,
            trees: 4,
            max_checks: 64,
            ratio: 0.8,
            max_match_distance: 50,
            temporal_max_distance: 24,
            merge_policy: MergePolicy::Majority,
            rebuild_factor: 2.0,
            min_word_images: 2,
            purge_age: 10,
            recent_window: 50,
            island_gap: 3,
            min_score: 0.05,
            consistent_images: 2,
            consistency_tolerance: 5,
            seed: 1,
        }
    }
}

fn bad(field: &'static str, reason: impl Into<String>) -> BowError {
    BowError::InvalidParams {
        field,
        reason: reason.into(),
    }
}

impl BowParams {
    /// Checks every field against its documented range.
    pub fn validate(&self) -> Result<()> {
        if self.branching < 2 {
            return Err(bad(
                "branching",
                format!("must be at least 2, got {}", self.branching),
            ));
        }
        if self.leaf_size < self.branching {
            return Err(bad(
                "leaf_size",
                format!(
                    "must be at least branching ({}), got {}",
                    self.branching, self.leaf_size
                ),
            ));
        }
        if self.trees == 0 || self.trees > 64 {
            return Err(bad(
                "trees",
                format!("must be in 1..=64, got {}", self.trees),
            ));
        }
        if self.max_checks == 0 {
            return Err(bad("max_checks", "must be at least 1"));
        }
        if !(self.ratio.is_finite() && self.ratio > 0.0 && self.ratio <= 1.0) {
            return Err(bad(
                "ratio",
                format!("must be in (0, 1], got {}", self.ratio),
            ));
        }
        if !(self.rebuild_factor.is_finite() && self.rebuild_factor > 1.0) {
            return Err(bad(
                "rebuild_factor",
                format!("must be > 1, got {}", self.rebuild_factor),
            ));
        }
        if !(self.min_score.is_finite() && (0.0..=1.0).contains(&self.min_score)) {
            return Err(bad(
                "min_score",
                format!("must be in [0, 1], got {}", self.min_score),
            ));
        }
        if self.consistent_images == 0 {
            return Err(bad("consistent_images", "must be at least 1"));
        }
        Ok(())
    }
}
