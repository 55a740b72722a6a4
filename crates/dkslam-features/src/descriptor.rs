//! Descriptors: L2-normalised `f32` vectors and their binary form (bit `i` set where component
//! `i >= 0`, DK-SLAM eq. 5), with a fast Hamming distance.

/// A binary descriptor of `64 * W` bits (W = 4: 256 bits, the size of ORB and of the binarised
/// network descriptor; W = 8: 512 bits as BRISK).
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct BinaryDescriptor<const W: usize>(pub [u64; W]);

/// The 256-bit descriptor used throughout dkslam.
pub type Descriptor256 = BinaryDescriptor<4>;

impl<const W: usize> Default for BinaryDescriptor<W> {
    fn default() -> Self {
        Self([0; W])
    }
}

impl<const W: usize> std::fmt::Debug for BinaryDescriptor<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("BinaryDescriptor(")?;
        for w in &self.0 {
            write!(f, "{w:016x}")?;
        }
        f.write_str(")")
    }
}

impl<const W: usize> BinaryDescriptor<W> {
    /// Number of bits.
    pub const BITS: usize = 64 * W;

    /// The Hamming distance (number of differing bits).
    #[inline]
    pub fn hamming(&self, other: &Self) -> u32 {
        dkslam_base::hamming(&self.0, &other.0)
    }

    /// Bit `i` (0-based, bit `i % 64` of word `i / 64`).
    #[inline]
    pub fn bit(&self, i: usize) -> bool {
        (self.0[i / 64] >> (i % 64)) & 1 == 1
    }

    /// Sets bit `i`.
    #[inline]
    pub fn set_bit(&mut self, i: usize, value: bool) {
        let mask = 1u64 << (i % 64);
        if value {
            self.0[i / 64] |= mask;
        } else {
            self.0[i / 64] &= !mask;
        }
    }

    /// The sign binarisation of a float descriptor: bit `i` = 1 where `v[i] >= 0` (missing
    /// components count as 0, i.e. set).
    pub fn from_signs(v: &[f32]) -> Self {
        let mut d = Self::default();
        for i in 0..Self::BITS {
            let x = v.get(i).copied().unwrap_or(0.0);
            if x >= 0.0 {
                d.0[i / 64] |= 1u64 << (i % 64);
            }
        }
        d
    }

    /// The descriptor as bytes, little-endian words.
    pub fn to_bytes(&self) -> Vec<u8> {
        self.0.iter().flat_map(|w| w.to_le_bytes()).collect()
    }
}

/// Dimension of the network's float descriptors.
pub const DESCRIPTOR_DIM: usize = 256;

/// L2-normalises `v` in place; a zero vector stays zero.
pub fn l2_normalize(v: &mut [f32]) {
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    if n > 0.0 {
        for x in v {
            *x /= n;
        }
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
            .0
            .iter()
            .all(|w| *w == u64::MAX));
    }

    #[test]
    fn normalisation() {
        let mut v = vec![3.0, 4.0];
        l2_normalize(&mut v);
        assert!((v[0] - 0.6).abs() < 1e-7 && (v[1] - 0.8).abs() < 1e-7);
        let mut z = vec![0.0; 4];
        l2_normalize(&mut z);
        assert!(z.iter().all(|x| *x == 0.0));
    }
}
