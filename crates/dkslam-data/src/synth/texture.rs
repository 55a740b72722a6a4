//! Procedural, tiling, photo-like grayscale surface textures with full mip chains.
//!
//! A [`Texture`] is a square power-of-two grid of intensities in [0, 1] that repeats in both
//! directions (texture coordinates are in *tile repeats*: `u = 1.0` is one whole tile, and any real
//! value wraps). Level 0 is the full resolution; each further level is a 2x2 box average of the
//! previous one, down to 1x1. [`Texture::sample`] filters trilinearly by a level of detail
//! `lod = log2(texels per pixel)`.
//!
//! [`generate`] builds one [`Material`] from a seed: noise lattices, brick bonds, window grids and
//! poster layouts all repeat with the tile period, so the texture is seamless; the result depends
//! only on `(material, seed, size)`, never on the number of threads. Each material covers
//! [`Material::tile_size_m`] metres of surface per tile.
//!
//! Texel `(x, y)` is stored at `y * size + x`; `u` runs along `x`, `v` along `y` (down), and the
//! centre of texel `i` is at `(i + 0.5) / size`.

use rayon::prelude::*;

use super::rng::{hash3, hash_unit, SplitMix64};

/// Smallest texture that [`generate`] makes (smaller requests are rounded up to it).
pub const MIN_GENERATED_SIZE: usize = 16;
/// Largest texture side that [`generate`] and [`Texture::from_level0`] make.
pub const MAX_TEXTURE_SIZE: usize = 8192;
/// Mixed into the caller's seed so that texture randomness is independent of other uses of it.
const TEXTURE_SEED_TAG: u64 = 0x7E87_0BE5_EED0_0001;
/// Gradient noise on a unit-gradient lattice stays within about ±0.7; this scales it to ±1.
const GRAD_NOISE_GAIN: f32 = 1.41;
/// Texels per lattice cell below which an fbm octave would only alias, so it is dropped.
const MIN_TEXELS_PER_CELL: usize = 2;

// ---------------------------------------------------------------------------------------------
// Texture and sampling
// ---------------------------------------------------------------------------------------------

/// One mip level of `size x size` texels (`size` a power of two), stored with one wrapped extra
/// column and row (`(size + 1)^2` values) so that a bilinear footprint never needs a second wrap.
#[derive(Clone)]
struct Level {
    size: usize,
    /// `size - 1`, for wrap-around by bit masking (also correct for negative indices).
    mask: i32,
    /// `size + 1`: the row pitch of `padded`.
    stride: usize,
    /// `size` as f32.
    scale: f32,
    padded: Vec<f32>,
}

impl Level {
    /// A level from `size * size` row-major texels.
    fn new(size: usize, data: &[f32]) -> Self {
        let stride = size + 1;
        let mut padded = Vec::with_capacity(stride * stride);
        for y in 0..stride {
            let row = &data[(y % size) * size..(y % size) * size + size];
            padded.extend_from_slice(row);
            padded.push(row[0]);
        }
        Self {
            size,
            mask: (size - 1) as i32,
            stride,
            scale: size as f32,
            padded,
        }
    }

    /// Texel `(x, y)`, `x, y < size`.
    #[inline]
    fn texel(&self, x: usize, y: usize) -> f32 {
        self.padded[y * self.stride + x]
    }

    /// The `size * size` texels, row-major.
    fn texels(&self) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.size * self.size);
        for row in self.padded.chunks_exact(self.stride).take(self.size) {
            out.extend_from_slice(&row[..self.size]);
        }
        out
    }

    /// The 2x2 box average of this level (half the size).
    fn downsample(&self) -> Level {
        let half = (self.size / 2).max(1);
        let mut data = Vec::with_capacity(half * half);
        for y in 0..half {
            for x in 0..half {
                let s = self.texel(2 * x, 2 * y)
                    + self.texel(2 * x + 1, 2 * y)
                    + self.texel(2 * x, 2 * y + 1)
                    + self.texel(2 * x + 1, 2 * y + 1);
                data.push(0.25 * s);
            }
        }
        Level::new(half, &data)
    }

    /// Bilinear, wrapping sample at `(u, v)` in tile repeats; texel centres are at
    /// `(i + 0.5) / size`. (Reducing `u` to [0, 1) first would gain no precision: `u * size` is
    /// exact, and `u` itself carries the f32 rounding.)
    #[inline]
    fn bilinear(&self, u: f32, v: f32) -> f32 {
        let x = u * self.scale - 0.5;
        let y = v * self.scale - 0.5;
        let xi = floor_i32(x);
        let yi = floor_i32(y);
        let tx = x - xi as f32;
        let ty = y - yi as f32;
        let i = ((yi & self.mask) as usize) * self.stride + (xi & self.mask) as usize;
        let s = self.stride;
        let Some(w) = self.padded.get(i..i + s + 2) else {
            return 0.0;
        };
        let (a, b, c, e) = (w[0], w[1], w[s], w[s + 1]);
        let top = a + (b - a) * tx;
        let bottom = c + (e - c) * tx;
        top + (bottom - top) * ty
    }
}

/// A square, power-of-two, tiling grayscale texture with a full mip chain (see the module docs).
#[derive(Clone)]
pub struct Texture {
    /// Level 0 first; never empty.
    levels: Vec<Level>,
}

impl std::fmt::Debug for Texture {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // The texels themselves would be megabytes of output.
        f.debug_struct("Texture")
            .field("size", &self.size())
            .field("levels", &self.levels())
            .finish_non_exhaustive()
    }
}

impl Texture {
    /// A texture from its level-0 texels (row-major, `size * size` values in [0, 1]); builds the
    /// mip chain.
    ///
    /// Never fails: values are clamped to [0, 1] (NaN becomes 0); a `size` that is not a power
    /// of two (or exceeds [`MAX_TEXTURE_SIZE`]) or a `data` of the wrong length is resampled,
    /// nearest texel, onto the next power of two (missing texels read 0), and `size == 0`
    /// gives a black 1x1 texture.
    pub fn from_level0(size: usize, data: Vec<f32>) -> Texture {
        let n = size.clamp(1, MAX_TEXTURE_SIZE).next_power_of_two();
        let sanitize = |t: f32| if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
        let base = if n == size && data.len() == n * n {
            let mut data = data;
            data.iter_mut().for_each(|t| *t = sanitize(*t));
            data
        } else {
            let mut out = Vec::with_capacity(n * n);
            // Nearest source texel, in u128 so that no size can overflow.
            let src = |k: usize| (k as u128 * size as u128 / n as u128) as usize;
            for y in 0..n {
                let row = src(y).checked_mul(size);
                for x in 0..n {
                    let t = row
                        .and_then(|r| r.checked_add(src(x)))
                        .and_then(|i| data.get(i))
                        .copied()
                        .unwrap_or(0.0);
                    out.push(sanitize(t));
                }
            }
            out
        };
        let mut levels = vec![Level::new(n, &base)];
        while let Some(last) = levels.last() {
            if last.size == 1 {
                break;
            }
            let next = last.downsample();
            levels.push(next);
        }
        Texture { levels }
    }

    /// Side of level 0 in texels (a power of two).
    pub fn size(&self) -> usize {
        self.levels.first().map_or(0, |l| l.size)
    }

    /// Number of mip levels, `log2(size) + 1` (the last one is 1x1).
    pub fn levels(&self) -> usize {
        self.levels.len()
    }

    /// The texels of `level` (clamped to the last level), row-major, `side * side` values with
    /// `side = size() >> level`.
    pub fn texels(&self, level: usize) -> Vec<f32> {
        self.level_ref(level).map_or_else(Vec::new, Level::texels)
    }

    #[inline]
    fn level_ref(&self, level: usize) -> Option<&Level> {
        self.levels
            .get(level.min(self.levels.len().saturating_sub(1)))
    }

    /// Bilinear sample of mip `level` (clamped to the last level) at `(u, v)` in tile repeats;
    /// wraps for any real `u`, `v`, negative ones included. At a texel centre
    /// `((i + 0.5) / side, (j + 0.5) / side)` it returns that texel.
    #[inline]
    pub fn sample_bilinear(&self, level: usize, u: f32, v: f32) -> f32 {
        self.level_ref(level).map_or(0.0, |l| l.bilinear(u, v))
    }

