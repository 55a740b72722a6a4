//! Image pyramids and ORB-SLAM's per-level keypoint quotas.

use image::GrayImage;

/// A grayscale image, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Image<T> {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Pixels, row-major.
    pub data: Vec<T>,
}

/// An empty image (0 x 0), a buffer to resample or blur into.
impl<T> Default for Image<T> {
    fn default() -> Self {
        Self {
            width: 0,
            height: 0,
            data: Vec::new(),
        }
    }
}

/// A grayscale image of `f32` in `[0, 1]` (the network's input and pyramid).
pub type ImageF32 = Image<f32>;

impl ImageF32 {
    /// From an 8-bit image, scaled to `[0, 1]`.
    pub fn from_gray(img: &GrayImage) -> Self {
        Self {
            width: img.width() as usize,
            height: img.height() as usize,
            data: img.as_raw().iter().map(|&v| f32::from(v) / 255.0).collect(),
        }
    }

    /// Pixel `(x, y)`, clamped to the border.
    #[inline]
    pub fn at_clamped(&self, x: isize, y: isize) -> f32 {
        let xc = x.clamp(0, self.width as isize - 1) as usize;
        let yc = y.clamp(0, self.height as isize - 1) as usize;
        self.data[yc * self.width + xc]
    }

    /// Bilinear sample at `(x, y)` (pixel centres at integers), clamped to the border.
    pub fn bilinear(&self, x: f32, y: f32) -> f32 {
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let (xi, yi) = (x0 as isize, y0 as isize);
        if xi >= 0 && yi >= 0 && (xi as usize) + 1 < self.width && (yi as usize) + 1 < self.height {
            // inside: the four pixels without clamping (the same arithmetic)
            let i = yi as usize * self.width + xi as usize;
            let (a, b) = (self.data[i], self.data[i + 1]);
            let (c, d) = (self.data[i + self.width], self.data[i + self.width + 1]);
            return (a * (1.0 - fx) + b * fx) * (1.0 - fy) + (c * (1.0 - fx) + d * fx) * fy;
        }
        let a = self.at_clamped(xi, yi);
        let b = self.at_clamped(xi + 1, yi);
        let c = self.at_clamped(xi, yi + 1);
        let d = self.at_clamped(xi + 1, yi + 1);
        (a * (1.0 - fx) + b * fx) * (1.0 - fy) + (c * (1.0 - fx) + d * fx) * fy
    }

    /// Resized to `width x height`; when shrinking, each output pixel averages the input over its
    /// footprint (area resampling, so the pyramid does not alias): the mean of bilinear samples at
    /// `+-s/4` around the pixel centre along each axis. Separable, with precomputed taps.
    pub fn resized(&self, width: usize, height: usize) -> Self {
        let mut out = Self::default();
        ResizeF32::plan((self.width, self.height), (width, height)).resample(
            self,
            &mut out,
            &mut Vec::new(),
        );
        out
    }
}

/// The horizontal taps of a resize: fixed arrays where every sample has the same number (4
/// when shrinking, else 2), so that the sum unrolls (the same products added in the same order).
#[derive(Clone, Debug)]
enum HorizontalTaps {
    Four(Vec<[(usize, f32); 4]>),
    Two(Vec<[(usize, f32); 2]>),
    Any(Vec<Vec<(usize, f32)>>),
}

/// The taps of one resize from one size to another ([`Image::resized`]), computed once and
/// reused for every frame of that size.
#[derive(Clone, Debug)]
struct ResizeF32 {
    from: (usize, usize),
    to: (usize, usize),
    tx: HorizontalTaps,
    ty: Vec<Vec<(usize, f32)>>,
}

impl ResizePlan<f32> for ResizeF32 {
    type Scratch = Vec<f32>;

    fn plan(from: (usize, usize), to: (usize, usize)) -> Self {
        let (sx, sy, shrink) = resize_factors(from, to);
        let tx = resample_taps(to.0, from.0, sx, shrink);
        let tx = if let Some(t) = fixed::<4>(&tx) {
            HorizontalTaps::Four(t)
        } else if let Some(t) = fixed::<2>(&tx) {
            HorizontalTaps::Two(t)
        } else {
            HorizontalTaps::Any(tx)
        };
        Self {
            from,
            to,
            tx,
            ty: resample_taps(to.1, from.1, sy, shrink),
        }
    }

