//! The binary descriptor of dkslam: `64 * W` bits in `W` little-endian 64-bit words, a plain
//! array, so that the extractors (`dkslam-features`), the map (`dkslam-map`) and the BoW
//! vocabulary (`dkslam-bow`) share one type without conversions. [`Descriptor256`] (W = 4) is
//! the size of ORB and of the binarised network descriptor; [`DescriptorBits`] adds the bit
//! operations and the sign binarisation (DK-SLAM eq. 5).
//!
//! ```
//! use dkslam_base::descriptor::{Descriptor256, DescriptorBits};
//! let d = Descriptor256::from_signs(&[1.0, -1.0, 0.0]);
//! assert!(d.bit(0) && !d.bit(1) && d.bit(2)); // missing components count as 0: set
//! assert_eq!(d.hamming(&d), 0);
//! assert_eq!(<Descriptor256 as DescriptorBits>::BITS, 256);
//! ```

/// A binary descriptor of `64 * W` bits (bit `i` is bit `i % 64` of word `i / 64`).
pub type BinaryDescriptor<const W: usize> = [u64; W];

/// The 256-bit descriptor used throughout dkslam.
pub type Descriptor256 = BinaryDescriptor<4>;

/// Bit operations of a [`BinaryDescriptor`].
pub trait DescriptorBits: Sized {
    /// Number of bits.
    const BITS: usize;
    /// The Hamming distance (number of differing bits; [`crate::hamming`]).
    fn hamming(&self, other: &Self) -> u32;
    /// Bit `i` (0-based).
    fn bit(&self, i: usize) -> bool;
    /// Sets bit `i`.
    fn set_bit(&mut self, i: usize, value: bool);
    /// The sign binarisation of a float descriptor: bit `i` = 1 where `v[i] >= 0` (missing
    /// components count as 0, i.e. set).
    fn from_signs(v: &[f32]) -> Self;
    /// The descriptor as bytes, little-endian words.
    fn to_bytes(&self) -> Vec<u8>;
}

impl<const W: usize> DescriptorBits for [u64; W] {
    const BITS: usize = 64 * W;

    #[inline]
    fn hamming(&self, other: &Self) -> u32 {
        crate::hamming(self, other)
    }

    #[inline]
    fn bit(&self, i: usize) -> bool {
        (self[i / 64] >> (i % 64)) & 1 == 1
    }

    #[inline]
    fn set_bit(&mut self, i: usize, value: bool) {
        let mask = 1u64 << (i % 64);
        if value {
            self[i / 64] |= mask;
        } else {
            self[i / 64] &= !mask;
        }
    }

    fn from_signs(v: &[f32]) -> Self {
        let mut d = [0u64; W];
        if v.len() >= Self::BITS {
            // A word at a time (the compiler vectorises the compares); the same bits.
            for (word, chunk) in d.iter_mut().zip(v.chunks_exact(64)) {
                *word = chunk
                    .iter()
                    .enumerate()
                    .fold(0, |b, (j, &x)| b | (u64::from(x >= 0.0) << j));
            }
            return d;
        }
        for i in 0..Self::BITS {
            let x = v.get(i).copied().unwrap_or(0.0);
            if x >= 0.0 {
                d[i / 64] |= 1u64 << (i % 64);
            }
        }
        d
    }

    fn to_bytes(&self) -> Vec<u8> {
        self.iter().flat_map(|w| w.to_le_bytes()).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sign_rule_and_hamming() {
        let v: Vec<f32> = (0..256)
            .map(|i| if i % 3 == 0 { -1.0 } else { 0.5 })
            .collect();
        let d = Descriptor256::from_signs(&v);
        for (i, x) in v.iter().enumerate() {
            assert_eq!(d.bit(i), *x >= 0.0, "bit {i}");
        }
        let zero = Descriptor256::default();
        assert_eq!(
            d.hamming(&zero),
            v.iter().filter(|x| **x >= 0.0).count() as u32
        );
        assert_eq!(d.hamming(&d), 0);
        let mut e = d;
        e.set_bit(7, !d.bit(7));
        e.set_bit(200, !d.bit(200));
        assert_eq!(d.hamming(&e), 2);
        // Exactly zero counts as positive (eq. 5 uses >= 0).
        assert!(Descriptor256::from_signs(&[0.0; 256])
            .iter()
            .all(|w| *w == u64::MAX));
        assert_eq!(d.to_bytes().len(), 32);
        assert_eq!(d.to_bytes()[..8], d[0].to_le_bytes());
    }

    #[test]
    fn word_at_a_time_signs_are_the_bit_rule() {
        // Full-length input (the word-at-a-time path), with -0.0 and NaN among the values.
        let v: Vec<f32> = (0..300)
            .map(|i| match i % 7 {
                0 => -0.0,
                1 => f32::NAN,
                2 => -1e-30,
                3 => 0.0,
                k => (k as f32 - 4.5) * (i as f32),
            })
            .collect();
        let d = Descriptor256::from_signs(&v);
        for (i, x) in v.iter().enumerate().take(256) {
            assert_eq!(d.bit(i), *x >= 0.0, "bit {i} of {x}");
        }
        // A short input: the missing values count as 0.0 (positive).
        let short = Descriptor256::from_signs(&v[..100]);
        for i in 0..256 {
            let want = v.get(i).filter(|_| i < 100).is_none_or(|x| *x >= 0.0);
            assert_eq!(short.bit(i), want, "bit {i}");
        }
    }
}
