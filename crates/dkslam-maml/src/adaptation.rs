//! Homographic adaptation (SuperPoint): run a detector on many homographic warps of an image,
//! map every response map back onto the image and average, so the pseudo-labels are those a
//! detector finds consistently under viewpoint change.

use dkslam_geom::homography::map_point;
use dkslam_geom::Vector2;

pub use dkslam_data::augment::Map;

use crate::homography::{sample_homography, HomographyParams};
use crate::rng::Rng;

/// Averages `detector` over the image and `warps` homographic warps of it (sampled with
/// `params` from `rng`), each response map brought back into the image frame. Pixels are
/// averaged over the warps that see them.
pub fn homographic_adaptation(
    image: &Map,
    warps: usize,
    params: &HomographyParams,
    rng: &mut Rng,
    mut detector: impl FnMut(&Map) -> Map,
) -> Map {
    let (w, h) = (image.width, image.height);
    let base = detector(image);
    let mut sum = base.data.clone();
    let mut count = vec![1u32; w * h];
    for _ in 0..warps {
        let Some(s) = sample_homography(w as u32, h as u32, params, rng) else {
            break;
        };
        let Some(warped) = image.warped(&s.h) else {
            continue;
        };
        let response = detector(&warped);
        for y in 0..h {
            for x in 0..w {
                let q = map_point(&s.h, &Vector2::new(x as f64, y as f64));
                if let Some(v) = q.and_then(|q| response.bilinear(q.x, q.y)) {
                    sum[y * w + x] += v;
                    count[y * w + x] += 1;
                }
            }
        }
    }
    Map {
        width: w,
        height: h,
        data: sum.iter().zip(&count).map(|(s, c)| s / *c as f32).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dkslam_geom::Matrix3;

    fn smooth(w: usize, h: usize) -> Map {
        let data = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                0.5 + 0.3 * (x * 0.05).sin() * (y * 0.07).cos()
            })
            .collect();
        Map {
            width: w,
            height: h,
            data,
        }
    }

    #[test]
    fn an_equivariant_detector_gives_back_its_own_response() {
        // The "detector" returns the image itself: warping and unwarping must undo each other.
        let img = smooth(96, 72);
        let out = homographic_adaptation(
            &img,
            10,
            &HomographyParams::default(),
            &mut Rng::new(2),
            |m| m.clone(),
        );
        let err = out
            .data
            .iter()
            .zip(&img.data)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(err < 0.02, "max error {err}");
    }

    #[test]
    fn averaging_over_warps_suppresses_inconsistent_responses() {
        // A detector that answers with noise that does not follow the image: the average of
        // 15 warps has a much smaller spread than one response.
        let img = smooth(64, 48);
        let mut noise = Rng::new(9);
        let mut detector = |m: &Map| Map {
            width: m.width,
            height: m.height,
            data: (0..m.data.len()).map(|_| noise.normal() as f32).collect(),
        };
        let single = detector(&img);
        let avg = homographic_adaptation(
            &img,
            15,
            &HomographyParams::default(),
            &mut Rng::new(3),
            detector,
        );
        let var = |m: &Map| m.data.iter().map(|v| v * v).sum::<f32>() / m.data.len() as f32;
        assert!(
            var(&avg) < 0.3 * var(&single),
            "{} vs {}",
            var(&avg),
            var(&single)
        );
    }

    #[test]
    fn warping_maps_content_through_h() {
        let img = smooth(50, 40);
        let h = Matrix3::new(1.0, 0.0, 5.0, 0.0, 1.0, -3.0, 0.0, 0.0, 1.0);
        let w = img.warped(&h).unwrap();
        // Warped pixel (20, 10) shows source pixel (15, 13).
        assert!((w.data[10 * 50 + 20] - img.data[13 * 50 + 15]).abs() < 1e-6);
        // Pixels whose source falls outside are 0.
        assert_eq!(w.data[0], 0.0);
    }
}
