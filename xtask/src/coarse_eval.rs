//! `cargo xtask eval coarse` (issue 25): the coarse stage over start frames. For each
//! sequence (the KITTI 06 snippet and the synthetic presets room-orbit, city-loop, fast-motion,
//! exposure-jump), each extractor (ORB, learned) and the stage off and on, `dkslam run` (sync,
//! in-process, default configuration otherwise) runs from start frames 0, 2, ..., 20. It
//! reports the tracked share and the median and worst ATE (Sim(3), the final map) per case,
//! and from the runs with the stage on, its per-frame record (`coarse.csv`): how often its pose
//! was used, its error against the final pose beside the constant-velocity prediction's, and
//! on which frames it made the pose worse, by condition. Writes `report.md` and
//! `frames.csv` (every coarse-stage row, with its case) in the output folder.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use dkslam_cli::runner::{run as run_dkslam, RunOptions};

/// The sequences, with the frames each run processes from its start.
const SEQUENCES: [(&str, Option<usize>); 5] = [
    ("kitti-06", None),
    ("room-orbit", Some(200)),
    ("city-loop", Some(200)),
    ("fast-motion", None),
    ("exposure-jump", None),
];

/// One run's figures.
struct RunResult {
    seed: u64,
    frames: usize,
    tracked: usize,
    ate: Option<f64>,
}

/// A coarse-stage frame, from `coarse.csv`.
#[derive(Clone, Debug, Default)]
struct CoarseRow {
    frame: usize,
    verdict: String,
    tracked: bool,
    patches: f64,
    cost_before: f64,
    cost_after: f64,
    gain: f64,
    bias: f64,
    error: Option<(f64, f64)>,
    pred_error: Option<(f64, f64)>,
    motion: Option<(f64, f64)>,
}

fn parse_rows(path: &Path) -> Result<Vec<CoarseRow>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .with_context(|| format!("{}: no column {name}", path.display()))
    };
    let (frame, state) = (col("frame")?, col("state")?);
    let (verdict, patches) = (col("verdict")?, col("patches")?);
    let (cb, ca, gain, bias) = (
        col("cost_before")?,
        col("cost_after")?,
        col("gain")?,
        col("bias")?,
    );
    let pairs = [
        (col("error_rot_deg")?, col("error_trans")?),
        (col("pred_error_rot_deg")?, col("pred_error_trans")?),
        (col("motion_rot_deg")?, col("motion_trans")?),
    ];
    let mut rows = Vec::new();
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let num = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok());
        let pair = |(r, t): (usize, usize)| Some((num(r)?, num(t)?));
        rows.push(CoarseRow {
            frame: num(frame).unwrap_or(0.0) as usize,
            verdict: f.get(verdict).unwrap_or(&"").to_string(),
            tracked: matches!(f.get(state), Some(&"Ok")),
            patches: num(patches).unwrap_or(0.0),
            cost_before: num(cb).unwrap_or(f64::NAN),
            cost_after: num(ca).unwrap_or(f64::NAN),
            gain: num(gain).unwrap_or(1.0),
            bias: num(bias).unwrap_or(0.0),
            error: pair(pairs[0]),
            pred_error: pair(pairs[1]),
            motion: pair(pairs[2]),
        });
    }
    Ok(rows)
}

/// `x` to three decimals, or `-` where there is no value (NaN: no run had an ATE, no frame
/// had both errors).
fn three(x: f64) -> String {
    if x.is_nan() {
        "-".into()
    } else {
        format!("{x:.3}")
    }
}