    /// Trilinear sample at `(u, v)` (tile repeats) for `lod = log2(texels per pixel)`: `lod <= 0`
    /// (or NaN) samples level 0, a fractional `lod` blends the two nearest levels, and anything
    /// at or beyond the last level samples the 1x1 level. No allocation; about 8 texel reads.
    #[inline]
    pub fn sample(&self, u: f32, v: f32, lod: f32) -> f32 {
        let levels = self.levels.as_slice();
        let last = levels.len().saturating_sub(1);
        // `max` maps NaN to 0; no branches until the blend.
        let lod = lod.max(0.0).min(last as f32);
        let l = (floor_i32(lod).max(0) as usize).min(last);
        let t = lod - l as f32;
        let Some(a) = levels.get(l) else { return 0.0 };
        let a = a.bilinear(u, v);
        match levels.get(l + 1) {
            Some(b) if t > 0.0 => a + (b.bilinear(u, v) - a) * t,
            _ => a,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Materials
// ---------------------------------------------------------------------------------------------

/// The surface kinds of the synthetic scenes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Material {
    /// Road: aggregate, stains, fine grain, cracks and repair patches; dark (~0.3).
    Asphalt,
    /// Sidewalk: 1 m slabs with dark joints, aggregate noise, pits and gum spots.
    Concrete,
    /// Running-bond brick wall with recessed light mortar and per-brick tone.
    Brick,
    /// Light plastered wall with a 3x2 grid of framed windows, sills and storey bands.
    Facade,
    /// High-contrast print: rectangles, discs, rings, stripes, checkers and text at many scales.
    Poster,
    /// Textureless paint (~0.6, variation below 0.004): the hard case for tracking.
    Plain,
    /// Floor boards: staggered planks with warped grain stripes, knots and seams.
    Wood,
    /// 25 cm floor tiles with grout, per-tile tone and faint marble veins.
    FloorTiles,
    /// Light painted wall with low-contrast, large-scale unevenness.
    PaintedWall,
    /// Lawn seen from above: fine blades and clumps, mid-dark.
    Grass,
    /// Suspended ceiling: light panels, faint grid and speckle.
    Ceiling,
}

impl Material {
    /// Every material, in declaration order.
    pub const ALL: [Material; 11] = [
        Material::Asphalt,
        Material::Concrete,
        Material::Brick,
        Material::Facade,
        Material::Poster,
        Material::Plain,
        Material::Wood,
        Material::FloorTiles,
        Material::PaintedWall,
        Material::Grass,
        Material::Ceiling,
    ];

    /// Metres of surface that one texture tile covers along each side.
    pub fn tile_size_m(self) -> f32 {
        match self {
            Material::Asphalt => 4.0,
            Material::Concrete => CONCRETE_SLABS as f32 * CONCRETE_SLAB_M,
            Material::Brick => 4.0,
            Material::Facade => FACADE_COLS as f32 * FACADE_CELL_W_M,
            Material::Poster => 2.0,
            Material::Plain => 4.0,
            Material::Wood => 2.0,
            Material::FloorTiles => FLOOR_TILES as f32 * FLOOR_TILE_M,
            Material::PaintedWall => 4.0,
            Material::Grass => 4.0,
            Material::Ceiling => CEILING_PANELS as f32 * CEILING_PANEL_M,
        }
    }

    /// A short lower-case name (`"floor_tiles"`), usable as a file name.
    pub fn name(self) -> &'static str {
        match self {
            Material::Asphalt => "asphalt",
            Material::Concrete => "concrete",
            Material::Brick => "brick",
            Material::Facade => "facade",
            Material::Poster => "poster",
            Material::Plain => "plain",
            Material::Wood => "wood",
            Material::FloorTiles => "floor_tiles",
            Material::PaintedWall => "painted_wall",
            Material::Grass => "grass",
            Material::Ceiling => "ceiling",
        }
    }

    /// Position in [`Material::ALL`].
    fn index(self) -> usize {
        self as usize
    }
}

/// One texture per [`Material`], generated together.
#[derive(Clone, Debug)]
pub struct TextureSet {
    /// In [`Material::ALL`] order.
    textures: Vec<Texture>,
}

impl TextureSet {
    /// Generates every material at `size` (see [`generate`]) in parallel; the result is the
    /// same for any number of threads.
    pub fn new(seed: u64, size: usize) -> TextureSet {
        let textures = Material::ALL
            .par_iter()
            .map(|&m| generate(m, seed, size))
            .collect();
        TextureSet { textures }
    }

