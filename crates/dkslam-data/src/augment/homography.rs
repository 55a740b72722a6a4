//! Homography sampling as in SuperPoint (perspective, scale, rotation and translation within
//! bounds) for homographic adaptation and for the warped pairs of the losses.
//!
//! A sample is a quadrilateral `Q` inside the source image; the warped image shows `Q` stretched
//! over its whole frame, so `H` maps `Q` onto the warped image's corners. Because `Q` stays inside
//! the source image (SuperPoint's `allow_artifacts = false`), every pixel of the warped image sees
//! source pixels.

use dkslam_geom::homography::{homography_from_points, map_point};
use dkslam_geom::{Matrix3, Vector2};

use super::rng::Rng;

/// Bounds of the sampled warps (SuperPoint's defaults in its homographic adaptation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HomographyParams {
    /// Side of the initial centred patch as a fraction of the image (0 < r <= 1).
    pub patch_ratio: f64,
    /// Standard deviation of the perspective displacement of the corners, fraction of the patch.
    pub perspective: f64,
    /// Standard deviation of the scale change (the scale is `1 + truncated normal`).
    pub scaling: f64,
    /// Largest rotation, radians.
    pub max_angle: f64,
    /// Allow translation within the space left inside the image.
    pub translation: bool,
    /// Tries for a scale and a rotation that keep the quad inside the image.
    pub tries: usize,
}

impl Default for HomographyParams {
    fn default() -> Self {
        Self {
            patch_ratio: 0.85,
            perspective: 0.2,
            scaling: 0.2,
            max_angle: std::f64::consts::FRAC_PI_2 * 0.5,
            translation: true,
            tries: 50,
        }
    }
}

/// A sampled warp: the quad in the source image and `H` (source pixels to warped pixels).
#[derive(Clone, Debug, PartialEq)]
pub struct SampledHomography {
    /// Corners of the quad in the source image (top-left, top-right, bottom-right, bottom-left).
    pub quad: [Vector2<f64>; 4],
    /// `warped ~ h * source`.
    pub h: Matrix3<f64>,
}

fn inside(q: &[Vector2<f64>; 4], w: f64, h: f64) -> bool {
    q.iter()
        .all(|p| p.x >= 0.0 && p.y >= 0.0 && p.x <= w && p.y <= h)
}

fn transform(q: &[Vector2<f64>; 4], f: impl Fn(Vector2<f64>) -> Vector2<f64>) -> [Vector2<f64>; 4] {
    [f(q[0]), f(q[1]), f(q[2]), f(q[3])]
}

/// Samples a homography for a `width x height` image.
///
/// Returns `None` for an image smaller than 2x2 or invalid parameters.
pub fn sample_homography(
    width: u32,
    height: u32,
    p: &HomographyParams,
    rng: &mut Rng,
) -> Option<SampledHomography> {
    if width < 2 || height < 2 || !(p.patch_ratio > 0.0 && p.patch_ratio <= 1.0) {
        return None;
    }
    let (w, h) = (width as f64, height as f64);
    let (mx, my) = (
        (1.0 - p.patch_ratio) / 2.0 * w,
        (1.0 - p.patch_ratio) / 2.0 * h,
    );
    let mut q = [
        Vector2::new(mx, my),
        Vector2::new(w - mx, my),
        Vector2::new(w - mx, h - my),
        Vector2::new(mx, h - my),
    ];
    // Perspective: move the left and right edges' corners vertically and the top and bottom
    // edges' corners horizontally, bounded so the quad stays inside the image.
    if p.perspective > 0.0 {
        let (pw, ph) = (p.patch_ratio * w, p.patch_ratio * h);
        let dy_l = p_clamp(rng.truncated_normal(p.perspective) * ph, my);
        let dy_r = p_clamp(rng.truncated_normal(p.perspective) * ph, my);
        let dx_t = p_clamp(rng.truncated_normal(p.perspective) * pw, mx);
        let dx_b = p_clamp(rng.truncated_normal(p.perspective) * pw, mx);
        q[0] += Vector2::new(dx_t, dy_l);
        q[3] += Vector2::new(dx_b, -dy_l);
        q[1] += Vector2::new(-dx_t, dy_r);
        q[2] += Vector2::new(-dx_b, -dy_r);
    }
    let centre = (q[0] + q[1] + q[2] + q[3]) / 4.0;
    // Scale about the centre; keep the first sample that fits.
    if p.scaling > 0.0 {
        for _ in 0..p.tries {
            let s = 1.0 + rng.truncated_normal(p.scaling);
            let cand = transform(&q, |v| centre + (v - centre) * s);
            if s > 0.0 && inside(&cand, w, h) {
                q = cand;
                break;
            }
        }
    }
    // Translation within the space left.
    if p.translation {
        let min_x = q.iter().map(|v| v.x).fold(f64::INFINITY, f64::min);
        let max_x = q.iter().map(|v| v.x).fold(f64::NEG_INFINITY, f64::max);
        let min_y = q.iter().map(|v| v.y).fold(f64::INFINITY, f64::min);
        let max_y = q.iter().map(|v| v.y).fold(f64::NEG_INFINITY, f64::max);
        let tx = rng.range(-min_x, w - max_x);
        let ty = rng.range(-min_y, h - max_y);
        q = transform(&q, |v| v + Vector2::new(tx, ty));
    }
    // Rotation about the quad's centre.
    if p.max_angle > 0.0 {
        let c = (q[0] + q[1] + q[2] + q[3]) / 4.0;
        for _ in 0..p.tries {
            let a = rng.range(-p.max_angle, p.max_angle);
            let (sn, cs) = a.sin_cos();
            let cand = transform(&q, |v| {
                let d = v - c;
                c + Vector2::new(cs * d.x - sn * d.y, sn * d.x + cs * d.y)
            });
            if inside(&cand, w, h) {
                q = cand;
                break;
            }
        }
    }
    let frame = [
        Vector2::new(0.0, 0.0),
        Vector2::new(w, 0.0),
        Vector2::new(w, h),
        Vector2::new(0.0, h),
    ];
    let hm = homography_from_points(&q, &frame).ok()?;
    Some(SampledHomography { quad: q, h: hm })
}

