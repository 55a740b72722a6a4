//! The generators of posters and of the softer and indoor surfaces (plain, wood, floor tiles, painted wall, grass, ceiling).

use super::*;

pub(super) fn poster(seed: u64, n: usize) -> Vec<f32> {
    let nf = n as f32;
    let ppm = nf / Material::Poster.tile_size_m();
    let mut rng = SplitMix64::new(sub_seed(seed, 1));
    let bg0 = rng.range(0.05, 0.95) as f32;
    let bg1 = rng.range(0.05, 0.95) as f32;
    let wash = Fbm::new(sub_seed(seed, 2), 1, 1, 3, 0.5, n);
    let data = fill_uv(n, |_, _, u, v| {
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

pub(super) fn plain(seed: u64, n: usize) -> Vec<f32> {
    let f = Fbm::new(sub_seed(seed, 1), 2, 2, 4, 0.5, n);
    fill_uv(n, |_, _, u, v| {
        0.6 + PLAIN_AMPLITUDE * f.at(u, v).clamp(-1.0, 1.0)
    })
}

pub(super) fn wood(seed: u64, n: usize) -> Vec<f32> {
    let (tile_m, pix_m) = Material::Wood.tile_and_texel_m(n);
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
    fill_uv(n, |x, y, u, v| {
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

pub(super) fn floor_tiles(seed: u64, n: usize) -> Vec<f32> {
    let (_, pix_m) = Material::FloorTiles.tile_and_texel_m(n);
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
    fill_uv(n, |x, y, u, v| {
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

pub(super) fn painted_wall(seed: u64, n: usize) -> Vec<f32> {
    let big = Fbm::new(sub_seed(seed, 1), 2, 2, 5, 0.5, n);
    let roller = Fbm::new(sub_seed(seed, 2), 128, 128, 2, 0.5, n);
    let grain_seed = sub_seed(seed, 3);
    let base = 0.74 + 0.08 * hash_centered(seed, 4, 0);
    fill_uv(n, |x, y, u, v| {
        base + 0.045 * big.at(u, v) + 0.012 * roller.at(u, v) + 0.008 * white(grain_seed, x, y)
    })
}

pub(super) fn grass(seed: u64, n: usize) -> Vec<f32> {
    let tile_m = Material::Grass.tile_size_m();
    let ppm = n as f32 / tile_m;
    let patches = Fbm::new(sub_seed(seed, 1), 2, 2, 4, 0.55, n);
    let clumps = Fbm::new(sub_seed(seed, 2), 32, 32, 3, 0.6, n);
    let flow = Fbm::new(sub_seed(seed, 3), 4, 4, 2, 0.5, n);
    let grain_seed = sub_seed(seed, 4);
    let data = fill_uv(n, |x, y, u, v| {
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

pub(super) fn ceiling(seed: u64, n: usize) -> Vec<f32> {
    let (_, pix_m) = Material::Ceiling.tile_and_texel_m(n);
    let panels = CEILING_PANELS as f32;
    let specks = Worley::new(sub_seed(seed, 1), 256.min(n / 2));
    let cloud = Fbm::new(sub_seed(seed, 2), 4, 4, 3, 0.5, n);
    let panel_rand = CellRandom::new(sub_seed(seed, 3), CEILING_PANELS, CEILING_PANELS);
    let bar_hw = 0.012;
    fill_uv(n, |_, _, u, v| {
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
