//! The handcrafted baseline: ORB (FAST-9 corners, intensity-centroid orientation, rotated BRIEF
//! with 256 tests) on the same pyramid, quotas and even spread as the network, behind the same
//! [`FeatureExtractor`] trait. Float descriptors are not produced.

use image::GrayImage;

use crate::detect::{distribute, nms, Candidate};
use crate::extractor::{ExtractorConfig, FeatureExtractor};
use crate::pyramid::{level_quotas, ImageF32, Pyramid};
use crate::{Descriptor256, DescriptorBits, FeatureError, Features, Keypoint, Result};

/// FAST intensity threshold, gray levels (ORB-SLAM's initial threshold).
pub const FAST_THRESHOLD: f32 = 20.0;
/// Fallback FAST threshold for cells where the first finds nothing (ORB-SLAM's minimum).
pub const FAST_MIN_THRESHOLD: f32 = 7.0;
/// Half size of the orientation and descriptor patch (ORB: 31x31).
pub const HALF_PATCH: i32 = 15;
/// Standard deviation of the pre-smoothing before the BRIEF tests, pixels.
pub const BRIEF_SIGMA: f32 = 2.0;
/// Seed of the BRIEF sampling pattern.
pub const BRIEF_SEED: u64 = 0x0B_2E1F;

/// The 16 offsets of the Bresenham circle of radius 3, in order around the circle.
const CIRCLE: [(i32, i32); 16] = [
    (0, -3),
    (1, -3),
    (2, -2),
    (3, -1),
    (3, 0),
    (3, 1),
    (2, 2),
    (1, 3),
    (0, 3),
    (-1, 3),
    (-2, 2),
    (-3, 1),
    (-3, 0),
    (-3, -1),
    (-2, -2),
    (-1, -3),
];

