//! `cargo xtask eval kitti`: the paper's KITTI experiment. Runs `dkslam run` (release build) on
//! each sequence of a KITTI odometry root, prints the table of t_rel / r_rel per sequence and
//! their average, with ATE (Sim(3)), frames tracked and frames/s, and writes per sequence the
//! run's outputs and a top-view plot against the ground truth. `--ablation` adds the paper's
//! variants: the coarse photometric stage on, loop closing off, the learned extractor.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use crate::eval::PairOptions;

/// One variant of the ablation.
pub(crate) struct Variant {
    pub(crate) name: &'static str,
    pub(crate) flags: &'static [&'static str],
}

pub(crate) const DEFAULT: Variant = Variant {
    name: "dkslam (ORB, coarse off, loops on)",
    flags: &[],
};
pub(crate) const ABLATION: [Variant; 3] = [
    Variant {
        name: "coarse stage on",
        flags: &["--coarse"],
    },
    Variant {
        name: "loop closing off",
        flags: &["--no-loop"],
    },
    Variant {
        name: "learned extractor",
        flags: &["--learned"],
    },
];

/// The sequence folder and its ground truth: `<root>/sequences/<seq>` with
/// `<root>/poses/<seq>.txt`, or `<root>/<seq>` with `poses.txt` inside, or `root` itself when
/// it is one sequence.
fn sequence_dir(root: &Path, seq: &str) -> Result<PathBuf> {
    for d in [root.join("sequences").join(seq), root.join(seq)] {
        if d.join("times.txt").is_file() {
            return Ok(d);
        }
    }
    if seq.is_empty() && root.join("times.txt").is_file() {
        return Ok(root.to_path_buf());
    }
    bail!(
        "no KITTI sequence {seq} under {} (expected sequences/{seq}/times.txt or {seq}/times.txt)",
        root.display()
    )
}

fn ground_truth(root: &Path, dir: &Path, seq: &str) -> Option<PathBuf> {
    [
        root.join("poses").join(format!("{seq}.txt")),
        dir.join("poses.txt"),
    ]
    .into_iter()
    .find(|p| p.is_file())
}

pub(crate) fn number(v: &serde_json::Value, key: &str) -> Option<f64> {
    v.get(key).and_then(serde_json::Value::as_f64)
}

pub(crate) fn fmt(v: Option<f64>, digits: usize) -> String {
    v.map_or("-".into(), |x| format!("{x:.digits$}"))
}

/// The default variant, and the ablation ones when asked.
pub(crate) fn variants(ablation: bool) -> Vec<&'static Variant> {
    let mut variants = vec![&DEFAULT];
    if ablation {
        variants.extend(ABLATION.iter());
    }
    variants
}

/// The `frames | tracked | maps | loops` cells of a table row, from a run's `summary.json`.
pub(crate) fn run_counts(s: &serde_json::Value) -> String {
    ["frames", "tracked", "maps", "loops"]
        .map(|key| fmt(number(s, key), 0))
        .join(" | ")
}

/// Runs the variant `v` on the sequence `label` in `dir` into `OUT/LABEL/VARIANT` (the name with
/// ` (),` replaced by `_`), saying so on stderr; returns that folder and the run's
/// `summary.json`.
pub(crate) fn run_variant(
    workspace: &Path,
    kind: &str,
    (label, dir): (&str, &Path),
    out: &Path,
    v: &Variant,
) -> Result<(PathBuf, serde_json::Value)> {
    let run_out = out
        .join(label)
        .join(v.name.replace([' ', '(', ')', ','], "_"));
    eprintln!("== {label}: {}", v.name);
    let s = run_dkslam(workspace, kind, dir, &run_out, v.flags)?;
    Ok((run_out, s))
}

