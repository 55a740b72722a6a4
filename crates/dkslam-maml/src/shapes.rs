//! Synthetic shapes with exact corner labels, to train the detector first (MagicPoint), since no
//! pretrained detector exists here: lines, polygons, stars, checkerboards, cubes and ellipses
//! (which have no corners), on a smooth background, drawn with 2x2 supersampling, then blurred
//! and noised. A corner covered by a shape drawn later is removed from the labels.
//!
//! Coordinates are output pixels with pixel centres at integers.

use dkslam_geom::Vector2;
use image::GrayImage;

use crate::rng::Rng;

/// Supersampling factor per axis.
const SS: usize = 2;
/// Minimum intensity difference between a shape and the background, in [0, 1].
const MIN_CONTRAST: f32 = 0.25;

/// The shape families.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ShapeKind {
    /// Thick line segments; corners at the end points.
    Lines,
    /// A filled convex polygon with 3 to 6 vertices; corners at the vertices.
    Polygon,
    /// Segments from a centre to 3-5 tips; corners at the centre and the tips.
    Star,
    /// A rotated checkerboard; corners at every grid intersection.
    Checkerboard,
    /// A cube in perspective with its three visible faces shaded differently; corners at the
    /// visible vertices.
    Cube,
    /// Filled ellipses: no corners (negative examples).
    Ellipses,
}

impl ShapeKind {
    /// All families.
    pub const ALL: [ShapeKind; 6] = [
        ShapeKind::Lines,
        ShapeKind::Polygon,
        ShapeKind::Star,
        ShapeKind::Checkerboard,
        ShapeKind::Cube,
        ShapeKind::Ellipses,
    ];
}

/// Parameters of the shapes images.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShapesParams {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Gaussian blur of the final image, pixels (0 = none).
    pub blur_sigma: f32,
    /// Additive Gaussian noise, gray levels.
    pub noise_sigma: f32,
}

impl Default for ShapesParams {
    /// 160x120 (SuperPoint's synthetic size), blur 0.7 px, noise 3 gray levels.
    fn default() -> Self {
        Self {
            width: 160,
            height: 120,
            blur_sigma: 0.7,
            noise_sigma: 3.0,
        }
    }
}

/// An image with its corner labels.
#[derive(Clone, Debug, PartialEq)]
pub struct LabelledImage {
    /// The image.
    pub image: GrayImage,
    /// Exact corner positions, pixels.
    pub corners: Vec<Vector2<f64>>,
}

/// A supersampled canvas that tracks the corners of what is drawn on it.
#[derive(Clone, Debug)]
pub struct Canvas {
    w: usize,
    h: usize,
    data: Vec<f32>,
    corners: Vec<Vector2<f64>>,
}

impl Canvas {
    /// A canvas of `width x height` output pixels filled with `value`.
    pub fn new(width: u32, height: u32, value: f32) -> Self {
        let (w, h) = (width as usize * SS, height as usize * SS);
        Self {
            w,
            h,
            data: vec![value; w * h],
            corners: Vec::new(),
        }
    }

    /// Output coordinates of the centre of supersampled pixel `(x, y)`.
    fn centre(x: usize, y: usize) -> (f64, f64) {
        (
            (x as f64 + 0.5) / SS as f64 - 0.5,
            (y as f64 + 0.5) / SS as f64 - 0.5,
        )
    }

