//! Noise lattices, coverage helpers and the drawing canvas that the materials are built from.

use super::*;

/// `floor(x)` as an integer without a libm call (baseline x86-64 has no SSE4.1 rounding);
/// saturates outside the `i32` range, NaN gives 0.
#[inline(always)]
pub(super) fn floor_i32(x: f32) -> i32 {
    let i = x as i32;
    i - i32::from(x < i as f32)
}

/// `floor(x)` for `|x| < 2^31` (see [`floor_i32`]).
#[inline(always)]
pub(super) fn floor_fast(x: f32) -> f32 {
    floor_i32(x) as f32
}

#[inline]
pub(super) fn lerp(a: f32, b: f32, t: f32) -> f32 {
    a + (b - a) * t
}

#[inline]
pub(super) fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Quintic fade of Perlin's improved noise.
#[inline]
pub(super) fn fade(t: f32) -> f32 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// Fractional part in [0, 1).
#[inline]
pub(super) fn fract(x: f32) -> f32 {
    x - floor_fast(x)
}

/// `x` reduced to [0, period) (no libm `fmod`).
#[inline]
pub(super) fn wrap_period(x: f32, period: f32) -> f32 {
    x - period * floor_fast(x / period)
}

/// A centred uniform in [-0.5, 0.5) from three integers.
#[inline]
pub(super) fn hash_centered(a: u64, b: u64, c: u64) -> f32 {
    hash_unit(a, b, c) - 0.5
}

/// Per-texel white noise in [-0.5, 0.5).
#[inline]
pub(super) fn white(seed: u64, x: usize, y: usize) -> f32 {
    hash_centered(seed, x as u64, y as u64)
}

/// Coverage of a pixel `[c - h, c + h]` by the interval `[a, b]`, in [0, 1] (`h` = half pixel).
#[inline]
pub(super) fn overlap(c: f32, h: f32, a: f32, b: f32) -> f32 {
    (((c + h).min(b) - (c - h).max(a)) / (2.0 * h)).clamp(0.0, 1.0)
}

/// Anti-aliased coverage of the pixel at `(x, y)` (half size `h`) by an axis-aligned box.
#[inline]
pub(super) fn box_cov(x: f32, y: f32, h: f32, x0: f32, x1: f32, y0: f32, y1: f32) -> f32 {
    overlap(x, h, x0, x1) * overlap(y, h, y0, y1)
}

/// Anti-aliased coverage of "distance to a feature below `half_width`" (all in pixel units).
#[inline]
pub(super) fn line_cov(dist: f32, half_width: f32) -> f32 {
    (half_width + 0.5 - dist).clamp(0.0, 1.0)
}

pub(super) fn sub_seed(seed: u64, k: u64) -> u64 {
    hash3(seed, k, 0x5EED)
}

// ---------------------------------------------------------------------------------------------
// Tiling noise
// ---------------------------------------------------------------------------------------------

/// Periodic 2D gradient (Perlin) noise on a `px x py` lattice per tile (powers of two), evaluated
/// at tile coordinates; range about [-1, 1]. The gradient table carries one wrapped extra column
/// and row so that a cell's four corners are one contiguous window.
#[derive(Clone, Debug)]
pub(super) struct GradNoise {
    pub(super) px: f32,
    pub(super) py: f32,
    pub(super) mask_x: i32,
    pub(super) mask_y: i32,
    /// `px + 1`: row pitch of `grads`.
    pub(super) stride: usize,
    pub(super) grads: Vec<[f32; 2]>,
}

impl GradNoise {
    pub(super) fn new(seed: u64, px: usize, py: usize) -> Self {
        let px = px.clamp(1, MAX_TEXTURE_SIZE).next_power_of_two();
        let py = py.clamp(1, MAX_TEXTURE_SIZE).next_power_of_two();
        let stride = px + 1;
        let mut grads = Vec::with_capacity(stride * (py + 1));
        for iy in 0..=py {
            for ix in 0..=px {
                let h = hash_unit(seed, (ix % px) as u64, (iy % py) as u64);
                let (s, c) = (h * std::f32::consts::TAU).sin_cos();
                grads.push([c, s]);
            }
        }
        Self {
            px: px as f32,
            py: py as f32,
            mask_x: (px - 1) as i32,
            mask_y: (py - 1) as i32,
            stride,
            grads,
        }
    }

