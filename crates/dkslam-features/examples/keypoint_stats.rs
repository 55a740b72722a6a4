//! Where an extractor puts its keypoints and how they match between two images: a quick
//! diagnosis of a model before it goes into SLAM.
//!
//! ```text
//! cargo run --release -p dkslam-features --example keypoint_stats -- MODEL A.png B.png
//! ```
//!
//! `MODEL` is `orb`, `default` (the embedded model) or a `.onnx` file. Prints the keypoints
//! per cell of a 8x4 grid and per pyramid level for image A, then the brute-force matches
//! (Hamming <= 50, ratio 0.9, cross-checked) between A and B with a histogram of their image
//! displacement: a model whose matches pile up at zero displacement fires on something that
//! does not move with the scene (borders, vignetting, a static overlay).

use std::path::PathBuf;

use dkslam_features::{
    match_brute_force, ExtractorConfig, FeatureExtractor, Features, MatchOptions, ModelSource,
    NetworkExtractor, OrbExtractor,
};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [model, a, b] = args.as_slice() else {
        return Err(
            "usage: keypoint_stats MODEL A.png B.png (MODEL: orb, default or a .onnx)".into(),
        );
    };
    let cfg = ExtractorConfig {
        levels: 8,
        max_keypoints: 2000,
        ..ExtractorConfig::default()
    };
    let mut ex: Box<dyn FeatureExtractor> = match model.as_str() {
        "orb" => Box::new(OrbExtractor::new(cfg)?),
        "default" => Box::new(NetworkExtractor::new(
            &ModelSource::embedded_default(),
            cfg,
        )?),
        path => Box::new(NetworkExtractor::new(
            &ModelSource::File(PathBuf::from(path)),
            cfg,
        )?),
    };
    let load = |p: &str| -> Result<image::GrayImage, Box<dyn std::error::Error>> {
        Ok(image::open(p).map_err(|e| format!("{p}: {e}"))?.to_luma8())
    };
    let (ia, ib) = (load(a)?, load(b)?);
    let fa = ex.extract(&ia)?;
    let fb = ex.extract(&ib)?;
    println!(
        "{}: {} keypoints in A, {} in B",
        ex.name(),
        fa.len(),
        fb.len()
    );
    grid(&fa, ia.width() as f32, ia.height() as f32);
    let mut levels = [0usize; 16];
    for k in &fa.keypoints {
        levels[usize::from(k.level).min(15)] += 1;
    }
    let last = levels.iter().rposition(|&n| n > 0).unwrap_or(0);
    println!("per level: {:?}", &levels[..=last]);
    let matches = match_brute_force(
        &fa.binary,
        &fb.binary,
        &MatchOptions {
            max_distance: 50,
            ratio: Some(0.9),
            cross_check: true,
        },
    );
    let edges = [0.5f32, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, f32::INFINITY];
    let mut hist = [0usize; 9];
    for m in &matches {
        let (p, q) = (&fa.keypoints[m.query], &fb.keypoints[m.train]);
        let d = ((p.x - q.x).powi(2) + (p.y - q.y).powi(2)).sqrt();
        let bin = edges.iter().position(|&e| d < e).unwrap_or(8);
        hist[bin] += 1;
    }
    println!("{} matches; displacement (px) histogram:", matches.len());
    let mut lo = 0.0f32;
    for (e, n) in edges.iter().zip(hist) {
        println!("  [{lo:>4}, {e:>4}): {n}");
        lo = *e;
    }
    Ok(())
}

fn grid(f: &Features, w: f32, h: f32) {
    let (gx, gy) = (8usize, 4usize);
    let mut g = vec![0usize; gx * gy];
    let mut border = 0usize;
    for k in &f.keypoints {
        let cx = ((k.x / w) * gx as f32).clamp(0.0, gx as f32 - 1.0) as usize;
        let cy = ((k.y / h) * gy as f32).clamp(0.0, gy as f32 - 1.0) as usize;
        g[cy * gx + cx] += 1;
        if k.x < 16.0 || k.y < 16.0 || k.x > w - 17.0 || k.y > h - 17.0 {
            border += 1;
        }
    }
    println!("keypoints per cell (8x4 grid over A), {border} within 16 px of the border:");
    for row in g.chunks(gx) {
        println!(
            "  {}",
            row.iter()
                .map(|n| format!("{n:>5}"))
                .collect::<Vec<_>>()
                .join("")
        );
    }
}
