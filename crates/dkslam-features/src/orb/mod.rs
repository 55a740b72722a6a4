//! The handcrafted baseline: ORB (FAST-9 corners, intensity-centroid orientation, rotated BRIEF
//! with 256 tests) on the same pyramid sizes, quotas and even spread as the network, behind the
//! same [`FeatureExtractor`] trait. Float descriptors are not produced.
//!
//! Everything runs on 8-bit images, as OpenCV's and ORB-SLAM's ORB do: the pyramid in fixed
//! point (module `gray`), FAST a SIMD vector of pixels at a time (module `fast`), integer
//! moments for the orientation, and the BRIEF tests on the nearest pixels of a 7-tap Gaussian
//! blur. The measured times against OpenCV are in `docs/benchmarks.md` ("Keypoints").

mod fast;
mod gray;

use image::GrayImage;

use crate::detect::{distribute, nms_ranked_in};
use crate::extractor::{ExtractorConfig, FeatureExtractor, StageTimes, Stopwatch};
use crate::pyramid::{level_quotas, resize_factors};
use crate::{Descriptor256, DescriptorBits, FeatureError, Features, Keypoint, Result};
use gray::Gray;

/// FAST intensity threshold, gray levels (ORB-SLAM's initial threshold).
pub const FAST_THRESHOLD: u8 = 20;
/// Fallback FAST threshold for levels where the first finds too few (ORB-SLAM's minimum).
pub const FAST_MIN_THRESHOLD: u8 = 7;
/// Half size of the orientation and descriptor patch (ORB: 31x31).
pub const HALF_PATCH: i32 = 15;
/// Seed of the BRIEF sampling pattern.
pub const BRIEF_SEED: u64 = 0x0B_2E1F;

/// The ORB extractor.
#[derive(Clone, Debug)]
pub struct OrbExtractor {
    config: ExtractorConfig,
    pattern: Box<FixedPattern>,
    patch: Box<PatchWeights>,
    /// Buffers kept from level to level and frame to frame (boxed: the extractor stays small).
    buffers: Box<Buffers>,
}

/// The extractor's reused buffers: the pyramid's levels and taps, the NMS mask, and the blur's
/// pass and result.
#[derive(Clone, Default)]
struct Buffers {
    pyramid: gray::PyramidBuffers,
    taken: Vec<bool>,
    blur_tmp: Vec<u8>,
    smooth: Gray,
}

impl std::fmt::Debug for Buffers {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Buffers").finish_non_exhaustive()
    }
}

impl OrbExtractor {
    /// An ORB extractor with the shared configuration (its `threshold` is not used: FAST has its
    /// own, [`FAST_THRESHOLD`]).
    ///
    /// # Errors
    /// [`FeatureError::Config`] for a bad configuration.
    pub fn new(config: ExtractorConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            config,
            pattern: Box::new(FixedPattern::new(&brief_pattern(BRIEF_SEED))),
            patch: Box::new(PatchWeights::new()),
            buffers: Box::default(),
        })
    }
}

/// 256 point pairs inside the patch, Gaussian (sigma = patch / 5, BRIEF's G II), clamped to the
/// circle of radius `HALF_PATCH - 2` so that every rotation stays inside the patch.
fn brief_pattern(seed: u64) -> Vec<[(f32, f32); 2]> {
    let mut rng = dkslam_base::rng::SplitMix64::new(seed);
    let mut next = move || rng.uniform();
    let sigma = (2 * HALF_PATCH + 1) as f64 / 5.0;
    let r_max = (HALF_PATCH - 2) as f64;
    let mut gauss = move || {
        let u1 = next().max(1e-300);
        let u2 = next();
        let r = (-2.0 * u1.ln()).sqrt() * sigma;
        let (sn, cs) = (std::f64::consts::TAU * u2).sin_cos();
        let (x, y) = (r * cs, r * sn);
        let n = (x * x + y * y).sqrt();
        if n > r_max {
            ((x / n * r_max) as f32, (y / n * r_max) as f32)
        } else {
            (x as f32, y as f32)
        }
    };
    (0..Descriptor256::BITS)
        .map(|_| [gauss(), gauss()])
        .collect()
}

/// Width of a row of the orientation patch.
const PATCH: usize = 2 * HALF_PATCH as usize + 1;