    #[inline]
    pub(super) fn at(&self, u: f32, v: f32) -> f32 {
        let x = u * self.px;
        let y = v * self.py;
        let xi = floor_i32(x);
        let yi = floor_i32(y);
        let fx = x - xi as f32;
        let fy = y - yi as f32;
        let s = self.stride;
        let i = ((yi & self.mask_y) as usize) * s + (xi & self.mask_x) as usize;
        let Some(g) = self.grads.get(i..i + s + 2) else {
            return 0.0;
        };
        let n00 = g[0][0] * fx + g[0][1] * fy;
        let n10 = g[1][0] * (fx - 1.0) + g[1][1] * fy;
        let n01 = g[s][0] * fx + g[s][1] * (fy - 1.0);
        let n11 = g[s + 1][0] * (fx - 1.0) + g[s + 1][1] * (fy - 1.0);
        let sx = fade(fx);
        let sy = fade(fy);
        GRAD_NOISE_GAIN * lerp(lerp(n00, n10, sx), lerp(n01, n11, sx), sy)
    }
}

/// Fractal sum of [`GradNoise`] octaves (period doubling, amplitude times `gain`), each shifted
/// by a random offset so lattice zeros do not line up; normalised to about [-1, 1].
#[derive(Clone, Debug)]
pub(super) struct Fbm {
    pub(super) octaves: Vec<(GradNoise, f32, f32, f32)>,
}

impl Fbm {
    /// `px x py` cells per tile at the first octave; octaves finer than
    /// [`MIN_TEXELS_PER_CELL`] texels per cell of an `n`-texel tile are dropped.
    pub(super) fn new(
        seed: u64,
        px: usize,
        py: usize,
        octaves: usize,
        gain: f32,
        n: usize,
    ) -> Self {
        let mut rng = SplitMix64::new(seed);
        let mut out = Vec::with_capacity(octaves);
        let mut amp = 1.0f32;
        let max_cells = (n / MIN_TEXELS_PER_CELL).max(1);
        let mut total = 0.0f32;
        for o in 0..octaves {
            let (ox, oy) = (px << o, py << o);
            if o > 0 && (ox > max_cells || oy > max_cells) {
                break;
            }
            let noise = GradNoise::new(rng.next_u64(), ox.min(max_cells), oy.min(max_cells));
            out.push((noise, amp, rng.uniform_f32(), rng.uniform_f32()));
            total += amp;
            amp *= gain;
        }
        let norm = if total > 0.0 { 1.0 / total } else { 0.0 };
        for o in &mut out {
            o.1 *= norm;
        }
        Self { octaves: out }
    }

    #[inline]
    pub(super) fn at(&self, u: f32, v: f32) -> f32 {
        self.octaves
            .iter()
            .map(|(n, a, ox, oy)| a * n.at(u + ox, v + oy))
            .sum()
    }
}

/// Periodic Worley (cellular) noise: one jittered feature point per cell of a `p x p` lattice.
#[derive(Clone, Debug)]
pub(super) struct Worley {
    pub(super) p: f32,
    pub(super) mask: i32,
    pub(super) shift: u32,
    /// Jitter x, jitter y, per-cell random value.
    pub(super) points: Vec<[f32; 3]>,
}

/// Distances (in cell units) to the nearest and second-nearest feature, and a uniform random
/// value in [0, 1) attached to the nearest feature's cell.
#[derive(Clone, Copy, Debug)]
pub(super) struct WorleyHit {
    pub(super) f1: f32,
    pub(super) f2: f32,
    pub(super) rand: f32,
}

impl Worley {
    pub(super) fn new(seed: u64, p: usize) -> Self {
        let p = p.clamp(1, MAX_TEXTURE_SIZE).next_power_of_two();
        let mut points = Vec::with_capacity(p * p);
        for iy in 0..p {
            for ix in 0..p {
                let h = hash3(seed, ix as u64, iy as u64);
                let jx = (h >> 40) as f32 / (1u32 << 24) as f32;
                let jy = ((h >> 16) & 0xFF_FFFF) as f32 / (1u32 << 24) as f32;
                points.push([jx, jy, hash_unit(h, 0x57_0E, 0)]);
            }
        }
        Self {
            p: p as f32,
            mask: (p - 1) as i32,
            shift: p.trailing_zeros(),
            points,
        }
    }

    #[inline]
    pub(super) fn at(&self, u: f32, v: f32) -> WorleyHit {
        let x = u * self.p;
        let y = v * self.p;
        let cx = floor_i32(x);
        let cy = floor_i32(y);
        let fx = x - cx as f32;
        let fy = y - cy as f32;
        let mut f1 = f32::MAX;
        let mut f2 = f32::MAX;
        let mut rand = 0.0;
        for dy in -1..=1 {
            let row = ((cy.wrapping_add(dy) & self.mask) as usize) << self.shift;
            for dx in -1..=1 {
                let i = row + (cx.wrapping_add(dx) & self.mask) as usize;
                let pt = self.points[i];
                let ex = dx as f32 + pt[0] - fx;
                let ey = dy as f32 + pt[1] - fy;
                let d = ex * ex + ey * ey;
                if d < f1 {
                    f2 = f1;
                    f1 = d;
                    rand = pt[2];
                } else if d < f2 {
                    f2 = d;
                }
            }
        }
        WorleyHit {
            f1: f1.sqrt(),
            f2: f2.sqrt(),
            rand,
        }
    }
}