    /// The texture of `material`.
    pub fn get(&self, material: Material) -> &Texture {
        &self.textures[material.index()]
    }
}

/// Generates `material` at `size x size` texels (rounded up to a power of two, at least
/// [`MIN_GENERATED_SIZE`], at most [`MAX_TEXTURE_SIZE`]), deterministically from `seed`,
/// seamlessly tiling, with values in [0, 1] and the mip chain built.
pub fn generate(material: Material, seed: u64, size: usize) -> Texture {
    let n = size
        .clamp(MIN_GENERATED_SIZE, MAX_TEXTURE_SIZE)
        .next_power_of_two();
    let seed = hash3(seed, material.index() as u64, TEXTURE_SEED_TAG);
    let data = match material {
        Material::Asphalt => asphalt(seed, n),
        Material::Concrete => concrete(seed, n),
        Material::Brick => brick(seed, n),
        Material::Facade => facade(seed, n),
        Material::Poster => poster(seed, n),
        Material::Plain => plain(seed, n),
        Material::Wood => wood(seed, n),
        Material::FloorTiles => floor_tiles(seed, n),
        Material::PaintedWall => painted_wall(seed, n),
        Material::Grass => grass(seed, n),
        Material::Ceiling => ceiling(seed, n),
    };
    Texture::from_level0(n, data)
}

// ---------------------------------------------------------------------------------------------
// Small maths
// ---------------------------------------------------------------------------------------------

/// `floor(x)` as an integer without a libm call (baseline x86-64 has no SSE4.1 rounding);
/// saturates outside the `i32` range, NaN gives 0.
#[inline(always)]
fn floor_i32(x: f32) -> i32 {
    let i = x as i32;
    i - i32::from(x < i as f32)
}

/// `floor(x)` for `|x| < 2^31` (see [`floor_i32`]).
#[inline(always)]
fn floor_fast(x: f32) -> f32 {
    floor_i32(x) as f32
}

#[inline]
fn lerp(a: f32, b: f32, t: f32) -> f32 {
    a + (b - a) * t
}

#[inline]
fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Quintic fade of Perlin's improved noise.
#[inline]
fn fade(t: f32) -> f32 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// Fractional part in [0, 1).
#[inline]
fn fract(x: f32) -> f32 {
    x - floor_fast(x)
}

/// `x` reduced to [0, period) (no libm `fmod`).
#[inline]
fn wrap_period(x: f32, period: f32) -> f32 {
    x - period * floor_fast(x / period)
}

/// A centred uniform in [-0.5, 0.5) from three integers.
#[inline]
fn hash_centered(a: u64, b: u64, c: u64) -> f32 {
    hash_unit(a, b, c) - 0.5
}

/// Per-texel white noise in [-0.5, 0.5).
#[inline]
fn white(seed: u64, x: usize, y: usize) -> f32 {
    hash_centered(seed, x as u64, y as u64)
}

/// Coverage of a pixel `[c - h, c + h]` by the interval `[a, b]`, in [0, 1] (`h` = half pixel).
#[inline]
fn overlap(c: f32, h: f32, a: f32, b: f32) -> f32 {
    (((c + h).min(b) - (c - h).max(a)) / (2.0 * h)).clamp(0.0, 1.0)
}

/// Anti-aliased coverage of the pixel at `(x, y)` (half size `h`) by an axis-aligned box.
#[inline]
fn box_cov(x: f32, y: f32, h: f32, x0: f32, x1: f32, y0: f32, y1: f32) -> f32 {
    overlap(x, h, x0, x1) * overlap(y, h, y0, y1)
}

/// Anti-aliased coverage of "distance to a feature below `half_width`" (all in pixel units).
#[inline]
fn line_cov(dist: f32, half_width: f32) -> f32 {
    (half_width + 0.5 - dist).clamp(0.0, 1.0)
}

fn sub_seed(seed: u64, k: u64) -> u64 {
    hash3(seed, k, 0x5EED)
}

// ---------------------------------------------------------------------------------------------
// Tiling noise
// ---------------------------------------------------------------------------------------------

/// Periodic 2D gradient (Perlin) noise on a `px x py` lattice per tile (powers of two), evaluated
/// at tile coordinates; range about [-1, 1]. The gradient table carries one wrapped extra column
/// and row so that a cell's four corners are one contiguous window.
#[derive(Clone, Debug)]
struct GradNoise {
    px: f32,
    py: f32,
    mask_x: i32,
    mask_y: i32,
    /// `px + 1`: row pitch of `grads`.
    stride: usize,
    grads: Vec<[f32; 2]>,
}

impl GradNoise {
    fn new(seed: u64, px: usize, py: usize) -> Self {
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
    fn at(&self, u: f32, v: f32) -> f32 {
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
struct Fbm {
    octaves: Vec<(GradNoise, f32, f32, f32)>,
}

impl Fbm {
    /// `px x py` cells per tile at the first octave; octaves finer than
    /// [`MIN_TEXELS_PER_CELL`] texels per cell of an `n`-texel tile are dropped.
    fn new(seed: u64, px: usize, py: usize, octaves: usize, gain: f32, n: usize) -> Self {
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
    fn at(&self, u: f32, v: f32) -> f32 {
        self.octaves
            .iter()
            .map(|(n, a, ox, oy)| a * n.at(u + ox, v + oy))
            .sum()
    }
}

/// Periodic Worley (cellular) noise: one jittered feature point per cell of a `p x p` lattice.
#[derive(Clone, Debug)]
struct Worley {
    p: f32,
    mask: i32,
    shift: u32,
    /// Jitter x, jitter y, per-cell random value.
    points: Vec<[f32; 3]>,
}

/// Distances (in cell units) to the nearest and second-nearest feature, and a uniform random
/// value in [0, 1) attached to the nearest feature's cell.
#[derive(Clone, Copy, Debug)]
struct WorleyHit {
    f1: f32,
    f2: f32,
    rand: f32,
}

impl Worley {
    fn new(seed: u64, p: usize) -> Self {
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
    fn at(&self, u: f32, v: f32) -> WorleyHit {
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
struct CellRandom {
    w: usize,
    h: usize,
    vals: Vec<[f32; 4]>,
}

impl CellRandom {
    fn new(seed: u64, w: usize, h: usize) -> Self {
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
    fn get(&self, i: usize, j: usize) -> [f32; 4] {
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
fn fill(n: usize, f: impl Fn(usize, usize) -> f32 + Sync) -> Vec<f32> {
    let n = n.max(1);
    let mut data = vec![0.0f32; n * n];
    data.par_chunks_mut(n).enumerate().for_each(|(y, row)| {
        for (x, out) in row.iter_mut().enumerate() {
            *out = f(x, y);
        }
    });
    data
}

/// An `n x n` wrap-around canvas for painting anti-aliased shapes in texel coordinates.
#[derive(Debug)]
struct Canvas {
    n: usize,
    data: Vec<f32>,
}

impl Canvas {
    /// Applies `f(cx, cy, old) -> new` to every texel whose centre `(cx, cy)` (unwrapped texel
    /// coordinates) lies in the box, wrapping the writes around the tile.
    fn modify(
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
    fn blend(&mut self, bbox: [f32; 4], value: f32, alpha: f32, cov: impl Fn(f32, f32) -> f32) {
        self.modify(bbox[0], bbox[1], bbox[2], bbox[3], |cx, cy, old| {
            let c = alpha * cov(cx, cy);
            if c > 0.0 {
                old + (value - old) * c
            } else {
                old
            }
        });
    }

    fn rect(&mut self, x0: f32, y0: f32, x1: f32, y1: f32, value: f32, alpha: f32) {
        self.blend([x0, y0, x1, y1], value, alpha, |cx, cy| {
            box_cov(cx, cy, 0.5, x0, x1, y0, y1)
        });
    }

    fn disk(&mut self, cx: f32, cy: f32, r: f32, value: f32, alpha: f32) {
        let bb = [cx - r - 1.0, cy - r - 1.0, cx + r + 1.0, cy + r + 1.0];
        self.blend(bb, value, alpha, |x, y| line_cov((x - cx).hypot(y - cy), r));
    }

    fn ring(&mut self, cx: f32, cy: f32, r: f32, half_width: f32, value: f32, alpha: f32) {
        let e = r + half_width + 1.0;
        self.blend([cx - e, cy - e, cx + e, cy + e], value, alpha, |x, y| {
            line_cov(((x - cx).hypot(y - cy) - r).abs(), half_width)
        });
    }

    /// A rectangle of half extents `(a, b)` rotated by `angle` about `(cx, cy)`.
    #[allow(clippy::too_many_arguments)]
    fn oriented_rect(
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

    fn triangle(&mut self, p: [[f32; 2]; 3], value: f32, alpha: f32) {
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
    fn segment(&mut self, a: [f32; 2], b: [f32; 2], hw: f32, value: f32, alpha: f32) {
        self.capsule(a, b, hw, |old, cov| old + (value - old) * alpha * cov);
    }

    /// A capsule from `a` to `b` with half width `hw` that adds `delta` (times its coverage).
    fn segment_add(&mut self, a: [f32; 2], b: [f32; 2], hw: f32, delta: f32) {
        self.capsule(a, b, hw, |old, cov| old + delta * cov);
    }

    fn capsule(&mut self, a: [f32; 2], b: [f32; 2], hw: f32, f: impl Fn(f32, f32) -> f32) {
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

// ---------------------------------------------------------------------------------------------
// Materials: dimensions
// ---------------------------------------------------------------------------------------------

/// Concrete: slabs per tile side and slab size.
const CONCRETE_SLABS: usize = 4;
const CONCRETE_SLAB_M: f32 = 1.0;
/// Concrete joint width.
const CONCRETE_JOINT_M: f32 = 0.016;
/// Brick: courses and bricks per course in one 4 m tile, and mortar joint width.
const BRICK_COURSES: usize = 48;
const BRICKS_PER_COURSE: usize = 16;
const BRICK_MORTAR_M: f32 = 0.013;
/// Facade: window grid (columns x storeys) and cell size.
const FACADE_COLS: usize = 3;
const FACADE_ROWS: usize = 2;
const FACADE_CELL_W_M: f32 = 2.0;
const FACADE_CELL_H_M: f32 = 3.0;
/// Facade: vertical shift of the window grid against the tile edge.
const FACADE_BORDER_OFFSET_M: f32 = 2.5;
/// Floor tiles per tile side, their size and the grout width.
const FLOOR_TILES: usize = 8;
const FLOOR_TILE_M: f32 = 0.25;
const FLOOR_GROUT_M: f32 = 0.006;
/// Wood: plank rows per tile and seam width.
const WOOD_ROWS: usize = 16;
const WOOD_SEAM_M: f32 = 0.003;
/// Wood: the most planks in one row of a tile (the shortest plank is 0.5 m of a 2 m tile).
const WOOD_MAX_PLANKS_PER_ROW: usize = 4;
/// Ceiling panels per tile side and panel size.
const CEILING_PANELS: usize = 4;
const CEILING_PANEL_M: f32 = 0.6;
/// Amplitude bound of the `Plain` material's variation.
const PLAIN_AMPLITUDE: f32 = 0.0035;

// ---------------------------------------------------------------------------------------------
// Materials: generators
// ---------------------------------------------------------------------------------------------

/// The start of a crack for [`draw_cracks`] (texel units).
#[derive(Clone, Copy, Debug)]
struct Crack {
    start: [f32; 2],
    heading: f32,
    steps: usize,
    width: f32,
}

/// Most cracks (including branches) that one call draws.
const MAX_CRACKS: usize = 48;

/// Draws cracks as walks of `step`-texel segments whose direction wanders slowly about the
/// heading, with a short-scale zigzag, tapering towards the end and spawning side branches.
fn draw_cracks(
    c: &mut Canvas,
    rng: &mut SplitMix64,
    mut cracks: Vec<Crack>,
    step: f32,
    value: f32,
) {
    let mut k = 0;
    while let Some(&crack) = cracks.get(k) {
        let mut p = crack.start;
        let mut wander = 0.0f32;
        for s in 0..crack.steps {
            wander = 0.9 * wander + 0.15 * rng.normal() as f32;
            let dir = crack.heading + wander + rng.range(-0.6, 0.6) as f32;
            let q = [p[0] + step * dir.cos(), p[1] + step * dir.sin()];
            let taper = 1.0 - s as f32 / crack.steps.max(1) as f32;
            c.segment(
                p,
                q,
                (0.5 * crack.width * (0.3 + 0.7 * taper)).max(0.3),
                value,
                0.85,
            );
            if rng.uniform() < 0.02 && cracks.len() < MAX_CRACKS {
                let side = if rng.uniform() < 0.5 { 1.0 } else { -1.0 };
                cracks.push(Crack {
                    start: q,
                    heading: crack.heading + wander + side * rng.range(0.6, 1.3) as f32,
                    steps: (crack.steps - s) / 3,
                    width: crack.width * 0.6,
                });
            }
            p = q;
        }
        k += 1;
    }
}

fn asphalt(seed: u64, n: usize) -> Vec<f32> {
    let tile_m = Material::Asphalt.tile_size_m();
    let ppm = n as f32 / tile_m;
    let stains = Fbm::new(sub_seed(seed, 1), 2, 2, 5, 0.55, n);
    let mottle = Fbm::new(sub_seed(seed, 2), 32, 32, 3, 0.6, n);
    // Stones of about 3 cm, but at least 4 texels.
    let stones = Worley::new(sub_seed(seed, 3), 128.min(n / 4));
    let grain_seed = sub_seed(seed, 5);
    let inv = 1.0 / n as f32;
    let data = fill(n, |x, y| {
        let u = (x as f32 + 0.5) * inv;
        let v = (y as f32 + 0.5) * inv;
        let w = stones.at(u, v);
        let stone = w.rand;
        let binder = smoothstep(0.02, 0.2, w.f2 - w.f1);
        let bright_chip = if stone > 0.965 { 0.12 } else { 0.0 };
        0.30 + 0.055 * stains.at(u, v)
            + 0.025 * mottle.at(u, v)
            + binder * ((stone - 0.5) * 0.14 + bright_chip)
            - (1.0 - binder) * 0.045
            + 0.06 * white(grain_seed, x, y)
    });
    let mut c = Canvas { n, data };
    let mut rng = SplitMix64::new(sub_seed(seed, 6));
    let nf = n as f32;
    // Repair patches: darker, smoother rectangles with a sealed (tar) outline.
    for _ in 0..(1 + rng.below(2)) {
        let w = rng.range(0.12, 0.35) as f32 * nf;
        let h = rng.range(0.08, 0.3) as f32 * nf;
        let x0 = rng.uniform_f32() * nf;
        let y0 = rng.uniform_f32() * nf;
        let tone = rng.range(0.18, 0.26) as f32;
        let (x1, y1) = (x0 + w, y0 + h);
        c.modify(x0 - 1.0, y0 - 1.0, x1 + 1.0, y1 + 1.0, |cx, cy, old| {
            let k = box_cov(cx, cy, 0.5, x0, x1, y0, y1);
            lerp(old, tone + (old - 0.3) * 0.35, k)
        });
        let seal = (0.012 * ppm).max(0.6);
        for (a, b) in [
            ([x0, y0], [x1, y0]),
            ([x1, y0], [x1, y1]),
            ([x1, y1], [x0, y1]),
            ([x0, y1], [x0, y0]),
        ] {
            c.segment(a, b, seal, 0.1, 0.8);
        }
    }
    // Cracks: jagged, mostly straight walks with side branches.
    let step = (0.02 * ppm).max(2.0);
    let mut cracks = Vec::new();
    for _ in 0..(2 + rng.below(3)) {
        cracks.push(Crack {
            start: [rng.uniform_f32() * nf, rng.uniform_f32() * nf],
            heading: rng.uniform_f32() * std::f32::consts::TAU,
            steps: (rng.range(0.25, 0.7) as f32 * nf / step) as usize,
            width: rng.range(0.006, 0.012) as f32 * ppm,
        });
    }
    draw_cracks(&mut c, &mut rng, cracks, step, 0.08);
    // Oil stains: soft dark blobs.
    for _ in 0..rng.below(3) {
        let (cx, cy) = (rng.uniform_f32() * nf, rng.uniform_f32() * nf);
        let r = rng.range(0.15, 0.4) as f32 * ppm;
        let depth = rng.range(0.04, 0.09) as f32;
        c.modify(
            cx - 2.0 * r,
            cy - 2.0 * r,
            cx + 2.0 * r,
            cy + 2.0 * r,
            |x, y, old| {
                let d2 = ((x - cx).powi(2) + (y - cy).powi(2)) / (r * r);
                old - depth * (-d2).exp()
            },
        );
    }
    c.data
}

fn concrete(seed: u64, n: usize) -> Vec<f32> {
    let tile_m = Material::Concrete.tile_size_m();
    let pix_m = tile_m / n as f32;
    let slabs = CONCRETE_SLABS as f32;
    let cloud = Fbm::new(sub_seed(seed, 1), 4, 4, 4, 0.5, n);
    let sand = Fbm::new(sub_seed(seed, 2), 64, 64, 3, 0.6, n);
    let edge_wear = Fbm::new(sub_seed(seed, 3), 64, 64, 2, 0.5, n);
    let pits = Worley::new(sub_seed(seed, 4), 256.min(n / 2));
    let slab_rand = CellRandom::new(sub_seed(seed, 5), CONCRETE_SLABS, CONCRETE_SLABS);
    let grain_seed = sub_seed(seed, 7);
    let base = 0.56 + 0.06 * hash_centered(seed, 8, 0);
    let inv = 1.0 / n as f32;
    let hw = 0.5 * CONCRETE_JOINT_M;
    let data = fill(n, |x, y| {
        let u = (x as f32 + 0.5) * inv;
        let v = (y as f32 + 0.5) * inv;
        let (sx, sy) = (u * slabs, v * slabs);
        let (fx, fy) = (sx - floor_fast(sx), sy - floor_fast(sy));
        let [r0, ox, oy, _] = slab_rand.get(floor_i32(sx) as usize, floor_i32(sy) as usize);
        let tone = 0.07 * (r0 - 0.5);
        let d = fx.min(1.0 - fx).min(fy.min(1.0 - fy)) * CONCRETE_SLAB_M;
        let d = d + 0.003 * edge_wear.at(u, v);
        let w = pits.at(u, v);
        let pit = if w.rand < 0.25 {
            0.12 * (1.0 - smoothstep(0.08, 0.3, w.f1))
        } else {
            0.0
        };
        let surface = base + tone + 0.05 * cloud.at(u + ox, v + oy) + 0.035 * sand.at(u, v) - pit
            + 0.05 * white(grain_seed, x, y)
            - 0.07 * (-d / 0.025).exp();
        let joint = line_cov(d / pix_m, hw / pix_m);
        lerp(surface, 0.22 + 0.05 * sand.at(u, v), joint)
    });
    let mut c = Canvas { n, data };
    let mut rng = SplitMix64::new(sub_seed(seed, 9));
    let ppm = 1.0 / pix_m;
    let nf = n as f32;
    // Chewing gum and small stains.
    for _ in 0..(6 + rng.below(10)) {
        let r = rng.range(0.006, 0.018) as f32 * ppm;
        let tone = rng.range(0.3, 0.45) as f32;
        c.disk(
            rng.uniform_f32() * nf,
            rng.uniform_f32() * nf,
            r.max(0.7),
            tone,
            0.75,
        );
    }
    // A crack across one slab.
    let slab_px = nf / slabs;
    let (i, j) = (
        rng.below(CONCRETE_SLABS as u64) as f32,
        rng.below(CONCRETE_SLABS as u64) as f32,
    );
    let step = (0.03 * ppm).max(2.0);
    let crack = Crack {
        start: [(i + rng.uniform_f32()) * slab_px, j * slab_px],
        heading: std::f32::consts::FRAC_PI_2 + rng.range(-0.6, 0.6) as f32,
        steps: (slab_px / step) as usize,
        width: (0.004 * ppm).max(0.8),
    };
    draw_cracks(&mut c, &mut rng, vec![crack], step, 0.2);
    c.data
}

fn brick(seed: u64, n: usize) -> Vec<f32> {
    let tile_m = Material::Brick.tile_size_m();
    let pix_m = tile_m / n as f32;
    let courses = BRICK_COURSES as f32;
    let per_course = BRICKS_PER_COURSE as f32;
    let course_m = tile_m / courses;
    let brick_m = tile_m / per_course;
    let hw = 0.5 * BRICK_MORTAR_M;
    let dirt = Fbm::new(sub_seed(seed, 1), 2, 2, 4, 0.5, n);
    let surface = Fbm::new(sub_seed(seed, 2), 32, 32, 4, 0.55, n);
    let chips = Fbm::new(sub_seed(seed, 3), 128, 128, 2, 0.5, n);
    let sand = Fbm::new(sub_seed(seed, 4), 128, 128, 2, 0.6, n);
    let pores = Worley::new(sub_seed(seed, 5), 256.min(n / 2));
    let brick_rand = CellRandom::new(sub_seed(seed, 6), BRICKS_PER_COURSE, BRICK_COURSES);
    let grain_seed = sub_seed(seed, 7);
    let mortar_tone = 0.66 + 0.08 * hash_centered(seed, 9, 0);
    let inv = 1.0 / n as f32;
    fill(n, |x, y| {
        let u = (x as f32 + 0.5) * inv;
        let v = (y as f32 + 0.5) * inv;
        let rv = v * courses;
        let row = floor_fast(rv);
        let fy = rv - row;
        let offset = if (row as u64) % 2 == 1 { 0.5 } else { 0.0 };
        let bx = u * per_course + offset;
        let col = floor_i32(bx) as usize % BRICKS_PER_COURSE;
        let fx = bx - floor_fast(bx);
        let [h, ox, oy, _] = brick_rand.get(col, row as usize);
        // Per-brick tone: mostly mid, some dark (over-burnt), a few light.
        let tone = 0.42
            + 0.16 * (h - 0.5)
            + if h < 0.08 { -0.12 } else { 0.0 }
            + if h > 0.95 { 0.08 } else { 0.0 };
        let dx = fx.min(1.0 - fx) * brick_m;
        let dy = fy.min(1.0 - fy) * course_m;
        let d = dx.min(dy) + 0.0025 * chips.at(u, v);
        let w = pores.at(u, v);
        let pore = if w.rand < 0.2 {
            0.1 * (1.0 - smoothstep(0.05, 0.3, w.f1))
        } else {
            0.0
        };
        let face = tone + 0.06 * surface.at(u + ox, v + oy) + 0.04 * white(grain_seed, x, y)
            - pore
            - 0.05 * (-d / 0.006).exp();
        // Mortar: recessed, with the shadow of the brick above on its upper part.
        let under_brick = dy < dx && fy > 0.5;
        let mortar = mortar_tone + 0.06 * sand.at(u, v) + 0.04 * white(grain_seed ^ 1, x, y)
            - if under_brick { 0.16 } else { 0.0 };
        let m = line_cov(d / pix_m, hw / pix_m);
        lerp(face, mortar, m) + 0.06 * dirt.at(u, v)
    })
}

/// Glass variants of facade windows.
#[derive(Clone, Copy, Debug)]
enum Glass {
    Dark,
    Reflective,
    Lit,
    Curtain,
    Blinds(f32),
}

fn facade(seed: u64, n: usize) -> Vec<f32> {
    let tile_m = Material::Facade.tile_size_m();
    let pix_m = tile_m / n as f32;
    let h = 0.5 * pix_m;
    let mut rng = SplitMix64::new(sub_seed(seed, 1));
    let wall_tone = rng.range(0.62, 0.78) as f32;
    let frame_tone = if rng.uniform() < 0.6 {
        rng.range(0.85, 0.95)
    } else {
        rng.range(0.12, 0.25)
    } as f32;
    let cells: Vec<(Glass, f32)> = (0..FACADE_COLS * FACADE_ROWS)
        .map(|_| {
            let g = match rng.below(10) {
                0..=3 => Glass::Dark,
                4 | 5 => Glass::Reflective,
                6 => Glass::Lit,
                7 => Glass::Curtain,
                _ => Glass::Blinds(rng.range(0.2, 0.8) as f32),
            };
            (g, rng.uniform_f32())
        })
        .collect();
    let plaster = Fbm::new(sub_seed(seed, 2), 4, 4, 5, 0.5, n);
    let fine = Fbm::new(sub_seed(seed, 3), 64, 64, 2, 0.5, n);
    let streaks = Fbm::new(sub_seed(seed, 4), 32, 2, 3, 0.5, n);
    let clouds = Fbm::new(sub_seed(seed, 5), 8, 4, 4, 0.55, n);
    let grain_seed = sub_seed(seed, 6);
    let inv = 1.0 / n as f32;
    // Window geometry inside a 2 m x 3 m cell (metres, y down).
    let half_w = rng.range(0.45, 0.6) as f32;
    let (wx0, wx1) = (
        0.5 * FACADE_CELL_W_M - half_w,
        0.5 * FACADE_CELL_W_M + half_w,
    );
    let wy0 = rng.range(0.45, 0.7) as f32;
    let wy1 = wy0 + rng.range(1.3, 1.6) as f32;
    let reveal = 0.07;
    let frame = rng.range(0.04, 0.08) as f32;
    let bar = 0.05;
    let mullion = rng.uniform() < 0.8;
    let transom_y = if rng.uniform() < 0.6 {
        wy0 + reveal + rng.range(0.35, 0.5) as f32
    } else {
        -10.0
    };
    fill(n, |x, y| {
        let u = (x as f32 + 0.5) * inv;
        let v = (y as f32 + 0.5) * inv;
        // Shifted so that the tile border runs through the wall between a sill and the band.
        let gx = u * tile_m;
        let gy = wrap_period(v * tile_m + FACADE_BORDER_OFFSET_M, tile_m);
        let col = (floor_fast(gx / FACADE_CELL_W_M) as usize).min(FACADE_COLS - 1);
        let row = (floor_fast(gy / FACADE_CELL_H_M) as usize).min(FACADE_ROWS - 1);
        let lx = gx - col as f32 * FACADE_CELL_W_M;
        let ly = gy - row as f32 * FACADE_CELL_H_M;
        let (glass, var) = cells
            .get(row * FACADE_COLS + col)
            .copied()
            .unwrap_or((Glass::Dark, 0.0));

        // Wall: plaster unevenness, grain, dirt streaks running down from the sills.
        let below_sill = smoothstep(wy1, wy1 + 0.1, ly) * (1.0 - smoothstep(wy1 + 0.1, 2.8, ly));
        let under_window = box_cov(lx, 0.0, 0.05, wx0 - 0.05, wx1 + 0.05, -1.0, 1.0);
        let mut val = wall_tone
            + 0.04 * plaster.at(u, v)
            + 0.02 * fine.at(u, v)
            + 0.03 * white(grain_seed, x, y)
            - 0.06 * below_sill * under_window * (0.5 + 0.5 * streaks.at(u, v));
        // Shadow under the storey band above, then the band itself (cornice) at the cell bottom.
        val -= 0.18 * (1.0 - smoothstep(0.0, 0.08, ly));
        let band = box_cov(lx, ly, h, -1.0, 3.0, 2.78, 3.1);
        let band_tone =
            0.84 + 0.02 * fine.at(u, v) - 0.12 * box_cov(lx, ly, h, -1.0, 3.0, 2.86, 2.88);
        val = lerp(val, band_tone, band);
        // Lintel above the window.
        val = lerp(
            val,
            wall_tone + 0.1,
            box_cov(lx, ly, h, wx0 - 0.05, wx1 + 0.05, wy0 - 0.12, wy0),
        );
        // Reveals: shadowed top and left (light from the upper left), lit right and bottom.
        let hole = box_cov(lx, ly, h, wx0, wx1, wy0, wy1);
        if hole > 0.0 {
            let (ix0, ix1, iy0, iy1) = (wx0 + reveal, wx1 - reveal, wy0 + reveal, wy1 - reveal);
            let mut r = wall_tone - 0.08;
            r = lerp(r, wall_tone - 0.3, box_cov(lx, ly, h, wx0, wx1, wy0, iy0));
            r = lerp(r, wall_tone - 0.18, box_cov(lx, ly, h, wx0, ix0, iy0, wy1));
            r = lerp(r, wall_tone + 0.06, box_cov(lx, ly, h, ix1, wx1, iy0, wy1));
            // Frame with a vertical mullion and a transom.
            let fr = box_cov(lx, ly, h, ix0, ix1, iy0, iy1);
            let mut inner = frame_tone + 0.02 * fine.at(u, v);
            let (gx0, gx1, gy0, gy1) = (ix0 + frame, ix1 - frame, iy0 + frame, iy1 - frame);
            let mid = 0.5 * (ix0 + ix1);
            let pane = box_cov(lx, ly, h, gx0, gx1, gy0, gy1)
                * (1.0
                    - if mullion {
                        box_cov(lx, ly, h, mid - 0.5 * bar, mid + 0.5 * bar, -1.0, 4.0)
                    } else {
                        0.0
                    })
                * (1.0 - box_cov(lx, ly, h, -1.0, 3.0, transom_y, transom_y + bar));
            if pane > 0.0 {
                let ty = ((ly - gy0) / (gy1 - gy0)).clamp(0.0, 1.0);
                let tx = ((lx - gx0) / (gx1 - gx0)).clamp(0.0, 1.0);
                let g = match glass {
                    Glass::Dark => 0.08 + 0.1 * (1.0 - ty) + 0.03 * clouds.at(u, v),
                    Glass::Reflective => {
                        let streak = smoothstep(
                            0.2,
                            0.0,
                            (fract(tx * 1.3 - ty * 0.8 + var) - 0.5).abs() - 0.1,
                        );
                        0.3 + 0.18 * clouds.at(u, v) + 0.25 * streak + 0.15 * (1.0 - ty)
                    }
                    Glass::Lit => {
                        let furniture = box_cov(
                            lx,
                            ly,
                            h,
                            gx0 + 0.2 + 0.3 * var,
                            gx0 + 0.55 + 0.3 * var,
                            gy1 - 0.35,
                            gy1 + 1.0,
                        );
                        lerp(0.8 + 0.04 * clouds.at(u, v), 0.35, furniture)
                    }
                    Glass::Curtain => 0.55 + 0.12 * (lx * 70.0 + 2.0 * clouds.at(u, v)).sin(),
                    Glass::Blinds(f) => {
                        let cover = gy0 + f * (gy1 - gy0);
                        if ly < cover {
                            let slat = fract(ly / 0.035);
                            0.62 + 0.1 * smoothstep(0.6, 0.8, slat)
                                - 0.25 * smoothstep(0.85, 1.0, slat)
                        } else {
                            0.1 + 0.08 * (1.0 - ty)
                        }
                    }
                };
                // Shadow of the frame on the glass at the top.
                let g = g - 0.06 * (1.0 - smoothstep(gy0, gy0 + 0.05, ly));
                inner = lerp(inner, g, pane);
            }
            r = lerp(r, inner, fr);
            val = lerp(val, r, hole);
        }
        // Sill with its shadow beneath.
        val -= 0.2
            * box_cov(lx, ly, h, wx0 - 0.05, wx1 + 0.05, wy1 + 0.06, wy1 + 0.1)
            * (1.0 - smoothstep(wy1 + 0.06, wy1 + 0.1, ly));
        let sill = box_cov(lx, ly, h, wx0 - 0.08, wx1 + 0.08, wy1, wy1 + 0.06);
        lerp(val, 0.9 + 0.02 * fine.at(u, v), sill)
    })
}

fn poster(seed: u64, n: usize) -> Vec<f32> {
    let nf = n as f32;
    let ppm = nf / Material::Poster.tile_size_m();
    let mut rng = SplitMix64::new(sub_seed(seed, 1));
    let bg0 = rng.range(0.05, 0.95) as f32;
    let bg1 = rng.range(0.05, 0.95) as f32;
    let wash = Fbm::new(sub_seed(seed, 2), 1, 1, 3, 0.5, n);
    let inv = 1.0 / nf;
    let data = fill(n, |x, y| {
        let (u, v) = ((x as f32 + 0.5) * inv, (y as f32 + 0.5) * inv);
        lerp(bg0, bg1, smoothstep(-0.5, 0.5, wash.at(u, v)))
    });
    let mut c = Canvas { n, data };
    let picture = Fbm::new(sub_seed(seed, 4), 8, 8, 4, 0.55, n);
    // "Photographs": boxes of sharp-edged blobs between two tones.
    for _ in 0..(1 + rng.below(3)) {
        let (w, h) = (
            rng.range(0.15, 0.4) as f32 * nf,
            rng.range(0.15, 0.4) as f32 * nf,
        );
        let (x0, y0) = (rng.uniform_f32() * nf, rng.uniform_f32() * nf);
        let (t0, t1) = (rng.range(0.0, 0.4) as f32, rng.range(0.6, 1.0) as f32);
        let level = rng.range(-0.2, 0.2) as f32;
        let (x1, y1) = (x0 + w, y0 + h);
        c.modify(x0, y0, x1 + 1.0, y1 + 1.0, |x, y, old| {
            let k = box_cov(x, y, 0.5, x0, x1, y0, y1);
            let f = picture.at(x / nf, y / nf);
            lerp(
                old,
                lerp(t0, t1, smoothstep(level - 0.04, level + 0.04, f)),
                k,
            )
        });
    }
    // A tone far from the background most of the time.
    let pick = |rng: &mut SplitMix64| -> f32 {
        let r = rng.uniform();
        if r < 0.4 {
            rng.range(0.02, 0.25) as f32
        } else if r < 0.8 {
            rng.range(0.75, 0.98) as f32
        } else {
            rng.range(0.3, 0.7) as f32
        }
    };
    // Shapes at three scales (fractions of the tile side), coarse first.
    for (count, lo, hi) in [(7u64, 0.12, 0.4), (30, 0.04, 0.12), (110, 0.01, 0.04)] {
        for _ in 0..count {
            let s = rng.range(lo, hi) as f32 * nf;
            let (cx, cy) = (rng.uniform_f32() * nf, rng.uniform_f32() * nf);
            let val = pick(&mut rng);
            let alpha = if rng.uniform() < 0.85 {
                1.0
            } else {
                rng.range(0.4, 0.8) as f32
            };
            match rng.below(8) {
                0 | 1 => {
                    let aspect = rng.range(0.2, 1.0) as f32;
                    let (w, h) = if rng.uniform() < 0.5 {
                        (s, s * aspect)
                    } else {
                        (s * aspect, s)
                    };
                    c.rect(
                        cx - 0.5 * w,
                        cy - 0.5 * h,
                        cx + 0.5 * w,
                        cy + 0.5 * h,
                        val,
                        alpha,
                    );
                }
                2 => {
                    let angle = rng.uniform_f32() * std::f32::consts::PI;
                    let aspect = rng.range(0.15, 1.0) as f32;
                    c.oriented_rect(cx, cy, 0.5 * s, 0.5 * s * aspect, angle, val, alpha);
                }
                3 => c.disk(cx, cy, 0.5 * s, val, alpha),
                4 => c.ring(
                    cx,
                    cy,
                    0.4 * s,
                    (rng.range(0.03, 0.12) as f32 * s).max(0.7),
                    val,
                    alpha,
                ),
                5 => {
                    let mut p = [[0.0f32; 2]; 3];
                    for q in &mut p {
                        *q = [
                            cx + (rng.uniform_f32() - 0.5) * s,
                            cy + (rng.uniform_f32() - 0.5) * s,
                        ];
                    }
                    c.triangle(p, val, alpha);
                }
                6 => {
                    // Stripes across an oriented box.
                    let angle = rng.uniform_f32() * std::f32::consts::PI;
                    let period = (s * rng.range(0.08, 0.25) as f32).max(2.5);
                    let duty = rng.range(0.3, 0.7) as f32;
                    let (sn, cs) = angle.sin_cos();
                    let a = 0.5 * s;
                    let b = 0.5 * s * rng.range(0.4, 1.0) as f32;
                    let e = a.hypot(b) + 1.0;
                    c.blend([cx - e, cy - e, cx + e, cy + e], val, alpha, |x, y| {
                        let (dx, dy) = (x - cx, y - cy);
                        let (pu, pv) = (dx * cs + dy * sn, dy * cs - dx * sn);
                        let inside = (0.5 - ((pu.abs() - a).max(pv.abs() - b))).clamp(0.0, 1.0);
                        // Distance to the nearest stripe edge, in pixels, for anti-aliasing.
                        let t = fract(pu / period + 10.0) * period;
                        let stripe = (duty * period * 0.5 - (t - duty * period * 0.5).abs() + 0.5)
                            .clamp(0.0, 1.0);
                        inside * stripe
                    });
                }
                _ => {
                    // Checkerboard patch.
                    let cells = 2 + rng.below(5) as usize;
                    let cell = s / cells as f32;
                    let (x0, y0) = (cx - 0.5 * s, cy - 0.5 * s);
                    for j in 0..cells {
                        for i in (j % 2..cells).step_by(2) {
                            let (ax, ay) = (x0 + i as f32 * cell, y0 + j as f32 * cell);
                            c.rect(ax, ay, ax + cell, ay + cell, val, alpha);
                        }
                    }
                }
            }
        }
    }
    // Text blocks: lines of words of 3x5-bit glyphs, sometimes on a contrasting box.
    for _ in 0..(5 + rng.below(4)) {
        let letter_h = (rng.range(0.015, 0.07) as f32 * ppm).max(5.0);
        let bit = letter_h / 5.0;
        let width = rng.range(0.1, 0.4) as f32 * nf;
        let lines = 1 + rng.below(7) as usize;
        let (x0, y0) = (rng.uniform_f32() * nf, rng.uniform_f32() * nf);
        let mut ink = pick(&mut rng);
        if rng.uniform() < 0.6 {
            let boxv = if ink < 0.5 {
                rng.range(0.8, 0.97) as f32
            } else {
                rng.range(0.03, 0.2) as f32
            };
            let h = lines as f32 * 7.0 * bit + 2.0 * bit;
            c.rect(
                x0 - 2.0 * bit,
                y0 - 2.0 * bit,
                x0 + width + 2.0 * bit,
                y0 + h,
                boxv,
                1.0,
            );
        } else if rng.uniform() < 0.5 {
            ink = if ink < 0.5 { 0.02 } else { 0.98 };
        }
        for line in 0..lines {
            let ly = y0 + line as f32 * 7.0 * bit;
            let mut lx = x0;
            let line_end = x0 + width * rng.range(0.6, 1.0) as f32;
            while lx < line_end {
                let letters = 2 + rng.below(7) as usize;
                for _ in 0..letters {
                    let glyph = rng.next_u64() | 0b010_000_010_000_010; // never empty
                    for b in 0..15 {
                        if glyph >> b & 1 == 1 {
                            let (gx, gy) = ((b % 3) as f32, (b / 3) as f32);
                            let (ax, ay) = (lx + gx * bit, ly + gy * bit);
                            c.rect(ax, ay, ax + bit, ay + bit, ink, 1.0);
                        }
                    }
                    lx += 4.0 * bit;
                }
                lx += 3.0 * bit;
            }
        }
    }
    // Print grain.
    let grain_seed = sub_seed(seed, 3);
    for (i, t) in c.data.iter_mut().enumerate() {
        *t += 0.02 * white(grain_seed, i % n, i / n);
    }
    c.data
}

fn plain(seed: u64, n: usize) -> Vec<f32> {
    let f = Fbm::new(sub_seed(seed, 1), 2, 2, 4, 0.5, n);
    let inv = 1.0 / n as f32;
    fill(n, |x, y| {
        let (u, v) = ((x as f32 + 0.5) * inv, (y as f32 + 0.5) * inv);
        0.6 + PLAIN_AMPLITUDE * f.at(u, v).clamp(-1.0, 1.0)
    })
}

fn wood(seed: u64, n: usize) -> Vec<f32> {
    let tile_m = Material::Wood.tile_size_m();
    let pix_m = tile_m / n as f32;
    let rows = WOOD_ROWS as f32;
    let row_m = tile_m / rows;
    let mut rng = SplitMix64::new(sub_seed(seed, 1));
    // Per row: plank length (divides the tile) and the offset of its butt joints.
    let row_layout: Vec<(f32, f32)> = (0..WOOD_ROWS)
        .map(|_| {
            let len = match rng.below(4) {
                0 => 0.5,
                1 | 2 => 1.0,
                _ => 2.0,
            };
            (len, rng.uniform_f32() * len)
        })
        .collect();
    let knots: Vec<(f32, f32, f32)> = (0..(3 + rng.below(4)))
        .map(|_| {
            (
                rng.uniform_f32() * tile_m,
                rng.uniform_f32() * tile_m,
                rng.range(0.006, 0.016) as f32,
            )
        })
        .collect();
    let warp = Fbm::new(sub_seed(seed, 2), 2, 8, 4, 0.5, n);
    let fibres = Fbm::new(sub_seed(seed, 3), 8, 256, 2, 0.5, n);
    let dirt = Fbm::new(sub_seed(seed, 4), 4, 4, 3, 0.5, n);
    let plank_rand = CellRandom::new(sub_seed(seed, 5), WOOD_MAX_PLANKS_PER_ROW, WOOD_ROWS);
    let grain_seed = sub_seed(seed, 6);
    let base = rng.range(0.42, 0.55) as f32;
    let inv = 1.0 / n as f32;
    fill(n, |x, y| {
        let u = (x as f32 + 0.5) * inv;
        let v = (y as f32 + 0.5) * inv;
        let (gx, gy) = (u * tile_m, v * tile_m);
        let rv = v * rows;
        let row = (floor_fast(rv) as usize).min(WOOD_ROWS - 1);
        let fy = rv - floor_fast(rv);
        let (len, off) = row_layout.get(row).copied().unwrap_or((1.0, 0.0));
        let along = gx - off;
        let k = floor_fast(along / len);
        let fx = along / len - k;
        let planks = (tile_m / len).round().max(1.0) as i64;
        let plank = (k as i64).rem_euclid(planks) as usize;
        let [r0, r1, ox, oy] = plank_rand.get(plank, row);
        let tone = 0.09 * (r0 - 0.5);
        let density = 35.0 + 40.0 * r1;
        // Growth rings: stripes across the plank, warped along it, bent around knots.
        let mut t = fy * row_m * density + 3.0 * warp.at(u + ox, v + oy) + 10.0 * (r0 + r1);
        let mut knot_dark = 0.0;
        for &(kx, ky, r) in &knots {
            let dx = wrap_period(gx - kx + 0.5 * tile_m, tile_m) - 0.5 * tile_m;
            let dy = wrap_period(gy - ky + 0.5 * tile_m, tile_m) - 0.5 * tile_m;
            let d2 = (dx * dx + dy * dy * 4.0) / (r * r);
            // exp(-d2 / 9) is below 1e-4 past d2 = 83.
            if d2 < 83.0 {
                t += 2.5 * (-d2 / 9.0).exp();
                knot_dark += 0.25 * (1.0 - smoothstep(0.6, 1.2, d2.sqrt()));
            }
        }
        let ring = 0.5 + 0.5 * (std::f32::consts::TAU * t).sin();
        let grain = ring * ring * ring;
        let seam_d = (fy.min(1.0 - fy) * row_m).min(fx.min(1.0 - fx) * len);
        let surface = base + tone - 0.12 * grain
            + 0.04 * fibres.at(u, v)
            + 0.04 * dirt.at(u, v)
            + 0.025 * white(grain_seed, x, y)
            - knot_dark
            - 0.05 * (-seam_d / 0.004).exp();
        lerp(
            surface,
            0.12,
            line_cov(seam_d / pix_m, 0.5 * WOOD_SEAM_M / pix_m),
        )
    })
}

fn floor_tiles(seed: u64, n: usize) -> Vec<f32> {
    let tile_m = Material::FloorTiles.tile_size_m();
    let pix_m = tile_m / n as f32;
    let tiles = FLOOR_TILES as f32;
    let marble = Fbm::new(sub_seed(seed, 1), 2, 2, 5, 0.6, n);
    let warp = Fbm::new(sub_seed(seed, 2), 4, 4, 2, 0.5, n);
    let grime = Fbm::new(sub_seed(seed, 3), 2, 2, 4, 0.5, n);
    let sand = Fbm::new(sub_seed(seed, 4), 128, 128, 2, 0.5, n);
    let tile_rand = CellRandom::new(sub_seed(seed, 5), FLOOR_TILES, FLOOR_TILES);
    let grain_seed = sub_seed(seed, 6);
    let mut rng = SplitMix64::new(sub_seed(seed, 7));
    let base = rng.range(0.66, 0.8) as f32;
    let grout_tone = rng.range(0.3, 0.5) as f32;
    let inv = 1.0 / n as f32;
    fill(n, |x, y| {
        let u = (x as f32 + 0.5) * inv;
        let v = (y as f32 + 0.5) * inv;
        let (sx, sy) = (u * tiles, v * tiles);
        let (fx, fy) = (sx - floor_fast(sx), sy - floor_fast(sy));
        let [r0, ox, oy, _] = tile_rand.get(floor_i32(sx) as usize, floor_i32(sy) as usize);
        let tone = 0.06 * (r0 - 0.5);
        let m = marble.at(
            u + ox + 0.1 * warp.at(u, v),
            v + oy + 0.1 * warp.at(u + 0.5, v + 0.5),
        );
        let vein = (-(m / 0.02).powi(2)).exp();
        let d = fx.min(1.0 - fx).min(fy.min(1.0 - fy)) * FLOOR_TILE_M;
        let face = base + tone - 0.1 * vein
            + 0.04 * m
            + 0.03 * grime.at(u, v)
            + 0.02 * white(grain_seed, x, y)
            - 0.05 * (-d / 0.004).exp();
        let grout = grout_tone + 0.05 * sand.at(u, v) + 0.03 * grime.at(u, v);
        lerp(
            face,
            grout,
            line_cov(d / pix_m, 0.5 * FLOOR_GROUT_M / pix_m),
        )
    })
}

fn painted_wall(seed: u64, n: usize) -> Vec<f32> {
    let big = Fbm::new(sub_seed(seed, 1), 2, 2, 5, 0.5, n);
    let roller = Fbm::new(sub_seed(seed, 2), 128, 128, 2, 0.5, n);
    let grain_seed = sub_seed(seed, 3);
    let base = 0.74 + 0.08 * hash_centered(seed, 4, 0);
    let inv = 1.0 / n as f32;
    fill(n, |x, y| {
        let (u, v) = ((x as f32 + 0.5) * inv, (y as f32 + 0.5) * inv);
        base + 0.045 * big.at(u, v) + 0.012 * roller.at(u, v) + 0.008 * white(grain_seed, x, y)
    })
}

fn grass(seed: u64, n: usize) -> Vec<f32> {
    let tile_m = Material::Grass.tile_size_m();
    let ppm = n as f32 / tile_m;
    let patches = Fbm::new(sub_seed(seed, 1), 2, 2, 4, 0.55, n);
    let clumps = Fbm::new(sub_seed(seed, 2), 32, 32, 3, 0.6, n);
    let flow = Fbm::new(sub_seed(seed, 3), 4, 4, 2, 0.5, n);
    let grain_seed = sub_seed(seed, 4);
    let inv = 1.0 / n as f32;
    let data = fill(n, |x, y| {
        let (u, v) = ((x as f32 + 0.5) * inv, (y as f32 + 0.5) * inv);
        let p = patches.at(u, v);
        0.33 + 0.12 * p + 0.08 * clumps.at(u, v) + 0.06 * white(grain_seed, x, y)
    });
    let mut c = Canvas { n, data };
    let mut rng = SplitMix64::new(sub_seed(seed, 5));
    let nf = n as f32;
    // Blades: short strokes, light or dark, loosely aligned with a smooth flow field.
    let blades = (n * n) / 12;
    for _ in 0..blades {
        let (x, y) = (rng.uniform_f32() * nf, rng.uniform_f32() * nf);
        let angle = 3.0 * flow.at(x / nf, y / nf) + rng.range(-0.8, 0.8) as f32;
        let len = (rng.range(0.006, 0.02) as f32 * ppm).max(1.5);
        let b = [x + len * angle.cos(), y + len * angle.sin()];
        let delta = if rng.uniform() < 0.5 {
            rng.range(0.08, 0.2)
        } else {
            -rng.range(0.08, 0.18)
        } as f32;
        c.segment_add([x, y], b, 0.35, delta);
    }
    c.data
}

fn ceiling(seed: u64, n: usize) -> Vec<f32> {
    let tile_m = Material::Ceiling.tile_size_m();
    let pix_m = tile_m / n as f32;
    let panels = CEILING_PANELS as f32;
    let specks = Worley::new(sub_seed(seed, 1), 256.min(n / 2));
    let cloud = Fbm::new(sub_seed(seed, 2), 4, 4, 3, 0.5, n);
    let panel_rand = CellRandom::new(sub_seed(seed, 3), CEILING_PANELS, CEILING_PANELS);
    let inv = 1.0 / n as f32;
    let bar_hw = 0.012;
    fill(n, |x, y| {
        let u = (x as f32 + 0.5) * inv;
        let v = (y as f32 + 0.5) * inv;
        let (sx, sy) = (u * panels, v * panels);
        let (i, j) = (floor_i32(sx) as usize, floor_i32(sy) as usize);
        let (fx, fy) = (sx - floor_fast(sx), sy - floor_fast(sy));
        let d = fx.min(1.0 - fx).min(fy.min(1.0 - fy)) * CEILING_PANEL_M;
        let w = specks.at(u, v);
        let speck = if w.rand < 0.5 {
            0.03 * (1.0 - smoothstep(0.1, 0.35, w.f1))
        } else {
            0.0
        };
        let panel = 0.82 + 0.012 * (panel_rand.get(i, j)[0] - 0.5) + 0.012 * cloud.at(u, v)
            - speck
            - 0.04 * line_cov((d - bar_hw) / pix_m, 0.004 / pix_m);
        lerp(panel, 0.86, line_cov(d / pix_m, bar_hw / pix_m))
    })
}

// ---------------------------------------------------------------------------------------------
// Tests
// ---------------------------------------------------------------------------------------------

#[cfg(test)]
mod tests {
    use super::*;

    const N: usize = 128;

    fn mean(xs: &[f32]) -> f64 {
        xs.iter().map(|&x| f64::from(x)).sum::<f64>() / xs.len() as f64
    }

    fn std_dev(xs: &[f32]) -> f64 {
        let m = mean(xs);
        (xs.iter().map(|&x| (f64::from(x) - m).powi(2)).sum::<f64>() / xs.len() as f64).sqrt()
    }

    /// Mean gradient magnitude (forward differences, wrapping), per texel.
    fn mean_gradient(t: &Texture) -> f64 {
        let n = t.size();
        let d = t.texels(0);
        let mut s = 0.0;
        for y in 0..n {
            for x in 0..n {
                let c = f64::from(d[y * n + x]);
                let gx = f64::from(d[y * n + (x + 1) % n]) - c;
                let gy = f64::from(d[((y + 1) % n) * n + x]) - c;
                s += gx.hypot(gy);
            }
        }
        s / (n * n) as f64
    }

    #[test]
    fn material_order_matches_all() {
        for (i, m) in Material::ALL.iter().enumerate() {
            assert_eq!(m.index(), i);
            assert!(m.tile_size_m() > 0.0);
            assert!(!m.name().is_empty());
        }
        let mut names: Vec<_> = Material::ALL.iter().map(|m| m.name()).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), Material::ALL.len());
    }

    #[test]
    fn generation_is_deterministic_and_seed_dependent() {
        for m in Material::ALL {
            let a = generate(m, 11, N);
            let b = generate(m, 11, N);
            let c = generate(m, 12, N);
            assert_eq!(a.texels(0), b.texels(0), "{}", m.name());
            assert_ne!(a.texels(0), c.texels(0), "{}", m.name());
        }
    }

    #[test]
    fn texture_set_does_not_depend_on_thread_count() {
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let three = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .unwrap();
        let a = one.install(|| TextureSet::new(5, 64));
        let b = three.install(|| TextureSet::new(5, 64));
        for m in Material::ALL {
            for l in 0..a.get(m).levels() {
                assert_eq!(
                    a.get(m).texels(l),
                    b.get(m).texels(l),
                    "{} level {l}",
                    m.name()
                );
            }
            assert_eq!(a.get(m).texels(0), generate(m, 5, 64).texels(0));
        }
    }

    #[test]
    fn values_in_unit_interval_and_sizes() {
        for m in Material::ALL {
            for size in [16, 64, 100] {
                let t = generate(m, 3, size);
                let n = size.next_power_of_two();
                assert_eq!(t.size(), n);
                assert_eq!(t.levels(), n.trailing_zeros() as usize + 1);
                for l in 0..t.levels() {
                    assert_eq!(t.texels(l).len(), (n >> l) * (n >> l));
                    assert!(
                        t.texels(l).iter().all(|v| (0.0..=1.0).contains(v)),
                        "{}",
                        m.name()
                    );
                }
            }
        }
        assert_eq!(generate(Material::Brick, 0, 3).size(), MIN_GENERATED_SIZE);
    }

    #[test]
    fn noise_is_periodic() {
        let f = Fbm::new(1, 2, 4, 6, 0.5, 256);
        let w = Worley::new(2, 16);
        for k in 0..50 {
            let v = k as f32 / 50.0;
            assert!((f.at(0.0, v) - f.at(1.0, v)).abs() < 1e-4);
            assert!((f.at(v, 0.0) - f.at(v, 1.0)).abs() < 1e-4);
            assert!((f.at(v, 0.3) - f.at(v - 2.0, 3.3)).abs() < 1e-4);
            assert!((w.at(0.0, v).f1 - w.at(1.0, v).f1).abs() < 1e-4);
            assert!((w.at(v, 0.0).f1 - w.at(v, 1.0).f1).abs() < 1e-4);
        }
    }

    /// Mean absolute difference between consecutive columns (k, k+1 mod n), for every k.
    fn column_steps(d: &[f32], n: usize) -> Vec<f64> {
        (0..n)
            .map(|k| {
                (0..n)
                    .map(|y| f64::from((d[y * n + (k + 1) % n] - d[y * n + k]).abs()))
                    .sum::<f64>()
                    / n as f64
            })
            .collect()
    }

    fn transpose(d: &[f32], n: usize) -> Vec<f32> {
        (0..n * n).map(|i| d[(i % n) * n + i / n]).collect()
    }

    /// Whether the wrap-around step between the last and the first column of `d` looks like an
    /// interior step: at most 1.25x the 95th percentile of the interior column steps.
    fn seam_like_interior(d: &[f32], n: usize) -> Result<(), String> {
        let steps = column_steps(d, n);
        let seam = steps[n - 1];
        let mut sorted = steps[..n - 1].to_vec();
        sorted.sort_by(f64::total_cmp);
        let p95 = sorted[(sorted.len() * 95) / 100];
        if seam <= 1.25 * p95 + 1e-5 {
            Ok(())
        } else {
            Err(format!("seam step {seam} vs interior p95 {p95}"))
        }
    }

    /// Whether the wrap-around column step is no larger than 1.5x the steps right next to it
    /// (a discontinuity stands out against both neighbours).
    fn seam_like_neighbours(d: &[f32], n: usize) -> Result<(), String> {
        let steps = column_steps(d, n);
        let near = [steps[n - 3], steps[n - 2], steps[0], steps[1]];
        let near_max = near.iter().copied().fold(0.0, f64::max);
        if steps[n - 1] <= 1.5 * near_max + 1e-7 {
            Ok(())
        } else {
            Err(format!("seam step {} vs neighbours {near:?}", steps[n - 1]))
        }
    }

    #[test]
    fn seam_check_catches_non_tiling_data() {
        let n = 64;
        let ramp: Vec<f32> = (0..n * n).map(|i| (i % n) as f32 / n as f32).collect();
        assert!(seam_like_interior(&ramp, n).is_err());
        assert!(seam_like_neighbours(&ramp, n).is_err());
        let f = Fbm::new(3, 4, 4, 4, 0.5, n);
        // Sampling a periodic fbm over 0.8 of its period does not tile.
        let cut: Vec<f32> = (0..n * n)
            .map(|i| f.at(0.8 * (i % n) as f32 / n as f32, (i / n) as f32 / n as f32))
            .collect();
        assert!(seam_like_interior(&cut, n).is_err());
        assert!(seam_like_neighbours(&cut, n).is_err());
    }

    #[test]
    fn textures_tile_seamlessly() {
        let n = 256;
        for m in Material::ALL {
            let t = generate(m, 21, n);
            let d = t.texels(0);
            for (axis, d) in [("u", d.clone()), ("v", transpose(&d, n))] {
                for check in [seam_like_interior, seam_like_neighbours] {
                    if let Err(e) = check(&d, n) {
                        panic!("{} along {axis}: {e}", m.name());
                    }
                }
            }
        }
        // Locally, too, for another seed.
        for m in Material::ALL {
            let t = generate(m, 8, n);
            for (axis, d) in [("u", t.texels(0)), ("v", transpose(&t.texels(0), n))] {
                if let Err(e) = seam_like_neighbours(&d, n) {
                    panic!("{} along {axis}: {e}", m.name());
                }
            }
        }
    }

    #[test]
    fn mip_levels_are_box_averages() {
        let t = generate(Material::Poster, 4, 64);
        let m0 = mean(&t.texels(0));
        for l in 1..t.levels() {
            let prev = t.texels(l - 1);
            let cur = t.texels(l);
            let pn = t.size() >> (l - 1);
            let cn = pn / 2;
            for y in 0..cn {
                for x in 0..cn {
                    let s = prev[2 * y * pn + 2 * x]
                        + prev[2 * y * pn + 2 * x + 1]
                        + prev[(2 * y + 1) * pn + 2 * x]
                        + prev[(2 * y + 1) * pn + 2 * x + 1];
                    assert!((cur[y * cn + x] - 0.25 * s).abs() < 1e-6);
                }
            }
            assert!((mean(&cur) - m0).abs() < 1e-5, "level {l}");
        }
        assert_eq!(t.texels(t.levels() - 1).len(), 1);
    }

    #[test]
    fn bilinear_hits_texel_centres_and_wraps() {
        let n = 16;
        let data: Vec<f32> = (0..n * n)
            .map(|i| ((i * 37) % 101) as f32 / 100.0)
            .collect();
        let t = Texture::from_level0(n, data.clone());
        for j in 0..n {
            for i in 0..n {
                let u = (i as f32 + 0.5) / n as f32;
                let v = (j as f32 + 0.5) / n as f32;
                let want = data[j * n + i];
                assert!((t.sample_bilinear(0, u, v) - want).abs() < 1e-6);
                for (du, dv) in [(-1.0, 0.0), (-3.0, 2.0), (5.0, -7.0), (1000.0, -1000.0)] {
                    let got = t.sample_bilinear(0, u + du, v + dv);
                    assert!(
                        (got - want).abs() < 1e-4,
                        "({i},{j}) shifted by ({du},{dv}): {got} vs {want}"
                    );
                }
            }
        }
        // Halfway between the last and the first texel of a row is their average (wrap).
        let u = 0.0;
        let v = 0.5 / n as f32;
        let want = 0.5 * (data[n - 1] + data[0]);
        assert!((t.sample_bilinear(0, u, v) - want).abs() < 1e-6);
        assert!((t.sample_bilinear(0, -1.0, v) - want).abs() < 1e-6);
        // Levels past the end clamp to the 1x1 level.
        let last = t.levels() - 1;
        assert_eq!(t.sample_bilinear(99, 0.3, 0.7), t.texels(last)[0]);
    }

    #[test]
    fn trilinear_matches_levels() {
        let t = generate(Material::Brick, 9, 64);
        for k in 0..40 {
            let (u, v) = (k as f32 * 0.137 - 2.0, k as f32 * 0.291 + 0.05);
            for l in 0..t.levels() {
                assert_eq!(t.sample(u, v, l as f32), t.sample_bilinear(l, u, v));
            }
            assert_eq!(t.sample(u, v, -3.0), t.sample_bilinear(0, u, v));
            assert_eq!(t.sample(u, v, f32::NAN), t.sample_bilinear(0, u, v));
            assert_eq!(
                t.sample(u, v, 50.0),
                t.sample_bilinear(t.levels() - 1, u, v)
            );
            let a = t.sample_bilinear(2, u, v);
            let b = t.sample_bilinear(3, u, v);
            assert!((t.sample(u, v, 2.25) - (a + 0.25 * (b - a))).abs() < 1e-6);
        }
    }

    #[test]
    fn from_level0_sanitises_bad_input() {
        let t = Texture::from_level0(3, vec![f32::NAN, 2.0, -1.0, 0.5]);
        assert_eq!(t.size(), 4);
        assert!(t.texels(0).iter().all(|v| (0.0..=1.0).contains(v)));
        let t = Texture::from_level0(0, Vec::new());
        assert_eq!(t.size(), 1);
        assert_eq!(t.sample(0.2, 0.3, 0.0), 0.0);
        // A 3x3 input is resampled (nearest) onto 4x4.
        let data: Vec<f32> = (0..9).map(|i| i as f32 / 10.0).collect();
        let t = Texture::from_level0(3, data.clone());
        let got = t.texels(0);
        for y in 0..4 {
            for x in 0..4 {
                assert_eq!(got[y * 4 + x], data[(y * 3 / 4) * 3 + x * 3 / 4]);
            }
        }
        // Too little data: the missing texels read 0.
        let t = Texture::from_level0(4, vec![1.0; 6]);
        assert_eq!(t.texels(0).iter().filter(|&&v| v == 1.0).count(), 6);
        assert!(format!("{t:?}").len() < 100);
    }

    #[test]
    fn plain_is_flat_and_structured_materials_are_not() {
        let n = 256;
        let plain = generate(Material::Plain, 1, n);
        let s = std_dev(&plain.texels(0));
        assert!(s < 0.005, "plain std {s}");
        let (lo, hi) = plain
            .texels(0)
            .iter()
            .fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
        assert!(
            hi - 0.6 < 0.004 && 0.6 - lo < 0.004,
            "plain range {lo}..{hi}"
        );
        let g_plain = mean_gradient(&plain);
        for m in [Material::Brick, Material::Facade, Material::Poster] {
            let g = mean_gradient(&generate(m, 1, n));
            assert!(
                g > 10.0 * g_plain && g > 0.02,
                "{}: mean |grad| {g} vs plain {g_plain}",
                m.name()
            );
        }
        for m in Material::ALL {
            let t = generate(m, 1, n);
            eprintln!(
                "{:>13}: std {:.4}, mean |grad| {:.4}",
                m.name(),
                std_dev(&t.texels(0)),
                mean_gradient(&t)
            );
            if m != Material::Plain {
                let s = std_dev(&t.texels(0));
                assert!(s > 0.008, "{} std {s}", m.name());
            }
        }
    }
}
