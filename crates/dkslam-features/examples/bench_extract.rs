//! Extraction time per stage on real frames: the table that `cargo xtask bench features` prints
//! beside OpenCV's ORB on the same frames (`xtask/peers/opencv_orb.py`).
//!
//! `cargo run --release -p dkslam-features --example bench_extract -- [--extractor orb |
//! learned | MODEL.onnx] [--keypoints N] [--levels L] [--scale F] [--threads T] [--repeats R]
//! IMAGE...`
//! prints one JSON object a line per image and stage, in the schema of the peer script:
//! `{"image", "name", "ms_median", "ms_min", "keypoints"}`. `learned` is the embedded default
//! model (ONNX Runtime must be found: `cargo xtask bench features` provisions it), with the
//! thresholds of `dkslam run`.

use dkslam_features::{
    ExtractorConfig, Features, ModelSource, NetworkExtractor, OrbExtractor, StageTimes,
};

/// One extractor.
enum Extractor {
    Orb(OrbExtractor),
    Network(Box<NetworkExtractor>),
}

impl Extractor {
    fn run(&mut self, img: &image::GrayImage) -> Result<(Features, StageTimes), String> {
        match self {
            Extractor::Orb(o) => o.extract_timed(img),
            Extractor::Network(n) => n.extract_timed(img),
        }
        .map_err(|e| e.to_string())
    }
}

fn main() {
    if let Err(e) = run() {
        eprintln!("bench_orb: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), String> {
    let mut args = std::env::args().skip(1);
    let (mut keypoints, mut levels, mut repeats, mut threads) =
        (2000usize, 8usize, 30usize, 1usize);
    let (mut kind, mut images) = (String::from("orb"), vec![]);
    let mut scale_factor = 1.2f32;
    while let Some(a) = args.next() {
        if a == "--extractor" {
            kind = args.next().ok_or("--extractor needs a name")?;
            continue;
        }
        if a == "--scale" {
            scale_factor = args
                .next()
                .and_then(|v| v.parse().ok())
                .filter(|s: &f32| *s > 1.0)
                .ok_or("--scale needs a number above 1")?;
            continue;
        }
        let mut value = |name: &str| -> Result<usize, String> {
            args.next()
                .and_then(|v| v.parse().ok())
                .ok_or(format!("{name} needs a number"))
        };
        match a.as_str() {
            "--keypoints" => keypoints = value("--keypoints")?,
            "--levels" => levels = value("--levels")?,
            "--threads" => threads = value("--threads")?,
            "--repeats" => repeats = value("--repeats")?.max(1),
            _ => images.push(a),
        }
    }
    if images.is_empty() {
        return Err("no image given".into());
    }
    let config = ExtractorConfig {
        max_keypoints: keypoints,
        levels,
        scale_factor,
        threads,
        ..ExtractorConfig::default()
    };
    let (mut extractor, label) = match kind.as_str() {
        "orb" => (
            Extractor::Orb(OrbExtractor::new(config).map_err(|e| e.to_string())?),
            "dkslam ORB".to_string(),
        ),
        other => {
            let source = if other == "learned" {
                ModelSource::embedded_default()
            } else {
                ModelSource::File(other.into())
            };
            let n = NetworkExtractor::new(&source, config).map_err(|e| e.to_string())?;
            (
                Extractor::Network(Box::new(n)),
                format!("dkslam learned ({other}, {threads} threads)"),
            )
        }
    };
    for path in &images {
        let img = image::open(path)
            .map_err(|e| format!("{path}: {e}"))?
            .to_luma8();
        // One warm-up, then the repeats.
        extractor.run(&img)?;
        let mut runs: Vec<(StageTimes, usize)> = Vec::with_capacity(repeats);
        for _ in 0..repeats {
            let (f, stages) = extractor.run(&img)?;
            runs.push((stages, f.len()));
        }
        let size = format!("{}x{}", img.width(), img.height());
        let median_min = |mut ms: Vec<f64>| {
            ms.sort_by(f64::total_cmp);
            (ms[ms.len() / 2], ms[0])
        };
        let total: Vec<f64> = runs
            .iter()
            .map(|(s, _)| s.total().as_secs_f64() * 1e3)
            .collect();
        let (med, min) = median_min(total);
        println!(
            "{{\"image\": \"{size}\", \"name\": \"{label} {keypoints} keypoints, {levels} levels\", \"ms_median\": {med:.3}, \"ms_min\": {min:.3}, \"keypoints\": {}}}",
            runs[0].1
        );
        if let Extractor::Orb(_) = extractor {
            // FAST alone on level 0, for the peers' FAST rows (one level, so no other stage
            // runs; the fallback threshold is not needed with 2000 corners asked for).
            let mut one = OrbExtractor::new(ExtractorConfig {
                levels: 1,
                ..config
            })
            .map_err(|e| e.to_string())?;
            let mut fast = Vec::with_capacity(repeats);
            for _ in 0..repeats {
                let (_, t) = one.extract_timed(&img).map_err(|e| e.to_string())?;
                fast.push(t.get("FAST").as_secs_f64() * 1e3);
            }
            let (med, min) = median_min(fast);
            println!(
                "{{\"image\": \"{size}\", \"name\": \"dkslam FAST-9 level 0, threshold 20\", \"ms_median\": {med:.3}, \"ms_min\": {min:.3}, \"keypoints\": null}}"
            );
        }
        for (stage, _) in runs[0].0.iter() {
            let ms = runs.iter().map(|(s, _)| s.get(stage).as_secs_f64() * 1e3);
            let (med, min) = median_min(ms.collect());
            println!(
                "{{\"image\": \"{size}\", \"name\": \"{label}: {stage}\", \"ms_median\": {med:.3}, \"ms_min\": {min:.3}, \"keypoints\": null}}"
            );
        }
    }
    Ok(())
}
