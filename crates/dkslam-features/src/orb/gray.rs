//! 8-bit images for ORB: the pyramid (the same sizes and area resampling as [`Pyramid`], in
//! fixed point) and the Gaussian blur before the BRIEF tests.
//!
//! [`Pyramid`]: crate::Pyramid

use image::GrayImage;

use crate::pyramid::{level_sizes, rebuild_levels, resample_taps, resize_factors, ResizePlan};

/// Fixed-point weights sum to `1 << WEIGHT_BITS`.
const WEIGHT_BITS: u32 = 8;
/// The 7-tap Gaussian of sigma 2 (OpenCV's ORB blurs with 7x7, sigma 2), summing to 256.
const GAUSS7: [u16; 7] = [18, 34, 49, 54, 49, 34, 18];

/// A grayscale 8-bit image, row-major.
pub(crate) type Gray = crate::pyramid::Image<u8>;

impl Gray {
    #[cfg(test)]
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
    #[cfg(test)]
    pub(crate) fn resized(&self, width: usize, height: usize) -> Self {
        let mut out = Self::default();
        Resize::plan((self.width, self.height), (width, height)).resample(
            self,
            &mut out,
            &mut Vec::new(),
        );
        out
    }

    /// Blurred by the separable 7-tap Gaussian of sigma 2, borders clamped. Each pass sums
    /// the symmetric taps in pairs in one sweep (vectorised over the row).
    #[cfg(test)]
    pub(crate) fn blurred(&self) -> Self {
        let mut out = Self::default();
        self.blurred_into(&mut Vec::new(), &mut out);
        out
    }

    /// [`Gray::blurred`] into `out`, with the horizontal pass in `tmp`: buffers the caller
    /// keeps, so that the blur of every level of every frame does not allocate (and fault in)
    /// two images.
    pub(crate) fn blurred_into(&self, tmp: &mut Vec<u8>, out: &mut Self) {
        let (w, h) = (self.width, self.height);
        out.width = w;
        out.height = h;
        out.data.clear();
        out.data.resize(w * h, 0);
        if w == 0 || h == 0 {
            return;
        }
        let [k3, k2, k1, k0, ..] = GAUSS7;
        let tap = |a: u8, b: u8, k: u16| k * (u16::from(a) + u16::from(b));
        // Horizontal: each row padded with copies of its end pixels.
        tmp.clear();
        tmp.resize(w * h, 0);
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
        for (y, dst) in out.data.chunks_exact_mut(w).enumerate() {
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
    }
}

/// Input pixels a horizontal sample reads at most, as one window (shrinking by less than 4).
const WINDOW: usize = 4;

/// Rounds a sum of two 8-bit-weighted passes back to 8 bits.
fn round_twice(s: u32) -> u8 {
    ((s + (1 << (2 * WEIGHT_BITS - 1))) >> (2 * WEIGHT_BITS)) as u8
}

/// The horizontal pass for any taps: each output sums its taps of `acc`.
fn horizontal_taps(taps: &[Vec<(u32, u16)>], acc: &[u16], out: &mut [u8]) {
    for (o, taps) in out.iter_mut().zip(taps) {
        let s: u32 = taps
            .iter()
            .map(|&(i, w)| u32::from(w) * u32::from(acc[i as usize]))
            .sum();
        *o = round_twice(s);
    }
}

/// The horizontal taps as one window of [`WINDOW`] neighbouring input pixels per output, from
/// `base`, with a weight for each (0 where the output does not read it): the same integer sums
/// as [`horizontal_taps`], with one bounds check and no index per tap.
#[derive(Clone, Debug)]
struct Windows {
    base: Vec<u32>,
    weights: Vec<[u16; WINDOW]>,
}

impl Windows {
    /// `None` when some output's taps span more than [`WINDOW`] pixels.
    fn new(taps: &[Vec<(u32, u16)>]) -> Option<Self> {
        let mut base = Vec::with_capacity(taps.len());
        let mut weights = Vec::with_capacity(taps.len());
        for t in taps {
            let b = t.iter().map(|&(i, _)| i).min().unwrap_or(0);
            let mut w = [0u16; WINDOW];
            for &(i, x) in t {
                *w.get_mut((i - b) as usize)? += x;
            }
            base.push(b);
            weights.push(w);
        }
        Some(Self { base, weights })
    }