    fn sizes(&self) -> ((usize, usize), (usize, usize)) {
        (self.from, self.to)
    }

    /// Resamples `img` (of size `from`) into `out`: the horizontal pass over every input row
    /// into `tmp`, then the vertical pass.
    fn resample(&self, img: &ImageF32, out: &mut ImageF32, tmp: &mut Vec<f32>) {
        let (width, height) = self.to;
        tmp.clear();
        tmp.resize(width * img.height, 0.0);
        match &self.tx {
            HorizontalTaps::Four(t) => horizontal(&img.data, img.width, t, width, tmp),
            HorizontalTaps::Two(t) => horizontal(&img.data, img.width, t, width, tmp),
            HorizontalTaps::Any(t) => horizontal(&img.data, img.width, t, width, tmp),
        }
        out.width = width;
        out.height = height;
        out.data.clear();
        out.data.resize(width * height, 0.0);
        for (row_out, taps) in out.data.chunks_exact_mut(width).zip(&self.ty) {
            for &(i, w) in taps {
                let src = &tmp[i * width..(i + 1) * width];
                for (o, v) in row_out.iter_mut().zip(src) {
                    *o += v * w;
                }
            }
        }
    }
}

/// A [`Pyramid`] kept from frame to frame (the network extractor's): the levels' buffers, the
/// horizontal pass's buffer and each level's taps are reused while the image size stays the
/// same, so that a frame neither recomputes the taps nor allocates (and faults in) its levels
/// again. The levels are those of [`Pyramid::from_image`] of [`ImageF32::from_gray`].
#[derive(Clone, Default)]
pub(crate) struct PyramidBuffers {
    pyramid: Pyramid,
    plans: Vec<ResizeF32>,
    tmp: Vec<f32>,
}

impl std::fmt::Debug for PyramidBuffers {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PyramidBuffers")
            .field("levels", &self.pyramid.levels.len())
            .finish_non_exhaustive()
    }
}

impl PyramidBuffers {
    /// The pyramid of `img`, as [`Pyramid::from_image`] builds it.
    pub(crate) fn build(&mut self, img: &GrayImage, levels: usize, scale_factor: f32) -> &Pyramid {
        let (w, h) = (img.width() as usize, img.height() as usize);
        let (sizes, scales) = level_sizes(w, h, levels, scale_factor);
        self.pyramid.scales = scales;
        let (levels, plans, tmp) = (&mut self.pyramid.levels, &mut self.plans, &mut self.tmp);
        rebuild_levels(levels, plans, tmp, &sizes, |data| {
            data.extend(img.as_raw().iter().map(|&v| f32::from(v) / 255.0));
        });
        &self.pyramid
    }
}

/// The sizes of a pyramid's levels and their scales: level `k` at `1 / scale_factor^k` of
/// `width x height` (rounded), `levels` at most (at least 1), levels under 16 pixels dropped.
pub(crate) fn level_sizes(
    width: usize,
    height: usize,
    levels: usize,
    scale_factor: f32,
) -> (Vec<(usize, usize)>, Vec<f32>) {
    let mut sizes = vec![(width, height)];
    let mut scales = vec![1.0f32];
    for k in 1..levels.max(1) {
        let s = scale_factor.powi(k as i32);
        let w = (width as f32 / s).round() as usize;
        let h = (height as f32 / s).round() as usize;
        if w < 16 || h < 16 {
            break;
        }
        sizes.push((w, h));
        scales.push(s);
    }
    (sizes, scales)
}

/// The horizontal and vertical scale factors of a resize from `from` to `to`, and whether it
/// shrinks (area resampling) rather than enlarges (bilinear).
pub(crate) fn resize_factors(from: (usize, usize), to: (usize, usize)) -> (f32, f32, bool) {
    let sx = from.0 as f32 / to.0 as f32;
    let sy = from.1 as f32 / to.1 as f32;
    (sx, sy, sx > 1.0 || sy > 1.0)
}

/// A resize between two image sizes, prepared once (its taps) and applied frame after frame.
pub(crate) trait ResizePlan<T> {
    /// A buffer the resampling works in, shared by the levels.
    type Scratch: Default;
    /// The plan from `from` to `to`.
    fn plan(from: (usize, usize), to: (usize, usize)) -> Self;
    /// The sizes it was made for.
    fn sizes(&self) -> ((usize, usize), (usize, usize));
    /// Resamples `img` into `out` (reusing its buffer).
    fn resample(&self, img: &Image<T>, out: &mut Image<T>, scratch: &mut Self::Scratch);
}

