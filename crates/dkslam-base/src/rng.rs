//! Small, seedable, dependency-free randomness (synthetic scenes, problems and noise).
//!
//! - [`SplitMix64`] is a sequential generator (Steele, Lea and Flood's SplitMix64): one `u64` of
//!   state, full period 2^64, good enough statistics for scene and texture layout.
//! - [`hash3`], [`hash_unit`] and [`hash_normal`] are stateless hashes of three integers, for
//!   values that must be the same whichever thread computes them (per-pixel sensor noise,
//!   noise lattices): the value at `(frame, x, y)` depends only on those three numbers.
//!
//! Everything here is bit-reproducible across platforms and thread counts.

/// The SplitMix64 increment (2^64 / golden ratio, odd).
const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;
/// Offsets that keep the three inputs of [`hash3`] in different lanes.
const HASH_LANE_B: u64 = 0xD1B5_4A32_D192_ED03;
const HASH_LANE_C: u64 = 0x8CB9_2BA7_2F3D_8DD7;
/// Decorrelates the second hash that [`hash_normal`] draws.
const HASH_SECOND_DRAW: u64 = 0xA076_1D64_78BD_642F;
/// 2^-53: turns the top 53 bits of a `u64` into an `f64` in [0, 1).
const F64_UNIT: f64 = 1.0 / (1u64 << 53) as f64;
/// 2^-24: turns the top 24 bits of a `u64` into an `f32` in [0, 1).
const F32_UNIT: f32 = 1.0 / (1u32 << 24) as f32;

/// The SplitMix64 / murmur3-style 64-bit finaliser: a bijection with full avalanche.
#[inline]
fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Top 24 bits of `h` as an `f32` in [0, 1).
#[inline]
fn unit_f32(h: u64) -> f32 {
    (h >> 40) as f32 * F32_UNIT
}

/// Top 24 bits of `h` as an `f32` in (0, 1] (safe to take the logarithm of).
#[inline]
fn unit_f32_open0(h: u64) -> f32 {
    ((h >> 40) + 1) as f32 * F32_UNIT
}

/// A SplitMix64 pseudo-random generator: deterministic from its seed, cheap to clone, never
/// fails.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator whose whole sequence is fixed by `seed` (every seed, 0 included, is fine).
    #[inline]
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// The internal state: `SplitMix64::new(r.state())` continues exactly where `r` is.
    #[inline]
    pub fn state(&self) -> u64 {
        self.0
    }

    /// The next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(GOLDEN_GAMMA);
        mix64(self.0)
    }

    /// Uniform in [0, 1) with 53 bits of resolution.
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * F64_UNIT
    }

    /// Uniform in [0, 1) as an `f32` (24 bits of resolution).
    #[inline]
    pub fn uniform_f32(&mut self) -> f32 {
        unit_f32(self.next_u64())
    }

    /// Uniform in [lo, hi) (or (hi, lo] when `hi < lo`; `lo` when they are equal).
    #[inline]
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// A standard normal sample (Box–Muller, one of the pair; two draws per call).
    #[inline]
    pub fn normal(&mut self) -> f64 {
        // 1 - uniform is in (0, 1], so the logarithm is finite.
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// Uniform integer in [0, n), without modulo bias (Lemire's multiply-and-reject);
    /// 0 when `n == 0`.
    #[inline]
    pub fn below(&mut self, n: u64) -> u64 {
        if n == 0 {
            return 0;
        }
        // 2^64 mod n: products whose low half falls below it would over-represent some values.
        let threshold = n.wrapping_neg() % n;
        loop {
            let m = u128::from(self.next_u64()) * u128::from(n);
            if (m as u64) >= threshold {
                return (m >> 64) as u64;
            }
        }
    }
}

/// A 64-bit hash of three integers with full avalanche: chained SplitMix64 finalisers, order
/// sensitive (`hash3(a, b, c) != hash3(b, a, c)` in general).
#[inline]
pub fn hash3(a: u64, b: u64, c: u64) -> u64 {
    let h = mix64(a.wrapping_add(GOLDEN_GAMMA));
    let h = mix64(h ^ b.wrapping_add(HASH_LANE_B));
    mix64(h ^ c.wrapping_add(HASH_LANE_C))
}

/// [`hash3`] as an `f32` uniform in [0, 1).
#[inline]
pub fn hash_unit(a: u64, b: u64, c: u64) -> f32 {
    unit_f32(hash3(a, b, c))
}

