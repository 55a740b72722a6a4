//! `cargo xtask eval features`: repeatability and matching score (HPatches-style, with a pixel
//! threshold) on the real Churchill homography set and on synthetic homography warps of rendered
//! frames (SuperPoint-style homographies from `dkslam_maml::homography`, default bounds), and
//! the number of matches between consecutive frames of KITTI 06.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use dkslam_data::augment::{sample_homography, HomographyParams, Map, Rng};
use dkslam_data::synth::{Preset, Sequence, SequenceSpec};
use dkslam_features::model::{random_model, Architecture};
use dkslam_features::{
    match_brute_force, ExtractorConfig, FeatureExtractor, Features, MatchOptions, ModelSource,
    NetworkExtractor, OrbExtractor,
};
use image::GrayImage;
use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

use crate::eval::{markdown_table, text_table};

/// Pixel threshold of a correct correspondence.
pub const CORRECT_PX: f64 = 3.0;
/// Keypoints per image for the homography tests (SuperPoint's protocol uses the best 300 for
/// 240x320 images; these images are larger).
pub const HOMOGRAPHY_KEYPOINTS: usize = 1000;
/// Seed of the synthetic warps.
const WARP_SEED: u64 = 77;

#[derive(Serialize, Default, Clone)]
struct PairScore {
    repeatability: f64,
    matching_score: f64,
    /// The matching score of the float descriptors (mutual nearest neighbours in L2), for the
    /// extractors that have them: what binarisation to 256 bits costs.
    matching_score_float: Option<f64>,
    keypoints: f64,
    /// Hamming distances of the mutual nearest-neighbour matches that land within
    /// [`CORRECT_PX`] (correct) and of the others (wrong): what the tracker's distance
    /// thresholds separate.
    #[serde(skip)]
    distances: (Vec<u32>, Vec<u32>),
}

/// The `q`-quantile (0..1) of `v` (sorted in place); `None` when empty.
fn quantile(v: &mut [u32], q: f64) -> Option<u32> {
    if v.is_empty() {
        return None;
    }
    v.sort_unstable();
    let i = ((v.len() - 1) as f64 * q).round() as usize;
    Some(v[i])
}

/// Quantiles 10, 50 and 90 % of correct and wrong match distances, as one line.
fn distance_summary(d: &(Vec<u32>, Vec<u32>)) -> String {
    let (mut c, mut w) = (d.0.clone(), d.1.clone());
    let q = |v: &mut Vec<u32>| {
        [0.1, 0.5, 0.9]
            .map(|p| quantile(v, p).map_or("-".to_string(), |x| x.to_string()))
            .join(" / ")
    };
    format!(
        "correct {} ({} matches), wrong {} ({} matches)",
        q(&mut c),
        c.len(),
        q(&mut w),
        w.len()
    )
}

/// Mutual nearest neighbours of unit float descriptors (`dim` values each) by dot product.
fn mutual_float_matches(a: &[f32], b: &[f32], dim: usize) -> Vec<(usize, usize)> {
    let (na, nb) = (a.len() / dim, b.len() / dim);
    if na == 0 || nb == 0 {
        return Vec::new();
    }
    let dot = |i: usize, j: usize| -> f32 {
        a[i * dim..(i + 1) * dim]
            .iter()
            .zip(&b[j * dim..(j + 1) * dim])
            .map(|(x, y)| x * y)
            .sum()
    };
    let mut best_b = vec![(f32::NEG_INFINITY, 0usize); nb];
    let mut best_a = Vec::with_capacity(na);
    for i in 0..na {
        let mut best = (f32::NEG_INFINITY, 0usize);
        for (j, bb) in best_b.iter_mut().enumerate() {
            let d = dot(i, j);
            if d > best.0 {
                best = (d, j);
            }
            if d > bb.0 {
                *bb = (d, i);
            }
        }
        best_a.push(best.1);
    }
    best_a
        .into_iter()
        .enumerate()
        .filter(|&(i, j)| best_b[j].1 == i)
        .collect()
}

#[derive(Serialize)]
struct ExtractorReport {
    extractor: String,
    weights: String,
    churchill: Option<PairScore>,
    synthetic_warps: PairScore,
    kitti06_consecutive_matches: Option<f64>,
}