/// Rebuilds the levels of a kept pyramid in place: `levels` becomes one image per size of
/// `sizes`, level 0 filled by `first` (its data cleared before), each other level resampled
/// from the one before through `plans[k - 1]`, kept while its sizes stay the same.
pub(crate) fn rebuild_levels<T, P: ResizePlan<T>>(
    levels: &mut Vec<Image<T>>,
    plans: &mut Vec<P>,
    scratch: &mut P::Scratch,
    sizes: &[(usize, usize)],
    first: impl FnOnce(&mut Vec<T>),
) {
    let n = sizes.len();
    levels.resize_with(n, Image::default);
    levels.truncate(n);
    let level0 = &mut levels[0];
    (level0.width, level0.height) = sizes[0];
    level0.data.clear();
    first(&mut level0.data);
    plans.truncate(n.saturating_sub(1));
    for k in 1..n {
        let want = (sizes[k - 1], sizes[k]);
        if plans.get(k - 1).map(ResizePlan::sizes) != Some(want) {
            plans.truncate(k - 1);
            plans.push(P::plan(want.0, want.1));
        }
        let (done, rest) = levels.split_at_mut(k);
        plans[k - 1].resample(&done[k - 1], &mut rest[0], scratch);
    }
}

/// The taps as arrays of `N`, when every sample has `N`.
fn fixed<const N: usize>(taps: &[Vec<(usize, f32)>]) -> Option<Vec<[(usize, f32); N]>> {
    taps.iter()
        .map(|t| <[(usize, f32); N]>::try_from(t.as_slice()).ok())
        .collect()
}

/// The horizontal pass of [`Image::resized`]: each row of `data` (`in_width` wide) resampled
/// through `taps` into a row of `tmp` (`out_width` wide).
fn horizontal<T: AsRef<[(usize, f32)]>>(
    data: &[f32],
    in_width: usize,
    taps: &[T],
    out_width: usize,
    tmp: &mut [f32],
) {
    for (row_in, row_out) in data
        .chunks_exact(in_width)
        .zip(tmp.chunks_exact_mut(out_width))
    {
        for (o, taps) in row_out.iter_mut().zip(taps) {
            *o = taps.as_ref().iter().map(|&(i, w)| row_in[i] * w).sum();
        }
    }
}

/// Taps `(input index, weight)` of each output sample along one axis: one bilinear sample at the
/// pixel centre, or (`area`) the mean of two at `+-max(s, 1)/4` around it; indices clamped.
pub(crate) fn resample_taps(
    out_len: usize,
    in_len: usize,
    s: f32,
    area: bool,
) -> Vec<Vec<(usize, f32)>> {
    let last = in_len.saturating_sub(1) as isize;
    (0..out_len)
        .map(|i| {
            let c = (i as f32 + 0.5) * s - 0.5;
            let offsets: &[f32] = if area { &[-0.25, 0.25] } else { &[0.0] };
            let n = offsets.len() as f32;
            let mut taps = Vec::with_capacity(2 * offsets.len());
            for o in offsets {
                let p = c + o * s.max(1.0);
                let p0 = p.floor();
                let f = p - p0;
                let i0 = (p0 as isize).clamp(0, last) as usize;
                let i1 = (p0 as isize + 1).clamp(0, last) as usize;
                taps.push((i0, (1.0 - f) / n));
                taps.push((i1, f / n));
            }
            taps
        })
        .collect()
}

/// An image pyramid: level `k` is level 0 scaled by `1 / scale_factor^k`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Pyramid {
    /// The levels, finest first.
    pub levels: Vec<ImageF32>,
    /// `scale_factor^k` for each level.
    pub scales: Vec<f32>,
}

impl Pyramid {
    /// Builds `levels` levels (at least 1); levels smaller than 16 pixels are dropped.
    pub fn new(img: &ImageF32, levels: usize, scale_factor: f32) -> Self {
        Self::from_image(img.clone(), levels, scale_factor)
    }

