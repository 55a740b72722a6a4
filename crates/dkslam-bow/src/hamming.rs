//! Binary descriptors as `[u64; W]` (256 bits: `W = 4`, ORB and the learned descriptor; BRISK's
//! 512: `W = 8`) and their Hamming distance.

/// A 256-bit descriptor.
pub type Descriptor256 = [u64; 4];
/// A 512-bit descriptor.
pub type Descriptor512 = [u64; 8];

/// Number of differing bits (one POPCNT per word on x86-64-v2 and later).
#[inline]
pub fn hamming<const W: usize>(a: &[u64; W], b: &[u64; W]) -> u32 {
    let mut d = 0;
    for i in 0..W {
        d += (a[i] ^ b[i]).count_ones();
    }
    d
}

/// A tiny seeded generator (SplitMix64) for the random centre choice: deterministic, no
/// dependency.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct Rng(pub(crate) u64);

impl Rng {
    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (`n > 0`; the modulo bias is below 2^-40 for the sizes used here).
    pub(crate) fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hamming_counts_differing_bits() {
        let a = [0u64, u64::MAX, 0b1011, 0];
        let b = [1u64, u64::MAX, 0b0001, 1 << 63];
        // 1 bit in the first word, none in the second, 2 in the third, 1 in the fourth
        assert_eq!(hamming(&a, &b), 4);
        assert_eq!(hamming(&a, &a), 0);
    }
}