/// Runs `cargo run --release -p dkslam-cli -- run --dataset KIND DIR --out OUT FLAGS` and returns
/// its `summary.json`.
pub(crate) fn run_dkslam(
    workspace: &Path,
    kind: &str,
    dir: &Path,
    out: &Path,
    flags: &[&str],
) -> Result<serde_json::Value> {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let status = std::process::Command::new(&cargo)
        .current_dir(workspace)
        .args([
            "run",
            "--quiet",
            "--release",
            "-p",
            "dkslam-cli",
            "--bin",
            "dkslam",
            "--",
        ])
        .args(["run", "--dataset", kind])
        .arg(dir)
        .arg("--out")
        .arg(out)
        .args(flags)
        .status()
        .context("running `cargo run --release -p dkslam-cli -- run`")?;
    if !status.success() {
        bail!("`dkslam run` failed on {} ({status})", dir.display());
    }
    let summary_path = out.join("summary.json");
    let text = std::fs::read_to_string(&summary_path)
        .with_context(|| format!("reading {}", summary_path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", summary_path.display()))
}

/// Runs the experiment; `seqs` empty means every sequence folder found (or `root` itself).
pub fn run(root: &Path, seqs: &[String], ablation: bool, out: &Path) -> Result<()> {
    let workspace = crate::workspace_root();
    let seqs: Vec<String> = if seqs.is_empty() {
        let mut found: Vec<String> = std::fs::read_dir(root.join("sequences"))
            .map(|rd| {
                rd.filter_map(|e| e.ok())
                    .filter(|e| e.path().join("times.txt").is_file())
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .collect()
            })
            .unwrap_or_default();
        found.sort();
        if found.is_empty() {
            vec![String::new()]
        } else {
            found
        }
    } else {
        seqs.to_vec()
    };
    let variants = variants(ablation);
    let mut table = String::from(
        "| sequence | variant | frames | tracked | maps | loops | t_rel (%) | r_rel (deg/100 m) | ATE Sim(3) (m) | frames/s |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut averages: Vec<(String, Vec<f64>, Vec<f64>)> = Vec::new();
    for v in &variants {
        averages.push((v.name.to_string(), Vec::new(), Vec::new()));
    }
    for seq in &seqs {
        let dir = sequence_dir(root, seq)?;
        let label = if seq.is_empty() {
            dir.file_name()
                .map_or("sequence".into(), |n| n.to_string_lossy().into_owned())
        } else {
            seq.clone()
        };
        for (vi, v) in variants.iter().enumerate() {
            let (run_out, s) = run_variant(&workspace, "kitti", (&label, &dir), out, v)?;
            let t_rel = number(&s, "t_rel_percent");
            let r_rel = number(&s, "r_rel_deg_per_100m");
            if let (Some(t), Some(r)) = (t_rel, r_rel) {
                averages[vi].1.push(t);
                averages[vi].2.push(r);
            }
            table.push_str(&format!(
                "| {label} | {} | {} | {} | {} | {} | {} |\n",
                v.name,
                run_counts(&s),
                t_rel.map_or_else(
                    || short(&s, "short_segments_t_rel_percent"),
                    |t| fmt(Some(t), 2)
                ),
                r_rel.map_or_else(
                    || short(&s, "short_segments_r_rel_deg_per_100m"),
                    |r| fmt(Some(r), 2)
                ),
                fmt(number(&s, "ate_sim3_m"), 3),
                fmt(number(&s, "frames_per_s"), 1),
            ));
            // Top-view plot and the full metric report against the ground truth.
            if let Some(gt) = ground_truth(root, &dir, seq) {
                let est = run_out.join("trajectory_kitti.txt");
                if est.is_file() {
                    let opts = PairOptions::kitti_sim3(
                        gt,
                        est,
                        run_out.join("eval"),
                        format!("KITTI {label}: {}", v.name),
                    );
                    if let Err(e) = crate::eval::run_pair(&opts) {
                        eprintln!("plot for {label}: {e:#}");
                    }
                }
            }
        }
    }
    for (name, t, r) in &averages {
        if !t.is_empty() {
            table.push_str(&format!(
                "| average ({} sequences) | {name} | | | | | {:.2} | {:.2} | | |\n",
                t.len(),
                t.iter().sum::<f64>() / t.len() as f64,
                r.iter().sum::<f64>() / r.len() as f64
            ));
        }
    }
    if table.contains("(10-50 m)") {
        table.push_str(
            "\n(10-50 m): the drive is shorter than the devkit's 100 m segments, so the errors are \
             over segments of 10-50 m (`dkslam eval --lengths`); they are not comparable with \
             published KITTI figures and are left out of the averages.\n",
        );
    }
    println!("{table}");
    let report = crate::eval::write_report(out, &table)?;
    eprintln!("wrote {}", report.display());
    Ok(())
}

/// A short-segment drift figure of a run summary, marked as such, or `-`.
fn short(summary: &serde_json::Value, key: &str) -> String {
    number(summary, key).map_or_else(|| "-".into(), |v| format!("{v:.2} (10-50 m)"))
}
