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

mod noise;
#[allow(unused_imports)]
use noise::*;
mod materials;
#[allow(unused_imports)]
use materials::*;
mod surfaces;
#[allow(unused_imports)]
use surfaces::*;
#[cfg(test)]
mod tests;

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

    /// The tile's side and one texel's side, metres, for a texture of `n x n` texels.
    fn tile_and_texel_m(self, n: usize) -> (f32, f32) {
        let tile_m = self.tile_size_m();
        (tile_m, tile_m / n as f32)
    }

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

// ---------------------------------------------------------------------------------------------
// Materials: dimensions
// ---------------------------------------------------------------------------------------------

// ---------------------------------------------------------------------------------------------
// Tests
// ---------------------------------------------------------------------------------------------
