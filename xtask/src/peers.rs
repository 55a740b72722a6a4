//! `cargo xtask bench features`: our ORB beside OpenCV's on the same frames, in the same run,
//! and the stages of the learned extractor.
//!
//! OpenCV comes from PyPI (`opencv-python-headless`), installed with pip into
//! `target/peers/opencv` on first use; it is a benchmark peer, never a dependency of dkslam.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};

use crate::{cargo, workspace_root};

/// The real frames of the comparison (KITTI 06 frame 0, EuRoC V1_01 cam0 frame 0).
const FRAMES: [&str; 2] = [
    "kitti/06-first51/image_0/000000.png",
    "euroc/V1_01-micro-static/mav0/cam0/data/1403715273262142976.png",
];

/// One timing line of either side.
#[derive(Debug, serde::Deserialize)]
struct Row {
    image: String,
    name: String,
    ms_median: f64,
    ms_min: f64,
    keypoints: Option<usize>,
}

fn target_dir(root: &Path) -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root.join("target"), PathBuf::from)
}

fn opencv(root: &Path) -> Result<PathBuf> {
    let dir = target_dir(root).join("peers/opencv");
    if dir.join("cv2").is_dir() {
        return Ok(dir);
    }
    eprintln!(
        "installing opencv-python-headless into {} (python3 -m pip, once; a benchmark peer only)",
        dir.display()
    );
    let status = Command::new("python3")
        .args(["-m", "pip", "install", "--quiet", "--target"])
        .arg(&dir)
        .arg("opencv-python-headless")
        .status()
        .context("running python3 -m pip (python3 with pip is needed for the OpenCV peer)")?;
    if !status.success() {
        bail!("pip could not install opencv-python-headless ({status})");
    }
    Ok(dir)
}

/// Builds a benchmark peer (`xtask/peers/<folder>`, its own cargo project and target folder
/// `peers/<folder>-target`, so that the workspace never depends on it) and returns its binary.
fn build_peer(root: &Path, folder: &str, bin: &str, what: &str) -> Result<PathBuf> {
    let target = target_dir(root).join(format!("peers/{folder}-target"));
    let status = cargo()
        .current_dir(root)
        .env("CARGO_TARGET_DIR", &target)
        .args(["build", "--release", "--quiet", "--manifest-path"])
        .arg(root.join(format!("xtask/peers/{folder}/Cargo.toml")))
        .status()
        .with_context(|| format!("building {what}"))?;
    if !status.success() {
        bail!("building {what} failed ({status})");
    }
    Ok(target.join("release").join(bin))
}

/// The kornia-rs ORB/FAST peer (`xtask/peers/kornia`).
fn kornia(root: &Path) -> Result<PathBuf> {
    build_peer(root, "kornia", "kornia-peer", "the kornia-rs peer")
}

