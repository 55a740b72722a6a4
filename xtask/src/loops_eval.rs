//! `cargo xtask eval loops`: precision/recall of the online BoW loop detector on the real
//! rtabmap loop images (`../shared/data/loops/rtabmap`: 84 images, images 41-84 revisit 1-44)
//! on the rendered synthetic `city-loop` (two laps) and on the synthetic descriptor stream with
//! revisits, with ORB descriptors (`dkslam-features`'
//! handcrafted binary descriptor) until the learned extractor is the default for loops.
//!
//! A detection `(query, candidate)` is correct when the ground truth lists it (within
//! `MATCH_TOLERANCE` images of a listed reference). The maximum recall at 100 % precision is
//! found by sweeping `min_score` over the scores that produced a detection (at most
//! `SWEEP_STEPS` of them, evenly spread).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use dkslam_bow::synthetic::{Stream, StreamSpec};
use dkslam_bow::{BowDatabase, BowParams, LoopResult};
use dkslam_data::synth::{Preset, Sequence, SequenceSpec};
use dkslam_features::{ExtractorConfig, FeatureExtractor, OrbExtractor};

/// A detection within this many images of a ground-truth reference counts as correct.
const MATCH_TOLERANCE: i64 = 2;
/// Thresholds tried in the `min_score` sweep.
const SWEEP_STEPS: usize = 12;
/// Extra `min_score` thresholds of the sweep, below the default 0.05.
const LOW_THRESHOLDS: [f64; 6] = [0.005, 0.01, 0.015, 0.02, 0.03, 0.04];
/// Keypoints per image.
const KEYPOINTS: usize = 1000;

struct Run {
    detections: Vec<(usize, usize, f64)>,
}

fn detect(images: &[Vec<[u64; 4]>], params: BowParams) -> Result<Run> {
    let mut db = BowDatabase::<4>::new(params)?;
    let mut detections = Vec::new();
    for (i, img) in images.iter().enumerate() {
        if let LoopResult::Loop(c) = db.add_image(img).result {
            detections.push((i, c.image as usize, c.score));
        }
    }
    Ok(Run { detections })
}

struct Scores {
    precision: f64,
    recall: f64,
    true_positives: usize,
    detections: usize,
}

fn score(run: &Run, truth: &dyn Fn(usize, usize) -> bool, queries_with_loop: usize) -> Scores {
    let tp = run
        .detections
        .iter()
        .filter(|(q, c, _)| truth(*q, *c))
        .count();
    Scores {
        precision: if run.detections.is_empty() {
            1.0
        } else {
            tp as f64 / run.detections.len() as f64
        },
        recall: tp as f64 / queries_with_loop.max(1) as f64,
        true_positives: tp,
        detections: run.detections.len(),
    }
}

/// Runs with the given parameters, then sweeps `min_score` upwards over the detection scores
/// and returns the best recall reached at precision 1 (and its threshold).
fn evaluate(
    name: &str,
    images: &[Vec<[u64; 4]>],
    params: BowParams,
    truth: &dyn Fn(usize, usize) -> bool,
    queries_with_loop: usize,
) -> Result<String> {
    let base = detect(images, params)?;
    let s = score(&base, truth, queries_with_loop);
    let mut thresholds: Vec<f64> = base.detections.iter().map(|d| d.2).collect();
    thresholds.sort_by(f64::total_cmp);
    thresholds.dedup();
    // at most SWEEP_STEPS thresholds, spread over the detection scores
    if thresholds.len() > SWEEP_STEPS {
        let n = thresholds.len();
        thresholds = (0..SWEEP_STEPS)
            .map(|k| thresholds[k * (n - 1) / (SWEEP_STEPS - 1)])
            .collect();
    }
    // Also thresholds below the default, where a descriptor with lower scores (the learned
    // one) starts to detect.
    thresholds.extend(LOW_THRESHOLDS.iter().filter(|&&t| t < params.min_score));
    let mut best = if s.precision >= 1.0 {
        (s.recall, params.min_score)
    } else {
        (0.0f64, f64::NAN)
    };
    for t in thresholds {
        let run = detect(
            images,
            BowParams {
                min_score: t,
                ..params
            },
        )?;
        let r = score(&run, truth, queries_with_loop);
        if r.precision >= 1.0 && r.recall > best.0 {
            best = (r.recall, t);
        }
    }
    Ok(format!(
        "| {name} | {} | {queries_with_loop} | {} | {} | {:.3} | {:.3} | {:.3} (min_score {:.4}) |",
        images.len(),
        s.detections,
        s.true_positives,
        s.precision,
        s.recall,
        best.0,
        best.1
    ))
}

fn read_pairs(path: &Path) -> Result<BTreeSet<(usize, usize)>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut pairs = BTreeSet::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let v: Vec<&str> = line.split_whitespace().collect();
        let parse = |s: &str| {
            s.parse::<usize>().with_context(|| {
                format!("{}:{}: `{s}` is not an image number", path.display(), n + 1)
            })
        };
        if v.len() != 2 {
            bail!("{}:{}: expected `query ref`", path.display(), n + 1);
        }
        let (q, r) = (parse(v[0])?, parse(v[1])?);
        if q == 0 || r == 0 {
            bail!("{}:{}: image numbers are 1-based", path.display(), n + 1);
        }
        pairs.insert((q - 1, r - 1));
    }
    Ok(pairs)
}

