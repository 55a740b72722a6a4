//! The materials' dimensions, and the generators of the outdoor hard surfaces (asphalt with cracks, concrete, brick, facade).

use super::*;

/// Concrete: slabs per tile side and slab size.
pub(super) const CONCRETE_SLABS: usize = 4;
pub(super) const CONCRETE_SLAB_M: f32 = 1.0;
/// Concrete joint width.
pub(super) const CONCRETE_JOINT_M: f32 = 0.016;
/// Brick: courses and bricks per course in one 4 m tile, and mortar joint width.
pub(super) const BRICK_COURSES: usize = 48;
pub(super) const BRICKS_PER_COURSE: usize = 16;
pub(super) const BRICK_MORTAR_M: f32 = 0.013;
/// Facade: window grid (columns x storeys) and cell size.
pub(super) const FACADE_COLS: usize = 3;
pub(super) const FACADE_ROWS: usize = 2;
pub(super) const FACADE_CELL_W_M: f32 = 2.0;
pub(super) const FACADE_CELL_H_M: f32 = 3.0;
/// Facade: vertical shift of the window grid against the tile edge.
pub(super) const FACADE_BORDER_OFFSET_M: f32 = 2.5;
/// Floor tiles per tile side, their size and the grout width.
pub(super) const FLOOR_TILES: usize = 8;
pub(super) const FLOOR_TILE_M: f32 = 0.25;
pub(super) const FLOOR_GROUT_M: f32 = 0.006;
/// Wood: plank rows per tile and seam width.
pub(super) const WOOD_ROWS: usize = 16;
pub(super) const WOOD_SEAM_M: f32 = 0.003;
/// Wood: the most planks in one row of a tile (the shortest plank is 0.5 m of a 2 m tile).
pub(super) const WOOD_MAX_PLANKS_PER_ROW: usize = 4;
/// Ceiling panels per tile side and panel size.
pub(super) const CEILING_PANELS: usize = 4;
pub(super) const CEILING_PANEL_M: f32 = 0.6;
/// Amplitude bound of the `Plain` material's variation.
pub(super) const PLAIN_AMPLITUDE: f32 = 0.0035;

// ---------------------------------------------------------------------------------------------
// Materials: generators
// ---------------------------------------------------------------------------------------------

/// The start of a crack for [`draw_cracks`] (texel units).
#[derive(Clone, Copy, Debug)]
pub(super) struct Crack {
    pub(super) start: [f32; 2],
    pub(super) heading: f32,
    pub(super) steps: usize,
    pub(super) width: f32,
}

/// Most cracks (including branches) that one call draws.
pub(super) const MAX_CRACKS: usize = 48;

/// Draws cracks as walks of `step`-texel segments whose direction wanders slowly about the
/// heading, with a short-scale zigzag, tapering towards the end and spawning side branches.
pub(super) fn draw_cracks(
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

pub(super) fn asphalt(seed: u64, n: usize) -> Vec<f32> {
    let tile_m = Material::Asphalt.tile_size_m();
    let ppm = n as f32 / tile_m;
    let stains = Fbm::new(sub_seed(seed, 1), 2, 2, 5, 0.55, n);
    let mottle = Fbm::new(sub_seed(seed, 2), 32, 32, 3, 0.6, n);
    // Stones of about 3 cm, but at least 4 texels.
    let stones = Worley::new(sub_seed(seed, 3), 128.min(n / 4));
    let grain_seed = sub_seed(seed, 5);
    let data = fill_uv(n, |x, y, u, v| {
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

pub(super) fn concrete(seed: u64, n: usize) -> Vec<f32> {
    let (_, pix_m) = Material::Concrete.tile_and_texel_m(n);
    let slabs = CONCRETE_SLABS as f32;
    let cloud = Fbm::new(sub_seed(seed, 1), 4, 4, 4, 0.5, n);
    let sand = Fbm::new(sub_seed(seed, 2), 64, 64, 3, 0.6, n);
    let edge_wear = Fbm::new(sub_seed(seed, 3), 64, 64, 2, 0.5, n);
    let pits = Worley::new(sub_seed(seed, 4), 256.min(n / 2));
    let slab_rand = CellRandom::new(sub_seed(seed, 5), CONCRETE_SLABS, CONCRETE_SLABS);
    let grain_seed = sub_seed(seed, 7);
    let base = 0.56 + 0.06 * hash_centered(seed, 8, 0);
    let hw = 0.5 * CONCRETE_JOINT_M;
    let data = fill_uv(n, |x, y, u, v| {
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

pub(super) fn brick(seed: u64, n: usize) -> Vec<f32> {
    let (tile_m, pix_m) = Material::Brick.tile_and_texel_m(n);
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
    fill_uv(n, |x, y, u, v| {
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
pub(super) enum Glass {
    Dark,
    Reflective,
    Lit,
    Curtain,
    Blinds(f32),
}

pub(super) fn facade(seed: u64, n: usize) -> Vec<f32> {
    let (tile_m, pix_m) = Material::Facade.tile_and_texel_m(n);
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
    fill_uv(n, |x, y, u, v| {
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