/// Sim(3) ATE of two runs of the same frames (the stage off and on) over only the frames that
/// both tracked in their final maps, against the ground truth the runs wrote: where the stage
/// keeps a map longer, its whole-map ATE covers frames the other run never scored. `None`
/// when the runs share fewer than 3 frames or a run has no ground truth.
fn common_ate(off: &Path, on: &Path) -> Result<Option<(usize, f64, f64)>> {
    use dkslam_data::metrics::{associate, ate, Association};
    use dkslam_data::{read_trajectory, Trajectory, TrajectoryFormat};
    let gt_path = off.join("groundtruth_tum.txt");
    if !gt_path.is_file() {
        return Ok(None);
    }
    // A run whose final map holds no frame writes an empty file.
    let read = |p: &Path| -> Result<Trajectory> {
        let text =
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
        if text.trim().is_empty() {
            return Ok(Trajectory::default());
        }
        Ok(read_trajectory(p, TrajectoryFormat::Tum)?)
    };
    let gt = read(&gt_path)?;
    let a = read(&off.join("trajectory_tum.txt"))?;
    let b = read(&on.join("trajectory_tum.txt"))?;
    let times = |t: &Trajectory| -> std::collections::BTreeSet<i64> {
        t.poses.iter().filter_map(|p| p.timestamp_ns).collect()
    };
    let common: std::collections::BTreeSet<i64> =
        times(&a).intersection(&times(&b)).copied().collect();
    if common.len() < 3 {
        return Ok(None);
    }
    let score = |t: &Trajectory| -> Result<f64> {
        let kept = Trajectory {
            poses: t
                .poses
                .iter()
                .filter(|p| p.timestamp_ns.is_some_and(|x| common.contains(&x)))
                .copied()
                .collect(),
            explicit_frames: false,
        };
        let pairs = associate(&gt, &kept, Association::default())?;
        Ok(ate(&pairs, Some(dkslam_geom::AlignmentKind::Sim3))?
            .stats
            .rmse)
    };
    Ok(Some((common.len(), score(&a)?, score(&b)?)))
}

/// The median (the mean of the middle two of an even count; NaN when empty), sorting `v`.
pub(crate) fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Which condition a frame falls under, first match in this order: the prediction was poor
/// (its translation error above half the step, or its rotation error above 0.5 degrees), fast
/// rotation (above 2 degrees since the last frame), an exposure change (gain off 1 by more
/// than 0.1, or offset above 0.05), low texture (fewer than 100 patches), else none of these.
fn condition(r: &CoarseRow) -> &'static str {
    let (Some(p), Some(m)) = (r.pred_error, r.motion) else {
        return "untracked";
    };
    if p.1 > 0.5 * m.1.max(1e-6) || p.0 > 0.5 {
        "poor prediction"
    } else if m.0 > 2.0 {
        "fast rotation"
    } else if (r.gain - 1.0).abs() > 0.1 || r.bias.abs() > 0.05 {
        "exposure change"
    } else if r.patches < 100.0 {
        "low texture"
    } else {
        "none of these"
    }
}

/// A tracked frame on which the stage's pose was worse than the prediction: its translation
/// error above the prediction's and above 10 % of the step, or its rotation error above the
/// prediction's and above 0.1 degrees.
fn worse(r: &CoarseRow) -> bool {
    let (Some(e), Some(p), Some(m)) = (r.error, r.pred_error, r.motion) else {
        return false;
    };
    (e.1 > p.1 && e.1 > 0.1 * m.1) || (e.0 > p.0 && e.0 > 0.1)
}

/// Runs the sweep and writes the report. `only` keeps the sequences whose name contains it,
/// `extractors` is "orb", "learned" or both, `starts` the start frames, `modes` "off", "on"
/// or both (the coarse stage).
/// What `cargo xtask eval coarse` runs.
pub struct Sweep<'a> {
    /// The workspace root (`../shared` is found beside it).
    pub root: &'a Path,
    /// Output folder.
    pub out: &'a Path,
    /// Only the sequences whose name contains this.
    pub only: Option<&'a str>,
    /// `orb`, `learned`.
    pub extractors: &'a [String],
    /// Start frames.
    pub starts: &'a [usize],
    /// `off`, `on`.
    pub modes: &'a [String],
    /// `tracker.seed` values.
    pub seeds: &'a [u64],
    /// Configuration file for every run.
    pub config: Option<&'a Path>,
}