fn warp_point(h: &Matrix3<f64>, x: f64, y: f64) -> Option<(f64, f64)> {
    let p = h * Vector3::new(x, y, 1.0);
    (p.z.abs() > 1e-12).then(|| (p.x / p.z, p.y / p.z))
}

fn inside(p: (f64, f64), w: u32, h: u32) -> bool {
    p.0 >= 0.0 && p.1 >= 0.0 && p.0 <= (w - 1) as f64 && p.1 <= (h - 1) as f64
}

/// Repeatability and matching score of one image pair related by `h` (image 1 -> image 2).
fn score_pair(
    f1: &Features,
    f2: &Features,
    h: &Matrix3<f64>,
    size1: (u32, u32),
    size2: (u32, u32),
) -> Option<PairScore> {
    let hinv = h.try_inverse()?;
    let p1: Vec<(f64, f64)> = f1
        .keypoints
        .iter()
        .map(|k| (k.x as f64, k.y as f64))
        .collect();
    let p2: Vec<(f64, f64)> = f2
        .keypoints
        .iter()
        .map(|k| (k.x as f64, k.y as f64))
        .collect();
    // Keypoints that are visible in the other image.
    let vis1: Vec<usize> = (0..p1.len())
        .filter(|&i| warp_point(h, p1[i].0, p1[i].1).is_some_and(|q| inside(q, size2.0, size2.1)))
        .collect();
    let vis2: Vec<usize> = (0..p2.len())
        .filter(|&j| {
            warp_point(&hinv, p2[j].0, p2[j].1).is_some_and(|q| inside(q, size1.0, size1.1))
        })
        .collect();
    if vis1.is_empty() || vis2.is_empty() {
        return None;
    }
    let near = |a: (f64, f64), set: &[(f64, f64)], idx: &[usize]| {
        idx.iter()
            .any(|&j| (set[j].0 - a.0).hypot(set[j].1 - a.1) <= CORRECT_PX)
    };
    let rep1 = vis1
        .iter()
        .filter(|&&i| warp_point(h, p1[i].0, p1[i].1).is_some_and(|q| near(q, &p2, &vis2)))
        .count();
    let rep2 = vis2
        .iter()
        .filter(|&&j| warp_point(&hinv, p2[j].0, p2[j].1).is_some_and(|q| near(q, &p1, &vis1)))
        .count();
    let repeatability = (rep1 + rep2) as f64 / (vis1.len() + vis2.len()) as f64;
    // Matching score: mutual nearest neighbours (no ratio test) that land within the threshold.
    let opts = MatchOptions {
        max_distance: 256,
        ratio: None,
        cross_check: true,
    };
    let matches = match_brute_force(&f1.binary, &f2.binary, &opts);
    let mut distances = (Vec::new(), Vec::new());
    for m in &matches {
        let ok = warp_point(h, p1[m.query].0, p1[m.query].1)
            .is_some_and(|q| (q.0 - p2[m.train].0).hypot(q.1 - p2[m.train].1) <= CORRECT_PX);
        if ok {
            distances.0.push(m.distance);
        } else {
            distances.1.push(m.distance);
        }
    }
    let correct = distances.0.len();
    let matching_score = 2.0 * correct as f64 / (vis1.len() + vis2.len()) as f64;
    let dim = dkslam_features::DESCRIPTOR_DIM;
    let matching_score_float =
        (!f1.descriptors.is_empty() && !f2.descriptors.is_empty()).then(|| {
            let correct = mutual_float_matches(&f1.descriptors, &f2.descriptors, dim)
                .into_iter()
                .filter(|&(i, j)| {
                    warp_point(h, p1[i].0, p1[i].1)
                        .is_some_and(|q| (q.0 - p2[j].0).hypot(q.1 - p2[j].1) <= CORRECT_PX)
                })
                .count();
            2.0 * correct as f64 / (vis1.len() + vis2.len()) as f64
        });
    Some(PairScore {
        repeatability,
        matching_score,
        matching_score_float,
        keypoints: (p1.len() + p2.len()) as f64 / 2.0,
        distances,
    })
}

fn mean(scores: &[PairScore]) -> PairScore {
    let n = scores.len().max(1) as f64;
    PairScore {
        repeatability: scores.iter().map(|s| s.repeatability).sum::<f64>() / n,
        matching_score: scores.iter().map(|s| s.matching_score).sum::<f64>() / n,
        matching_score_float: scores
            .iter()
            .map(|s| s.matching_score_float)
            .sum::<Option<f64>>()
            .map(|v| v / n),
        keypoints: scores.iter().map(|s| s.keypoints).sum::<f64>() / n,
        distances: (
            scores.iter().flat_map(|s| s.distances.0.clone()).collect(),
            scores.iter().flat_map(|s| s.distances.1.clone()).collect(),
        ),
    }
}

