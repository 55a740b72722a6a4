//! Tests of the texture generator.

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
