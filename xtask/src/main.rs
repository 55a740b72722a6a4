//! `cargo xtask`: developer and CI tasks for dkslam.
//!
//! - `cargo xtask demo`: the main job on the bundled default (for now: evaluation of the bundled
//!   demo trajectory pair in `fixtures/demo`).
//! - `cargo xtask test`: the whole test suite (what `.ci/run` calls).
//! - `cargo xtask eval --gt FILE --est FILE`: metrics, reports and a plot for one trajectory pair.
//! - `cargo xtask eval kitti --root DIR --results DIR`: the KITTI table of the DK-SLAM paper.
//! - `cargo xtask fixtures [--check]`: regenerate (or verify) the bundled fixtures.

mod baselines;
mod coarse_eval;
mod euroc_eval;
mod eval;
mod features_eval;
mod fixtures;
mod kitti_eval;
mod loops_eval;
mod ort_setup;
mod peers;
mod plot;
mod python;
mod synth;
mod track_eval;

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};

use eval::{Align, Format};

#[derive(Parser)]
#[command(name = "cargo xtask", about = "dkslam developer tasks", version)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the main job on the bundled default and print its results.
    Demo {
        /// Output folder.
        #[arg(long, default_value = "out/demo")]
        out: PathBuf,
        /// Frames of the SLAM run (default: the whole built-in sequence, 600).
        #[arg(long)]
        slam_frames: Option<usize>,
    },
    /// Install ONNX Runtime for the keypoint network under target/onnxruntime (from PyPI).
    SetupOrt,
    /// Run the whole test suite (`cargo test --workspace`); extra arguments go to cargo test.
    Test {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Build the `dkslam` Python wheel (crates/dkslam-py, PyO3 abi3: one wheel for CPython
    /// 3.9+) with maturin from PyPI, into target/wheels.
    Wheel {
        /// Release build (default: the dev profile, whose SLAM crates are optimised too).
        #[arg(long)]
        release: bool,
    },
    /// Build the wheel, install it with numpy and pytest into a fresh virtual environment
    /// (target/py-test) and run the Python tests (crates/dkslam-py/tests); extra arguments go
    /// to pytest.
    Pytest {
        /// Release build of the wheel and of the CLI it is compared with.
        #[arg(long)]
        release: bool,
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Static int8 quantisation of a keypoint model (ONNX Runtime's quantiser, from PyPI into
    /// target/py-quant; `training/quantize.py`): BatchNorm folded, min-max calibration on
    /// images from --images, per-channel int8 weights, uint8 activations (docs/training.md).
    Quantize {
        /// The float model (a `dkslam-train --export` output).
        #[arg(long)]
        model: PathBuf,
        /// Where to write the int8 model.
        #[arg(long)]
        out: PathBuf,
        /// Folder of calibration images (.jpg/.png, searched recursively). Use training
        /// images, never the evaluation data.
        #[arg(long, default_value = "../shared/data/train-images")]
        images: PathBuf,
        /// Calibration images drawn from the folder.
        #[arg(long, default_value_t = 48)]
        calib: usize,
        /// Node names left in float, comma-separated (e.g. `convDb/Conv,convPb/Conv`).
        #[arg(long, default_value = "")]
        keep: String,
    },
    /// Evaluate an estimated trajectory against ground truth (ATE, RPE, KITTI t_rel/r_rel).
    Eval(Box<EvalCmd>),
    /// Render a synthetic sequence with ground truth (KITTI layout at --out, EuRoC under --out/mav0).
    Synth(synth::SynthOptions),
    /// Run benchmarks (criterion, release build): `synth`, `features`, `ba`, `bow`, `map`, or
    /// all when no name is given. `ba` first prints the BAL/synthetic/pose-graph table of
    /// `crates/dkslam-ba/examples/bench_ba.rs` (1 and 2 threads), `bow` the growth table of
    /// `crates/dkslam-bow/examples/bench_bow.rs` (to 5000 images), `map` the memory and
    /// save/load table of `crates/dkslam-map/examples/bench_map.rs` (1000 keyframes, 200k
    /// landmarks), `solvers` only the table of dkslam-track's geometry solvers against
    /// kornia-3d's (`xtask/peers/kornia3d`); then the criterion benches.
    Bench {
        /// Benchmark names (synth, features, ba, bow, map, solvers).
        names: Vec<String>,
    },
    /// Train the keypoint network: runs one training configuration (release build of
    /// `dkslam-train`); see training/README.md.
    Train {
        /// The training configuration (TOML).
        #[arg(long)]
        config: PathBuf,
        /// Continue from the newest checkpoint of the run.
        #[arg(long)]
        resume: bool,
        /// Stop after this step (checkpointed), to resume later.
        #[arg(long)]
        until: Option<usize>,
        /// Compute device: cpu, cuda, cuda:N or wgpu (GPU devices need `--features`).
        #[arg(long, default_value = "cpu")]
        device: String,
        /// Cargo features of dkslam-maml to build with (for example `cuda`).
        #[arg(long)]
        features: Option<String>,
    },
    /// Regenerate the bundled fixtures in `fixtures/`.
    Fixtures {
        /// Only check that the committed fixtures are up to date.
        #[arg(long)]
        check: bool,
    },
}

#[derive(Args)]
#[command(args_conflicts_with_subcommands = true)]
struct EvalCmd {
    #[command(subcommand)]
    sub: Option<EvalSub>,
    #[command(flatten)]
    pair: PairArgs,
}

#[derive(Args)]
struct PairArgs {
    /// Ground-truth trajectory file.
    #[arg(long)]
    gt: Option<PathBuf>,
    /// Estimated trajectory file.
    #[arg(long)]
    est: Option<PathBuf>,
    /// File format (default: detected from the extension and the first line).
    #[arg(long, value_enum)]
    format: Option<Format>,
    /// Alignment of the estimate before the errors are computed.
    #[arg(long, value_enum, default_value = "sim3")]
    align: Align,
    /// RPE delta (frames, or metres with --delta-unit m).
    #[arg(long, default_value_t = 1.0)]
    delta: f64,
    /// RPE delta unit: f (frames) or m (metres of travelled path).
    #[arg(long, default_value = "f", value_parser = ["f", "m"])]
    delta_unit: String,
    /// RPE over all pairs instead of consecutive pairs.
    #[arg(long)]
    all_pairs: bool,
    /// Maximum timestamp difference for association, seconds (TUM/EuRoC).
    #[arg(long, default_value_t = 0.01)]
    max_diff: f64,
    /// Time offset added to the estimate's timestamps, seconds.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    t_offset: f64,
    /// Plot title.
    #[arg(long)]
    title: Option<String>,
    /// Output folder for report.json, report.md and trajectory.png (with --check: the runs
    /// and report.md under OUT/check).
    #[arg(long, default_value = "out/eval")]
    out: PathBuf,
    /// Runs the cases of the baseline file and fails when one regresses beyond its tolerance
    /// (ATE, tracked frames, loops; frames/s in release builds only).
    #[arg(long, conflicts_with_all = ["gt", "est"])]
    check: bool,
    /// The baseline file of --check.
    #[arg(long, default_value = "docs/baselines.toml")]
    baselines: PathBuf,
    /// With --check: only the cases whose name contains this.
    #[arg(long, requires = "check")]
    only: Option<String>,
}

#[derive(Subcommand)]
enum EvalSub {
    /// Keypoint repeatability and matching score (Churchill homographies, synthetic warps) and
    /// consecutive-frame matches on KITTI 06.
    Features {
        /// Extractors, comma-separated: orb, default (the embedded model), lite or superpoint-bn
        /// (random weights), paths to .onnx models, or all (orb,default,lite).
        #[arg(long, default_value = "all")]
        extractor: String,
        /// Output folder.
        #[arg(long, default_value = "out/eval-features")]
        out: PathBuf,
    },
    /// Loop detection precision/recall of the online BoW (rtabmap loop images with ORB
    /// descriptors, and the synthetic descriptor stream).
    Loops {
        /// Extractors for the real rtabmap images, comma-separated (as `eval features`: orb,
        /// default, a .onnx file ...); the synthetic rows use ORB.
        #[arg(long, default_value = "orb,default")]
        extractor: String,
        /// Output folder for report.md.
        #[arg(long, default_value = "out/eval-loops")]
        out: PathBuf,
    },
    /// The tracker on the synthetic presets (with and without the coarse stage) and the KITTI 06
    /// snippet: tracked frames, ATE (Sim(3)), refusal reasons, time per stage.
    Track {
        /// Output folder for report.md.
        #[arg(long, default_value = "out/eval-track")]
        out: PathBuf,
        /// Only the cases whose name contains this (room-orbit, city-loop, exposure-jump,
        /// pure-rotation, static, textureless-corridor, fast-motion, city-loop-kitti-like,
        /// kitti-06).
        #[arg(long)]
        only: Option<String>,
    },
    /// The coarse stage over start frames (issue 25): `dkslam run` (sync) on the KITTI 06
    /// snippet and the synthetic presets room-orbit, city-loop, fast-motion and exposure-jump,
    /// ORB and learned, the stage off and on, from each start frame; the median and worst ATE
    /// per case, and the stage's per-frame record (its pose error against the final pose
    /// beside the prediction's, by condition). Release build:
    /// `cargo run --release -p xtask -- eval coarse`.
    Coarse {
        /// Output folder (report.md, frames.csv, runs/).
        #[arg(long, default_value = "out/eval-coarse")]
        out: PathBuf,
        /// Only the sequences whose name contains this.
        #[arg(long)]
        only: Option<String>,
        /// Extractors, comma-separated: orb, learned.
        #[arg(long, default_value = "orb,learned", value_delimiter = ',')]
        extractor: Vec<String>,
        /// Start frames, comma-separated.
        #[arg(
            long,
            default_value = "0,2,4,6,8,10,12,14,16,18,20",
            value_delimiter = ','
        )]
        starts: Vec<usize>,
        /// The coarse stage: off, on or both.
        #[arg(long, default_value = "off,on", value_delimiter = ',')]
        modes: Vec<String>,
        /// Seeds (`tracker.seed`, the RANSAC draws) to run each start with, comma-separated.
        #[arg(long, default_value = "1,2,3", value_delimiter = ',')]
        seeds: Vec<u64>,
        /// Configuration file for every run (e.g. the coarse stage's checks).
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// The paper's KITTI experiment: without --results, runs `dkslam run` (release) on each
    /// sequence of a KITTI odometry root (`sequences/NN/` with `poses/NN.txt`, or one sequence
    /// folder with `poses.txt`) and prints t_rel / r_rel per sequence and on average, ATE,
    /// tracked frames and frames/s, with plots; `--ablation` adds the coarse stage on, loop
    /// closing off and the learned extractor. With --results, evaluates existing result files.
    Kitti {
        /// KITTI odometry root holding poses/XX.txt (or dataset/poses/XX.txt, or XX.txt).
        #[arg(long)]
        root: PathBuf,
        /// Folder of result files XX.txt (12 numbers per line, or 13 with a frame index); when
        /// given, nothing is run.
        #[arg(long)]
        results: Option<PathBuf>,
        /// Sequences (default: every one found).
        #[arg(long, num_args = 1..)]
        seq: Vec<String>,
        /// Also run the ablation variants (runs only).
        #[arg(long)]
        ablation: bool,
        /// Alignment (monocular results need sim3).
        #[arg(long, value_enum, default_value = "sim3")]
        align: Align,
        /// Output folder.
        #[arg(long, default_value = "out/eval-kitti")]
        out: PathBuf,
    },
    /// Runs `dkslam run` (release) on each sequence of a EuRoC MAV root (NAME/mav0/, or one
    /// sequence folder holding mav0/) and prints ATE (Sim(3)) per sequence and on average,
    /// tracked frames, loops and frames/s; `--ablation` adds the coarse stage on, loop closing
    /// off and the learned extractor.
    Euroc {
        /// EuRoC root (holding MH_01_easy/mav0, ...) or one sequence folder.
        #[arg(long)]
        root: PathBuf,
        /// Sequences (default: every one found).
        #[arg(long, num_args = 1..)]
        seq: Vec<String>,
        /// Also run the ablation variants.
        #[arg(long)]
        ablation: bool,
        /// Output folder.
        #[arg(long, default_value = "out/eval-euroc")]
        out: PathBuf,
    },
}

fn workspace_root() -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    root.canonicalize().unwrap_or(root)
}

fn cargo() -> Command {
    Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()))
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Cmd::Demo { out, slam_frames } => {
            let root = workspace_root();
            let dir = root.join("fixtures/demo");
            let opts = eval::PairOptions::kitti_sim3(
                dir.join("gt_kitti.txt"),
                dir.join("est_kitti.txt"),
                out.clone(),
                "dkslam demo: bundled drive, Sim(3) aligned".into(),
            );
            // 1. The SLAM itself on the built-in sequence.
            println!(
                "dkslam demo: the SLAM on the built-in synthetic sequence (two orbits of the rendered room, 640x480), as `dkslam run`\n"
            );
            let summary = dkslam_cli::runner::run(&dkslam_cli::runner::RunOptions {
                out: out.join("slam"),
                frames: slam_frames,
                ..Default::default()
            })?;
            print!("{}", summary.text);
            println!(
                "\ndkslam demo: evaluating the bundled demo estimate against its ground truth\n"
            );
            eval::run_pair(&opts)?;
            let lib = ort_setup::ensure_onnxruntime(&root)?;
            std::env::set_var("ORT_DYLIB_PATH", &lib);
            println!();
            demo_keypoints(&root.join("fixtures").join(fixtures::SYNTH_FIXTURE_DIR))
        }
        Cmd::SetupOrt => {
            let lib = ort_setup::ensure_onnxruntime(&workspace_root())?;
            println!("ONNX Runtime: {}", lib.display());
            Ok(())
        }
        Cmd::Test { args } => {
            let lib = ort_setup::ensure_onnxruntime(&workspace_root())?;
            let status = cargo()
                .env("ORT_DYLIB_PATH", &lib)
                .current_dir(workspace_root())
                .args(["test", "--workspace"])
                .args(&args)
                .status()
                .context("running cargo test")?;
            if !status.success() {
                bail!("cargo test failed ({status})");
            }
            Ok(())
        }
        Cmd::Wheel { release } => python::wheel(&workspace_root(), release).map(|_| ()),
        Cmd::Pytest { release, args } => python::pytest(&workspace_root(), release, &args),
        Cmd::Quantize {
            model,
            out,
            images,
            calib,
            keep,
        } => {
            let mut extra = vec!["--calib".to_string(), calib.to_string()];
            if !keep.is_empty() {
                extra.extend(["--keep".to_string(), keep]);
            }
            python::quantize(&workspace_root(), &model, &out, &images, &extra)
        }
        Cmd::Eval(cmd) => run_eval(*cmd),
        Cmd::Synth(opts) => synth::run(&opts),
        Cmd::Bench { names } => {
            // Benchmarks that also print a table from an example (release build) first.
            for (bench, package, example) in [
                ("ba", "dkslam-ba", "bench_ba"),
                ("bow", "dkslam-bow", "bench_bow"),
                ("map", "dkslam-map", "bench_map"),
            ] {
                if names.is_empty() || names.iter().any(|n| n == bench) {
                    let status = cargo()
                        .current_dir(workspace_root())
                        .args(["run", "--release", "-p", package, "--example", example])
                        .status()
                        .with_context(|| format!("running the {bench} table ({example})"))?;
                    if !status.success() {
                        bail!("{example} failed ({status})");
                    }
                }
            }
            if names.is_empty() || names.iter().any(|n| n == "features") {
                peers::orb_against_opencv()?;
            }
            // `solvers` is the kornia-3d peer's table only, not a criterion bench.
            if names.is_empty() || names.iter().any(|n| n == "solvers") {
                peers::solvers_against_kornia()?;
            }
            let criterion: Vec<&String> = names.iter().filter(|n| *n != "solvers").collect();
            if !names.is_empty() && criterion.is_empty() {
                return Ok(());
            }
            let mut cmd = cargo();
            cmd.current_dir(workspace_root())
                .args(["bench", "--workspace"]);
            for n in criterion {
                cmd.args(["--bench", n]);
            }
            let status = cmd.status().context("running cargo bench")?;
            if !status.success() {
                bail!("cargo bench failed ({status})");
            }
            Ok(())
        }
        Cmd::Train {
            config,
            resume,
            until,
            device,
            features,
        } => {
            // The configuration is read relative to the caller's folder. xtask does not link the
            // trainer (so that `cargo xtask demo` builds without it): dkslam-train validates the
            // file; here a missing file or broken TOML fails before the release build.
            let text = std::fs::read_to_string(&config).with_context(|| {
                format!(
                    "{}: cannot read the training configuration",
                    config.display()
                )
            })?;
            toml::from_str::<toml::Table>(&text)
                .map_err(|e| anyhow::anyhow!("{}: {e}", config.display()))?;
            let config = config.canonicalize().unwrap_or(config);
            let mut cmd = cargo();
            cmd.current_dir(workspace_root()).args([
                "run",
                "--release",
                "-p",
                "dkslam-maml",
                "--bin",
                "dkslam-train",
            ]);
            if let Some(f) = &features {
                cmd.args(["--features", f]);
            }
            cmd.args(["--", "--device", &device, "--config"]);
            cmd.arg(&config);
            if resume {
                cmd.arg("--resume");
            }
            if let Some(u) = until {
                cmd.args(["--until", &u.to_string()]);
            }
            let status = cmd.status().context("running dkslam-train")?;
            if !status.success() {
                bail!("training failed ({status})");
            }
            Ok(())
        }
        Cmd::Fixtures { check } => fixtures::run(&workspace_root().join("fixtures"), check),
    }
}