/// `umax[dy]`: the largest `|dx|` with `dx^2 + dy^2 <= HALF_PATCH^2`, for `dy` in
/// `0..=HALF_PATCH` (the rows of the circular patch).
fn patch_rows() -> [i32; HALF_PATCH as usize + 1] {
    let r2 = HALF_PATCH * HALF_PATCH;
    std::array::from_fn(|dy| {
        let dy = dy as i32;
        (0..=HALF_PATCH)
            .rev()
            .find(|dx| dx * dx + dy * dy <= r2)
            .unwrap_or(0)
    })
}

/// The circular patch as weights over whole rows of `PATCH` pixels, so that each row of the
/// orientation sums vectorises: per row, `dx` inside the disc (0 outside) and 1 inside.
#[derive(Clone, Debug)]
struct PatchWeights {
    dx: [[i32; PATCH]; PATCH],
    inside: [[i32; PATCH]; PATCH],
}

impl PatchWeights {
    fn new() -> Self {
        let umax = patch_rows();
        let mut dx = [[0i32; PATCH]; PATCH];
        let mut inside = [[0i32; PATCH]; PATCH];
        for (r, (dxr, inr)) in dx.iter_mut().zip(inside.iter_mut()).enumerate() {
            let u = umax[(r as i32 - HALF_PATCH).unsigned_abs() as usize];
            for (k, (d, i)) in dxr.iter_mut().zip(inr.iter_mut()).enumerate() {
                let x = k as i32 - HALF_PATCH;
                if x.abs() <= u {
                    *d = x;
                    *i = 1;
                }
            }
        }
        Self { dx, inside }
    }
}

/// Orientation by the intensity centroid of the circular patch around `(x, y)`, which the
/// caller keeps `HALF_PATCH` pixels inside the image.
fn orientation(img: &Gray, x: usize, y: usize, patch: &PatchWeights) -> f32 {
    let w = img.width;
    let (mut m01, mut m10) = (0i32, 0i32);
    let half = HALF_PATCH as usize;
    for (r, (dxr, inr)) in patch.dx.iter().zip(&patch.inside).enumerate() {
        let start = (y + r - half) * w + x - half;
        let row: &[u8; PATCH] = img.data[start..start + PATCH]
            .try_into()
            .expect("a patch row");
        let (mut s10, mut s) = (0i32, 0i32);
        for ((&v, &d), &i) in row.iter().zip(dxr).zip(inr) {
            s10 += d * i32::from(v);
            s += i * i32::from(v);
        }
        m10 += s10;
        m01 += (r as i32 - HALF_PATCH) * s;
    }
    (m01 as f32).atan2(m10 as f32)
}

/// Fixed-point scale of the BRIEF pattern coordinates.
const PATTERN_ONE: f32 = 64.0;
/// Fixed-point scale of the rotation.
const ROTATION_ONE: f32 = 4096.0;
/// Bits to drop after rotating a pattern point (`PATTERN_ONE * ROTATION_ONE`).
const ROTATED_SHIFT: u32 = 18;

/// The BRIEF pattern in fixed point (`PATTERN_ONE` per pixel), one array a coordinate, so that
/// rotating it vectorises.
#[derive(Clone, Debug)]
struct FixedPattern {
    /// x of the first and of the second point of each test, then y of both.
    coords: [[i32; 256]; 4],
}

impl FixedPattern {
    fn new(pattern: &[[(f32, f32); 2]]) -> Self {
        let mut coords = [[0i32; 256]; 4];
        for (i, [a, b]) in pattern.iter().enumerate().take(256) {
            for (c, v) in coords.iter_mut().zip([a.0, b.0, a.1, b.1]) {
                c[i] = (v * PATTERN_ONE).round() as i32;
            }
        }
        Self { coords }
    }
}