/// The ORB extractor.
#[derive(Clone, Debug)]
pub struct OrbExtractor {
    config: ExtractorConfig,
    pattern: Vec<[(f32, f32); 2]>,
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
            pattern: brief_pattern(BRIEF_SEED),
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

/// Separable Gaussian blur (kernel radius 3 sigma, borders clamped). Each pass adds the taps
/// in kernel order over a whole row at once (vectorisable; the sums are the same as tap by tap
/// per pixel).
fn blur(img: &ImageF32, sigma: f32) -> ImageF32 {
    let r = (3.0 * sigma).ceil() as usize;
    let k: Vec<f32> = (-(r as i32)..=r as i32)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let norm: f32 = k.iter().sum();
    let (w, h) = (img.width, img.height);
    let mut tmp = vec![0.0f32; w * h];
    if w == 0 || h == 0 {
        return ImageF32 {
            width: w,
            height: h,
            data: tmp,
        };
    }
    // Horizontal: a row padded with copies of its end pixels.
    let mut padded = vec![0.0f32; w + 2 * r];
    for (row, out) in img.data.chunks_exact(w).zip(tmp.chunks_exact_mut(w)) {
        padded[..r].fill(row[0]);
        padded[r..r + w].copy_from_slice(row);
        padded[r + w..].fill(row[w - 1]);
        for (j, &kv) in k.iter().enumerate() {
            for (o, &v) in out.iter_mut().zip(&padded[j..j + w]) {
                *o += kv * v;
            }
        }
        out.iter_mut().for_each(|o| *o /= norm);
    }
    // Vertical: the rows above and below, clamped at the borders.
    let mut out = vec![0.0f32; w * h];
    for (y, acc) in out.chunks_exact_mut(w).enumerate() {
        for (j, &kv) in k.iter().enumerate() {
            let src = (y + j).saturating_sub(r).min(h - 1);
            for (o, &v) in acc.iter_mut().zip(&tmp[src * w..(src + 1) * w]) {
                *o += kv * v;
            }
        }
        acc.iter_mut().for_each(|o| *o /= norm);
    }
    ImageF32 {
        width: w,
        height: h,
        data: out,
    }
}

/// FAST-9 score at `(x, y)` (values in gray levels): the sum of `|I(c) - I(p)| - t` over the
/// circle pixels beyond the threshold, when at least 9 contiguous ones are all brighter or all
/// darker; `None` otherwise.
fn fast9(img: &ImageF32, x: usize, y: usize, t: f32) -> Option<f32> {
    let w = img.width;
    let p = img.data[y * w + x];
    let at = |i: usize| {
        let (dx, dy) = CIRCLE[i];
        img.data[(y as i32 + dy) as usize * w + (x as i32 + dx) as usize]
    };
    // Quick tests: an arc of 9 holds pixel 0 or pixel 8, and at least two of the four
    // compass points.
    let (top, bottom) = (at(0), at(8));
    if (top - p).abs() <= t && (bottom - p).abs() <= t {
        return None;
    }
    let compass = [top, at(4), bottom, at(12)];
    let bright = compass.iter().filter(|&&v| v > p + t).count();
    let dark = compass.iter().filter(|&&v| v < p - t).count();
    if bright < 2 && dark < 2 {
        return None;
    }
    let vals: [f32; 16] = std::array::from_fn(at);
    for sign in [1.0f32, -1.0] {
        let mut run = 0;
        let mut best = 0;
        for i in 0..32 {
            if sign * (vals[i % 16] - p) > t {
                run += 1;
                best = best.max(run);
            } else {
                run = 0;
            }
        }
        if best >= 9 {
            let score = vals.iter().map(|v| (sign * (v - p) - t).max(0.0)).sum();
            return Some(score);
        }
    }
    None
}

/// Orientation by the intensity centroid of the circular patch.
fn orientation(img: &ImageF32, x: usize, y: usize) -> f32 {
    let (mut m01, mut m10) = (0.0f32, 0.0f32);
    let r2 = HALF_PATCH * HALF_PATCH;
    for dy in -HALF_PATCH..=HALF_PATCH {
        for dx in -HALF_PATCH..=HALF_PATCH {
            if dx * dx + dy * dy > r2 {
                continue;
            }
            let v = img.data[(y as i32 + dy) as usize * img.width + (x as i32 + dx) as usize];
            m10 += dx as f32 * v;
            m01 += dy as f32 * v;
        }
    }
    m01.atan2(m10)
}

impl FeatureExtractor for OrbExtractor {
    fn extract(&mut self, image: &GrayImage) -> Result<Features> {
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
        let pyramid = Pyramid::new(&ImageF32::from_gray(image), cfg.levels, cfg.scale_factor);
        let quotas = level_quotas(cfg.max_keypoints, pyramid.levels.len(), cfg.scale_factor);
        let mut out = Features::default();
        for (level, (img, &scale)) in pyramid.levels.iter().zip(&pyramid.scales).enumerate() {
            let (w, h) = (img.width, img.height);
            if w < min || h < min {
                continue;
            }
            let gray = ImageF32 {
                width: w,
                height: h,
                data: img.data.iter().map(|v| v * 255.0).collect(),
            };
            let detect = |t: f32| -> Vec<Candidate> {
                let mut c = Vec::new();
                for y in border..h - border {
                    for x in border..w - border {
                        if let Some(s) = fast9(&gray, x, y, t) {
                            c.push(Candidate {
                                x: x as u32,
                                y: y as u32,
                                score: s,
                            });
                        }
                    }
                }
                c
            };
            let mut cands = detect(FAST_THRESHOLD);
            if cands.len() < quotas[level] {
                cands = detect(FAST_MIN_THRESHOLD);
            }
            let kept = nms(cands, cfg.nms_radius.max(1), w, h);
            let chosen = distribute(&kept, quotas[level], cfg.cell_px, w, h);
            let smooth = blur(&gray, BRIEF_SIGMA);
            for c in &chosen {
                let (x, y) = (c.x as usize, c.y as usize);
                let angle = orientation(&gray, x, y);
                let (sn, cs) = angle.sin_cos();
                let mut d: Descriptor256 = [0u64; 4];
                for (i, [a, b]) in self.pattern.iter().enumerate() {
                    let rot = |p: (f32, f32)| {
                        (
                            x as f32 + cs * p.0 - sn * p.1,
                            y as f32 + sn * p.0 + cs * p.1,
                        )
                    };
                    let (ax, ay) = rot(*a);
                    let (bx, by) = rot(*b);
                    if smooth.bilinear(ax, ay) < smooth.bilinear(bx, by) {
                        d.set_bit(i, true);
                    }
                }
                out.keypoints.push(Keypoint::at_level(
                    c.x,
                    c.y,
                    level,
                    scale,
                    c.score,
                    Some(angle),
                ));
                out.binary.push(d);
            }
        }
        Ok(out)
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
        let describe = |g: &GrayImage| {
            let gray = ImageF32 {
                width: 121,
                height: 121,
                data: ImageF32::from_gray(g)
                    .data
                    .iter()
                    .map(|v| v * 255.0)
                    .collect(),
            };
            let smooth = blur(&gray, BRIEF_SIGMA);
            let angle = orientation(&gray, 60, 60);
            let (sn, cs) = angle.sin_cos();
            let mut d: Descriptor256 = [0u64; 4];
            for (i, [p, q]) in orb.pattern.iter().enumerate() {
                let rot = |p: (f32, f32)| (60.0 + cs * p.0 - sn * p.1, 60.0 + sn * p.0 + cs * p.1);
                let (ax, ay) = rot(*p);
                let (bx, by) = rot(*q);
                d.set_bit(i, smooth.bilinear(ax, ay) < smooth.bilinear(bx, by));
            }
            d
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
