//! The project's own bundled fixtures, generated deterministically by `cargo xtask fixtures`.
//!
//! `fixtures/demo/`: a KITTI-like drive (camera frame x right, y down, z forward; 10 Hz, about
//! 1 m per frame around a rounded block) as ground truth, and an "estimate" of it with the
//! errors of a monocular run: an unknown scale, a slowly growing heading drift, and per-frame
//! noise. Written in KITTI and TUM formats.
//!
//! `fixtures/synth/city-loop/`: the synthetic `city-loop` at 320x240, two laps of the block at
//! 2 m/frame (200 frames, KITTI layout with ground truth and loop ground truth), rendered by
//! `dkslam_data::synth`; [`SYNTH_FIXTURE_ARGS`] regenerates it with `cargo xtask synth`.

use std::path::Path;

use anyhow::{bail, Context, Result};
use dkslam_data::synth::{self, Layouts, Preset, Sequence, SequenceSpec};
use dkslam_data::{format_trajectory, Trajectory, TrajectoryFormat};
use dkslam_geom::{Se3, UnitQuaternion, Vector3};

/// Frames of the demo drive.
pub const DEMO_FRAMES: usize = 600;
/// Seed of the demo noise.
pub const DEMO_SEED: u64 = 2026;
const FRAME_PERIOD_NS: i64 = 100_000_000;
const START_NS: i64 = 1_000_000_000;
/// Scale of the simulated monocular estimate relative to metres.
const DEMO_SCALE: f64 = 0.37;
/// Heading drift of the estimate, radians per frame.
const DEMO_YAW_DRIFT: f64 = 8.0e-5;
/// Standard deviation of the per-frame position noise, metres (before scaling).
const DEMO_NOISE_M: f64 = 0.05;

/// SplitMix64 with the normal draw the bundled fixtures were made with.
struct SplitMix(dkslam_geom::rng::SplitMix64);

impl SplitMix {
    fn uniform(&mut self) -> f64 {
        self.0.uniform()
    }

    /// Standard normal by Box-Muller.
    fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// Heading rate of the demo drive at frame `i` (radians per frame): straights and four rounded
/// 90-degree turns, so the drive is a closed block.
fn yaw_rate(i: usize) -> f64 {
    const STRAIGHT: usize = 120;
    const TURN: usize = 30;
    let period = STRAIGHT + TURN;
    if i % period >= STRAIGHT {
        std::f64::consts::FRAC_PI_2 / TURN as f64
    } else {
        0.0
    }
}

/// The demo ground truth and estimate.
pub fn demo_trajectories() -> (Trajectory, Trajectory) {
    let mut rng = SplitMix(dkslam_geom::rng::SplitMix64::new(DEMO_SEED));
    let (mut yaw, mut pos) = (0.0f64, Vector3::zeros());
    let (mut est_yaw, mut est_pos) = (0.0f64, Vector3::zeros());
    let mut gt = Vec::with_capacity(DEMO_FRAMES);
    let mut est = Vec::with_capacity(DEMO_FRAMES);
    for i in 0..DEMO_FRAMES {
        let ts = Some(START_NS + i as i64 * FRAME_PERIOD_NS);
        // Camera frame: yaw about -y (y points down), forward is +z.
        let rot = UnitQuaternion::from_axis_angle(&-Vector3::y_axis(), yaw);
        gt.push((i as u64, ts, Se3::new(rot, pos)));
        let est_rot = UnitQuaternion::from_axis_angle(&-Vector3::y_axis(), est_yaw);
        let noise = Vector3::new(rng.normal(), 0.3 * rng.normal(), rng.normal()) * DEMO_NOISE_M;
        est.push((
            i as u64,
            ts,
            Se3::new(est_rot, (est_pos + noise) * DEMO_SCALE),
        ));
        // Advance: 1 m forward along the current heading, with a gentle slope in y.
        let step = Vector3::new(-yaw.sin(), 0.002 * (i as f64 * 0.02).sin(), yaw.cos());
        pos += step;
        let est_step = Vector3::new(-est_yaw.sin(), step.y, est_yaw.cos());
        est_pos += est_step;
        yaw += yaw_rate(i);
        est_yaw += yaw_rate(i) + DEMO_YAW_DRIFT * (1.0 + i as f64 / DEMO_FRAMES as f64);
    }
    (Trajectory::from_se3(gt), Trajectory::from_se3(est))
}

/// The fixture files: relative path and content.
pub fn demo_files() -> Result<Vec<(&'static str, String)>> {
    let (gt, est) = demo_trajectories();
    Ok(vec![
        (
            "demo/gt_kitti.txt",
            format_trajectory(&gt, TrajectoryFormat::Kitti)?,
        ),
        (
            "demo/est_kitti.txt",
            format_trajectory(&est, TrajectoryFormat::Kitti)?,
        ),
        (
            "demo/gt_tum.txt",
            format_trajectory(&gt, TrajectoryFormat::Tum)?,
        ),
        (
            "demo/est_tum.txt",
            format_trajectory(&est, TrajectoryFormat::Tum)?,
        ),
    ])
}

/// The `cargo xtask synth` arguments that make the bundled synthetic fixture.
pub const SYNTH_FIXTURE_ARGS: &str =
    "--preset city-loop --size 320x240 --speed 2 --noise 1 --layout kitti";

/// The spec of the bundled synthetic fixture (see [`SYNTH_FIXTURE_ARGS`]).
pub fn synth_fixture_spec() -> SequenceSpec {
    SequenceSpec {
        width: 320,
        height: 240,
        speed: 2.0,
        noise_sigma: 1.0,
        ..SequenceSpec::new(Preset::CityLoop)
    }
}

/// Relative path of the synthetic fixture under `fixtures/`.
pub const SYNTH_FIXTURE_DIR: &str = "synth/city-loop";

fn files_under(dir: &Path) -> Result<Vec<std::path::PathBuf>> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).with_context(|| format!("listing {}", d.display()))? {
            let p = e?.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p.strip_prefix(dir)?.to_path_buf());
            }
        }
    }
    out.sort();
    Ok(out)
}