/// The 256 BRIEF tests around `(x, y)` at `angle`, on the nearest pixels of the blurred level:
/// the pattern is rotated in fixed point and rounded to whole pixels (it stays `HALF_PATCH - 2`
/// pixels from the centre; the caller keeps the patch inside the image).
fn brief(smooth: &Gray, pattern: &FixedPattern, x: usize, y: usize, angle: f32) -> Descriptor256 {
    let (sn, cs) = angle.sin_cos();
    let (sn, cs) = (
        (sn * ROTATION_ONE).round() as i32,
        (cs * ROTATION_ONE).round() as i32,
    );
    let w = smooth.width as i32;
    let half = 1i32 << (ROTATED_SHIFT - 1);
    // Offsets of both points of every test from the centre pixel.
    let [ax, bx, ay, by] = &pattern.coords;
    let rotate = |px: &[i32; 256], py: &[i32; 256], out: &mut [i32; 256]| {
        for ((o, &u), &v) in out.iter_mut().zip(px).zip(py) {
            let dx = (cs * u - sn * v + half) >> ROTATED_SHIFT;
            let dy = (sn * u + cs * v + half) >> ROTATED_SHIFT;
            *o = dy * w + dx;
        }
    };
    let (mut oa, mut ob) = ([0i32; 256], [0i32; 256]);
    rotate(ax, ay, &mut oa);
    rotate(bx, by, &mut ob);
    let centre = (y * smooth.width + x) as isize;
    let at = |o: i32| smooth.data[centre.wrapping_add(o as isize) as usize];
    let mut d: Descriptor256 = [0u64; 4];
    for (word, (ca, cb)) in d
        .iter_mut()
        .zip(oa.chunks_exact(64).zip(ob.chunks_exact(64)))
    {
        for (bit, (&a, &b)) in ca.iter().zip(cb).enumerate() {
            *word |= u64::from(at(a) < at(b)) << bit;
        }
    }
    d
}

impl OrbExtractor {
    /// [`FeatureExtractor::extract`], with the time of each stage (benchmarks: `cargo xtask
    /// bench features`).
    ///
    /// # Errors
    /// [`FeatureError::Image`] for an image too small for the patch and border.
    pub fn extract_timed(&mut self, image: &GrayImage) -> Result<(Features, StageTimes)> {
        let cfg = self.config;
        let border = cfg.border.max(HALF_PATCH as usize + 1);
        let min = 2 * border + 1;
        if (image.width() as usize) < min || (image.height() as usize) < min {
            return Err(FeatureError::Image(format!(
                "{}x{} is too small for ORB (at least {min}x{min})",
                image.width(),
                image.height()
            )));
        }
        let mut watch = Stopwatch::start();
        let Self {
            pattern,
            patch,
            buffers,
            ..
        } = self;
        let Buffers {
            pyramid,
            taken,
            blur_tmp,
            smooth,
        } = &mut **buffers;
        let (levels, scales) = pyramid.build(image, cfg.levels, cfg.scale_factor);
        watch.lap("pyramid");
        let quotas = level_quotas(cfg.max_keypoints, levels.len(), cfg.scale_factor);
        let mut out = Features::default();
        let level0 = (image.width() as usize, image.height() as usize);
        for (level, (img, &scale)) in levels.iter().zip(scales).enumerate() {
            let (w, h) = (img.width, img.height);
            let (fx, fy, _) = resize_factors(level0, (w, h));
            if w < min || h < min {
                continue;
            }
            let mut cands = Vec::new();
            fast::detect(img, border, FAST_THRESHOLD, &mut cands);
            if cands.len() < quotas[level] {
                cands.clear();
                fast::detect(img, border, FAST_MIN_THRESHOLD, &mut cands);
            }
            watch.lap("FAST");
            let kept = nms_ranked_in(fast::rank(cands), cfg.nms_radius.max(1), w, h, taken);
            watch.lap("NMS");
            let chosen = distribute(&kept, quotas[level], cfg.cell_px, w, h);
            watch.lap("spread");
            if chosen.is_empty() {
                continue;
            }
            img.blurred_into(blur_tmp, smooth);
            watch.lap("blur");
            for c in &chosen {
                let (x, y) = (c.x as usize, c.y as usize);
                let angle = orientation(img, x, y, patch);
                out.binary.push(brief(smooth, pattern, x, y, angle));
                out.keypoints.push(Keypoint::at_level(
                    c.x,
                    c.y,
                    level,
                    scale,
                    (fx, fy),
                    c.score,
                    Some(angle),
                ));
            }
            watch.lap("orientation + BRIEF");
        }
        Ok((out, watch.finish()))
    }
}

impl FeatureExtractor for OrbExtractor {
    fn extract(&mut self, image: &GrayImage) -> Result<Features> {
        Ok(self.extract_timed(image)?.0)
    }

