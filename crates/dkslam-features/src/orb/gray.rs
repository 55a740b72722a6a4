//! 8-bit images for ORB: the pyramid (the same sizes and area resampling as [`Pyramid`], in
//! fixed point) and the Gaussian blur before the BRIEF tests.
//!
//! [`Pyramid`]: crate::Pyramid

use image::GrayImage;

use crate::pyramid::resample_taps;

/// Fixed-point weights sum to `1 << WEIGHT_BITS`.
const WEIGHT_BITS: u32 = 8;
/// The 7-tap Gaussian of sigma 2 (OpenCV's ORB blurs with 7x7, sigma 2), summing to 256.
const GAUSS7: [u16; 7] = [18, 34, 49, 54, 49, 34, 18];

/// A grayscale 8-bit image, row-major.
pub(crate) type Gray = crate::pyramid::Image<u8>;

impl Gray {
    pub(crate) fn from_image(img: &GrayImage) -> Self {
        Self {
            width: img.width() as usize,
            height: img.height() as usize,
            data: img.as_raw().clone(),
        }
    }

    /// Pixel `(x, y)`; the caller keeps it inside.
    #[cfg(test)]
    pub(crate) fn at(&self, x: usize, y: usize) -> u8 {
        self.data[y * self.width + x]
    }

    /// Resized to `width x height` with the taps of [`crate::ImageF32::resized`] (area
    /// resampling when shrinking: the mean of two bilinear samples a quarter of the step on
    /// either side of each pixel centre) in 8-bit fixed point: the vertical pass first, over
    /// whole rows, then the horizontal one. A bilinear pyramid (OpenCV's and ORB-SLAM's) costs
    /// a third less but was less accurate on KITTI (`docs/benchmarks.md`, "Keypoints").
    pub(crate) fn resized(&self, width: usize, height: usize) -> Self {
        let sx = self.width as f32 / width as f32;
        let sy = self.height as f32 / height as f32;
        let shrink = sx > 1.0 || sy > 1.0;
        // At most four taps a sample (scale factors up to 4), padded with weight 0.
        let tx: Vec<[(u32, u16); 4]> = fixed_taps(resample_taps(width, self.width, sx, shrink))
            .into_iter()
            .map(|t| std::array::from_fn(|k| t.get(k).copied().unwrap_or((t[0].0, 0))))
            .collect();
        let ty = fixed_taps(resample_taps(height, self.height, sy, shrink));
        let mut out = vec![0u8; width * height];
        let mut acc = vec![0u16; self.width];
        for (row_out, taps) in out.chunks_exact_mut(width).zip(&ty) {
            acc.fill(0);
            for &(i, w) in taps {
                let src = &self.data[i as usize * self.width..(i as usize + 1) * self.width];
                // At most 255 * 256 in all: no overflow.
                for (a, &v) in acc.iter_mut().zip(src) {
                    *a += w * u16::from(v);
                }
            }
            for (o, taps) in row_out.iter_mut().zip(&tx) {
                let s: u32 = taps
                    .iter()
                    .map(|&(i, w)| u32::from(w) * u32::from(acc[i as usize]))
                    .sum();
                *o = ((s + (1 << (2 * WEIGHT_BITS - 1))) >> (2 * WEIGHT_BITS)) as u8;
            }
        }
        Self {
            width,
            height,
            data: out,
        }
    }

    /// Blurred by the separable 7-tap Gaussian of sigma 2, borders clamped. Each pass sums
    /// the symmetric taps in pairs in one sweep (vectorised over the row).
    pub(crate) fn blurred(&self) -> Self {
        let (w, h) = (self.width, self.height);
        let mut out = vec![0u8; w * h];
        if w == 0 || h == 0 {
            return Self {
                width: w,
                height: h,
                data: out,
            };
        }
        let [k3, k2, k1, k0, ..] = GAUSS7;
        let tap = |a: u8, b: u8, k: u16| k * (u16::from(a) + u16::from(b));
        // Horizontal: each row padded with copies of its end pixels.
        let mut tmp = vec![0u8; w * h];
        let mut padded = vec![0u8; w + 6];
        for (row, dst) in self.data.chunks_exact(w).zip(tmp.chunks_exact_mut(w)) {
            padded[..3].fill(row[0]);
            padded[3..3 + w].copy_from_slice(row);
            padded[3 + w..].fill(row[w - 1]);
            let p = &padded[..];
            for (x, d) in dst.iter_mut().enumerate() {
                let s = tap(p[x], p[x + 6], k3)
                    + tap(p[x + 1], p[x + 5], k2)
                    + tap(p[x + 2], p[x + 4], k1)
                    + k0 * u16::from(p[x + 3]);
                *d = ((s + 128) >> 8) as u8;
            }
        }
        // Vertical: the rows above and below, clamped at the borders.
        let row = |y: usize| &tmp[y * w..(y + 1) * w];
        for (y, dst) in out.chunks_exact_mut(w).enumerate() {
            let r = |d: usize| row((y + d).saturating_sub(3).min(h - 1));
            let (r0, r1, r2, r3, r4, r5, r6) = (r(0), r(1), r(2), r(3), r(4), r(5), r(6));
            for (x, d) in dst.iter_mut().enumerate() {
                let s = tap(r0[x], r6[x], k3)
                    + tap(r1[x], r5[x], k2)
                    + tap(r2[x], r4[x], k1)
                    + k0 * u16::from(r3[x]);
                *d = ((s + 128) >> 8) as u8;
            }
        }
        Self {
            width: w,
            height: h,
            data: out,
        }
    }
}

