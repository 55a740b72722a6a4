//! Binary descriptors as `[u64; W]` (256 bits: `W = 4`, ORB and the learned descriptor; BRISK's
//! 512: `W = 8`) and their Hamming distance.

/// The 256-bit descriptor (the one type that features, map and BoW share).
pub use dkslam_base::descriptor::Descriptor256;
/// A 512-bit descriptor.
pub type Descriptor512 = [u64; 8];

/// Number of differing bits (one POPCNT per word on x86-64-v2 and later).
pub use dkslam_base::hamming;

/// A tiny seeded generator (SplitMix64) for the random centre choice: deterministic, no
/// dependency.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct Rng(pub(crate) dkslam_base::rng::SplitMix64);

impl Rng {
    /// A generator from a seed (or a saved [`Rng::state`]).
    pub(crate) fn new(seed: u64) -> Self {
        Self(dkslam_base::rng::SplitMix64::new(seed))
    }

    /// The state, as saved with a database.
    pub(crate) fn state(&self) -> u64 {
        self.0.state()
    }

    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// Uniform in `0..n` (`n > 0`; the modulo bias is below 2^-40 for the sizes used here).
    /// Kept as modulo, not `SplitMix64::below`, so that saved databases and seeded trees stay
    /// the same.
    pub(crate) fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
}