fn read_h(path: &Path) -> Result<Matrix3<f64>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let v: Vec<f64> = text
        .split_whitespace()
        .map(|t| {
            t.parse::<f64>()
                .with_context(|| format!("{}: '{t}' is not a number", path.display()))
        })
        .collect::<Result<_>>()?;
    if v.len() != 9 {
        bail!(
            "{}: expected 9 numbers (a 3x3 homography), found {}",
            path.display(),
            v.len()
        );
    }
    Ok(Matrix3::from_row_slice(&v))
}

fn load_gray(path: &Path) -> Result<GrayImage> {
    Ok(image::open(path)
        .with_context(|| format!("reading {}", path.display()))?
        .to_luma8())
}

/// Warps `img` by `h` (output pixel q samples input at h^-1 q), bilinear, border 0.
fn warp_image(img: &GrayImage, h: &Matrix3<f64>) -> Option<GrayImage> {
    let map = Map {
        width: img.width() as usize,
        height: img.height() as usize,
        data: img.as_raw().iter().map(|&v| f32::from(v)).collect(),
    };
    let warped = map.warped(h)?;
    GrayImage::from_raw(
        img.width(),
        img.height(),
        warped
            .data
            .iter()
            .map(|v| v.round().clamp(0.0, 255.0) as u8)
            .collect(),
    )
}

/// The extractors under test.
pub(crate) fn extractors(
    which: &str,
    cfg: ExtractorConfig,
) -> Result<Vec<(Box<dyn FeatureExtractor>, String)>> {
    let mut out: Vec<(Box<dyn FeatureExtractor>, String)> = Vec::new();
    for name in which.split(',') {
        match name {
            "orb" => out.push((Box::new(OrbExtractor::new(cfg)?), "handcrafted".into())),
            "lite" | "superpoint-bn" => {
                // Random weights of the architecture: the floor a trained model must beat.
                let arch = Architecture::from_name(name).context("architecture")?;
                let (bytes, m) = random_model(arch, 1);
                out.push((
                    Box::new(NetworkExtractor::new(
                        &ModelSource::Bytes(name.into(), bytes),
                        cfg,
                    )?),
                    m.training_run,
                ));
            }
            "default" => {
                let ex = NetworkExtractor::new(&ModelSource::embedded_default(), cfg)?;
                let run = format!("default: {}", ex.manifest().training_run);
                out.push((Box::new(ex), run));
            }
            path if path.ends_with(".onnx") => {
                let ex = NetworkExtractor::new(&ModelSource::File(PathBuf::from(path)), cfg)?;
                let run = ex.manifest().training_run.clone();
                out.push((Box::new(ex), run));
            }
            "all" => out.extend(extractors("orb,default,lite", cfg)?),
            other => bail!(
                "unknown extractor '{other}': expected orb, default, lite, superpoint-bn, a .onnx file or all"
            ),
        }
    }
    Ok(out)
}

