//! `cargo xtask eval`: metrics of an estimate against ground truth, with a table on stdout and
//! `report.json`, `report.md` and a top-view plot in the output folder; and `cargo xtask eval
//! kitti`: the per-sequence table of the DK-SLAM paper from a KITTI root and a results folder.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use dkslam_data::metrics::{self, Association, Delta, ErrorStats, KittiLengthError, KittiResult};
use dkslam_data::{read_trajectory, Trajectory, TrajectoryFormat};
use dkslam_geom::AlignmentKind;
use nalgebra::Vector3;
use serde::Serialize;

use crate::plot;

/// Alignment names on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Align {
    /// Rotation + translation (evo `-a`, kitti-odom-eval `6dof`).
    Se3,
    /// Rotation + translation + scale (evo `-as`, kitti-odom-eval `7dof`); for monocular runs.
    Sim3,
    /// Compare the raw poses.
    None,
}

impl Align {
    pub fn kind(self) -> Option<AlignmentKind> {
        match self {
            Align::Se3 => Some(AlignmentKind::Se3),
            Align::Sim3 => Some(AlignmentKind::Sim3),
            Align::None => None,
        }
    }

    fn label(self) -> &'static str {
        match self {
            Align::Se3 => "SE(3)",
            Align::Sim3 => "Sim(3)",
            Align::None => "none",
        }
    }
}

/// Trajectory formats on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    Kitti,
    Tum,
    Euroc,
}

impl From<Format> for TrajectoryFormat {
    fn from(f: Format) -> Self {
        match f {
            Format::Kitti => TrajectoryFormat::Kitti,
            Format::Tum => TrajectoryFormat::Tum,
            Format::Euroc => TrajectoryFormat::Euroc,
        }
    }
}

