//! The keypoints near an epipolar line, for the triangulation search of local mapping.
//!
//! Every epipolar line of a keyframe pair passes through the epipole. Around it, a keypoint at
//! distance `r` and angle `theta` lies `r |sin(theta - phi)|` from the line of direction `phi`.
//! So the keypoints sorted by `theta` (modulo pi: a line has no direction) give each line's
//! candidates in one short window of angles, where a grid walk visits every cell along the
//! line (about 70 cells a line on KITTI). The window is narrower the farther the keypoints
//! are, so they are kept in rings of doubling radius, each sorted by angle with its own
//! window. Keypoints within [`NEAR_EPIPOLE_PX`] of the epipole, where the window would be
//! wide, are always tested. The test itself is the grid's
//! ([`GridIndex::near_line`]), so both give the same candidates in the same order; with the
//! epipole at infinity (no motion along the optical axis) the grid is used.

use std::f64::consts::PI;

use dkslam_features::matcher::GridIndex;

/// Keypoints closer than this to the epipole are tested for every line, pixels.
const NEAR_EPIPOLE_PX: f64 = 40.0;
/// Rings of doubling radius beyond `NEAR_EPIPOLE_PX` (the last one holds every farther point).
const RINGS: usize = 8;
/// An epipole farther than this from the origin counts as at infinity, pixels.
const FAR_EPIPOLE_PX: f64 = 1e7;
/// Margin on the angle window for rounding (the line passes through the epipole only up to
/// rounding), pixels.
const MARGIN_PX: f64 = 1e-3;

/// Finds the points (level-0 pixels) within a distance of lines through one epipole.
#[derive(Debug)]
pub(crate) enum EpipolarIndex {
    /// Sorted by angle around the epipole.
    Polar {
        /// Per ring: the nearest distance of its points to the epipole, and their
        /// `(theta mod pi, index)`, sorted.
        rings: Vec<(f64, Vec<(f64, u32)>)>,
        /// The points near the epipole.
        near: Vec<u32>,
        points: Vec<(f32, f32)>,
    },
    /// The epipole at infinity: a grid.
    Grid(GridIndex),
}

impl EpipolarIndex {
    /// Indexes `points` for lines through `epipole` (`None`, or a far or non-finite one: a grid
    /// with cells of `cell_px` over the `width x height` image).
    pub(crate) fn new(
        points: &[(f32, f32)],
        epipole: Option<(f64, f64)>,
        (width, height): (u32, u32),
        cell_px: f32,
    ) -> Self {
        let usable =
            epipole.filter(|&(x, y)| x.is_finite() && y.is_finite() && x.hypot(y) < FAR_EPIPOLE_PX);
        let Some((ex, ey)) = usable else {
            return Self::Grid(GridIndex::new(points, width, height, cell_px));
        };
        let mut rings: Vec<(f64, Vec<(f64, u32)>)> = Vec::new();
        let mut near = Vec::new();
        for (i, &(x, y)) in points.iter().enumerate() {
            let (dx, dy) = (f64::from(x) - ex, f64::from(y) - ey);
            let r = dx.hypot(dy);
            if !r.is_finite() {
                continue;
            }
            if r < NEAR_EPIPOLE_PX {
                near.push(i as u32);
                continue;
            }
            // Ring k holds radii in [NEAR * 2^k, NEAR * 2^(k+1)).
            let k = ((r / NEAR_EPIPOLE_PX).log2().floor().max(0.0) as usize).min(RINGS - 1);
            if rings.len() <= k {
                rings.resize_with(k + 1, || (f64::INFINITY, Vec::new()));
            }
            rings[k].0 = rings[k].0.min(r);
            rings[k].1.push((dy.atan2(dx).rem_euclid(PI), i as u32));
        }
        for (_, ring) in &mut rings {
            ring.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        }
        Self::Polar {
            rings,
            near,
            points: points.to_vec(),
        }
    }