pub fn run(root: &Path, extractors: &str, out: &Path) -> Result<()> {
    let rtabmap = root.join("../shared/data/loops/rtabmap");
    let mut rows = Vec::new();
    let header = "| sequence | images | queries with a loop | detections | correct | precision | recall | max recall at 100 % precision |\n|---|---|---|---|---|---|---|---|";
    if rtabmap.is_dir() {
        let pairs = read_pairs(&rtabmap.join("samples_GT_pairs.txt"))?;
        let cfg = ExtractorConfig {
            max_keypoints: KEYPOINTS,
            ..ExtractorConfig::default()
        };
        for (mut ex, weights) in crate::features_eval::extractors(extractors, cfg)? {
            let mut images = Vec::new();
            for k in 1..=84 {
                let path: PathBuf = rtabmap.join(format!("samples/{k}.jpg"));
                let img = image::open(&path)
                    .with_context(|| format!("reading {}", path.display()))?
                    .to_luma8();
                let f = ex.extract(&img)?;
                images.push(f.binary.clone());
            }
            let queries: BTreeSet<usize> = pairs.iter().map(|p| p.0).collect();
            let truth = |q: usize, c: usize| {
                pairs
                    .iter()
                    .any(|&(pq, pr)| pq == q && (pr as i64 - c as i64).abs() <= MATCH_TOLERANCE)
            };
            // 84 images of a slow indoor walk: a short recent window, islands of neighbours.
            let params = BowParams {
                recent_window: 10,
                ..BowParams::default()
            };
            let name = if weights == "handcrafted" {
                "ORB".to_string()
            } else {
                format!("learned {weights}")
            };
            rows.push(evaluate(
                &format!("rtabmap (real, {name}, 1000 keypoints)"),
                &images,
                params,
                &truth,
                queries.len(),
            )?);
            // The descriptors, for timing in a release build:
            // cargo run --release -p dkslam-bow --example bench_bow -- --descriptor-file FILE
            std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
            let tag = if weights == "handcrafted" {
                "orb"
            } else {
                "learned"
            };
            let file = out.join(format!("rtabmap-{tag}.desc"));
            std::fs::write(
                &file,
                dkslam_bow::synthetic::encode_descriptor_file(&images),
            )
            .with_context(|| format!("writing {}", file.display()))?;
            eprintln!("wrote {}", file.display());
        }
    } else {
        eprintln!("SKIPPED rtabmap: {} not found", rtabmap.display());
    }
    // The rendered synthetic loop sequence (two laps of a city block), ground truth from the
    // poses (`Sequence::loop_pairs`: centres within the radius, overlapping views).
    {
        let seq = Sequence::new(&SequenceSpec::new(Preset::CityLoop))?;
        let textures = seq.textures();
        let mut renderer = seq.renderer(&textures);
        let mut ex = OrbExtractor::new(ExtractorConfig {
            max_keypoints: KEYPOINTS,
            ..ExtractorConfig::default()
        })?;
        let mut images = Vec::with_capacity(seq.len());
        for i in 0..seq.len() {
            let f = ex.extract(&seq.render_frame(&mut renderer, i))?;
            images.push(f.binary.clone());
        }
        let pairs: BTreeSet<(usize, usize)> = seq.loop_pairs().into_iter().collect();
        let params = BowParams::default();
        // queries that have a reference outside the recent window
        let queries: BTreeSet<usize> = pairs
            .iter()
            .filter(|&&(q, r)| r + params.recent_window < q)
            .map(|p| p.0)
            .collect();
        let truth = |q: usize, c: usize| {
            pairs.contains(&(q, c))
                || (1..=MATCH_TOLERANCE as usize)
                    .any(|d| pairs.contains(&(q, c + d)) || (c >= d && pairs.contains(&(q, c - d))))
        };
        rows.push(evaluate(
            "synthetic city-loop (rendered, ORB 1000)",
            &images,
            params,
            &truth,
            queries.len(),
        )?);
    }
    // Synthetic descriptor stream with revisits (ground truth: shared lineage).
    let spec = StreamSpec {
        descriptors: 1000,
        ..StreamSpec::default()
    };
    let mut stream = Stream::new(spec);
    let images: Vec<Vec<[u64; 4]>> = (0..900).filter_map(|_| stream.next()).collect();
    let truth = |q: usize, c: usize| stream.shared_fraction(q, c) >= 0.05;
    // queries with a loop: images sharing content with an image outside the recent window
    let window = BowParams::default().recent_window;
    let queries = (0..images.len())
        .filter(|&i| (0..i.saturating_sub(window)).any(|c| truth(i, c)))
        .count();
    rows.push(evaluate(
        "synthetic stream (1000 desc., revisit 50 of every 300)",
        &images,
        BowParams::default(),
        &truth,
        queries,
    )?);
    let report = format!("{header}\n{}\n", rows.join("\n"));
    println!("{report}");
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    std::fs::write(out.join("report.md"), &report)
        .with_context(|| format!("writing {}", out.join("report.md").display()))?;
    Ok(())
}
