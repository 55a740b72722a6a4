//! A seeded, sequence-like stream of binary descriptors for tests and benchmarks.
//!
//! Each image carries a fraction of the previous image's descriptors with a few random bit
//! flips (features tracked from frame to frame) and draws the rest at random (new features).
//! With revisits enabled, images `i` with `i >= period` and `i % period < length` revisit image
//! `i % period` of the first lap: they take `revisit_fraction` of its descriptors (with the same
//! bit noise) and fill up with new ones, so they form a loop with every earlier visit of the
//! same place (and noise does not compound from lap to lap).
//!
//! The stream records the lineage of every descriptor (the random draw it descends from), so
//! [`Stream::shared_fraction`] gives the exact ground truth of how much two images have in
//! common — including the images right after a revisit, which still see the revisited place.

use crate::hamming::Rng;

/// Parameters of [`Stream`] (defaults: the stream, 1000 descriptors, 70 % carried with
/// 8 flipped bits, a revisit of 50 images every 300).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StreamSpec {
    /// Descriptors per image (default 1000).
    pub descriptors: usize,
    /// Fraction carried from the previous image (default 0.7).
    pub carried: f64,
    /// Bits flipped in each carried or revisited descriptor (default 8).
    pub flips: u32,
    /// Revisits: `(period, length)` (default `Some((300, 50))`).
    pub revisits: Option<(usize, usize)>,
    /// Fraction of a revisited image's descriptors that reappear (default 0.6).
    pub revisit_fraction: f64,
    /// Seed (default 1).
    pub seed: u64,
}

impl Default for StreamSpec {
    fn default() -> Self {
        Self {
            descriptors: 1000,
            carried: 0.7,
            flips: 8,
            revisits: Some((300, 50)),
            revisit_fraction: 0.6,
            seed: 1,
        }
    }
}

/// The stream: an iterator over images (`Vec<[u64; 4]>`).
#[derive(Clone, Debug)]
pub struct Stream {
    spec: StreamSpec,
    rng: Rng,
    history: Vec<Vec<[u64; 4]>>,
    /// per image: the lineage of each descriptor
    lineage: Vec<Vec<u32>>,
    /// per image: the lineages, sorted
    sorted_lineage: Vec<Vec<u32>>,
    next_lineage: u32,
}

impl Stream {
    /// A stream from `spec`.
    pub fn new(spec: StreamSpec) -> Self {
        Self {
            spec,
            rng: Rng::new(spec.seed),
            history: Vec::new(),
            lineage: Vec::new(),
            sorted_lineage: Vec::new(),
            next_lineage: 0,
        }
    }

    /// The fraction of image `i`'s descriptors that descend from the same draws as some
    /// descriptor of image `j` (both already generated; 0 otherwise).
    pub fn shared_fraction(&self, i: usize, j: usize) -> f64 {
        let (Some(a), Some(b)) = (self.sorted_lineage.get(i), self.sorted_lineage.get(j)) else {
            return 0.0;
        };
        let (mut x, mut y, mut common) = (0, 0, 0);
        while x < a.len() && y < b.len() {
            match a[x].cmp(&b[y]) {
                std::cmp::Ordering::Less => x += 1,
                std::cmp::Ordering::Greater => y += 1,
                std::cmp::Ordering::Equal => {
                    common += 1;
                    x += 1;
                    y += 1;
                }
            }
        }
        common as f64 / a.len().max(1) as f64
    }

    /// For image `i`, the first-lap image it revisits, if any.
    pub fn revisit_of(spec: &StreamSpec, i: usize) -> Option<usize> {
        let (period, length) = spec.revisits?;
        (period > 0 && i >= period && i % period < length).then(|| i % period)
    }

    fn noisy(&mut self, d: &[u64; 4]) -> [u64; 4] {
        let mut out = *d;
        for _ in 0..self.spec.flips {
            let b = self.rng.below(256);
            out[b / 64] ^= 1u64 << (b % 64);
        }
        out
    }

    fn random(&mut self) -> [u64; 4] {
        [
            self.rng.next_u64(),
            self.rng.next_u64(),
            self.rng.next_u64(),
            self.rng.next_u64(),
        ]
    }
}

impl Iterator for Stream {
    type Item = Vec<[u64; 4]>;

    fn next(&mut self) -> Option<Vec<[u64; 4]>> {
        let i = self.history.len();
        let n = self.spec.descriptors;
        let (source, fraction) = match Stream::revisit_of(&self.spec, i) {
            Some(j) => (Some(j), self.spec.revisit_fraction),
            None => (i.checked_sub(1), self.spec.carried),
        };
        let mut img = Vec::with_capacity(n);
        let mut lin = Vec::with_capacity(n);
        if let Some(j) = source {
            let keep = ((n as f64) * fraction).round() as usize;
            let src = self.history[j].clone();
            // a random subset of the source image's descriptors
            let mut idx: Vec<usize> = (0..src.len()).collect();
            for k in 0..keep.min(src.len()) {
                let r = k + self.rng.below(src.len() - k);
                idx.swap(k, r);
                let d = self.noisy(&src[idx[k]]);
                img.push(d);
                lin.push(self.lineage[j][idx[k]]);
            }
        }
        while img.len() < n {
            let d = self.random();
            img.push(d);
            lin.push(self.next_lineage);
            self.next_lineage += 1;
        }
        let mut sorted = lin.clone();
        sorted.sort_unstable();
        self.history.push(img.clone());
        self.lineage.push(lin);
        self.sorted_lineage.push(sorted);
        Some(img)
    }
}

/// Encodes images of 256-bit descriptors as a plain file: `DKDESC01`, the image count (u32 LE),
/// then per image its descriptor count (u32 LE) and the descriptors (4 u64 LE each). Used to
/// time the database on descriptors from real images
/// (`cargo run --release -p dkslam-bow --example bench_bow -- --descriptor-file FILE`).
pub fn encode_descriptor_file(images: &[Vec<[u64; 4]>]) -> Vec<u8> {
    let mut out = b"DKDESC01".to_vec();
    out.extend_from_slice(&(images.len() as u32).to_le_bytes());
    for img in images {
        out.extend_from_slice(&(img.len() as u32).to_le_bytes());
        for d in img {
            for v in d {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
    }
    out
}

/// Decodes [`encode_descriptor_file`]; `None` when the bytes are not such a file.
pub fn decode_descriptor_file(bytes: &[u8]) -> Option<Vec<Vec<[u64; 4]>>> {
    let rest = bytes.strip_prefix(b"DKDESC01")?;
    let mut pos = 0usize;
    let u32_at = |pos: &mut usize| -> Option<u32> {
        let b = rest.get(*pos..*pos + 4)?;
        *pos += 4;
        Some(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    };
    let n = u32_at(&mut pos)? as usize;
    let mut images = Vec::with_capacity(n.min(1 << 20));
    for _ in 0..n {
        let k = u32_at(&mut pos)? as usize;
        let end = pos.checked_add(k.checked_mul(32)?)?;
        let chunk = rest.get(pos..end)?;
        let img = chunk
            .chunks_exact(32)
            .map(|c| {
                let mut d = [0u64; 4];
                for (i, v) in d.iter_mut().enumerate() {
                    let mut a = [0u8; 8];
                    a.copy_from_slice(&c[i * 8..i * 8 + 8]);
                    *v = u64::from_le_bytes(a);
                }
                d
            })
            .collect();
        images.push(img);
        pos = end;
    }
    (pos == rest.len()).then_some(images)
}