/// Four uniform random values in [0, 1) per cell of a `w x h` grid (wrapping), looked up
/// instead of hashed per texel.
#[derive(Clone, Debug)]
pub(super) struct CellRandom {
    pub(super) w: usize,
    pub(super) h: usize,
    pub(super) vals: Vec<[f32; 4]>,
}

impl CellRandom {
    pub(super) fn new(seed: u64, w: usize, h: usize) -> Self {
        let (w, h) = (w.max(1), h.max(1));
        let mut vals = Vec::with_capacity(w * h);
        for j in 0..h {
            for i in 0..w {
                let mut rng = SplitMix64::new(hash3(seed, i as u64, j as u64));
                vals.push([
                    rng.uniform_f32(),
                    rng.uniform_f32(),
                    rng.uniform_f32(),
                    rng.uniform_f32(),
                ]);
            }
        }
        Self { w, h, vals }
    }

    #[inline]
    pub(super) fn get(&self, i: usize, j: usize) -> [f32; 4] {
        self.vals
            .get((j % self.h) * self.w + i % self.w)
            .copied()
            .unwrap_or([0.5; 4])
    }
}

// ---------------------------------------------------------------------------------------------
// Raster helpers
// ---------------------------------------------------------------------------------------------

/// Evaluates `f(x, y)` for every texel of an `n x n` tile, rows in parallel (deterministic: each
/// texel depends only on its coordinates).
pub(super) fn fill(n: usize, f: impl Fn(usize, usize) -> f32 + Sync) -> Vec<f32> {
    let n = n.max(1);
    let mut data = vec![0.0f32; n * n];
    data.par_chunks_mut(n).enumerate().for_each(|(y, row)| {
        for (x, out) in row.iter_mut().enumerate() {
            *out = f(x, y);
        }
    });
    data
}

/// [`fill`] with the texture coordinates of each pixel's centre: `f(x, y, u, v)`, where
/// `u = (x + 0.5) / n` and `v = (y + 0.5) / n`.
pub(super) fn fill_uv(n: usize, f: impl Fn(usize, usize, f32, f32) -> f32 + Sync) -> Vec<f32> {
    let inv = 1.0 / n as f32;
    fill(n, |x, y| {
        f(x, y, (x as f32 + 0.5) * inv, (y as f32 + 0.5) * inv)
    })
}

/// An `n x n` wrap-around canvas for painting anti-aliased shapes in texel coordinates.
#[derive(Debug)]
pub(super) struct Canvas {
    pub(super) n: usize,
    pub(super) data: Vec<f32>,
}

impl Canvas {
    /// Applies `f(cx, cy, old) -> new` to every texel whose centre `(cx, cy)` (unwrapped texel
    /// coordinates) lies in the box, wrapping the writes around the tile.
    pub(super) fn modify(
        &mut self,
        x0: f32,
        y0: f32,
        x1: f32,
        y1: f32,
        mut f: impl FnMut(f32, f32, f32) -> f32,
    ) {
        let n = self.n as i64;
        let m = n - 1;
        let xa = x0.floor() as i64;
        let ya = y0.floor() as i64;
        let xb = (x1.ceil() as i64).min(xa.saturating_add(n));
        let yb = (y1.ceil() as i64).min(ya.saturating_add(n));
        for py in ya..yb {
            let row = ((py & m) * n) as usize;
            let cy = py as f32 + 0.5;
            for px in xa..xb {
                let cx = px as f32 + 0.5;
                if let Some(d) = self.data.get_mut(row + (px & m) as usize) {
                    *d = f(cx, cy, *d);
                }
            }
        }
    }

    /// Blends `value` with opacity `alpha * cov(cx, cy)` inside the box.
    pub(super) fn blend(
        &mut self,
        bbox: [f32; 4],
        value: f32,
        alpha: f32,
        cov: impl Fn(f32, f32) -> f32,
    ) {
        self.modify(bbox[0], bbox[1], bbox[2], bbox[3], |cx, cy, old| {
            let c = alpha * cov(cx, cy);
            if c > 0.0 {
                old + (value - old) * c
            } else {
                old
            }
        });
    }