    /// `out` becomes the indices of the points within `half_width` pixels of the line
    /// `a x + b y + c = 0` (through the epipole), in increasing order: exactly
    /// [`GridIndex::near_line`]'s.
    pub(crate) fn near_line(
        &self,
        (a, b, c): (f64, f64, f64),
        half_width: f64,
        out: &mut Vec<usize>,
    ) {
        out.clear();
        let (rings, near, points) = match self {
            Self::Grid(grid) => {
                out.extend(grid.near_line(a, b, c, half_width));
                return;
            }
            Self::Polar {
                rings,
                near,
                points,
            } => (rings, near, points),
        };
        let norm = a.hypot(b);
        if !(norm > 0.0 && norm.is_finite() && c.is_finite() && half_width >= 0.0) {
            return;
        }
        let (a, b, c) = (a / norm, b / norm, c / norm);
        let within = |i: u32| {
            let (px, py) = points[i as usize];
            (a * f64::from(px) + b * f64::from(py) + c).abs() <= half_width
        };
        out.extend(
            near.iter()
                .copied()
                .filter(|&i| within(i))
                .map(|i| i as usize),
        );
        let phi = (-a).atan2(b).rem_euclid(PI);
        for (r_min, ring) in rings {
            // Angles with |sin(theta - phi)| <= s hold every point of the ring within the band.
            let s = (half_width + MARGIN_PX) / r_min;
            if s >= 1.0 {
                out.extend(ring.iter().filter(|p| within(p.1)).map(|p| p.1 as usize));
                continue;
            }
            let delta = s.asin() + 1e-9;
            let mut take = |lo: f64, hi: f64| {
                let start = ring.partition_point(|p| p.0 < lo);
                for &(theta, i) in &ring[start..] {
                    if theta > hi {
                        break;
                    }
                    if within(i) {
                        out.push(i as usize);
                    }
                }
            };
            let (lo, hi) = (phi - delta, phi + delta);
            // The window, wrapped into [0, pi).
            if lo < 0.0 {
                take(0.0, hi);
                take(lo + PI, PI);
            } else if hi >= PI {
                take(lo, PI);
                take(0.0, hi - PI);
            } else {
                take(lo, hi);
            }
        }
        out.sort_unstable();
        out.dedup();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dkslam_base::rng::SplitMix64;

    #[test]
    fn the_angle_window_finds_what_the_grid_finds() {
        let mut rng = SplitMix64::new(5);
        let (w, h) = (640u32, 480u32);
        let points: Vec<(f32, f32)> = (0..1500)
            .map(|_| {
                (
                    (rng.uniform() * f64::from(w)) as f32,
                    (rng.uniform() * f64::from(h)) as f32,
                )
            })
            .collect();
        let grid = GridIndex::new(&points, w, h, 24.0);
        // Epipoles inside the image, near a corner, outside it and far away.
        for epipole in [(320.0, 240.0), (5.0, 470.0), (-300.0, 100.0), (2e5, -1e5)] {
            let index = EpipolarIndex::new(&points, Some(epipole), (w, h), 24.0);
            assert!(matches!(index, EpipolarIndex::Polar { .. }));
            let mut got = Vec::new();
            for k in 0..200 {
                let phi = f64::from(k) * 0.0157 * 3.0;
                // The line through the epipole with direction phi, scaled arbitrarily.
                let (dx, dy) = (phi.cos(), phi.sin());
                let scale = 0.5 + f64::from(k % 7);
                let (a, b) = (dy * scale, -dx * scale);
                let c = -(a * epipole.0 + b * epipole.1);
                let half_width = [0.0, 1.0, 2.4, 9.0, 60.0][k as usize % 5];
                index.near_line((a, b, c), half_width, &mut got);
                assert_eq!(
                    got,
                    grid.near_line(a, b, c, half_width),
                    "{epipole:?}, line {k}"
                );
            }
        }
        // At infinity: the grid itself.
        let at_infinity = EpipolarIndex::new(&points, Some((f64::INFINITY, 0.0)), (w, h), 24.0);
        assert!(matches!(at_infinity, EpipolarIndex::Grid(_)));
        let mut got = Vec::new();
        at_infinity.near_line((0.0, 1.0, -200.0), 3.0, &mut got);
        assert_eq!(got, grid.near_line(0.0, 1.0, -200.0, 3.0));
        assert!(!got.is_empty());
    }
}
