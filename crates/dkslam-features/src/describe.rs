//! Descriptors from the network's coarse descriptor map.

use crate::descriptor::{
    divide_by_norm, l2_normalize, Descriptor256, DescriptorBits, DESCRIPTOR_DIM,
};
use crate::detect::CELL;

/// Samples the coarse descriptor map (`[dim, hc, wc]`, channel-major) at a level pixel
/// `(x, y)` bilinearly and L2-normalises the result into `out` (`dim` values).
///
/// Coarse cell `(i, j)` describes the pixels `8i..8i+8 x 8j..8j+8`, so its centre is at pixel
/// `(8j + 3.5, 8i + 3.5)`; positions between centres interpolate, positions beyond the outer
/// centres clamp.
pub fn sample_descriptor(
    desc: &[f32],
    dim: usize,
    hc: usize,
    wc: usize,
    x: f32,
    y: f32,
    out: &mut [f32],
) {
    let taps = Taps::at(hc, wc, x, y);
    let plane = hc * wc;
    for (c, o) in out.iter_mut().enumerate().take(dim) {
        *o = taps.sample(&desc[c * plane..(c + 1) * plane]);
    }
    l2_normalize(&mut out[..dim]);
}

/// The float and binary descriptors at level pixels `points`: the samples of
/// [`sample_descriptor`], computed a channel at a time over all points (each channel's plane
/// stays in cache; the arithmetic is the same, so the values are identical).
pub fn describe(
    desc: &[f32],
    hc: usize,
    wc: usize,
    points: &[(f32, f32)],
) -> (Vec<f32>, Vec<Descriptor256>) {
    let (mut floats, mut bins) = (Vec::new(), Vec::new());
    describe_into(desc, hc, wc, points, &mut floats, &mut bins);
    (floats, bins)
}

/// [`describe`], appending to `floats` (`DESCRIPTOR_DIM` values a point) and `bins`.
pub fn describe_into(
    desc: &[f32],
    hc: usize,
    wc: usize,
    points: &[(f32, f32)],
    floats: &mut Vec<f32>,
    bins: &mut Vec<Descriptor256>,
) {
    let plane = hc * wc;
    let base = floats.len();
    floats.resize(base + points.len() * DESCRIPTOR_DIM, 0.0);
    let rows = &mut floats[base..];
    if points.is_empty() || plane == 0 || desc.len() < DESCRIPTOR_DIM * plane {
        // What `sample_descriptor` does for each point (it panics on a short map too).
        for (out, &(x, y)) in rows.chunks_exact_mut(DESCRIPTOR_DIM).zip(points) {
            sample_descriptor(desc, DESCRIPTOR_DIM, hc, wc, x, y, out);
        }
    } else {
        let taps: Vec<Taps> = points
            .iter()
            .map(|&(x, y)| Taps::at(hc, wc, x, y))
            .collect();
        // The points in the order of their cells, so that the gather walks each plane from
        // its start to its end (the hardware prefetcher follows that; in the points' order the
        // reads jump around a plane that is not in cache yet, and wait on memory).
        let mut order: Vec<u32> = (0..taps.len() as u32).collect();
        order.sort_unstable_by_key(|&i| taps[i as usize].index[0]);
        // Each point's sum of squares grows with its channels, in channel order: the sum
        // `l2_normalize` forms, term by term, but the points' sums are independent (no chain
        // of 256 dependent adds per point).
        let mut squares = vec![0.0f32; points.len()];
        for (c, p) in desc.chunks_exact(plane).take(DESCRIPTOR_DIM).enumerate() {
            for &i in &order {
                let i = i as usize;
                let v = taps[i].sample(p);
                rows[i * DESCRIPTOR_DIM + c] = v;
                squares[i] += v * v;
            }
        }
        for (out, &sq) in rows.chunks_exact_mut(DESCRIPTOR_DIM).zip(&squares) {
            divide_by_norm(out, sq);
        }
    }
    bins.extend(
        floats[base..]
            .chunks_exact(DESCRIPTOR_DIM)
            .map(Descriptor256::from_signs),
    );
}