/// Runs `cargo xtask eval features`.
pub fn run(root: &Path, which: &str, out_dir: &Path) -> Result<()> {
    let shared = root.join("../shared/data");
    let churchill = shared.join("homography/churchill");
    let kitti = shared.join("kitti/06-first51/image_0");
    let cfg = ExtractorConfig {
        max_keypoints: HOMOGRAPHY_KEYPOINTS,
        ..ExtractorConfig::default()
    };
    // Synthetic: rendered city and room frames, each warped by a random homography.
    let mut synth_pairs = Vec::new();
    for (k, preset) in [Preset::CityLoop, Preset::RoomOrbit]
        .into_iter()
        .enumerate()
    {
        let seq = Sequence::new(&SequenceSpec {
            frames: Some(60),
            ..SequenceSpec::new(preset)
        })?;
        let t = seq.textures();
        let mut r = seq.renderer(&t);
        for i in 0..4 {
            let img = seq.render_frame(&mut r, i * 15);
            let mut rng = Rng::new(WARP_SEED + (k * 10 + i) as u64);
            let h = sample_homography(
                img.width(),
                img.height(),
                &HomographyParams::default(),
                &mut rng,
            )
            .context("homography sampling")?
            .h;
            let warped = warp_image(&img, &h).context("degenerate homography")?;
            synth_pairs.push((img, warped, h));
        }
    }
    let mut reports = Vec::new();
    for (mut ex, weights) in extractors(which, cfg)? {
        let name = ex.name();
        eprintln!("evaluating {name}");
        let churchill_score = if churchill.is_dir() {
            let img1 = load_gray(&churchill.join("1.ppm"))?;
            let f1 = ex.extract(&img1)?;
            let mut scores = Vec::new();
            for k in 2..=6 {
                let img = load_gray(&churchill.join(format!("{k}.ppm")))?;
                let h = read_h(&churchill.join(format!("H_1_{k}")))?;
                let f = ex.extract(&img)?;
                if let Some(s) = score_pair(&f1, &f, &h, img1.dimensions(), img.dimensions()) {
                    scores.push(s);
                }
            }
            Some(mean(&scores))
        } else {
            eprintln!("SKIPPED Churchill: {} not found", churchill.display());
            None
        };
        let mut synth_scores = Vec::new();
        for (a, b, h) in &synth_pairs {
            let (fa, fb) = (ex.extract(a)?, ex.extract(b)?);
            if let Some(s) = score_pair(&fa, &fb, h, a.dimensions(), b.dimensions()) {
                synth_scores.push(s);
            }
        }
        let kitti_matches = if kitti.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(&kitti)?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .collect();
            files.sort();
            let mut prev: Option<Features> = None;
            let mut counts = Vec::new();
            let kcfg_opts = MatchOptions::default();
            for f in &files {
                let feats = ex.extract(&load_gray(f)?)?;
                if let Some(p) = &prev {
                    counts
                        .push(match_brute_force(&p.binary, &feats.binary, &kcfg_opts).len() as f64);
                }
                prev = Some(feats);
            }
            Some(counts.iter().sum::<f64>() / counts.len().max(1) as f64)
        } else {
            eprintln!("SKIPPED KITTI 06: {} not found", kitti.display());
            None
        };
        reports.push(ExtractorReport {
            extractor: name,
            weights,
            churchill: churchill_score,
            synthetic_warps: mean(&synth_scores),
            kitti06_consecutive_matches: kitti_matches,
        });
    }
    let fmt = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{v:.3}"));
    let header = [
        "extractor",
        "weights",
        "Churchill rep.",
        "Churchill MS",
        "Churchill MS float",
        "synthetic rep.",
        "synthetic MS",
        "KITTI 06 matches",
    ];
    let rows: Vec<Vec<String>> = reports
        .iter()
        .map(|r| {
            vec![
                r.extractor.clone(),
                r.weights.clone(),
                fmt(r.churchill.as_ref().map(|s| s.repeatability)),
                fmt(r.churchill.as_ref().map(|s| s.matching_score)),
                fmt(r.churchill.as_ref().and_then(|s| s.matching_score_float)),
                format!("{:.3}", r.synthetic_warps.repeatability),
                format!("{:.3}", r.synthetic_warps.matching_score),
                r.kitti06_consecutive_matches
                    .map_or("n/a".into(), |v| format!("{v:.0}")),
            ]
        })
        .collect();
    println!(
        "keypoint evaluation: {HOMOGRAPHY_KEYPOINTS} keypoints per image, correct within {CORRECT_PX} px; KITTI matches: mutual, ratio 0.9, <= 64 bits\n{}",
        text_table(&header, &rows)
    );
    println!(
        "Hamming distances of the mutual matches on Churchill, 10 / 50 / 90 % quantiles (bits of 256):"
    );
    for r in &reports {
        if let Some(c) = &r.churchill {
            println!(
                "  {} {}: {}",
                r.extractor,
                r.weights,
                distance_summary(&c.distances)
            );
        }
    }
    std::fs::create_dir_all(out_dir)?;
    dkslam_data::write_atomic(
        &out_dir.join("features.json"),
        serde_json::to_string_pretty(&reports)?.as_bytes(),
    )?;
    dkslam_data::write_atomic(
        &out_dir.join("features.md"),
        markdown_table(&header, &rows).as_bytes(),
    )?;
    println!(
        "wrote {0}/features.json and {0}/features.md",
        out_dir.display()
    );
    Ok(())
}