/// Renders the synthetic fixture into `dir`.
pub fn write_synth_fixture(dir: &Path) -> Result<()> {
    let seq = Sequence::new(&synth_fixture_spec())?;
    synth::write_sequence(
        &seq,
        dir,
        Layouts {
            kitti: true,
            euroc: false,
        },
        |_, _| {},
    )?;
    Ok(())
}

/// Renders the synthetic fixture into a temporary folder and lists the files that differ from
/// (or are missing in) `committed`.
pub fn check_synth_fixture(committed: &Path) -> Result<Vec<String>> {
    let tmp = std::env::temp_dir().join(format!("dkslam-fixture-check-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    write_synth_fixture(&tmp)?;
    let fresh = files_under(&tmp)?;
    let mut stale = Vec::new();
    for rel in &fresh {
        let a = std::fs::read(tmp.join(rel))?;
        let b = std::fs::read(committed.join(rel)).unwrap_or_default();
        if a != b {
            stale.push(committed.join(rel).display().to_string());
        }
    }
    for rel in files_under(committed).unwrap_or_default() {
        if !fresh.contains(&rel) {
            stale.push(format!(
                "{} (not made by the generator)",
                committed.join(rel).display()
            ));
        }
    }
    let _ = std::fs::remove_dir_all(&tmp);
    Ok(stale)
}

/// The embedded default model of dkslam-features (a copy of the shipped training run's
/// exported model) and its path relative to the workspace root.
pub fn default_model() -> Result<(&'static str, Vec<u8>)> {
    use dkslam_features::model::{DEFAULT_MODEL_FILE, DEFAULT_MODEL_RUN};
    let run = crate::workspace_root()
        .join("training/runs")
        .join(DEFAULT_MODEL_RUN)
        .join(DEFAULT_MODEL_FILE);
    let bytes = std::fs::read(&run).with_context(|| {
        format!(
            "reading {} (the shipped training run's model; see training/README.md)",
            run.display()
        )
    })?;
    Ok(("crates/dkslam-features/models/default.onnx", bytes))
}

/// Writes the fixtures under `root` (or, with `check`, verifies they are up to date).
pub fn run(root: &Path, check: bool) -> Result<()> {
    let mut stale = Vec::new();
    let (rel, bytes) = default_model()?;
    let model_path = root.join("..").join(rel);
    if check {
        if std::fs::read(&model_path).unwrap_or_default() != bytes {
            stale.push(model_path.display().to_string());
        }
    } else {
        dkslam_data::write_atomic(&model_path, &bytes)
            .with_context(|| format!("writing {}", model_path.display()))?;
        println!("wrote {}", model_path.display());
    }
    for (rel, text) in demo_files()? {
        let path = root.join(rel);
        if check {
            let on_disk = std::fs::read_to_string(&path).unwrap_or_default();
            if on_disk != text {
                stale.push(path.display().to_string());
            }
        } else {
            dkslam_data::write_atomic(&path, text.as_bytes())
                .with_context(|| format!("writing {}", path.display()))?;
            println!("wrote {}", path.display());
        }
    }
    let synth_dir = root.join(SYNTH_FIXTURE_DIR);
    if check {
        stale.extend(check_synth_fixture(&synth_dir)?);
    } else {
        if synth_dir.exists() {
            std::fs::remove_dir_all(&synth_dir)
                .with_context(|| format!("removing {}", synth_dir.display()))?;
        }
        write_synth_fixture(&synth_dir)?;
        println!(
            "wrote {} (cargo xtask synth {SYNTH_FIXTURE_ARGS})",
            synth_dir.display()
        );
    }
    if !stale.is_empty() {
        bail!(
            "fixtures out of date (run `cargo xtask fixtures`): {}",
            stale.join(", ")
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn committed_fixtures_match_the_generator() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures");
        run(&root, true).unwrap();
    }

    #[test]
    fn demo_drive_is_a_closed_block() {
        let (gt, est) = demo_trajectories();
        assert_eq!(gt.len(), DEMO_FRAMES);
        assert_eq!(est.len(), DEMO_FRAMES);
        let first = gt.poses[0].position();
        let last = gt.poses[DEMO_FRAMES - 1].position();
        // Four sides of one lap: the last frame is back within a few metres of the start.
        assert!((last - first).norm() < 5.0, "{}", (last - first).norm());
        assert!(gt.path_length() > 550.0);
    }
}
