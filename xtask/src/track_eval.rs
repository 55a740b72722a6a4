//! `cargo xtask eval track`: the tracker (ORB extractor) on the synthetic presets, with and
//! without the coarse stage, and on the real KITTI 06 snippet: share of tracked frames after
//! initialisation, ATE (Sim(3)), the final state or refusal reason, and the time per stage.
//! Writes `report.md` in the output folder.
//!
//! The tracking code runs at the optimisation level of its own crates (opt-level 3 in dev
//! builds); the timings in docs/ come from a release build of xtask:
//! `cargo run --release -p xtask -- eval track`.

use std::fmt::Write as _;
use std::path::Path;
use std::time::Duration;

use anyhow::{Context, Result};
use dkslam_data::metrics::{associate, ate, Association};
use dkslam_data::synth::{Preset, Sequence, SequenceSpec};
use dkslam_data::trajectory::Trajectory;
use dkslam_data::{Dataset, KittiOdometry};
use dkslam_features::{ExtractorConfig, OrbExtractor};
use dkslam_geom::{AlignmentKind, PinholeCamera};
use dkslam_track::{FrameReport, Mapper, Tracker, TrackerConfig, TrackingState};
use image::GrayImage;

struct Outcome {
    name: String,
    frames: usize,
    init: Option<usize>,
    tracked_after_init: usize,
    after_init: usize,
    tracked_all: usize,
    maps: usize,
    ate: Option<(f64, usize)>,
    last_state: String,
    keyframes: usize,
    /// extract, coarse, fine, local map, keyframe (mean ms over tracked frames)
    times: [f64; 5],
}

fn run_one(
    name: String,
    camera: PinholeCamera,
    frames: usize,
    mut image: impl FnMut(usize) -> Result<(GrayImage, i64)>,
    gt: Option<&Trajectory>,
    keypoints: usize,
    coarse: bool,
) -> Result<Outcome> {
    let ex = ExtractorConfig {
        levels: 8,
        max_keypoints: keypoints,
        threads: 1,
        ..Default::default()
    };
    let pyramid = dkslam_track::pyramid_of(&ex);
    let mut extractor = OrbExtractor::new(ex)?;
    let config = TrackerConfig {
        coarse_stage: coarse,
        ..Default::default()
    };
    let mut tracker = Tracker::new(config, camera)?;
    let mut mapper = Mapper::new()?;
    let mut reports: Vec<FrameReport> = Vec::with_capacity(frames);
    for i in 0..frames {
        let (img, ts) = image(i)?;
        reports.push(tracker.track_image(&mut mapper, &mut extractor, &img, ts, pyramid)?);
    }
    let init = reports
        .iter()
        .rposition(|r| matches!(r.state, TrackingState::Initialised));
    let (tracked_after_init, after_init) = match init {
        Some(i) => (
            reports[i..].iter().filter(|r| r.state.is_tracked()).count(),
            frames - i,
        ),
        None => (0, 0),
    };
    let mut sums = [Duration::ZERO; 5];
    let mut n = 0u32;
    for r in reports
        .iter()
        .filter(|r| matches!(r.state, TrackingState::Ok))
    {
        let t = r.times;
        for (s, d) in sums
            .iter_mut()
            .zip([t.extract, t.coarse, t.fine, t.local_map, t.keyframe])
        {
            *s += d;
        }
        n += 1;
    }
    let times = sums.map(|d| {
        if n == 0 {
            0.0
        } else {
            d.as_secs_f64() * 1e3 / f64::from(n)
        }
    });
    let map = mapper.map();
    let est = Trajectory::from_frame_poses(map.trajectory());
    let ate = match gt {
        Some(gt) => {
            let pairs =
                associate(gt, &est, Association::by_timestamp(1_000_000)).unwrap_or_default();
            if pairs.len() >= 3 {
                Some((
                    ate(&pairs, Some(AlignmentKind::Sim3))?.stats.rmse,
                    pairs.len(),
                ))
            } else {
                None
            }
        }
        None => None,
    };
    let last_state = reports
        .iter()
        .rev()
        .find(|r| !r.state.is_tracked())
        .map(|r| format!("{:?}", r.state))
        .unwrap_or_else(|| "-".into());
    let tracked_all = reports.iter().filter(|r| r.state.is_tracked()).count();
    let maps = mapper.archived_maps().len() + usize::from(!mapper.map().is_empty());
    Ok(Outcome {
        name,
        frames,
        init,
        tracked_after_init,
        after_init,
        tracked_all,
        maps,
        ate,
        last_state,
        keyframes: map.num_keyframes(),
        times,
    })
}

