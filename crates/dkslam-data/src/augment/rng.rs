//! A small seeded generator (SplitMix64) so that training data is reproducible.

/// SplitMix64 ([`dkslam_geom::rng::SplitMix64`]) with the integer and normal draws that the
/// committed training runs were made with (so that they resume bit for bit).
#[derive(Clone, Debug)]
pub struct Rng(dkslam_geom::rng::SplitMix64);

impl Rng {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Self {
        Self(dkslam_geom::rng::SplitMix64::new(seed))
    }

    /// The internal state: `Rng::new(r.state())` continues exactly where `r` is.
    pub fn state(&self) -> u64 {
        self.0.state()
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// Uniform in `[0, 1)`.
    pub fn uniform(&mut self) -> f64 {
        self.0.uniform()
    }

    /// Uniform in `[lo, hi)`.
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        self.0.range(lo, hi)
    }

    /// Uniform integer in `[0, n)` (0 for n = 0).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.uniform() * n as f64) as usize % n
        }
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// Normal with mean 0 and standard deviation `sigma`, truncated to `[-2 sigma, 2 sigma]`
    /// (SuperPoint's truncated normal).
    pub fn truncated_normal(&mut self, sigma: f64) -> f64 {
        loop {
            let v = self.normal();
            if v.abs() <= 2.0 {
                return v * sigma;
            }
        }
    }
}