    /// Fills every sample for which `inside(x, y)` holds (output coordinates) with `value`,
    /// removes the earlier corners the fill covers, then adds `corners` (those inside the image).
    pub fn fill(
        &mut self,
        value: f32,
        inside: impl Fn(f64, f64) -> bool,
        corners: &[Vector2<f64>],
    ) {
        let mut covered = vec![false; self.w * self.h];
        for y in 0..self.h {
            for x in 0..self.w {
                let (u, v) = Self::centre(x, y);
                if inside(u, v) {
                    self.data[y * self.w + x] = value;
                    covered[y * self.w + x] = true;
                }
            }
        }
        let (w, h) = (self.w, self.h);
        self.corners.retain(|c| {
            // The supersampled pixels around the corner; a corner stays if it is not buried.
            let sx = ((c.x + 0.5) * SS as f64).floor() as isize;
            let sy = ((c.y + 0.5) * SS as f64).floor() as isize;
            let mut n = 0;
            let mut k = 0;
            for dy in -1..=0 {
                for dx in -1..=0 {
                    let (x, y) = (sx + dx, sy + dy);
                    if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
                        n += 1;
                        if covered[y as usize * w + x as usize] {
                            k += 1;
                        }
                    }
                }
            }
            k < n
        });
        let (ow, oh) = ((self.w / SS) as f64, (self.h / SS) as f64);
        self.corners.extend(
            corners
                .iter()
                .filter(|c| c.x >= 0.0 && c.y >= 0.0 && c.x <= ow - 1.0 && c.y <= oh - 1.0),
        );
    }

    /// Fills a polygon (even-odd rule).
    pub fn polygon(&mut self, pts: &[Vector2<f64>], value: f32, corners: &[Vector2<f64>]) {
        let pts = pts.to_vec();
        self.fill(value, move |x, y| point_in_polygon(&pts, x, y), corners);
    }

    /// Draws a segment of the given thickness (a filled rectangle).
    pub fn segment(
        &mut self,
        a: Vector2<f64>,
        b: Vector2<f64>,
        thickness: f64,
        value: f32,
        corners: &[Vector2<f64>],
    ) {
        let d = b - a;
        let len = d.norm().max(1e-9);
        let n = Vector2::new(-d.y, d.x) / len * (thickness / 2.0);
        self.polygon(&[a + n, b + n, b - n, a - n], value, corners);
    }

    /// The final image: downsampled, blurred, noised and quantised, with its corners.
    pub fn finish(self, params: &ShapesParams, rng: &mut Rng) -> LabelledImage {
        let (ow, oh) = (self.w / SS, self.h / SS);
        let mut out = vec![0.0f32; ow * oh];
        for y in 0..oh {
            for x in 0..ow {
                let mut acc = 0.0;
                for dy in 0..SS {
                    for dx in 0..SS {
                        acc += self.data[(y * SS + dy) * self.w + x * SS + dx];
                    }
                }
                out[y * ow + x] = acc / (SS * SS) as f32;
            }
        }
        if params.blur_sigma > 0.0 {
            out = gaussian_blur(&out, ow, oh, params.blur_sigma);
        }
        let bytes: Vec<u8> = out
            .iter()
            .map(|v| {
                (v * 255.0 + params.noise_sigma * rng.normal() as f32)
                    .round()
                    .clamp(0.0, 255.0) as u8
            })
            .collect();
        let image = GrayImage::from_raw(ow as u32, oh as u32, bytes)
            .unwrap_or_else(|| GrayImage::new(ow as u32, oh as u32));
        LabelledImage {
            image,
            corners: self.corners,
        }
    }
}

fn point_in_polygon(pts: &[Vector2<f64>], x: f64, y: f64) -> bool {
    let mut inside = false;
    let n = pts.len();
    for i in 0..n {
        let (a, b) = (pts[i], pts[(i + 1) % n]);
        if (a.y > y) != (b.y > y) && x < a.x + (y - a.y) * (b.x - a.x) / (b.y - a.y) {
            inside = !inside;
        }
    }
    inside
}

fn gaussian_blur(img: &[f32], w: usize, h: usize, sigma: f32) -> Vec<f32> {
    let r = (3.0 * sigma).ceil() as isize;
    let k: Vec<f32> = (-r..=r)
        .map(|i| (-((i * i) as f32) / (2.0 * sigma * sigma)).exp())
        .collect();
    let norm: f32 = k.iter().sum();
    let at = |v: &[f32], x: isize, y: isize| {
        v[y.clamp(0, h as isize - 1) as usize * w + x.clamp(0, w as isize - 1) as usize]
    };
    let mut tmp = vec![0.0; w * h];
    for y in 0..h as isize {
        for x in 0..w as isize {
            tmp[y as usize * w + x as usize] = (-r..=r)
                .zip(&k)
                .map(|(i, kv)| kv * at(img, x + i, y))
                .sum::<f32>()
                / norm;
        }
    }
    let mut out = vec![0.0; w * h];
    for y in 0..h as isize {
        for x in 0..w as isize {
            out[y as usize * w + x as usize] = (-r..=r)
                .zip(&k)
                .map(|(i, kv)| kv * at(&tmp, x, y + i))
                .sum::<f32>()
                / norm;
        }
    }
    out
}

/// A shape intensity that differs from the background by at least [`MIN_CONTRAST`].
fn contrasting(bg: f32, rng: &mut Rng) -> f32 {
    loop {
        let v = rng.uniform() as f32;
        if (v - bg).abs() >= MIN_CONTRAST {
            return v;
        }
    }
}