    fn name(&self) -> String {
        "orb".into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn img(w: u32, h: u32, f: impl Fn(u32, u32) -> u8) -> GrayImage {
        GrayImage::from_fn(w, h, |x, y| image::Luma([f(x, y)]))
    }

    #[test]
    fn fast_finds_the_corners_of_a_square() {
        let g = img(120, 100, |x, y| {
            if (40..80).contains(&x) && (30..70).contains(&y) {
                200
            } else {
                40
            }
        });
        let mut orb = OrbExtractor::new(ExtractorConfig {
            levels: 1,
            max_keypoints: 50,
            ..ExtractorConfig::default()
        })
        .unwrap();
        let f = orb.extract(&g).unwrap();
        assert!(!f.is_empty());
        for corner in [(40.0, 30.0), (79.0, 30.0), (40.0, 69.0), (79.0, 69.0)] {
            let near = f
                .keypoints
                .iter()
                .any(|k| (k.x - corner.0).abs() <= 2.0 && (k.y - corner.1).abs() <= 2.0);
            assert!(
                near,
                "no keypoint near {corner:?}: {:?}",
                f.keypoints.iter().map(|k| (k.x, k.y)).collect::<Vec<_>>()
            );
        }
        // Straight edges are not corners.
        assert!(f
            .keypoints
            .iter()
            .all(|k| !((50.0..70.0).contains(&k.x) && (k.y - 30.0).abs() < 2.0)));
    }

    #[test]
    fn the_patch_rows_make_a_disc() {
        let umax = patch_rows();
        assert_eq!(umax[0], HALF_PATCH);
        assert_eq!(umax[HALF_PATCH as usize], 0);
        for (dy, &u) in umax.iter().enumerate() {
            let dy = dy as i32;
            assert!(u * u + dy * dy <= HALF_PATCH * HALF_PATCH);
            assert!((u + 1) * (u + 1) + dy * dy > HALF_PATCH * HALF_PATCH);
        }
    }

    #[test]
    fn orientation_sums_the_disc() {
        let g = Gray::from_image(&img(50, 40, |x, y| ((x * 37 + y * 91 + x * y) % 251) as u8));
        let patch = PatchWeights::new();
        let (x, y) = (24i32, 19i32);
        let (mut m01, mut m10) = (0i64, 0i64);
        for dy in -HALF_PATCH..=HALF_PATCH {
            for dx in -HALF_PATCH..=HALF_PATCH {
                if dx * dx + dy * dy <= HALF_PATCH * HALF_PATCH {
                    let v = i64::from(g.data[((y + dy) * 50 + x + dx) as usize]);
                    m10 += i64::from(dx) * v;
                    m01 += i64::from(dy) * v;
                }
            }
        }
        let want = (m01 as f32).atan2(m10 as f32);
        assert_eq!(orientation(&g, x as usize, y as usize, &patch), want);
    }

    #[test]
    fn orientation_points_to_the_bright_side() {
        // Brighter to the right: angle 0; brighter below: +pi/2 (y down).
        let right = Gray::from_image(&img(41, 41, |x, _| (x * 5) as u8));
        let below = Gray::from_image(&img(41, 41, |_, y| (y * 5) as u8));
        let patch = PatchWeights::new();
        assert!(orientation(&right, 20, 20, &patch).abs() < 1e-3);
        let a = orientation(&below, 20, 20, &patch);
        assert!((a - std::f32::consts::FRAC_PI_2).abs() < 1e-3, "{a}");
    }

    #[test]
    fn descriptors_are_rotation_invariant() {
        // A textured blob and its 90-degree rotation give close descriptors at the same point.
        let tex = |x: i32, y: i32| -> u8 {
            let (dx, dy) = (x as f32 - 60.0, y as f32 - 60.0);
            let v = (dx * 0.21).sin() * (dy * 0.13).cos() * 80.0
                + (dx * dy * 0.01).sin() * 40.0
                + 128.0;
            if dx * dx + dy * dy < 900.0 {
                v as u8
            } else {
                128
            }
        };
        let a = img(121, 121, |x, y| tex(x as i32, y as i32));
        let b = img(121, 121, |x, y| tex(y as i32, 120 - x as i32));
        let orb = OrbExtractor::new(ExtractorConfig::default()).unwrap();
        let patch = PatchWeights::new();
        let describe = |g: &GrayImage| {
            let gray = Gray::from_image(g);
            let angle = orientation(&gray, 60, 60, &patch);
            brief(&gray.blurred(), &orb.pattern, 60, 60, angle)
        };
        let (da, db) = (describe(&a), describe(&b));
        assert!(
            da.hamming(&db) < 40,
            "rotated copy differs by {} bits",
            da.hamming(&db)
        );
        let unrelated = describe(&img(121, 121, |x, y| tex(x as i32 + 17, y as i32 - 9)));
        assert!(da.hamming(&unrelated) > da.hamming(&db));
    }
}
