//! Hamming distances of one 256-bit descriptor to many, the inner loop of brute-force matching.
//!
//! [`distances`] picks its kernel at run time: AVX-512 with `VPOPCNTQ` (8 descriptors a step,
//! 4 XORs and 4 vector popcounts) where the CPU has it, otherwise four scalar POPCNTs a
//! descriptor (the `x86-64-v2` baseline, [`crate::hamming`]). The minimum target stays
//! `x86-64-v2`. Both give the same distances; a test checks them against each other.
//!
//! ```
//! use dkslam_base::hamming_many::distances;
//! let q = [0u64, 0, 0, 0];
//! let many = [[1u64, 0, 0, 0], [u64::MAX, 0, 0, 1], [0; 4]];
//! let mut out = Vec::new();
//! distances(&q, &many, &mut out);
//! assert_eq!(out, [1, 65, 0]);
//! ```

use crate::descriptor::Descriptor256;

/// The kernel [`distances`] runs on this CPU.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// Four 64-bit POPCNTs a descriptor.
    Scalar,
    /// AVX-512 `VPOPCNTQ`, 8 descriptors a step.
    Avx512Vpopcntdq,
}

impl Kernel {
    /// The fastest kernel the CPU supports (found once; the detection is cached by `std`).
    #[must_use]
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx512vpopcntdq")
            {
                return Self::Avx512Vpopcntdq;
            }
        }
        Self::Scalar
    }
}

/// `out` becomes the Hamming distance from `q` to each of `many`, in order, with the fastest
/// kernel of this CPU ([`Kernel::detect`]).
pub fn distances(q: &Descriptor256, many: &[Descriptor256], out: &mut Vec<u32>) {
    distances_with(Kernel::detect(), q, many, out);
}

/// [`distances`] with a chosen kernel; a kernel the CPU lacks falls back to [`Kernel::Scalar`].
pub fn distances_with(
    kernel: Kernel,
    q: &Descriptor256,
    many: &[Descriptor256],
    out: &mut Vec<u32>,
) {
    out.clear();
    out.resize(many.len(), 0);
    let done = match kernel {
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx512Vpopcntdq if Kernel::detect() == Kernel::Avx512Vpopcntdq => {
            let steps = many.len() / 8;
            // SAFETY: the CPU has AVX-512F and VPOPCNTDQ (checked just above); the kernel reads
            // `many[..8 * steps]` and writes `out[..8 * steps]`, both in bounds.
            #[allow(unsafe_code)]
            unsafe {
                avx512::distances(q, &many[..8 * steps], &mut out[..8 * steps]);
            }
            8 * steps
        }
        _ => 0,
    };
    for (o, d) in out[done..].iter_mut().zip(&many[done..]) {
        *o = crate::hamming(q, d);
    }
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod avx512 {
    use std::arch::x86_64::{
        __m512i, _mm256_permutevar8x32_epi32, _mm256_setr_epi32, _mm256_storeu_si256,
        _mm512_add_epi64, _mm512_cvtepi64_epi32, _mm512_loadu_si512, _mm512_popcnt_epi64,
        _mm512_set_epi64, _mm512_shuffle_i64x2, _mm512_unpackhi_epi64, _mm512_unpacklo_epi64,
        _mm512_xor_si512,
    };

    use crate::descriptor::Descriptor256;

    /// Distances of `q` to `many` (a multiple of 8 long) into `out` (as long).
    ///
    /// # Safety
    /// The CPU must have AVX-512F and AVX-512 VPOPCNTDQ, and `out.len() == many.len()`, a
    /// multiple of 8.
    #[target_feature(enable = "avx512f,avx512vpopcntdq")]
    pub(super) unsafe fn distances(q: &Descriptor256, many: &[Descriptor256], out: &mut [u32]) {
        debug_assert!(many.len().is_multiple_of(8) && out.len() == many.len());
        let w = |i: usize| q[i] as i64;
        // The query twice: one 512-bit register holds two descriptors.
        let qq = _mm512_set_epi64(w(3), w(2), w(1), w(0), w(3), w(2), w(1), w(0));
        // Sums come out in the order 0, 2, 1, 3, 4, 6, 5, 7 (below): put them back.
        let order = _mm256_setr_epi32(0, 2, 1, 3, 4, 6, 5, 7);
        for (chunk, dst) in many.chunks_exact(8).zip(out.chunks_exact_mut(8)) {
            let mut c = [_mm512_set_epi64(0, 0, 0, 0, 0, 0, 0, 0); 4];
            for (k, ck) in c.iter_mut().enumerate() {
                // SAFETY: descriptors 2k and 2k + 1 of the chunk, 64 bytes in bounds.
                let v: __m512i = unsafe { _mm512_loadu_si512(chunk[2 * k..].as_ptr().cast()) };
                *ck = _mm512_popcnt_epi64(_mm512_xor_si512(v, qq));
            }
            let [c0, c1, c2, c3] = c;
            // c_k holds, per 128-bit lane, two word counts: lanes 0-1 descriptor 2k, lanes 2-3
            // descriptor 2k + 1. Pair the words within each lane, two registers at once...
            let t0 = _mm512_add_epi64(_mm512_unpacklo_epi64(c0, c1), _mm512_unpackhi_epi64(c0, c1));
            let t1 = _mm512_add_epi64(_mm512_unpacklo_epi64(c2, c3), _mm512_unpackhi_epi64(c2, c3));
            // ...then the two lanes of each descriptor: sums of descriptors 0, 2, 1, 3, 4, 6, 5, 7.
            let sums = _mm512_add_epi64(
                _mm512_shuffle_i64x2::<0b10_00_10_00>(t0, t1),
                _mm512_shuffle_i64x2::<0b11_01_11_01>(t0, t1),
            );
            let packed = _mm256_permutevar8x32_epi32(_mm512_cvtepi64_epi32(sums), order);
            // SAFETY: 8 u32 of `dst`, 32 bytes in bounds.
            unsafe { _mm256_storeu_si256(dst.as_mut_ptr().cast(), packed) };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    fn random(rng: &mut SplitMix64, n: usize) -> Vec<Descriptor256> {
        (0..n)
            .map(|_| std::array::from_fn(|_| rng.next_u64()))
            .collect()
    }

    #[test]
    fn every_kernel_gives_the_definition() {
        let mut rng = SplitMix64::new(11);
        // Lengths around the 8-descriptor step, and extreme words.
        for n in [0usize, 1, 7, 8, 9, 16, 23, 100] {
            let mut many = random(&mut rng, n);
            if n > 2 {
                many[1] = [u64::MAX; 4];
                many[2] = [0; 4];
            }
            let q = random(&mut rng, 1)[0];
            let want: Vec<u32> = many.iter().map(|d| crate::hamming(&q, d)).collect();
            for kernel in [Kernel::Scalar, Kernel::Avx512Vpopcntdq, Kernel::detect()] {
                let mut got = vec![7; 3];
                distances_with(kernel, &q, &many, &mut got);
                assert_eq!(got, want, "{kernel:?}, {n} descriptors");
            }
        }
    }
}