    /// [`Pyramid::new`] taking the image as level 0 without a copy.
    pub fn from_image(img: ImageF32, levels: usize, scale_factor: f32) -> Self {
        let (sizes, scales) = level_sizes(img.width, img.height, levels, scale_factor);
        let mut out = vec![img];
        for &(w, h) in &sizes[1..] {
            let next = out[out.len() - 1].resized(w, h);
            out.push(next);
        }
        Self {
            levels: out,
            scales,
        }
    }
}

/// ORB-SLAM's per-level quotas: `total` keypoints over `levels` levels in geometric proportion
/// `1 / scale_factor^k` (level 0 gets the most); the last level takes the remainder.
pub fn level_quotas(total: usize, levels: usize, scale_factor: f32) -> Vec<usize> {
    let levels = levels.max(1);
    let f = 1.0 / scale_factor as f64;
    let first = if (f - 1.0).abs() < 1e-12 {
        total as f64 / levels as f64
    } else {
        total as f64 * (1.0 - f) / (1.0 - f.powi(levels as i32))
    };
    let mut out = Vec::with_capacity(levels);
    let mut sum = 0usize;
    for k in 0..levels - 1 {
        let n = (first * f.powi(k as i32)).round() as usize;
        let n = n.min(total - sum);
        out.push(n);
        sum += n;
    }
    out.push(total - sum);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Keypoint;

    #[test]
    fn the_kept_pyramid_equals_a_fresh_one_frame_after_frame() {
        let image = |w: u32, h: u32, k: u32| {
            GrayImage::from_fn(w, h, |x, y| {
                image::Luma([((x * 31 + y * 17 + k * 7) % 251) as u8])
            })
        };
        let fresh =
            |img: &GrayImage, levels| Pyramid::from_image(ImageF32::from_gray(img), levels, 1.2);
        let mut kept = PyramidBuffers::default();
        // Frames of one size (the taps reused), then another size, fewer levels, and back.
        for (w, h, levels, k) in [
            (90, 50, 5, 0),
            (90, 50, 5, 1),
            (50, 90, 5, 2),
            (90, 50, 3, 3),
            (90, 50, 5, 4),
        ] {
            let img = image(w, h, k);
            assert_eq!(
                kept.build(&img, levels, 1.2),
                &fresh(&img, levels),
                "{w}x{h}, {levels} levels"
            );
        }
    }

    /// A keypoint's level-0 position is where its level pixel's value came from: on a ramp
    /// (which the resampling keeps linear away from the borders) the value at a level's pixel
    /// is the ramp's at the position [`Keypoint::at_level`] gives, at every level of sizes that
    /// round (KITTI's 1226 x 370 and EuRoC's 752 x 480). With `scale_factor^k` in place of the
    /// level's own factors the lowest rows of level 7 land 0.9 px off.
    #[test]
    fn keypoint_positions_follow_the_levels_rounded_sizes() {
        for (w, h) in [(1226u32, 370u32), (752, 480), (250, 250)] {
            // Exact integers in x (mod 256 would break the ramp, so x over 250 columns only)
            // and in y, as two images.
            for vertical in [false, true] {
                let img = GrayImage::from_fn(w, h, |x, y| {
                    let v = if vertical { y } else { x };
                    image::Luma([v.min(250) as u8])
                });
                let mut kept = PyramidBuffers::default();
                let pyramid = kept.build(&img, 8, 1.2);
                for (level, (lv, &scale)) in pyramid.levels.iter().zip(&pyramid.scales).enumerate()
                {
                    let (fx, fy, _) =
                        resize_factors((w as usize, h as usize), (lv.width, lv.height));
                    for (x, y) in [
                        (2, 2),
                        (lv.width / 2, lv.height / 2),
                        (lv.width - 3, lv.height - 3),
                    ] {
                        let kp = Keypoint::at_level(
                            x as u32,
                            y as u32,
                            level,
                            scale,
                            (fx, fy),
                            1.0,
                            None,
                        );
                        let truth = if vertical { kp.y } else { kp.x };
                        if truth > 248.0 {
                            continue; // past the ramp's clamp
                        }
                        let got = lv.data[y * lv.width + x] * 255.0;
                        assert!(
                            (got - truth).abs() < 0.02,
                            "{w}x{h} level {level} ({x}, {y}), {}: value {got} at position {truth}",
                            if vertical { "y" } else { "x" }
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn the_fixed_tap_pass_is_the_generic_pass_bit_for_bit() {
        let (w, h) = (37, 5);
        let data: Vec<f32> = (0..w * h)
            .map(|i| ((i * 7919) % 251) as f32 / 251.0)
            .collect();
        // shrinking (4 taps), enlarging (2 taps)
        for (ow, taps) in [(23, 4), (51, 2)] {
            let s = w as f32 / ow as f32;
            let tx = resample_taps(ow, w, s, s > 1.0);
            assert!(tx.iter().all(|t| t.len() == taps));
            assert!(fixed::<3>(&tx).is_none());
            let mut generic = vec![0.0f32; ow * h];
            horizontal(&data, w, &tx, ow, &mut generic);
            let mut unrolled = vec![0.0f32; ow * h];
            match taps {
                4 => horizontal(&data, w, &fixed::<4>(&tx).unwrap(), ow, &mut unrolled),
                _ => horizontal(&data, w, &fixed::<2>(&tx).unwrap(), ow, &mut unrolled),
            }
            assert!(unrolled
                .iter()
                .zip(&generic)
                .all(|(a, b)| a.to_bits() == b.to_bits()));
        }
    }

    #[test]
    fn quotas_sum_and_decrease() {
        for (total, levels, f) in [(3000, 3, 1.2), (1000, 8, 1.2), (7, 3, 2.0), (100, 1, 1.2)] {
            let q = level_quotas(total, levels, f);
            assert_eq!(q.len(), levels);
            assert_eq!(q.iter().sum::<usize>(), total);
            for w in q.windows(2).take(levels.saturating_sub(2)) {
                assert!(w[0] >= w[1], "{q:?}");
            }
        }
        // 3000 over 3 levels at 1.2: 3000 * (1 - 1/1.2) / (1 - 1/1.2^3) = 1186.8, then x 1/1.2.
        assert_eq!(level_quotas(3000, 3, 1.2), vec![1187, 989, 824]);
    }

    #[test]
    fn separable_resize_equals_four_bilinear_taps() {
        let (w, h) = (37usize, 23usize);
        let data: Vec<f32> = (0..w * h)
            .map(|i| ((i * 7919) % 101) as f32 / 100.0)
            .collect();
        let img = ImageF32 {
            width: w,
            height: h,
            data,
        };
        for (ow, oh) in [(30usize, 19usize), (18, 11), (37, 23), (50, 30)] {
            let r = img.resized(ow, oh);
            let (sx, sy) = (w as f32 / ow as f32, h as f32 / oh as f32);
            for y in 0..oh {
                for x in 0..ow {
                    let cx = (x as f32 + 0.5) * sx - 0.5;
                    let cy = (y as f32 + 0.5) * sy - 0.5;
                    let want = if sx <= 1.0 && sy <= 1.0 {
                        img.bilinear(cx, cy)
                    } else {
                        let (dx, dy) = (0.25 * sx.max(1.0), 0.25 * sy.max(1.0));
                        0.25 * (img.bilinear(cx - dx, cy - dy)
                            + img.bilinear(cx + dx, cy - dy)
                            + img.bilinear(cx - dx, cy + dy)
                            + img.bilinear(cx + dx, cy + dy))
                    };
                    assert!(
                        (r.data[y * ow + x] - want).abs() < 1e-5,
                        "{ow}x{oh} at {x},{y}"
                    );
                }
            }
        }
    }

    #[test]
    fn pyramid_sizes_and_mean_are_kept() {
        let w = 100;
        let h = 60;
        let data: Vec<f32> = (0..w * h)
            .map(|i| ((i % w) as f32 * 0.1).sin() * 0.5 + 0.5)
            .collect();
        let img = ImageF32 {
            width: w,
            height: h,
            data,
        };
        let p = Pyramid::new(&img, 3, 1.2);
        assert_eq!(p.levels.len(), 3);
        assert_eq!((p.levels[1].width, p.levels[1].height), (83, 50));
        assert_eq!((p.levels[2].width, p.levels[2].height), (69, 42));
        let mean = |i: &ImageF32| i.data.iter().sum::<f32>() / i.data.len() as f32;
        assert!((mean(&p.levels[0]) - mean(&p.levels[2])).abs() < 0.02);
    }
}