/// A standard normal `f32` that depends only on `(a, b, c)`: Box–Muller on two hashes.
#[inline]
pub fn hash_normal(a: u64, b: u64, c: u64) -> f32 {
    let h1 = hash3(a, b, c);
    let h2 = mix64(h1 ^ HASH_SECOND_DRAW);
    let u1 = unit_f32_open0(h1);
    let u2 = unit_f32(h2);
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix_matches_reference_sequence() {
        // Reference values of SplitMix64 seeded with 1234567 (Vigna's splitmix64.c).
        let mut rng = SplitMix64::new(1_234_567);
        let expected: [u64; 5] = [
            6_457_827_717_110_365_317,
            3_203_168_211_198_807_973,
            9_817_491_932_198_370_423,
            4_593_380_528_125_082_431,
            16_408_922_859_458_223_821,
        ];
        for e in expected {
            assert_eq!(rng.next_u64(), e);
        }
    }

    #[test]
    fn same_seed_same_sequence_different_seed_different() {
        let mut a = SplitMix64::new(42);
        let mut b = SplitMix64::new(42);
        let mut c = SplitMix64::new(43);
        let sa: Vec<u64> = (0..100).map(|_| a.next_u64()).collect();
        let sb: Vec<u64> = (0..100).map(|_| b.next_u64()).collect();
        let sc: Vec<u64> = (0..100).map(|_| c.next_u64()).collect();
        assert_eq!(sa, sb);
        assert!(sa.iter().zip(&sc).all(|(x, y)| x != y));
    }

    #[test]
    fn uniform_range_and_moments() {
        let mut rng = SplitMix64::new(9);
        let n = 200_000;
        let (mut s, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            let x = rng.uniform();
            assert!((0.0..1.0).contains(&x));
            let y = rng.uniform_f32();
            assert!((0.0..1.0).contains(&y));
            s += x;
            s2 += x * x;
        }
        let mean = s / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!((mean - 0.5).abs() < 0.005, "mean {mean}");
        assert!((var - 1.0 / 12.0).abs() < 0.002, "var {var}");
        for _ in 0..1000 {
            let r = rng.range(-3.0, 5.0);
            assert!((-3.0..5.0).contains(&r));
        }
        assert_eq!(rng.range(2.0, 2.0), 2.0);
    }

    #[test]
    fn normal_moments() {
        let mut rng = SplitMix64::new(5);
        let n = 200_000;
        let xs: Vec<f64> = (0..n).map(|_| rng.normal()).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.02, "var {var}");
        assert!(xs.iter().all(|x| x.is_finite()));
    }

    #[test]
    fn below_is_in_range_and_unbiased() {
        let mut rng = SplitMix64::new(77);
        assert_eq!(rng.below(0), 0);
        assert_eq!(rng.below(1), 0);
        let n = 7u64;
        let mut counts = [0usize; 7];
        for _ in 0..70_000 {
            let k = rng.below(n);
            assert!(k < n);
            counts[k as usize] += 1;
        }
        for c in counts {
            assert!((c as i64 - 10_000).abs() < 500, "{counts:?}");
        }
        // A huge bound exercises the rejection path.
        for _ in 0..1000 {
            assert!(rng.below(u64::MAX - 3) < u64::MAX - 3);
        }
    }

    #[test]
    fn hashes_are_pure_order_sensitive_and_avalanche() {
        assert_eq!(hash3(1, 2, 3), hash3(1, 2, 3));
        assert_ne!(hash3(1, 2, 3), hash3(2, 1, 3));
        assert_ne!(hash3(1, 2, 3), hash3(1, 3, 2));
        assert_ne!(hash3(0, 0, 0), hash3(0, 0, 1));
        // Flipping one input bit flips about half of the output bits.
        let mut total = 0u32;
        let trials = 64 * 3;
        for bit in 0..64 {
            let base = hash3(10, 20, 30);
            total += (base ^ hash3(10 ^ (1 << bit), 20, 30)).count_ones();
            total += (base ^ hash3(10, 20 ^ (1 << bit), 30)).count_ones();
            total += (base ^ hash3(10, 20, 30 ^ (1 << bit))).count_ones();
        }
        let mean_flips = f64::from(total) / f64::from(trials);
        assert!(
            (mean_flips - 32.0).abs() < 2.0,
            "mean flipped bits {mean_flips}"
        );
    }

    #[test]
    fn hash_unit_and_normal_statistics() {
        let n = 100_000u64;
        let (mut s, mut s2, mut g, mut g2) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for i in 0..n {
            let u = hash_unit(3, i % 317, i / 317);
            assert!((0.0..1.0).contains(&u));
            s += f64::from(u);
            s2 += f64::from(u) * f64::from(u);
            let z = hash_normal(3, i % 317, i / 317);
            assert!(z.is_finite());
            g += f64::from(z);
            g2 += f64::from(z) * f64::from(z);
        }
        let nf = n as f64;
        assert!((s / nf - 0.5).abs() < 0.005);
        assert!((s2 / nf - (s / nf).powi(2) - 1.0 / 12.0).abs() < 0.002);
        assert!((g / nf).abs() < 0.015, "normal mean {}", g / nf);
        assert!(
            (g2 / nf - (g / nf).powi(2) - 1.0).abs() < 0.03,
            "normal var"
        );
        assert_eq!(hash_normal(1, 2, 3), hash_normal(1, 2, 3));
    }
}