/// Writes `table` to `OUT/report.md` (creating the folder; atomic) and returns the path.
pub fn write_report(out: &Path, table: &str) -> Result<PathBuf> {
    let path = out.join("report.md");
    dkslam_data::write_atomic(&path, table.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// Options of a pair evaluation.
#[derive(Debug, Clone)]
pub struct PairOptions {
    pub gt: PathBuf,
    pub est: PathBuf,
    pub format: Option<Format>,
    pub align: Align,
    pub delta: f64,
    pub delta_meters: bool,
    pub all_pairs: bool,
    pub max_diff_s: f64,
    pub offset_s: f64,
    pub out: PathBuf,
    pub title: Option<String>,
}

impl PairOptions {
    /// A KITTI-format estimate against KITTI-format ground truth, Sim(3)-aligned, RPE over one
    /// frame, timestamps matched within 10 ms (the demo's and `eval kitti`'s report).
    pub fn kitti_sim3(gt: PathBuf, est: PathBuf, out: PathBuf, title: String) -> Self {
        Self {
            gt,
            est,
            format: Some(Format::Kitti),
            align: Align::Sim3,
            delta: 1.0,
            delta_meters: false,
            all_pairs: false,
            max_diff_s: 0.01,
            offset_s: 0.0,
            out,
            title: Some(title),
        }
    }
}

#[derive(Serialize)]
struct AteSet {
    se3: ErrorStats,
    sim3: ErrorStats,
    sim3_scale: f64,
    none: ErrorStats,
}

#[derive(Serialize)]
struct RpeReport {
    delta: String,
    alignment: Align,
    pairs: usize,
    trans_m: ErrorStats,
    rot_deg: ErrorStats,
}

#[derive(Serialize)]
struct KittiReport {
    alignment: Align,
    t_rel_percent: f64,
    r_rel_deg_per_100m: f64,
    segments: usize,
    per_length: Vec<KittiLengthError>,
    ate_m: f64,
    rpe_trans_m: f64,
    rpe_rot_deg: f64,
    path_length_m: f64,
}

impl KittiReport {
    fn new(r: &KittiResult, alignment: Align) -> Self {
        Self {
            alignment,
            t_rel_percent: r.t_rel_percent,
            r_rel_deg_per_100m: r.r_rel_deg_per_100m,
            segments: r.segments.len(),
            per_length: r.per_length.clone(),
            ate_m: r.ate_m,
            rpe_trans_m: r.rpe_trans_m,
            rpe_rot_deg: r.rpe_rot_deg,
            path_length_m: r.path_length_m,
        }
    }
}

#[derive(Serialize)]
struct PairReport {
    tool: &'static str,
    ground_truth: String,
    estimate: String,
    format: String,
    association: String,
    gt_poses: usize,
    est_poses: usize,
    pairs: usize,
    alignment: Align,
    ate_m: AteSet,
    ate_chosen_m: ErrorStats,
    rpe: RpeReport,
    kitti: Option<KittiReport>,
    /// For KITTI drives shorter than the devkit's 100 m: t_rel / r_rel over 10-50 m segments.
    kitti_short_segments: Option<KittiReport>,
    plot: String,
}

fn read(path: &Path, format: TrajectoryFormat) -> Result<Trajectory> {
    if !path.is_file() {
        bail!("{}: no such file", path.display());
    }
    Ok(read_trajectory(path, format)?)
}

/// Runs `cargo xtask eval --gt --est`.
pub fn run_pair(o: &PairOptions) -> Result<()> {
    for (what, p) in [("ground truth", &o.gt), ("estimate", &o.est)] {
        if !p.is_file() {
            bail!("{}: no such file ({what})", p.display());
        }
    }
    let format = match o.format {
        Some(f) => f.into(),
        None => dkslam_data::detect_format(&o.gt)?,
    };
    let gt = read(&o.gt, format)?;
    let est = read(&o.est, format)?;
    if !(o.max_diff_s >= 0.0 && o.max_diff_s.is_finite()) {
        bail!(
            "--max-diff must be a non-negative number of seconds, got {}",
            o.max_diff_s
        );
    }
    let (how, how_label) = if format == TrajectoryFormat::Kitti {
        (Association::Frame, "by frame index".to_string())
    } else {
        (
            Association::Timestamp {
                max_diff_ns: (o.max_diff_s * 1e9).round() as i64,
                offset_ns: (o.offset_s * 1e9).round() as i64,
            },
            format!(
                "by timestamp, max diff {} s, offset {} s",
                o.max_diff_s, o.offset_s
            ),
        )
    };
    let pairs = metrics::associate(&gt, &est, how)
        .with_context(|| format!("associating {} with {}", o.gt.display(), o.est.display()))?;
    let ate_se3 = metrics::ate(&pairs, Some(AlignmentKind::Se3))?;
    let ate_sim3 = metrics::ate(&pairs, Some(AlignmentKind::Sim3))?;
    let ate_none = metrics::ate(&pairs, None)?;
    let chosen = match o.align {
        Align::Se3 => &ate_se3,
        Align::Sim3 => &ate_sim3,
        Align::None => &ate_none,
    };
    let delta = if o.delta_meters {
        Delta::Meters(o.delta)
    } else {
        if !(o.delta >= 1.0 && o.delta.fract() == 0.0) {
            bail!(
                "--delta in frames must be a positive whole number, got {}",
                o.delta
            );
        }
        Delta::Frames(o.delta as usize)
    };
    let rpe = metrics::rpe(&pairs, delta, o.align.kind(), o.all_pairs)?;
    let kitti = if format == TrajectoryFormat::Kitti {
        let k = metrics::kitti_odometry(&gt, &est, o.align.kind())?;
        (!k.segments.is_empty()).then(|| KittiReport::new(&k, o.align))
    } else {
        None
    };
    let kitti_short_segments = if format == TrajectoryFormat::Kitti && kitti.is_none() {
        let k = metrics::kitti_odometry_lengths(
            &gt,
            &est,
            o.align.kind(),
            &metrics::SHORT_SEGMENT_LENGTHS_M,
        )?;
        (!k.segments.is_empty()).then(|| KittiReport::new(&k, o.align))
    } else {
        None
    };

    std::fs::create_dir_all(&o.out).with_context(|| format!("creating {}", o.out.display()))?;
    let plot_path = o.out.join("trajectory.png");
    let title = o.title.clone().unwrap_or_else(|| {
        format!(
            "{} vs {} ({} aligned)",
            file_name(&o.est),
            file_name(&o.gt),
            o.align.label()
        )
    });
    let gt_pos: Vec<Vector3<f64>> = gt.positions();
    let est_pos: Vec<Vector3<f64>> = chosen
        .aligned_est
        .iter()
        .map(|m| m.fixed_view::<3, 1>(0, 3).into_owned())
        .collect();
    plot::plot_top_view(&plot_path, &title, &gt_pos, &est_pos)?;

    let delta_label = match delta {
        Delta::Frames(d) => format!("{d} frame{}", if d == 1 { "" } else { "s" }),
        Delta::Meters(m) => format!("{m} m"),
    };
    let report = PairReport {
        tool: "dkslam xtask eval",
        ground_truth: o.gt.display().to_string(),
        estimate: o.est.display().to_string(),
        format: format.to_string(),
        association: how_label.clone(),
        gt_poses: gt.len(),
        est_poses: est.len(),
        pairs: pairs.len(),
        alignment: o.align,
        ate_m: AteSet {
            se3: ate_se3.stats,
            sim3: ate_sim3.stats,
            sim3_scale: ate_sim3.scale,
            none: ate_none.stats,
        },
        ate_chosen_m: chosen.stats,
        rpe: RpeReport {
            delta: format!(
                "{delta_label}{}",
                if o.all_pairs {
                    ", all pairs"
                } else {
                    ", consecutive pairs"
                }
            ),
            alignment: o.align,
            pairs: rpe.id_pairs.len(),
            trans_m: rpe.trans,
            rot_deg: rpe.rot_deg,
        },
        kitti,
        kitti_short_segments,
        plot: plot_path.display().to_string(),
    };

    let mut rows: Vec<(String, String)> = vec![
        (
            "ATE rmse, SE(3) aligned [m]".into(),
            format!("{:.6}", report.ate_m.se3.rmse),
        ),
        (
            "ATE rmse, Sim(3) aligned [m]".into(),
            format!(
                "{:.6}  (scale {:.6})",
                report.ate_m.sim3.rmse, report.ate_m.sim3_scale
            ),
        ),
        (
            "ATE rmse, no alignment [m]".into(),
            format!("{:.6}", report.ate_m.none.rmse),
        ),
        (
            format!("ATE {} mean / median / max [m]", o.align.label()),
            format!(
                "{:.6} / {:.6} / {:.6}",
                chosen.stats.mean, chosen.stats.median, chosen.stats.max
            ),
        ),
        (
            format!("RPE trans rmse / mean, {} [m]", report.rpe.delta),
            format!("{:.6} / {:.6}", rpe.trans.rmse, rpe.trans.mean),
        ),
        (
            format!("RPE rot rmse / mean, {} [deg]", report.rpe.delta),
            format!("{:.6} / {:.6}", rpe.rot_deg.rmse, rpe.rot_deg.mean),
        ),
    ];
    if let Some(k) = &report.kitti {
        rows.push(("KITTI t_rel [%]".into(), format!("{:.4}", k.t_rel_percent)));
        rows.push((
            "KITTI r_rel [deg/100 m]".into(),
            format!("{:.4}", k.r_rel_deg_per_100m),
        ));
    } else if let Some(k) = &report.kitti_short_segments {
        rows.push((
            "KITTI t_rel / r_rel (100-800 m)".into(),
            "n/a (ground truth shorter than 100 m)".into(),
        ));
        rows.push((
            "t_rel over 10-50 m segments [%] (not the devkit's)".into(),
            format!("{:.4}", k.t_rel_percent),
        ));
        rows.push((
            "r_rel over 10-50 m segments [deg/100 m]".into(),
            format!("{:.4}", k.r_rel_deg_per_100m),
        ));
    } else if format == TrajectoryFormat::Kitti {
        rows.push((
            "KITTI t_rel / r_rel".into(),
            "n/a (ground truth shorter than 100 m)".into(),
        ));
    }
    let header = format!(
        "{} vs {}\nformat {}, {} pairs ({}), {} ground-truth and {} estimated poses",
        o.est.display(),
        o.gt.display(),
        format,
        pairs.len(),
        how_label,
        gt.len(),
        est.len()
    );
    println!(
        "{header}\n{}",
        text_table(&["metric", "value"], &rows_to_vec(&rows))
    );

    let mut md = String::new();
    let _ = writeln!(md, "# Trajectory evaluation\n");
    let _ = writeln!(
        md,
        "- ground truth: `{}`\n- estimate: `{}`",
        report.ground_truth, report.estimate
    );
    let _ = writeln!(
        md,
        "- format {}, {} pairs ({})\n",
        report.format, report.pairs, report.association
    );
    md.push_str(&markdown_table(&["metric", "value"], &rows_to_vec(&rows)));
    if let Some(k) = &report.kitti {
        let _ = writeln!(md, "\n## KITTI segments ({} aligned)\n", o.align.label());
        md.push_str(&per_length_table(&k.per_length));
    }
    let _ = writeln!(md, "\n![trajectory](trajectory.png)");
    write_reports(&o.out, &report, &md)?;
    println!(
        "wrote {0}/report.json, {0}/report.md, {0}/trajectory.png",
        o.out.display()
    );
    Ok(())
}

fn rows_to_vec(rows: &[(String, String)]) -> Vec<Vec<String>> {
    rows.iter()
        .map(|(a, b)| vec![a.clone(), b.clone()])
        .collect()
}

fn file_name(p: &Path) -> String {
    p.file_name().map_or_else(
        || p.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

fn per_length_table(per_length: &[KittiLengthError]) -> String {
    let rows: Vec<Vec<String>> = per_length
        .iter()
        .map(|l| {
            vec![
                format!("{}", l.length_m),
                format!("{:.4}", l.t_rel_percent),
                format!("{:.4}", l.r_rel_deg_per_100m),
                l.count.to_string(),
            ]
        })
        .collect();
    markdown_table(
        &["length [m]", "t_rel [%]", "r_rel [deg/100 m]", "segments"],
        &rows,
    )
}

fn write_reports(out: &Path, report: &impl Serialize, md: &str) -> Result<()> {
    let json = serde_json::to_string_pretty(report)?;
    dkslam_data::write_atomic(&out.join("report.json"), json.as_bytes())?;
    dkslam_data::write_atomic(&out.join("report.md"), md.as_bytes())?;
    Ok(())
}

/// A plain-text table with aligned columns.
pub fn text_table(header: &[&str], rows: &[Vec<String>]) -> String {
    let mut widths: Vec<usize> = header.iter().map(|h| h.chars().count()).collect();
    for r in rows {
        for (w, c) in widths.iter_mut().zip(r) {
            *w = (*w).max(c.chars().count());
        }
    }
    let fmt_row = |cells: Vec<&str>| -> String {
        cells
            .iter()
            .zip(&widths)
            .map(|(c, w)| format!("{c:<w$}", w = *w))
            .collect::<Vec<_>>()
            .join("  ")
            .trim_end()
            .to_string()
    };
    let mut s = fmt_row(header.to_vec());
    s.push('\n');
    s.push_str(
        &widths
            .iter()
            .map(|w| "-".repeat(*w))
            .collect::<Vec<_>>()
            .join("  "),
    );
    for r in rows {
        s.push('\n');
        s.push_str(&fmt_row(r.iter().map(String::as_str).collect()));
    }
    s
}

/// A GitHub-flavoured markdown table.
pub fn markdown_table(header: &[&str], rows: &[Vec<String>]) -> String {
    let mut s = format!(
        "| {} |\n|{}|\n",
        header.join(" | "),
        header.iter().map(|_| "---").collect::<Vec<_>>().join("|")
    );
    for r in rows {
        let _ = writeln!(s, "| {} |", r.join(" | "));
    }
    s
}

/// Options of `eval kitti`.
#[derive(Debug, Clone)]
pub struct KittiOptions {
    pub root: PathBuf,
    pub results: PathBuf,
    pub seqs: Vec<String>,
    pub align: Align,
    pub out: PathBuf,
}

#[derive(Serialize)]
struct SequenceRow {
    sequence: String,
    frames: usize,
    gt_frames: usize,
    #[serde(flatten)]
    metrics: KittiReport,
}

#[derive(Serialize)]
struct KittiTableReport {
    tool: &'static str,
    root: String,
    results: String,
    alignment: Align,
    sequences: Vec<SequenceRow>,
    mean_t_rel_percent: f64,
    mean_r_rel_deg_per_100m: f64,
    all_segments_t_rel_percent: f64,
    all_segments_r_rel_deg_per_100m: f64,
}

/// Finds the ground-truth file of a sequence under a KITTI root.
fn gt_path(root: &Path, seq: &str) -> Option<PathBuf> {
    let name = format!("{seq}.txt");
    [
        root.join("poses").join(&name),
        root.join("dataset/poses").join(&name),
        root.join("gt_poses").join(&name),
        root.join(&name),
    ]
    .into_iter()
    .find(|p| p.is_file())
}

/// Runs `cargo xtask eval kitti`.
pub fn run_kitti(o: &KittiOptions) -> Result<()> {
    if !o.root.is_dir() {
        bail!(
            "--root {}: not a directory (expected a KITTI odometry root with poses/XX.txt)",
            o.root.display()
        );
    }
    if !o.results.is_dir() {
        bail!(
            "--results {}: not a directory (expected XX.txt result files)",
            o.results.display()
        );
    }
    let seqs: Vec<String> = if o.seqs.is_empty() {
        let mut found: Vec<String> = std::fs::read_dir(&o.results)
            .with_context(|| format!("listing {}", o.results.display()))?
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                let stem = name.strip_suffix(".txt")?.to_string();
                (stem.len() == 2 && stem.chars().all(|c| c.is_ascii_digit())).then_some(stem)
            })
            .collect();
        found.sort();
        if found.is_empty() {
            bail!("{}: no XX.txt result files found", o.results.display());
        }
        found
    } else {
        o.seqs.clone()
    };
    std::fs::create_dir_all(&o.out).with_context(|| format!("creating {}", o.out.display()))?;
    let mut rows = Vec::new();
    let mut all_t = Vec::new();
    let mut all_r = Vec::new();
    for seq in &seqs {
        let gt_file = gt_path(&o.root, seq).with_context(|| {
            format!(
                "sequence {seq}: no ground truth poses/{seq}.txt under {}",
                o.root.display()
            )
        })?;
        let est_file = o.results.join(format!("{seq}.txt"));
        let gt = read(&gt_file, TrajectoryFormat::Kitti)?;
        let est = read(&est_file, TrajectoryFormat::Kitti)?;
        let r = metrics::kitti_odometry(&gt, &est, o.align.kind()).with_context(|| {
            format!(
                "sequence {seq}: {} vs {}",
                est_file.display(),
                gt_file.display()
            )
        })?;
        if r.segments.is_empty() {
            bail!("sequence {seq}: no segment of 100 m or more; the sequence is too short for the KITTI metric");
        }
        all_t.extend(r.segments.iter().map(|s| s.t_err));
        all_r.extend(r.segments.iter().map(|s| s.r_err));
        let est_pos: Vec<Vector3<f64>> = r
            .aligned_est
            .iter()
            .map(|(_, m)| m.fixed_view::<3, 1>(0, 3).into_owned())
            .collect();
        let gt_pos: Vec<Vector3<f64>> = r
            .anchored_gt
            .iter()
            .map(|m| m.fixed_view::<3, 1>(0, 3).into_owned())
            .collect();
        plot::plot_top_view(
            &o.out.join(format!("{seq}.png")),
            &format!(
                "KITTI {seq} ({} aligned): t_rel {:.2} %, r_rel {:.2} deg/100 m",
                o.align.label(),
                r.t_rel_percent,
                r.r_rel_deg_per_100m
            ),
            &gt_pos,
            &est_pos,
        )?;
        rows.push(SequenceRow {
            sequence: seq.clone(),
            frames: r.frames,
            gt_frames: gt.len(),
            metrics: KittiReport::new(&r, o.align),
        });
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let seq_t: Vec<f64> = rows.iter().map(|r| r.metrics.t_rel_percent).collect();
    let seq_r: Vec<f64> = rows.iter().map(|r| r.metrics.r_rel_deg_per_100m).collect();
    let report = KittiTableReport {
        tool: "dkslam xtask eval kitti",
        root: o.root.display().to_string(),
        results: o.results.display().to_string(),
        alignment: o.align,
        mean_t_rel_percent: mean(&seq_t),
        mean_r_rel_deg_per_100m: mean(&seq_r),
        all_segments_t_rel_percent: mean(&all_t) * 100.0,
        all_segments_r_rel_deg_per_100m: mean(&all_r).to_degrees() * 100.0,
        sequences: rows,
    };
    let header = [
        "seq",
        "frames",
        "length [m]",
        "t_rel [%]",
        "r_rel [deg/100 m]",
        "ATE [m]",
        "RPE t [m]",
        "RPE r [deg]",
    ];
    let mut table: Vec<Vec<String>> = report
        .sequences
        .iter()
        .map(|s| {
            vec![
                s.sequence.clone(),
                format!("{}/{}", s.frames, s.gt_frames),
                format!("{:.1}", s.metrics.path_length_m),
                format!("{:.2}", s.metrics.t_rel_percent),
                format!("{:.2}", s.metrics.r_rel_deg_per_100m),
                format!("{:.3}", s.metrics.ate_m),
                format!("{:.4}", s.metrics.rpe_trans_m),
                format!("{:.4}", s.metrics.rpe_rot_deg),
            ]
        })
        .collect();
    table.push(vec![
        "mean".into(),
        String::new(),
        String::new(),
        format!("{:.2}", report.mean_t_rel_percent),
        format!("{:.2}", report.mean_r_rel_deg_per_100m),
        String::new(),
        String::new(),
        String::new(),
    ]);
    println!(
        "KITTI odometry ({} aligned), results {}\n{}",
        o.align.label(),
        o.results.display(),
        text_table(&header, &table)
    );
    println!(
        "mean = average of the per-sequence values (the paper's table); over all {} segments: t_rel {:.2} %, r_rel {:.2} deg/100 m",
        all_t.len(),
        report.all_segments_t_rel_percent,
        report.all_segments_r_rel_deg_per_100m
    );
    let mut md = format!(
        "# KITTI odometry evaluation ({} aligned)\n\n- ground truth: `{}`\n- results: `{}`\n\n",
        o.align.label(),
        report.root,
        report.results
    );
    md.push_str(&markdown_table(&header, &table));
    let _ = writeln!(
        md,
        "\nOver all segments: t_rel {:.3} %, r_rel {:.3} deg/100 m.\n",
        report.all_segments_t_rel_percent, report.all_segments_r_rel_deg_per_100m
    );
    for s in &report.sequences {
        let _ = writeln!(md, "## {}\n", s.sequence);
        md.push_str(&per_length_table(&s.metrics.per_length));
        let _ = writeln!(md, "\n![{0}]({0}.png)\n", s.sequence);
    }
    write_reports(&o.out, &report, &md)?;
    println!(
        "wrote {0}/report.json, {0}/report.md and one plot per sequence",
        o.out.display()
    );
    Ok(())
}