/// Renders one image of `kind` with its corner labels.
pub fn render(kind: ShapeKind, params: &ShapesParams, rng: &mut Rng) -> LabelledImage {
    let (w, h) = (params.width as f64, params.height as f64);
    let bg = rng.range(0.1, 0.9) as f32;
    let mut c = Canvas::new(params.width, params.height, bg);
    let p = |rng: &mut Rng| Vector2::new(rng.range(0.0, w - 1.0), rng.range(0.0, h - 1.0));
    let scale = w.min(h);
    match kind {
        ShapeKind::Lines => {
            for _ in 0..1 + rng.below(4) {
                let (a, b) = (p(rng), p(rng));
                if (a - b).norm() < 0.1 * scale {
                    continue;
                }
                let t = rng.range(1.0, 3.0);
                let v = contrasting(bg, rng);
                c.segment(a, b, t, v, &[a, b]);
            }
        }
        ShapeKind::Polygon => {
            let centre = p(rng);
            let n = 3 + rng.below(4);
            let r0 = rng.range(0.15, 0.35) * scale;
            // Evenly spread angles with jitter: every vertex gap is at least 0.4 of an even gap,
            // so there are no slivers.
            let offset = rng.range(0.0, std::f64::consts::TAU);
            let gap = std::f64::consts::TAU / n as f64;
            let pts: Vec<Vector2<f64>> = (0..n)
                .map(|k| {
                    let a = offset + gap * (k as f64 + rng.range(-0.3, 0.3));
                    centre + Vector2::new(a.cos(), a.sin()) * r0 * rng.range(0.6, 1.0)
                })
                .collect();
            let v = contrasting(bg, rng);
            c.polygon(&pts, v, &pts);
        }
        ShapeKind::Star => {
            let centre = p(rng);
            let n = 3 + rng.below(3);
            let v = contrasting(bg, rng);
            let t = rng.range(1.5, 3.0);
            let mut tips = Vec::new();
            for k in 0..n {
                let a = std::f64::consts::TAU * (k as f64 + rng.range(-0.2, 0.2)) / n as f64;
                let tip = centre + Vector2::new(a.cos(), a.sin()) * rng.range(0.2, 0.4) * scale;
                c.segment(centre, tip, t, v, &[tip]);
                tips.push(tip);
            }
            // The centre is added last so the later segments do not remove it.
            c.corners.push(centre);
        }
        ShapeKind::Checkerboard => {
            let (rows, cols) = (3 + rng.below(4), 3 + rng.below(4));
            let cell = rng.range(0.08, 0.15) * scale;
            let angle = rng.range(-0.6, 0.6);
            let origin = Vector2::new(rng.range(0.1 * w, 0.4 * w), rng.range(0.1 * h, 0.4 * h));
            let (sn, cs) = angle.sin_cos();
            let at = |i: usize, j: usize| {
                origin
                    + Vector2::new(cs * j as f64 - sn * i as f64, sn * j as f64 + cs * i as f64)
                        * cell
            };
            let (dark, light) = (contrasting(bg, rng), bg);
            for i in 0..rows {
                for j in 0..cols {
                    let quad = [at(i, j), at(i, j + 1), at(i + 1, j + 1), at(i + 1, j)];
                    let v = if (i + j) % 2 == 0 { dark } else { light };
                    c.polygon(&quad, v, &[]);
                }
            }
            let grid: Vec<Vector2<f64>> = (0..=rows)
                .flat_map(|i| (0..=cols).map(move |j| (i, j)))
                .map(|(i, j)| at(i, j))
                .collect();
            c.corners.extend(
                grid.into_iter()
                    .filter(|q| q.x >= 0.0 && q.y >= 0.0 && q.x <= w - 1.0 && q.y <= h - 1.0),
            );
        }
        ShapeKind::Cube => {
            // A unit cube seen from a random direction: the three faces towards the viewer.
            let (yaw, pitch) = (rng.range(0.3, 1.2), rng.range(0.3, 0.9));
            let size = rng.range(0.2, 0.35) * scale;
            let centre = Vector2::new(rng.range(0.3 * w, 0.7 * w), rng.range(0.3 * h, 0.7 * h));
            let proj = |x: f64, y: f64, z: f64| {
                // Rotate about y (yaw) then x (pitch), orthographic with a slight perspective.
                let (sy, cy) = yaw.sin_cos();
                let (sp, cp) = pitch.sin_cos();
                let (x1, z1) = (cy * x + sy * z, -sy * x + cy * z);
                let (y2, z2) = (cp * y - sp * z1, sp * y + cp * z1);
                let f = 1.0 / (1.0 + 0.15 * z2);
                centre + Vector2::new(x1, y2) * size * f
            };
            let v = |i: u8| {
                proj(
                    if i & 1 == 0 { -0.5 } else { 0.5 },
                    if i & 2 == 0 { -0.5 } else { 0.5 },
                    if i & 4 == 0 { -0.5 } else { 0.5 },
                )
            };
            // Vertex i has x, y, z = -0.5 or +0.5 by its bits 0, 1, 2. For yaw in (0.3, 1.2) and
            // pitch in (0.3, 0.9) the faces x = +0.5, y = -0.5 and z = -0.5 face the viewer (their
            // rotated normals point to -z); they share vertex 1 and do not overlap.
            let faces: [[u8; 4]; 3] = [[1, 3, 7, 5], [0, 1, 5, 4], [0, 1, 3, 2]];
            let mut corners = Vec::new();
            for face in faces {
                let pts: Vec<Vector2<f64>> = face.iter().map(|&i| v(i)).collect();
                let shade = contrasting(bg, rng);
                c.polygon(&pts, shade, &[]);
                corners.extend(pts);
            }
            corners.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
            corners.dedup_by(|a, b| (*a - *b).norm() < 1e-9);
            c.corners.extend(
                corners
                    .into_iter()
                    .filter(|q| q.x >= 0.0 && q.y >= 0.0 && q.x <= w - 1.0 && q.y <= h - 1.0),
            );
        }
        ShapeKind::Ellipses => {
            for _ in 0..1 + rng.below(4) {
                let centre = p(rng);
                let (a, b) = (rng.range(0.05, 0.25) * scale, rng.range(0.05, 0.25) * scale);
                let t = rng.range(0.0, std::f64::consts::PI);
                let (sn, cs) = t.sin_cos();
                let v = contrasting(bg, rng);
                c.fill(
                    v,
                    move |x, y| {
                        let (dx, dy) = (x - centre.x, y - centre.y);
                        let (u, w2) = (cs * dx + sn * dy, -sn * dx + cs * dy);
                        (u / a).powi(2) + (w2 / b).powi(2) <= 1.0
                    },
                    &[],
                );
            }
        }
    }
    c.finish(params, rng)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn clean() -> ShapesParams {
        ShapesParams {
            blur_sigma: 0.0,
            noise_sigma: 0.0,
            ..ShapesParams::default()
        }
    }

    #[test]
    fn a_polygon_labels_its_vertices_and_a_later_shape_hides_them() {
        let mut c = Canvas::new(100, 80, 0.2);
        let tri = [
            Vector2::new(20.0, 20.0),
            Vector2::new(60.0, 25.0),
            Vector2::new(30.0, 60.0),
        ];
        c.polygon(&tri, 0.9, &tri);
        assert_eq!(c.corners.len(), 3);
        // A rectangle over the first vertex removes it, and only it.
        c.polygon(
            &[
                Vector2::new(10.0, 10.0),
                Vector2::new(26.0, 10.0),
                Vector2::new(26.0, 26.0),
                Vector2::new(10.0, 26.0),
            ],
            0.5,
            &[],
        );
        assert_eq!(c.corners.len(), 2);
        assert!(c.corners.iter().all(|p| (p - tri[0]).norm() > 1.0));
        let img = c.finish(&clean(), &mut Rng::new(1));
        // Inside the triangle is bright, outside dark.
        assert!(img.image.get_pixel(37, 35).0[0] > 200);
        assert!(img.image.get_pixel(80, 70).0[0] < 60);
    }

    #[test]
    fn checkerboard_corners_sit_where_the_pattern_alternates() {
        let mut rng = Rng::new(5);
        let img = render(ShapeKind::Checkerboard, &clean(), &mut rng);
        assert!(img.corners.len() >= 16);
        let px =
            |x: f64, y: f64| img.image.get_pixel(x.round() as u32, y.round() as u32).0[0] as i32;
        let mut alternating = 0;
        let mut interior = 0;
        for q in &img.corners {
            if q.x < 4.0 || q.y < 4.0 || q.x > 155.0 || q.y > 115.0 {
                continue;
            }
            // Diagonal neighbours: equal across the corner, different along the edges' sides.
            let d = 2.5;
            let (a, b, cc, e) = (
                px(q.x - d, q.y - d),
                px(q.x + d, q.y + d),
                px(q.x + d, q.y - d),
                px(q.x - d, q.y + d),
            );
            interior += 1;
            if (a - b).abs() < 10 && (cc - e).abs() < 10 && (a - cc).abs() > 40 {
                alternating += 1;
            }
        }
        assert!(interior > 0);
        // Border corners of the board have background on some sides; most interior ones alternate.
        assert!(alternating * 3 >= interior, "{alternating} of {interior}");
    }

    #[test]
    fn every_family_renders_deterministically_with_labels_inside() {
        for kind in ShapeKind::ALL {
            let a = render(kind, &ShapesParams::default(), &mut Rng::new(9));
            let b = render(kind, &ShapesParams::default(), &mut Rng::new(9));
            assert_eq!(a, b, "{kind:?}");
            assert_eq!(a.image.dimensions(), (160, 120));
            for q in &a.corners {
                assert!(
                    q.x >= 0.0 && q.y >= 0.0 && q.x <= 159.0 && q.y <= 119.0,
                    "{kind:?}: {q:?}"
                );
            }
            if kind == ShapeKind::Ellipses {
                assert!(a.corners.is_empty());
            }
        }
        let polys: usize = (0..20)
            .map(|s| {
                render(ShapeKind::Polygon, &clean(), &mut Rng::new(s))
                    .corners
                    .len()
            })
            .sum();
        assert!(polys >= 40, "polygons give their vertices: {polys}");
    }
}