/// Float taps to fixed point: weights rounded to `1 / 256`, the rounding error given to the
/// largest weight so that each output's weights sum to exactly 256.
fn fixed_taps(taps: Vec<Vec<(usize, f32)>>) -> Vec<Vec<(u32, u16)>> {
    let one = 1i32 << WEIGHT_BITS;
    taps.into_iter()
        .map(|t| {
            let mut q: Vec<(u32, i32)> = t
                .iter()
                .map(|&(i, w)| (i as u32, (w * one as f32).round() as i32))
                .collect();
            let err = one - q.iter().map(|&(_, w)| w).sum::<i32>();
            if let Some(big) = q.iter_mut().max_by_key(|(_, w)| *w) {
                big.1 += err;
            }
            // Taps on the same input pixel become one.
            let mut merged: Vec<(u32, u16)> = Vec::with_capacity(q.len());
            for (i, w) in q.into_iter().filter(|&(_, w)| w > 0) {
                match merged.iter_mut().find(|(j, _)| *j == i) {
                    Some(tap) => tap.1 += w as u16,
                    None => merged.push((i, w as u16)),
                }
            }
            merged
        })
        .collect()
}

/// The ORB pyramid: `levels` levels (at least 1), level `k` at `1 / scale_factor^k` of the
/// image, each resampled from the one before, with the sizes of [`crate::Pyramid::new`]
/// (levels under 16 pixels dropped). Returns the levels and their scales.
pub(crate) fn pyramid(img: Gray, levels: usize, scale_factor: f32) -> (Vec<Gray>, Vec<f32>) {
    let (w0, h0) = (img.width, img.height);
    let mut out = vec![img];
    let mut scales = vec![1.0f32];
    for k in 1..levels.max(1) {
        let s = scale_factor.powi(k as i32);
        let w = (w0 as f32 / s).round() as usize;
        let h = (h0 as f32 / s).round() as usize;
        if w < 16 || h < 16 {
            break;
        }
        let next = out[k - 1].resized(w, h);
        out.push(next);
        scales.push(s);
    }
    (out, scales)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ImageF32;

    fn test_image(w: usize, h: usize) -> Gray {
        Gray {
            width: w,
            height: h,
            data: (0..w * h).map(|i| ((i * 7919) % 251) as u8).collect(),
        }
    }

    #[test]
    fn the_fixed_point_resize_follows_the_float_one() {
        let g = test_image(61, 37);
        let f = ImageF32 {
            width: 61,
            height: 37,
            data: g.data.iter().map(|&v| f32::from(v) / 255.0).collect(),
        };
        for (w, h) in [(51usize, 31usize), (30, 18), (61, 37)] {
            let a = g.resized(w, h);
            let b = f.resized(w, h);
            let worst = a
                .data
                .iter()
                .zip(&b.data)
                .map(|(&x, &y)| (f32::from(x) - y * 255.0).abs())
                .fold(0.0f32, f32::max);
            // 8-bit weights and two roundings.
            assert!(worst <= 2.5, "{w}x{h}: off by {worst} gray levels");
        }
    }

    #[test]
    fn the_blur_keeps_flat_images_and_smooths_noise() {
        let flat = Gray {
            width: 20,
            height: 10,
            data: vec![77; 200],
        };
        assert_eq!(flat.blurred(), flat);
        let g = test_image(40, 30);
        let b = g.blurred();
        let var = |d: &[u8]| {
            let m = d.iter().map(|&v| f64::from(v)).sum::<f64>() / d.len() as f64;
            d.iter().map(|&v| (f64::from(v) - m).powi(2)).sum::<f64>() / d.len() as f64
        };
        assert!(var(&b.data) < 0.1 * var(&g.data));
    }

    #[test]
    fn pyramid_sizes_match_the_float_pyramid() {
        let g = test_image(100, 60);
        let (levels, scales) = pyramid(g.clone(), 4, 1.2);
        let f = crate::Pyramid::new(
            &ImageF32 {
                width: 100,
                height: 60,
                data: vec![0.0; 6000],
            },
            4,
            1.2,
        );
        assert_eq!(scales, f.scales);
        for (a, b) in levels.iter().zip(&f.levels) {
            assert_eq!((a.width, a.height), (b.width, b.height));
        }
    }
}