    pub(super) fn rect(&mut self, x0: f32, y0: f32, x1: f32, y1: f32, value: f32, alpha: f32) {
        self.blend([x0, y0, x1, y1], value, alpha, |cx, cy| {
            box_cov(cx, cy, 0.5, x0, x1, y0, y1)
        });
    }

    pub(super) fn disk(&mut self, cx: f32, cy: f32, r: f32, value: f32, alpha: f32) {
        let bb = [cx - r - 1.0, cy - r - 1.0, cx + r + 1.0, cy + r + 1.0];
        self.blend(bb, value, alpha, |x, y| line_cov((x - cx).hypot(y - cy), r));
    }

    pub(super) fn ring(
        &mut self,
        cx: f32,
        cy: f32,
        r: f32,
        half_width: f32,
        value: f32,
        alpha: f32,
    ) {
        let e = r + half_width + 1.0;
        self.blend([cx - e, cy - e, cx + e, cy + e], value, alpha, |x, y| {
            line_cov(((x - cx).hypot(y - cy) - r).abs(), half_width)
        });
    }

    /// A rectangle of half extents `(a, b)` rotated by `angle` about `(cx, cy)`.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn oriented_rect(
        &mut self,
        cx: f32,
        cy: f32,
        a: f32,
        b: f32,
        angle: f32,
        value: f32,
        alpha: f32,
    ) {
        let (s, c) = angle.sin_cos();
        let e = a.hypot(b) + 1.0;
        self.blend([cx - e, cy - e, cx + e, cy + e], value, alpha, |x, y| {
            let (dx, dy) = (x - cx, y - cy);
            let sd = ((dx * c + dy * s).abs() - a).max((dy * c - dx * s).abs() - b);
            (0.5 - sd).clamp(0.0, 1.0)
        });
    }

    pub(super) fn triangle(&mut self, p: [[f32; 2]; 3], value: f32, alpha: f32) {
        let area2 =
            (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[2][0] - p[0][0]) * (p[1][1] - p[0][1]);
        if area2.abs() < 1e-3 {
            return;
        }
        // Outward unit normals and offsets of the three edges.
        let sign = area2.signum();
        let mut edges = [[0.0f32; 3]; 3];
        for (k, e) in edges.iter_mut().enumerate() {
            let a = p[k];
            let b = p[(k + 1) % 3];
            let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
            let len = ex.hypot(ey).max(1e-6);
            let (nx, ny) = (sign * ey / len, -sign * ex / len);
            *e = [nx, ny, -(nx * a[0] + ny * a[1])];
        }
        let xs = [p[0][0], p[1][0], p[2][0]];
        let ys = [p[0][1], p[1][1], p[2][1]];
        let bb = [
            xs.iter().copied().fold(f32::MAX, f32::min) - 1.0,
            ys.iter().copied().fold(f32::MAX, f32::min) - 1.0,
            xs.iter().copied().fold(f32::MIN, f32::max) + 1.0,
            ys.iter().copied().fold(f32::MIN, f32::max) + 1.0,
        ];
        self.blend(bb, value, alpha, |x, y| {
            let sd = edges
                .iter()
                .map(|e| e[0] * x + e[1] * y + e[2])
                .fold(f32::MIN, f32::max);
            (0.5 - sd).clamp(0.0, 1.0)
        });
    }

    /// A capsule from `a` to `b` with half width `hw`, blended towards `value`.
    pub(super) fn segment(&mut self, a: [f32; 2], b: [f32; 2], hw: f32, value: f32, alpha: f32) {
        self.capsule(a, b, hw, |old, cov| old + (value - old) * alpha * cov);
    }

    /// A capsule from `a` to `b` with half width `hw` that adds `delta` (times its coverage).
    pub(super) fn segment_add(&mut self, a: [f32; 2], b: [f32; 2], hw: f32, delta: f32) {
        self.capsule(a, b, hw, |old, cov| old + delta * cov);
    }

    pub(super) fn capsule(
        &mut self,
        a: [f32; 2],
        b: [f32; 2],
        hw: f32,
        f: impl Fn(f32, f32) -> f32,
    ) {
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len2 = (dx * dx + dy * dy).max(1e-12);
        let e = hw + 1.0;
        self.modify(
            a[0].min(b[0]) - e,
            a[1].min(b[1]) - e,
            a[0].max(b[0]) + e,
            a[1].max(b[1]) + e,
            |x, y, old| {
                let t = (((x - a[0]) * dx + (y - a[1]) * dy) / len2).clamp(0.0, 1.0);
                let cov = line_cov((x - a[0] - t * dx).hypot(y - a[1] - t * dy), hw);
                if cov > 0.0 {
                    f(old, cov)
                } else {
                    old
                }
            },
        );
    }
}
