//! A single-channel float image with bilinear sampling and homographic warps.

use dkslam_geom::homography::map_point;
use dkslam_geom::{Matrix3, Vector2};

/// A single-channel `f32` map, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Map {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Values, row-major.
    pub data: Vec<f32>,
}

impl Map {
    /// Bilinear sample at `(x, y)` (pixel centres at integers); `None` outside the map.
    pub fn bilinear(&self, x: f64, y: f64) -> Option<f32> {
        if !(x >= 0.0 && y >= 0.0 && x <= (self.width - 1) as f64 && y <= (self.height - 1) as f64)
        {
            return None;
        }
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let at = |x: usize, y: usize| self.data[y * self.width + x];
        Some(
            (at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx) * (1.0 - fy)
                + (at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx) * fy,
        )
    }

    /// The map warped by `h` (source to warped pixels): each warped pixel samples the source at
    /// `h^-1` of its position; pixels that map outside get 0.
    pub fn warped(&self, h: &Matrix3<f64>) -> Option<Map> {
        let hinv = h.try_inverse()?;
        let mut data = vec![0.0f32; self.width * self.height];
        for y in 0..self.height {
            for x in 0..self.width {
                let src = map_point(&hinv, &Vector2::new(x as f64, y as f64));
                if let Some(v) = src.and_then(|s| self.bilinear(s.x, s.y)) {
                    data[y * self.width + x] = v;
                }
            }
        }
        Some(Map {
            width: self.width,
            height: self.height,
            data,
        })
    }
}