/// Runs a benchmark command and parses each of its JSON output lines.
fn rows<T: serde::de::DeserializeOwned>(mut cmd: Command, what: &str) -> Result<Vec<T>> {
    let out = cmd.output().with_context(|| format!("running {what}"))?;
    if !out.status.success() {
        bail!(
            "{what} failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
    }
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter(|l| l.starts_with('{'))
        .map(|l| serde_json::from_str(l).with_context(|| format!("{what}: bad line {l}")))
        .collect()
}

/// A markdown table of timing rows under a title.
fn print_table(title: &str, rows: &[Row]) {
    println!("\n{title}\n");
    println!("| frame | extractor | median | min | keypoints |");
    println!("|---|---|---|---|---|");
    for r in rows {
        let kp = r.keypoints.map_or(String::new(), |k| k.to_string());
        let (image, name) = (&r.image, &r.name);
        println!(
            "| {image} | {name} | {:.2} ms | {:.2} ms | {kp} |",
            r.ms_median, r.ms_min
        );
    }
    println!();
}

/// Prints the ORB table: every stage of ours, then OpenCV's ORB, FAST and pyramid on the same
/// frames, and the ratio of the two ORB totals per frame.
pub fn orb_against_opencv() -> Result<()> {
    let root = workspace_root();
    let data = root.join("../shared/data");
    let frames: Vec<PathBuf> = FRAMES
        .iter()
        .map(|f| data.join(f))
        .filter(|p| p.is_file())
        .collect();
    if frames.is_empty() {
        eprintln!(
            "bench features: no real frames under {}, ORB peer table skipped",
            data.display()
        );
        return Ok(());
    }
    let (keypoints, levels) = ("2000", "8");
    let status = cargo()
        .current_dir(&root)
        .args([
            "build",
            "--release",
            "-p",
            "dkslam-features",
            "--example",
            "bench_extract",
        ])
        .status()
        .context("building the extraction bench")?;
    if !status.success() {
        bail!("building bench_extract failed ({status})");
    }
    let bin = target_dir(&root).join("release/examples/bench_extract");
    let mut ours = Command::new(&bin);
    ours.args(["--keypoints", keypoints, "--levels", levels])
        .args(&frames);
    let mut all = rows(ours, "bench_extract")?;
    match opencv(&root) {
        Ok(dir) => {
            let mut peer = Command::new("python3");
            peer.env("PYTHONPATH", dir)
                .arg(root.join("xtask/peers/opencv_orb.py"))
                .args(["--keypoints", keypoints, "--levels", levels])
                .args(&frames);
            all.extend(rows(peer, "the OpenCV peer (xtask/peers/opencv_orb.py)")?);
        }
        Err(e) => eprintln!("bench features: OpenCV peer skipped: {e:#}"),
    }
    match kornia(&root) {
        Ok(bin) => {
            let mut peer = Command::new(bin);
            peer.env("RAYON_NUM_THREADS", "1")
                .args(["--keypoints", keypoints, "--levels", levels])
                .args(&frames);
            all.extend(rows(peer, "the kornia-rs peer (xtask/peers/kornia)")?);
        }
        Err(e) => eprintln!("bench features: kornia-rs peer skipped: {e:#}"),
    }
    // The learned extractor with the shipped model, as `dkslam run --learned` runs it (8
    // levels), on 1 and 2 threads, and at 3 levels.
    let mut learned = Vec::new();
    match crate::ort_setup::ensure_onnxruntime(&root) {
        Ok(lib) => {
            for (threads, levels) in [("1", levels), ("2", levels), ("2", "3")] {
                let mut cmd = Command::new(&bin);
                cmd.env("ORT_DYLIB_PATH", &lib)
                    .args(["--extractor", "learned", "--repeats", "10"])
                    .args([
                        "--keypoints",
                        keypoints,
                        "--levels",
                        levels,
                        "--threads",
                        threads,
                    ])
                    .args(&frames);
                learned.extend(rows(cmd, "bench_extract --extractor learned")?);
            }
        }
        Err(e) => eprintln!("bench features: learned rows skipped (no ONNX Runtime): {e:#}"),
    }
    print_table(
        &format!("ORB, {keypoints} keypoints, {levels} levels at scale 1.2, 1 thread, real frames (median / min of 30 runs):"),
        &all,
    );
    if !learned.is_empty() {
        print_table(
            "The learned extractor (shipped model; median / min of 10 runs):",
            &learned,
        );
    }
    let total = |image: &str, prefix: &str| {
        all.iter()
            .find(|r| {
                r.image == image
                    && r.name.starts_with(prefix)
                    && r.name.contains(" ORB ")
                    && r.keypoints.is_some()
            })
            .map(|r| r.ms_median)
    };
    let mut images: Vec<&str> = Vec::new();
    for r in &all {
        if !images.contains(&r.image.as_str()) {
            images.push(&r.image);
        }
    }
    for image in images {
        if let (Some(a), Some(b)) = (total(image, "dkslam ORB"), total(image, "OpenCV")) {
            println!(
                "{image}: dkslam ORB / OpenCV ORB = {:.2}x (target at most 1.2x)",
                a / b
            );
        }
    }
    Ok(())
}

/// One result line of the kornia-3d solver peer.
#[derive(Debug, serde::Deserialize)]
struct SolverRow {
    solver: String,
    case: String,
    failures: usize,
    trials: usize,
    us_per_call: f64,
    #[serde(flatten)]
    error: std::collections::BTreeMap<String, f64>,
}

/// `cargo xtask bench solvers`: kornia-3d's PnP, homography, fundamental and triangulation
/// solvers against dkslam-track's on the same synthetic problems (`xtask/peers/kornia3d`, its
/// own cargo project and target folder: the workspace never depends on kornia-3d).
pub fn solvers_against_kornia() -> Result<()> {
    let root = workspace_root();
    let exe = build_peer(
        &root,
        "kornia3d",
        "kornia3d-peer",
        "the kornia-3d solver peer",
    )?;
    let solvers: Vec<SolverRow> = rows(Command::new(&exe), "the kornia-3d solver peer")?;
    println!("\nGeometry solvers, dkslam-track against kornia-3d 0.2.0 (1 thread, synthetic KITTI-like problems)\n");
    println!("| solver | case | median error | failures | time per call |");
    println!("|---|---|---|---|---|");
    for r in solvers {
        let err = r
            .error
            .iter()
            .map(|(k, v)| format!("{} {v:.4}", k.trim_start_matches("median_")))
            .collect::<Vec<_>>()
            .join(", ");
        println!(
            "| {} | {} | {err} | {} of {} | {:.2} us |",
            r.solver, r.case, r.failures, r.trials, r.us_per_call
        );
    }
    println!();
    Ok(())
}