    /// `acc` holds [`WINDOW`]` - 1` entries past the last input pixel (never weighted).
    fn apply(&self, acc: &[u16], out: &mut [u8]) {
        for ((o, &b), w) in out.iter_mut().zip(&self.base).zip(&self.weights) {
            let a = &acc[b as usize..b as usize + WINDOW];
            let s = u32::from(w[0]) * u32::from(a[0])
                + u32::from(w[1]) * u32::from(a[1])
                + u32::from(w[2]) * u32::from(a[2])
                + u32::from(w[3]) * u32::from(a[3]);
            *o = round_twice(s);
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

/// The taps of one resize from one image size to another, in fixed point, computed once and
/// reused for every frame of that size.
#[derive(Clone, Debug)]
struct Resize {
    from: (usize, usize),
    to: (usize, usize),
    /// The horizontal taps as windows, where they fit; otherwise `tx` tap by tap.
    windows: Option<Windows>,
    tx: Vec<Vec<(u32, u16)>>,
    ty: Vec<Vec<(u32, u16)>>,
}

impl ResizePlan<u8> for Resize {
    type Scratch = Vec<u16>;

    fn plan(from: (usize, usize), to: (usize, usize)) -> Self {
        let (sx, sy, shrink) = resize_factors(from, to);
        let tx = fixed_taps(resample_taps(to.0, from.0, sx, shrink));
        let windows = Windows::new(&tx);
        Self {
            from,
            to,
            tx: if windows.is_some() { Vec::new() } else { tx },
            windows,
            ty: fixed_taps(resample_taps(to.1, from.1, sy, shrink)),
        }
    }

    fn sizes(&self) -> ((usize, usize), (usize, usize)) {
        (self.from, self.to)
    }

    /// Resamples `img` (of size `from`) into `out`, with the vertical sums in `acc`.
    fn resample(&self, img: &Gray, out: &mut Gray, acc: &mut Vec<u16>) {
        let (width, height) = self.to;
        out.width = width;
        out.height = height;
        out.data.clear();
        out.data.resize(width * height, 0);
        // The vertical sums of a row, with room for a window read from the last pixel.
        acc.clear();
        acc.resize(img.width + WINDOW - 1, 0);
        for (row_out, taps) in out.data.chunks_exact_mut(width).zip(&self.ty) {
            acc[..img.width].fill(0);
            for &(i, w) in taps {
                let src = &img.data[i as usize * img.width..(i as usize + 1) * img.width];
                // At most 255 * 256 in all: no overflow.
                for (a, &v) in acc.iter_mut().zip(src) {
                    *a += w * u16::from(v);
                }
            }
            match &self.windows {
                Some(win) => win.apply(acc, row_out),
                None => horizontal_taps(&self.tx, acc, row_out),
            }
        }
    }
}

/// The ORB pyramid, kept from frame to frame: the levels' buffers and each level's resize
/// taps are reused while the image size stays the same (every frame of a sequence), so a
/// frame neither recomputes the taps nor allocates (and faults in) its levels again.
#[derive(Clone, Debug, Default)]
pub(crate) struct PyramidBuffers {
    levels: Vec<Gray>,
    scales: Vec<f32>,
    plans: Vec<Resize>,
    acc: Vec<u16>,
}

impl PyramidBuffers {
    /// Builds the pyramid of `img`: `levels` levels (at least 1), level `k` at `1 /
    /// scale_factor^k` of the image, each resampled from the one before, with the sizes of
    /// [`crate::Pyramid::new`] (levels under 16 pixels dropped). Returns the levels and
    /// their scales.
    pub(crate) fn build(
        &mut self,
        img: &GrayImage,
        levels: usize,
        scale_factor: f32,
    ) -> (&[Gray], &[f32]) {
        let (w, h) = (img.width() as usize, img.height() as usize);
        let (sizes, scales) = level_sizes(w, h, levels, scale_factor);
        self.scales = scales;
        rebuild_levels(
            &mut self.levels,
            &mut self.plans,
            &mut self.acc,
            &sizes,
            |data| {
                data.extend_from_slice(img.as_raw());
            },
        );
        (&self.levels, &self.scales)
    }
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
    fn the_windowed_horizontal_pass_equals_the_tap_by_tap_one() {
        // Widths and scale factors of ORB pyramids and beyond (a window covers shrinking by under 4).
        for (w_in, w_out) in [
            (1226usize, 1022usize),
            (100, 83),
            (61, 37),
            (40, 40),
            (50, 20),
            (50, 14),
            (30, 60),
        ] {
            let shrink = w_in > w_out;
            let taps = fixed_taps(resample_taps(
                w_out,
                w_in,
                w_in as f32 / w_out as f32,
                shrink,
            ));
            let win = Windows::new(&taps).expect("fits a window");
            let mut acc: Vec<u16> = (0..w_in).map(|i| ((i * 7919) % 65281) as u16).collect();
            let mut a = vec![0u8; w_out];
            horizontal_taps(&taps, &acc, &mut a);
            // The padding is read with weight 0: garbage there must not matter.
            acc.extend([u16::MAX; WINDOW - 1]);
            let mut b = vec![1u8; w_out];
            win.apply(&acc, &mut b);
            assert_eq!(a, b, "{w_in} -> {w_out}");
        }
        // Taps wider than a window fall back to the tap-by-tap pass.
        let wide = fixed_taps(resample_taps(10, 100, 10.0, true));
        assert!(Windows::new(&wide).is_none());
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
        let image = GrayImage::from_raw(100, 60, g.data.clone()).unwrap();
        let mut buffers = PyramidBuffers::default();
        let (levels, scales) = buffers.build(&image, 4, 1.2);
        // Each level as a resize of the one before.
        for k in 1..levels.len() {
            assert_eq!(
                levels[k],
                levels[k - 1].resized(levels[k].width, levels[k].height)
            );
        }
        let (levels, scales) = (levels.to_vec(), scales.to_vec());
        // Again, with the buffers and taps reused, then another size, then the first again.
        let other = GrayImage::from_raw(60, 100, g.data.clone()).unwrap();
        assert_eq!(buffers.build(&image, 4, 1.2).0, &levels[..]);
        let rotated = buffers.build(&other, 4, 1.2).0.to_vec();
        assert_eq!(rotated[0].data, g.data);
        assert_eq!((rotated[3].width, rotated[3].height), (35, 58));
        assert_eq!(buffers.build(&image, 3, 1.2).0, &levels[..3]);
        assert_eq!(buffers.build(&image, 4, 1.2).0, &levels[..]);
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