/// Frames of the bundled sequence the demo extracts keypoints from.
const DEMO_KEYPOINT_FRAMES: usize = 20;

/// The keypoint part of the demo: both extractors on the first frames of the bundled synthetic
/// sequence, with keypoints per frame and matches between consecutive frames.
fn demo_keypoints(seq_dir: &Path) -> Result<()> {
    use dkslam_data::dataset::{Dataset, KittiOdometry};
    use dkslam_features::{
        match_brute_force, ExtractorConfig, FeatureExtractor, MatchOptions, ModelSource,
        NetworkExtractor, OrbExtractor,
    };
    let seq = KittiOdometry::open(seq_dir)?;
    let frames: Vec<_> = seq.frames().take(DEMO_KEYPOINT_FRAMES).collect();
    let cfg = ExtractorConfig {
        max_keypoints: 1000,
        ..ExtractorConfig::default()
    };
    let mut extractors: Vec<Box<dyn FeatureExtractor>> = vec![
        Box::new(OrbExtractor::new(cfg)?),
        Box::new(NetworkExtractor::new(
            &ModelSource::embedded_default(),
            cfg,
        )?),
    ];
    println!(
        "keypoints on the bundled sequence {} ({} frames, {}x{}):",
        seq_dir.display(),
        frames.len(),
        seq.camera().width,
        seq.camera().height
    );
    let mut rows = Vec::new();
    for ex in &mut extractors {
        let start = std::time::Instant::now();
        let (mut kps, mut matches, mut prev) = (0usize, 0usize, None::<dkslam_features::Features>);
        for f in &frames {
            let feats = ex.extract(&f.load_gray()?)?;
            kps += feats.len();
            if let Some(p) = &prev {
                matches +=
                    match_brute_force(&p.binary, &feats.binary, &MatchOptions::default()).len();
            }
            prev = Some(feats);
        }
        let n = frames.len().max(1);
        rows.push(vec![
            ex.name(),
            format!("{:.0}", kps as f64 / n as f64),
            format!(
                "{:.0}",
                matches as f64 / (n.saturating_sub(1)).max(1) as f64
            ),
            format!("{:.1}", start.elapsed().as_secs_f64() * 1e3 / n as f64),
        ]);
    }
    println!(
        "{}",
        eval::text_table(
            &[
                "extractor",
                "keypoints/frame",
                "matches/consecutive pair",
                "ms/frame"
            ],
            &rows
        )
    );
    println!(
        "(network:lite is the embedded default model, training run {}; docs/training.md has its \
         quality against ORB; `cargo run --release -p dkslam-cli -- run --learned` runs the SLAM with it)",
        dkslam_features::model::DEFAULT_MODEL_RUN
    );
    Ok(())
}