fn synthetic(preset: Preset, width: u32, height: u32, coarse: bool) -> Result<Outcome> {
    let mut spec = SequenceSpec::new(preset);
    spec.width = width;
    spec.height = height;
    let seq = Sequence::new(&spec)?;
    let textures = seq.textures();
    let mut renderer = seq.renderer(&textures);
    let gt = seq.ground_truth();
    let keypoints = if width >= 1000 { 2000 } else { 1000 };
    run_one(
        format!("synthetic {preset} {width}x{height}"),
        seq.camera,
        seq.len(),
        |i| Ok((seq.render_frame(&mut renderer, i), seq.timestamps_ns[i])),
        Some(&gt),
        keypoints,
        coarse,
    )
}

/// Runs the evaluation (the cases whose name contains `only`, when given) and writes
/// `out/report.md`.
pub fn run(root: &Path, out: &Path, only: Option<&str>) -> Result<()> {
    let wanted = |name: &str| only.is_none_or(|o| name.contains(o));
    let mut outcomes = Vec::new();
    for coarse in [false, true] {
        for preset in [Preset::RoomOrbit, Preset::CityLoop, Preset::ExposureJump] {
            if wanted(preset.name()) {
                eprintln!("{preset} (coarse {coarse})");
                outcomes.push((coarse, synthetic(preset, 640, 480, coarse)?));
            }
        }
    }
    for preset in [
        Preset::PureRotation,
        Preset::Static,
        Preset::TexturelessCorridor,
        Preset::FastMotion,
    ] {
        if wanted(preset.name()) {
            eprintln!("{preset}");
            outcomes.push((false, synthetic(preset, 640, 480, false)?));
        }
    }
    if wanted("city-loop-kitti-like") {
        eprintln!("city-loop kitti-like");
        outcomes.push((false, synthetic(Preset::CityLoop, 1226, 370, false)?));
    }
    let kitti_dir = root.join("../shared/data/kitti/06-first51");
    if kitti_dir.is_dir() && wanted("kitti-06") {
        for coarse in [false, true] {
            eprintln!("kitti 06 (coarse {coarse})");
            let ds = KittiOdometry::open(&kitti_dir).context("KITTI 06 snippet")?;
            let frames: Vec<_> = ds.frames().collect();
            let o = run_one(
                "KITTI 06 frames 0-50 1226x370".into(),
                *ds.camera(),
                frames.len(),
                |i| Ok((frames[i].load_gray()?, frames[i].timestamp_ns)),
                ds.ground_truth(),
                2000,
                coarse,
            )?;
            outcomes.push((coarse, o));
        }
    }
    let mut md = String::new();
    writeln!(md, "# Tracking evaluation (`cargo xtask eval track`)\n")?;
    writeln!(md, "ORB extractor (8 levels, scale 1.2, 1000 keypoints at 640x480, 2000 at 1226x370), default `TrackerConfig` apart from the coarse stage; ATE after Sim(3) alignment over the frames of the final map; times are means over tracked frames (ms).\n")?;
    writeln!(md, "| sequence | coarse | frames | tracked (all) | maps | last initialised at | tracked after it | ATE rmse (m) | keyframes | last untracked state | extract | coarse | fine | local map | keyframe |")?;
    writeln!(
        md,
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    )?;
    for (coarse, o) in &outcomes {
        let ate = o
            .ate
            .map_or("-".into(), |(e, n)| format!("{e:.3} ({n} poses)"));
        let mut state = o.last_state.clone();
        state.truncate(90);
        writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} / {} | {} | {} | {} | {:.1} | {:.1} | {:.2} | {:.2} | {:.1} |",
            o.name,
            if *coarse { "on" } else { "off" },
            o.frames,
            o.tracked_all,
            o.maps,
            o.init.map_or("never".into(), |i| i.to_string()),
            o.tracked_after_init,
            o.after_init,
            ate,
            o.keyframes,
            state,
            o.times[0],
            o.times[1],
            o.times[2],
            o.times[3],
            o.times[4]
        )?;
    }
    std::fs::create_dir_all(out)?;
    let path = out.join("report.md");
    std::fs::write(&path, &md).with_context(|| format!("writing {}", path.display()))?;
    print!("{md}");
    eprintln!("wrote {}", path.display());
    Ok(())
}