fn p_clamp(v: f64, bound: f64) -> f64 {
    v.clamp(-bound, bound)
}

/// Maps keypoints through `h`, keeping those that land inside a `width x height` image
/// (with their indices).
pub fn warp_points(
    h: &Matrix3<f64>,
    points: &[Vector2<f64>],
    width: u32,
    height: u32,
) -> Vec<(usize, Vector2<f64>)> {
    points
        .iter()
        .enumerate()
        .filter_map(|(i, p)| {
            let q = map_point(h, p)?;
            (q.x >= 0.0 && q.y >= 0.0 && q.x <= (width - 1) as f64 && q.y <= (height - 1) as f64)
                .then_some((i, q))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::{any, prop_assert, proptest, ProptestConfig};

    proptest! {
        #![proptest_config(ProptestConfig { cases: 200, failure_persistence: None, ..ProptestConfig::default() })]

        #[test]
        fn samples_stay_in_bounds_and_map_consistently(seed in any::<u64>(), w in 16u32..1300, h in 16u32..800) {
            let mut rng = Rng::new(seed);
            let s = sample_homography(w, h, &HomographyParams::default(), &mut rng).unwrap();
            let (wf, hf) = (w as f64, h as f64);
            // The quad is inside the source image.
            for c in &s.quad {
                prop_assert!(c.x >= -1e-9 && c.y >= -1e-9 && c.x <= wf + 1e-9 && c.y <= hf + 1e-9, "{c:?}");
            }
            // H maps the quad onto the warped frame's corners...
            let frame = [(0.0, 0.0), (wf, 0.0), (wf, hf), (0.0, hf)];
            for (c, f) in s.quad.iter().zip(frame) {
                let m = map_point(&s.h, c).unwrap();
                prop_assert!((m - Vector2::new(f.0, f.1)).norm() < 1e-6 * (wf + hf));
            }
            // ...so every warped pixel comes from inside the source image, and H^-1 H = id.
            let hinv = s.h.try_inverse().unwrap();
            for k in 0..20 {
                let p = Vector2::new(wf * ((k * 7) % 20) as f64 / 19.0, hf * ((k * 13) % 20) as f64 / 19.0);
                let src = map_point(&hinv, &p).unwrap();
                prop_assert!(src.x >= -1e-6 * wf && src.y >= -1e-6 * hf && src.x <= wf * (1.0 + 1e-6) && src.y <= hf * (1.0 + 1e-6));
                let back = map_point(&s.h, &src).unwrap();
                prop_assert!((back - p).norm() < 1e-6 * (wf + hf));
            }
        }
    }

    #[test]
    fn sampling_is_deterministic_and_varied() {
        let a =
            sample_homography(320, 240, &HomographyParams::default(), &mut Rng::new(3)).unwrap();
        let b =
            sample_homography(320, 240, &HomographyParams::default(), &mut Rng::new(3)).unwrap();
        let c =
            sample_homography(320, 240, &HomographyParams::default(), &mut Rng::new(4)).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert!(
            sample_homography(1, 240, &HomographyParams::default(), &mut Rng::new(3)).is_none()
        );
        // With every perturbation off, H is the plain zoom of the centred patch.
        let p = HomographyParams {
            perspective: 0.0,
            scaling: 0.0,
            max_angle: 0.0,
            translation: false,
            ..HomographyParams::default()
        };
        let z = sample_homography(200, 100, &p, &mut Rng::new(1)).unwrap();
        let centre = map_point(&z.h, &Vector2::new(100.0, 50.0)).unwrap();
        assert!((centre - Vector2::new(100.0, 50.0)).norm() < 1e-9);
        assert!((z.h[(0, 0)] - 1.0 / 0.85).abs() < 1e-9);
    }

    #[test]
    fn warped_points_outside_the_image_are_dropped() {
        let h = Matrix3::new(1.0, 0.0, 50.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        let pts = [Vector2::new(10.0, 10.0), Vector2::new(90.0, 10.0)];
        let w = warp_points(&h, &pts, 100, 100);
        assert_eq!(w.len(), 1);
        assert_eq!(w[0].0, 0);
        assert!((w[0].1 - Vector2::new(60.0, 10.0)).norm() < 1e-12);
    }
}