/// The four cells and weights of a bilinear sample of the coarse map.
struct Taps {
    index: [usize; 4],
    weight: [f32; 4],
}

impl Taps {
    /// As [`sample_descriptor`] places a level pixel `(x, y)` on the coarse grid.
    fn at(hc: usize, wc: usize, x: f32, y: f32) -> Self {
        let half = (CELL as f32 - 1.0) / 2.0;
        let gx = ((x - half) / CELL as f32).clamp(0.0, (wc - 1) as f32);
        let gy = ((y - half) / CELL as f32).clamp(0.0, (hc - 1) as f32);
        let (x0, y0) = (gx.floor() as usize, gy.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(wc - 1), (y0 + 1).min(hc - 1));
        let (fx, fy) = (gx - x0 as f32, gy - y0 as f32);
        Self {
            index: [y0 * wc + x0, y0 * wc + x1, y1 * wc + x0, y1 * wc + x1],
            weight: [
                (1.0 - fx) * (1.0 - fy),
                fx * (1.0 - fy),
                (1.0 - fx) * fy,
                fx * fy,
            ],
        }
    }

    /// The sample of one channel's plane, summed in [`sample_descriptor`]'s order.
    #[inline]
    fn sample(&self, plane: &[f32]) -> f32 {
        let [i00, i10, i01, i11] = self.index;
        let [w00, w10, w01, w11] = self.weight;
        plane[i00] * w00 + plane[i10] * w10 + plane[i01] * w01 + plane[i11] * w11
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_channel_order_gives_the_samples_bit_for_bit() {
        let (hc, wc) = (5, 7);
        let plane = hc * wc;
        let desc: Vec<f32> = (0..DESCRIPTOR_DIM * plane)
            .map(|i| (((i * 7919) % 101) as f32 - 50.0) / 17.0)
            .collect();
        let pts = [
            (3.5, 3.5),
            (10.2, 12.9),
            (-5.0, 100.0),
            (55.0, 37.3),
            (20.0, 1.0),
        ];
        let (f, _) = describe(&desc, hc, wc, &pts);
        for (i, &(x, y)) in pts.iter().enumerate() {
            let mut want = vec![0.0f32; DESCRIPTOR_DIM];
            sample_descriptor(&desc, DESCRIPTOR_DIM, hc, wc, x, y, &mut want);
            let got = &f[i * DESCRIPTOR_DIM..(i + 1) * DESCRIPTOR_DIM];
            assert!(got
                .iter()
                .zip(&want)
                .all(|(a, b)| a.to_bits() == b.to_bits()));
        }
    }

    #[test]
    fn descriptors_are_unit_and_binary_follows_signs() {
        let (hc, wc) = (3, 4);
        let plane = hc * wc;
        let desc: Vec<f32> = (0..DESCRIPTOR_DIM * plane)
            .map(|i| ((i * 7919) % 13) as f32 - 6.0)
            .collect();
        let pts = [(3.5, 3.5), (10.0, 12.0), (-5.0, 100.0), (31.0, 23.0)];
        let (f, b) = describe(&desc, hc, wc, &pts);
        for i in 0..pts.len() {
            let v = &f[i * DESCRIPTOR_DIM..(i + 1) * DESCRIPTOR_DIM];
            let n: f32 = v.iter().map(|x| x * x).sum::<f32>().sqrt();
            assert!((n - 1.0).abs() < 1e-5);
            assert_eq!(b[i], Descriptor256::from_signs(v));
        }
        // At a cell centre the sample is that cell's vector (normalised).
        let v0: Vec<f32> = (0..DESCRIPTOR_DIM).map(|c| desc[c * plane]).collect();
        let n0 = v0.iter().map(|x| x * x).sum::<f32>().sqrt();
        for c in 0..DESCRIPTOR_DIM {
            assert!((f[c] - v0[c] / n0).abs() < 1e-5);
        }
    }
}