/// Writes `base` with each `tracker.seed` of `seeds` to `dir/seed-N.toml` (the folder created
/// first) and returns each seed with its file, in the order given.
pub(crate) fn seed_configs(
    base: &dkslam::SlamConfig,
    seeds: &[u64],
    dir: &Path,
) -> Result<Vec<(u64, PathBuf)>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    seeds
        .iter()
        .map(|&seed| {
            let mut c = base.clone();
            c.tracker.seed = seed;
            let path = dir.join(format!("seed-{seed}.toml"));
            std::fs::write(&path, c.to_toml())
                .with_context(|| format!("writing {}", path.display()))?;
            Ok((seed, path))
        })
        .collect()
}

pub fn run(sweep: &Sweep<'_>) -> Result<()> {
    let &Sweep {
        root,
        out,
        only,
        extractors,
        starts,
        modes,
        seeds,
        config,
    } = sweep;
    let modes: Vec<bool> = modes.iter().map(|m| m == "on").collect();
    // One configuration file per seed: the given one (or the defaults) with `tracker.seed`
    // set. The seed draws the RANSAC samples, and with them the initial map: the spread over
    // seeds is the noise floor that the stage's effect has to stand out from.
    let base = match config {
        Some(p) => dkslam::SlamConfig::from_file(p)?,
        None => dkslam::SlamConfig::default(),
    };
    let configs = seed_configs(&base, seeds, &out.join("configs"))?;
    if extractors.iter().any(|e| e == "learned") {
        let lib = crate::ort_setup::ensure_onnxruntime(root)?;
        std::env::set_var("ORT_DYLIB_PATH", lib);
    }
    let kitti = root.join("../shared/data/kitti/06-first51");
    std::fs::create_dir_all(out)?;
    let mut frames_csv = String::from("sequence,extractor,start,seed,");
    frames_csv.push_str("frame,verdict,tracked,patches,cost_before,cost_after,gain,bias,error_rot_deg,error_trans,pred_error_rot_deg,pred_error_trans,motion_rot_deg,motion_trans,condition\n");
    let mut cases = String::new();
    let mut stage = String::new();
    let mut conditions = String::new();
    let mut common = String::new();
    writeln!(common, "| sequence | extractor | pairs | pairs with under 3 common frames (left out) | common frames (median) | off: median / worst (m) | on: median / worst (m) | pairs where on is better |")?;
    writeln!(common, "|---|---|---|---|---|---|---|---|")?;
    writeln!(cases, "| sequence | extractor | coarse | runs | tracked | ATE median (m) | median per seed | ATE worst (m) | runs without an ATE |")?;
    writeln!(cases, "|---|---|---|---|---|---|---|---|---|")?;
    writeln!(stage, "| sequence | extractor | frames | used | verdicts (not used) | rotation error, stage / prediction (deg, median) | translation error / step, stage / prediction (median) | cost after / before (median) | stage worse than the prediction |")?;
    writeln!(stage, "|---|---|---|---|---|---|---|---|---|")?;
    writeln!(
        conditions,
        "| sequence | extractor | condition | frames | stage worse | share worse |"
    )?;
    writeln!(conditions, "|---|---|---|---|---|---|")?;
    for (seq, frames) in SEQUENCES {
        if only.is_some_and(|o| !seq.contains(o)) {
            continue;
        }
        if seq == "kitti-06" && !kitti.is_dir() {
            eprintln!("{} not found: KITTI 06 left out", kitti.display());
            continue;
        }
        for extractor in extractors {
            let learned = extractor == "learned";
            let mut rows_all: Vec<(usize, u64, CoarseRow)> = Vec::new();
            // Each run's folder by (stage on, start, seed), for the ATE over common frames.
            let mut dirs: std::collections::BTreeMap<(bool, usize, u64), std::path::PathBuf> =
                Default::default();
            for &coarse in &modes {
                let mut results = Vec::new();
                for (&start, (seed, config)) in starts
                    .iter()
                    .flat_map(|s| configs.iter().map(move |c| (s, c)))
                {
                    let dir = out.join("runs").join(format!(
                        "{seq}-{extractor}-{}-{start:02}-s{seed}",
                        u8::from(coarse)
                    ));
                    let dataset = (seq == "kitti-06")
                        .then(|| vec!["kitti".to_string(), kitti.display().to_string()]);
                    eprintln!("{seq} {extractor} coarse {coarse} start {start} seed {seed}");
                    let s = run_dkslam(&RunOptions {
                        dataset,
                        synthetic: seq.into(),
                        config: Some(config.clone()),
                        out: dir.clone(),
                        frames,
                        start,
                        learned,
                        coarse,
                        ..Default::default()
                    })
                    .with_context(|| {
                        format!("{seq} {extractor} coarse {coarse} start {start} seed {seed}")
                    })?;
                    let j = &s.json;
                    let n = |k: &str| j[k].as_f64();
                    results.push(RunResult {
                        seed: *seed,
                        frames: n("frames").unwrap_or(0.0) as usize,
                        tracked: n("tracked").unwrap_or(0.0) as usize,
                        ate: n("ate_sim3_m").filter(|a| a.is_finite()),
                    });
                    if coarse {
                        for r in parse_rows(&dir.join("coarse.csv"))? {
                            rows_all.push((start, *seed, r));
                        }
                    }
                    // The maps are not needed for the report (about 1-4 MB a run).
                    let _ = std::fs::remove_file(dir.join("map.dkmap"));
                    dirs.insert((coarse, start, *seed), dir);
                }
                let frames: usize = results.iter().map(|r| r.frames).sum();
                let tracked: usize = results.iter().map(|r| r.tracked).sum();
                let mut ates: Vec<f64> = results.iter().filter_map(|r| r.ate).collect();
                let without = results.len() - ates.len();
                let per_seed: Vec<String> = configs
                    .iter()
                    .map(|(seed, _)| {
                        let mut v: Vec<f64> = results
                            .iter()
                            .filter(|r| r.seed == *seed)
                            .filter_map(|r| r.ate)
                            .collect();
                        three(median(&mut v))
                    })
                    .collect();
                let worst = ates.iter().copied().fold(f64::NAN, f64::max);
                writeln!(
                    cases,
                    "| {seq} | {extractor} | {} | {} | {tracked} / {frames} ({:.1} %) | {} | {} | {} | {without} |",
                    if coarse { "on" } else { "off" },
                    results.len(),
                    100.0 * tracked as f64 / frames.max(1) as f64,
                    three(median(&mut ates)),
                    per_seed.join(" / "),
                    three(worst),
                )?;
            }
            // Both settings scored over the frames both kept.
            let mut pairs_off = Vec::new();
            let mut pairs_on = Vec::new();
            let mut shared = Vec::new();
            let mut on_better = 0usize;
            let mut no_common = 0usize;
            for (&(coarse, start, seed), off_dir) in &dirs {
                let Some(on_dir) = dirs.get(&(true, start, seed)).filter(|_| !coarse) else {
                    continue;
                };
                if let Some((n, off, on)) = common_ate(off_dir, on_dir)
                    .with_context(|| format!("{seq} {extractor} start {start} seed {seed}"))?
                {
                    shared.push(n as f64);
                    pairs_off.push(off);
                    pairs_on.push(on);
                    on_better += usize::from(on < off);
                } else {
                    no_common += 1;
                }
            }
            if !pairs_off.is_empty() || no_common > 0 {
                let worst = |v: &[f64]| v.iter().copied().fold(f64::NAN, f64::max);
                writeln!(
                    common,
                    "| {seq} | {extractor} | {} | {no_common} | {:.0} | {} / {} | {} / {} | {on_better} |",
                    pairs_off.len(),
                    median(&mut shared),
                    three(median(&mut pairs_off.clone())),
                    three(worst(&pairs_off)),
                    three(median(&mut pairs_on.clone())),
                    three(worst(&pairs_on)),
                )?;
            }
            // The stage's own record.
            let rows: Vec<&CoarseRow> = rows_all.iter().map(|(_, _, r)| r).collect();
            let used = rows.iter().filter(|r| r.verdict == "used").count();
            let mut verdicts: std::collections::BTreeMap<&str, usize> = Default::default();
            for r in rows.iter().filter(|r| r.verdict != "used") {
                *verdicts.entry(r.verdict.as_str()).or_default() += 1;
            }
            let both: Vec<&&CoarseRow> = rows
                .iter()
                .filter(|r| r.error.is_some() && r.pred_error.is_some() && r.motion.is_some())
                .collect();
            let pick = |f: &dyn Fn(&CoarseRow) -> f64| {
                let mut v: Vec<f64> = both.iter().map(|r| f(r)).collect();
                three(median(&mut v))
            };
            let step = |r: &CoarseRow| r.motion.map_or(1.0, |m| m.1.max(1e-6));
            let worse_n = both.iter().filter(|r| worse(r)).count();
            let mut ratio: Vec<f64> = rows
                .iter()
                .filter(|r| r.cost_before > 0.0 && r.cost_after.is_finite())
                .map(|r| r.cost_after / r.cost_before)
                .collect();
            writeln!(
                stage,
                "| {seq} | {extractor} | {} | {used} ({:.0} %) | {} | {} / {} | {} / {} | {} | {worse_n} of {} ({:.0} %) |",
                rows.len(),
                100.0 * used as f64 / rows.len().max(1) as f64,
                if verdicts.is_empty() {
                    "-".to_string()
                } else {
                    verdicts
                        .iter()
                        .map(|(k, v)| format!("{k} {v}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                },
                pick(&|r| r.error.map_or(f64::NAN, |e| e.0)),
                pick(&|r| r.pred_error.map_or(f64::NAN, |e| e.0)),
                pick(&|r| r.error.map_or(f64::NAN, |e| e.1) / step(r)),
                pick(&|r| r.pred_error.map_or(f64::NAN, |e| e.1) / step(r)),
                three(median(&mut ratio)),
                both.len(),
                100.0 * worse_n as f64 / both.len().max(1) as f64,
            )?;
            let mut by: std::collections::BTreeMap<&str, (usize, usize)> = Default::default();
            for r in &both {
                let e = by.entry(condition(r)).or_default();
                e.0 += 1;
                e.1 += usize::from(worse(r));
            }
            for (c, (n, w)) in by {
                writeln!(
                    conditions,
                    "| {seq} | {extractor} | {c} | {n} | {w} | {:.0} % |",
                    100.0 * w as f64 / n.max(1) as f64
                )?;
            }
            for (start, seed, r) in &rows_all {
                let p =
                    |d: Option<(f64, f64)>| d.map_or(",".into(), |(a, b)| format!("{a:.4},{b:.5}"));
                writeln!(
                    frames_csv,
                    "{seq},{extractor},{start},{seed},{},{},{},{},{:.6},{:.6},{:.4},{:.4},{},{},{},{}",
                    r.frame,
                    r.verdict,
                    u8::from(r.tracked),
                    r.patches,
                    r.cost_before,
                    r.cost_after,
                    r.gain,
                    r.bias,
                    p(r.error),
                    p(r.pred_error),
                    p(r.motion),
                    condition(r)
                )?;
            }
        }
    }
    let mut md = String::new();
    writeln!(
        md,
        "# The coarse stage over start frames (`cargo xtask eval coarse`)\n"
    )?;
    writeln!(md, "`dkslam run` (sync, default configuration{}) from start frames {starts:?}, each with the seeds {seeds:?}; KITTI 06 snippet (51 frames), synthetic presets at 640x480 (room-orbit and city-loop: 200 frames from the start). ATE: Sim(3), over the final map.\n", config.map_or(String::new(), |c| format!(", {}", c.display())))?;
    writeln!(md, "## Runs\n\n{cases}")?;
    writeln!(md, "## Over the frames both settings track\n\nEach pair: the runs with the stage off and on from the same start and seed, Sim(3) ATE of each over only the frames both final maps hold (the whole-map ATEs above cover different frames when one run keeps its map longer).\n\n{common}")?;
    writeln!(md, "## The stage, frame by frame (runs with it on)\n\nErrors against the final (local-map) pose; the step is the distance the camera moved since the last frame. \"Worse\": the stage's translation error above the prediction's and above 10 % of the step, or its rotation error above the prediction's and above 0.1 degrees.\n\n{stage}")?;
    writeln!(md, "## Where it is worse, by condition\n\nFirst match: poor prediction (translation error above half the step or rotation error above 0.5 degrees), fast rotation (above 2 degrees a frame), exposure change (gain off 1 by more than 0.1 or offset above 0.05), low texture (fewer than 100 patches).\n\n{conditions}")?;
    let path = out.join("report.md");
    std::fs::write(&path, &md).with_context(|| format!("writing {}", path.display()))?;
    std::fs::write(out.join("frames.csv"), frames_csv)?;
    print!("{md}");
    eprintln!("wrote {}", path.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{common_ate, median, three};

    /// TUM lines `t x 0 0 0 0 0 1` for the given (time s, x) pairs.
    fn tum(points: &[(f64, f64)]) -> String {
        points
            .iter()
            .map(|(t, x)| format!("{t:.1} {x} 0 0 0 0 0 1\n"))
            .collect()
    }

    #[test]
    fn the_common_frames_ate_scores_both_runs_over_the_frames_both_kept() {
        let dir = tempfile::tempdir().unwrap();
        let (off, on) = (dir.path().join("off"), dir.path().join("on"));
        for d in [&off, &on] {
            std::fs::create_dir_all(d).unwrap();
        }
        // Ground truth along x with a bend at t = 4 (y = 1 from there), so that a
        // trajectory that goes straight cannot be aligned onto it.
        let mut gt = String::new();
        for i in 0..10 {
            let y = if i >= 4 { 1.0 } else { 0.0 };
            gt.push_str(&format!("{:.1} {i} {y} 0 0 0 0 1\n", f64::from(i)));
        }
        std::fs::write(off.join("groundtruth_tum.txt"), gt).unwrap();
        // Off tracks frames 0-4 exactly (half scale: Sim(3) absorbs it); on tracks 2-9 and
        // goes straight from frame 4, so over its own frames it is wrong.
        let mut exact = String::new();
        for i in 0..5 {
            let y = if i >= 4 { 0.5 } else { 0.0 };
            exact.push_str(&format!(
                "{:.1} {} {y} 0 0 0 0 1\n",
                f64::from(i),
                0.5 * f64::from(i)
            ));
        }
        std::fs::write(off.join("trajectory_tum.txt"), exact).unwrap();
        let straight: Vec<(f64, f64)> = (2..10).map(|i| (f64::from(i), f64::from(i))).collect();
        std::fs::write(on.join("trajectory_tum.txt"), tum(&straight)).unwrap();
        let (n, a, b) = common_ate(&off, &on).unwrap().unwrap();
        assert_eq!(n, 3, "frames 2, 3 and 4");
        assert!(a < 1e-9, "off is exact over the common frames: {a}");
        assert!(b > 0.05, "on misses the bend at frame 4: {b}");
        // An empty final map, or under 3 common frames, gives no score.
        std::fs::write(on.join("trajectory_tum.txt"), "").unwrap();
        assert!(common_ate(&off, &on).unwrap().is_none());
        std::fs::write(
            on.join("trajectory_tum.txt"),
            tum(&[(3.0, 3.0), (4.0, 4.0)]),
        )
        .unwrap();
        assert!(common_ate(&off, &on).unwrap().is_none());
        // Without a ground truth there is nothing to score.
        std::fs::remove_file(off.join("groundtruth_tum.txt")).unwrap();
        std::fs::write(on.join("trajectory_tum.txt"), tum(&straight)).unwrap();
        assert!(common_ate(&off, &on).unwrap().is_none());
    }

    #[test]
    fn a_missing_median_prints_as_a_dash() {
        assert_eq!(three(median(&mut [])), "-");
        assert_eq!(three(median(&mut [0.2, 0.1, 0.4])), "0.200");
        assert_eq!(three(median(&mut [0.1, 0.2])), "0.150");
    }
}
