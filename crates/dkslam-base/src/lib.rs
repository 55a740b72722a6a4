//! Basics that every dkslam crate shares, with no dependency of their own, so that each is
//! written once:
//!
//! - [`rng`]: the seeded SplitMix64 generator ([`rng::SplitMix64`]) and stateless hashes of
//!   integers, bit-reproducible on every platform and thread count;
//! - [`codec`]: the little-endian byte codec of the map and BoW files and their checksums;
//! - [`descriptor`]: the binary descriptor type (`[u64; W]`) that features, map and BoW share,
//!   with its bit operations;
//! - [`fs::write_atomic`]: a file written to a hidden temporary sibling, synced and renamed over
//!   the target, so that a crash leaves the old file or the new one, never half of one;
//! - [`hamming`]: the Hamming distance of two binary descriptors of `W` 64-bit words, and
//!   [`hamming_many::distances`]: of one to many, with AVX-512 `VPOPCNTQ` where the CPU has it;
//! - [`thread`]: the one place where dkslam starts threads ([`thread::spawn`], and
//!   [`thread::Worker`], a named thread running jobs from a bounded queue).
//!
//! Depends on nothing: no workspace crate and no external crate (only `tempfile`, for its own
//! tests). Every other dkslam crate that needs these basics depends on it.
//!
//! ```
//! use dkslam_base::{hamming, rng::SplitMix64};
//! let mut rng = SplitMix64::new(7);
//! let a = [rng.next_u64(), rng.next_u64(), rng.next_u64(), rng.next_u64()];
//! assert_eq!(hamming(&a, &a), 0);
//! assert_eq!(hamming(&a, &[!a[0], a[1], a[2], a[3]]), 64);
//!
//! // An atomic write: the file is complete, or absent.
//! let path = std::env::temp_dir().join(format!("dkslam-base-doc-{}.txt", std::process::id()));
//! dkslam_base::fs::write_atomic(&path, b"hello").unwrap();
//! assert_eq!(std::fs::read(&path).unwrap(), b"hello");
//! std::fs::remove_file(&path).unwrap();
//! ```

pub mod codec;
pub mod descriptor;
pub mod fs;
pub mod hamming_many;
pub mod rng;
pub mod thread;

/// The Hamming distance of two binary descriptors of `W` 64-bit words (bits that differ).
#[inline]
pub fn hamming<const W: usize>(a: &[u64; W], b: &[u64; W]) -> u32 {
    let mut d = 0;
    for i in 0..W {
        d += (a[i] ^ b[i]).count_ones();
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hamming_counts_differing_bits() {
        let a = [0u64, u64::MAX, 0b1011, 0];
        let b = [1u64, u64::MAX, 0b0001, 1 << 63];
        // 1 bit in the first word, none in the second, 2 in the third, 1 in the fourth.
        assert_eq!(hamming(&a, &b), 4);
        assert_eq!(hamming(&a, &a), 0);
        assert_eq!(hamming(&[u64::MAX; 8], &[0; 8]), 512);
    }
}