fn run_eval(cmd: EvalCmd) -> Result<()> {
    match cmd {
        EvalCmd {
            sub: Some(EvalSub::Features { extractor, out }),
            ..
        } => {
            let root = workspace_root();
            let lib = ort_setup::ensure_onnxruntime(&root)?;
            // The extractors load the library from the environment variable.
            std::env::set_var("ORT_DYLIB_PATH", &lib);
            features_eval::run(&root, &extractor, &out)
        }
        EvalCmd {
            sub: Some(EvalSub::Loops { extractor, out }),
            ..
        } => {
            let root = workspace_root();
            if extractor.split(',').any(|e| e != "orb") {
                let lib = ort_setup::ensure_onnxruntime(&root)?;
                std::env::set_var("ORT_DYLIB_PATH", &lib);
            }
            loops_eval::run(&root, &extractor, &out)
        }
        EvalCmd {
            sub: Some(EvalSub::Track { out, only }),
            ..
        } => track_eval::run(&workspace_root(), &out, only.as_deref()),
        EvalCmd {
            sub:
                Some(EvalSub::Coarse {
                    out,
                    only,
                    extractor,
                    starts,
                    modes,
                    seeds,
                    config,
                }),
            ..
        } => coarse_eval::run(&coarse_eval::Sweep {
            root: &workspace_root(),
            out: &out,
            only: only.as_deref(),
            extractors: &extractor,
            starts: &starts,
            modes: &modes,
            seeds: &seeds,
            config: config.as_deref(),
        }),
        EvalCmd {
            sub:
                Some(EvalSub::Kitti {
                    root,
                    results,
                    seq,
                    ablation,
                    align,
                    out,
                }),
            ..
        } => match results {
            Some(results) => eval::run_kitti(&eval::KittiOptions {
                root,
                results,
                seqs: seq,
                align,
                out,
            }),
            None => {
                if ablation {
                    let lib = ort_setup::ensure_onnxruntime(&workspace_root())?;
                    std::env::set_var("ORT_DYLIB_PATH", &lib);
                }
                kitti_eval::run(&root, &seq, ablation, &out)
            }
        },
        EvalCmd {
            sub:
                Some(EvalSub::Euroc {
                    root,
                    seq,
                    ablation,
                    out,
                }),
            ..
        } => euroc_eval::run(&root, &seq, ablation, &out),
        EvalCmd { sub: None, pair } if pair.check => {
            let root = workspace_root();
            let file = if pair.baselines.is_absolute() {
                pair.baselines.clone()
            } else {
                root.join(&pair.baselines)
            };
            baselines::check(&root, &file, pair.only.as_deref(), &pair.out.join("check"))
        }
        EvalCmd { sub: None, pair } => {
            let (Some(gt), Some(est)) = (pair.gt, pair.est) else {
                bail!(
                    "eval needs --gt FILE and --est FILE (or the `kitti` subcommand); see --help"
                );
            };
            eval::run_pair(&eval::PairOptions {
                gt,
                est,
                format: pair.format,
                align: pair.align,
                delta: pair.delta,
                delta_meters: pair.delta_unit == "m",
                all_pairs: pair.all_pairs,
                max_diff_s: pair.max_diff,
                offset_s: pair.t_offset,
                out: pair.out,
                title: pair.title,
            })
        }
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_documented_fixture_command_makes_the_fixture_spec() {
        let mut argv = vec!["xtask", "synth"];
        argv.extend(fixtures::SYNTH_FIXTURE_ARGS.split_whitespace());
        argv.extend(["--out", "unused"]);
        let cli = Cli::try_parse_from(argv).unwrap();
        let Cmd::Synth(opts) = cli.command else {
            panic!("not the synth command");
        };
        assert_eq!(
            synth::spec_of(&opts).unwrap(),
            fixtures::synth_fixture_spec()
        );
        assert_eq!(opts.layout, "kitti");
    }
}
