//! The `dkslam` command line: run a dataset end to end, evaluate a trajectory, print the
//! configuration defaults, describe a map file.

use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::{Parser, Subcommand};
use dkslam::SlamConfig;
use dkslam_cli::runner::{self, RunOptions};
use dkslam_map::Map;

/// Writes a line to stdout; a closed pipe (`dkslam eval ... | head`) ends the program quietly
/// instead of panicking.
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let mut stdout = std::io::stdout().lock();
        if let Err(e) = writeln!(stdout, $($arg)*) {
            if e.kind() == std::io::ErrorKind::BrokenPipe {
                std::process::exit(0);
            }
            eprintln!("dkslam: error: writing to stdout: {e}");
            std::process::exit(1);
        }
    }};
}

/// The error and its causes, each cause once (an I/O error's message often repeats its
/// source's).
#[derive(Parser, Debug)]
#[command(name = "dkslam", version, about = "DK-SLAM monocular visual SLAM")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Runs a sequence end to end; without --dataset, the built-in synthetic sequence (two
    /// orbits of the rendered room, 640x480, 600 frames, rendered on the fly).
    Run(RunOptions),
    /// Configuration files.
    Config {
        #[command(subcommand)]
        command: ConfigCommand,
    },
    /// Map files.
    Map {
        #[command(subcommand)]
        command: MapCommand,
    },
    /// Evaluates an estimated trajectory against ground truth (evo semantics): ATE, RPE and,
    /// for KITTI files, t_rel / r_rel. `cargo xtask eval` adds plots and reports.
    Eval {
        /// Ground-truth trajectory file.
        #[arg(long)]
        gt: PathBuf,
        /// Estimated trajectory file (e.g. `trajectory_tum.txt` or `trajectory_kitti.txt` of
        /// `dkslam run`).
        #[arg(long)]
        est: PathBuf,
        /// File format: tum, kitti or euroc (default: detected from the ground truth).
        #[arg(long)]
        format: Option<String>,
        /// Alignment of the estimate: sim3 (monocular: scale is free), se3 or none.
        #[arg(long, default_value = "sim3", value_parser = ["sim3", "se3", "none"])]
        align: String,
        /// RPE delta, frames.
        #[arg(long, default_value_t = 1)]
        delta: usize,
        /// Maximum timestamp difference when associating by time (TUM, EuRoC), seconds.
        #[arg(long, default_value_t = 0.01)]
        max_diff: f64,
        /// KITTI files: segment lengths of t_rel / r_rel in metres, comma-separated, instead of
        /// the devkit's 100,200,...,800 (for drives shorter than 100 m, e.g. 10,20,30,40,50;
        /// not comparable with published KITTI figures).
        #[arg(long, value_delimiter = ',')]
        lengths: Vec<f64>,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Installs ONNX Runtime (the shared library of PyPI's `onnxruntime` wheel, through
    /// `python3 -m pip`) for the learned extractor (`--learned`), into the per-user cache that
    /// `dkslam` searches from any folder, or into `--dest`.
    SetupOrt {
        /// Install here instead (a folder beside the `dkslam` executable is also searched).
        #[arg(long)]
        dest: Option<PathBuf>,
        /// Install even when a runtime is found already.
        #[arg(long)]
        force: bool,
    },
}

#[derive(Subcommand, Debug)]
enum ConfigCommand {
    /// Prints the default configuration (every field, as TOML).
    Defaults,
    /// Reads a configuration file and reports the first problem, or that it is valid.
    Check {
        /// The file.
        file: PathBuf,
    },
}

#[derive(Subcommand, Debug)]
enum MapCommand {
    /// Loads a map file (checking it) and prints what it holds.
    Info {
        /// The file.
        file: PathBuf,
    },
}

fn setup_ort(dest: Option<&Path>, force: bool) -> Result<()> {
    use dkslam_features::runtime::{find_onnxruntime, install, user_cache_dir, ORT_VERSION};
    if !force && dest.is_none() {
        if let Ok(p) = find_onnxruntime() {
            out!(
                "ONNX Runtime found: {} (--force installs anyway)",
                p.display()
            );
            return Ok(());
        }
    }
    let dest = match dest {
        Some(d) => d.to_path_buf(),
        None => user_cache_dir().ok_or_else(|| {
            anyhow::anyhow!(
                "no per-user cache folder (HOME and XDG_CACHE_HOME are unset): pass --dest DIR"
            )
        })?,
    };
    eprintln!(
        "installing ONNX Runtime {ORT_VERSION} into {} (python3 -m pip)",
        dest.display()
    );
    let lib = install(&dest)?;
    out!("installed {}", lib.display());
    Ok(())
}

fn map_info(path: &Path) -> Result<()> {
    let map = Map::load(path)?;
    let m = map.memory_usage();
    let traj = map.trajectory();
    out!(
        "{}: {} keyframes, {} landmarks, {} observations, {} loop edges, {} frames ({} tracked), BoW {}, {:.1} MiB in memory",
        path.display(),
        map.num_keyframes(),
        map.num_landmarks(),
        map.num_observations(),
        map.all_loop_edges().len(),
        traj.len(),
        traj.iter().filter(|(_, p)| p.is_some()).count(),
        if map.bow().is_some() { "yes" } else { "no" },
        m.total() as f64 / (1024.0 * 1024.0)
    );
    if let Some(bow) = map.bow() {
        let s = bow.stats();
        out!(
            "BoW: {} images ({} with words), {} words alive of {} issued, {} inverted entries; about {:.1} MiB (vocabulary {:.1}, images and inverted index {:.1})",
            s.images,
            s.images_with_words,
            s.live_words,
            s.words_issued,
            s.inverted_entries,
            (s.vocabulary_bytes + s.images_bytes) as f64 / (1024.0 * 1024.0),
            s.vocabulary_bytes as f64 / (1024.0 * 1024.0),
            s.images_bytes as f64 / (1024.0 * 1024.0)
        );
    }
    Ok(())
}

struct EvalArgs<'a> {
    gt: &'a Path,
    est: &'a Path,
    format: Option<&'a str>,
    align: &'a str,
    delta: usize,
    max_diff: f64,
    lengths: &'a [f64],
    json: bool,
}

fn eval(a: &EvalArgs<'_>) -> Result<()> {
    use dkslam_data::metrics::{self, Association, Delta};
    use dkslam_data::TrajectoryFormat;
    use dkslam_geom::AlignmentKind;
    let format: TrajectoryFormat = match a.format {
        Some(f) => f
            .parse()
            .map_err(|e| anyhow::anyhow!("--format {f}: {e}"))?,
        None => dkslam_data::detect_format(a.gt)?,
    };
    let gt = dkslam_data::read_trajectory(a.gt, format)?;
    let est = dkslam_data::read_trajectory(a.est, format)?;
    let alignment = match a.align {
        "sim3" => Some(AlignmentKind::Sim3),
        "se3" => Some(AlignmentKind::Se3),
        _ => None,
    };
    if !(a.max_diff.is_finite() && a.max_diff >= 0.0) {
        anyhow::bail!(
            "--max-diff must be a non-negative number of seconds, got {}",
            a.max_diff
        );
    }
    if a.delta == 0 {
        anyhow::bail!("--delta must be at least 1 frame");
    }
    let how = if format == TrajectoryFormat::Kitti {
        Association::Frame
    } else {
        Association::Timestamp {
            max_diff_ns: (a.max_diff * 1e9).round() as i64,
            offset_ns: 0,
        }
    };
    let pairs = metrics::associate(&gt, &est, how)?;
    let ate = metrics::ate(&pairs, alignment)?;
    let rpe = metrics::rpe(&pairs, Delta::Frames(a.delta), alignment, false)?;
    let kitti = if format == TrajectoryFormat::Kitti {
        let k = if a.lengths.is_empty() {
            metrics::kitti_odometry(&gt, &est, alignment)?
        } else {
            metrics::kitti_odometry_lengths(&gt, &est, alignment, a.lengths)?
        };
        (!k.segments.is_empty()).then_some((k.t_rel_percent, k.r_rel_deg_per_100m))
    } else {
        None
    };
    if a.json {
        let v = serde_json::json!({
            "ground_truth": a.gt.display().to_string(),
            "estimate": a.est.display().to_string(),
            "pairs": pairs.len(),
            "alignment": a.align,
            "scale": ate.scale,
            "ate_m": ate.stats,
            "rpe_delta_frames": a.delta,
            "rpe_trans_m": rpe.trans,
            "rpe_rot_deg": rpe.rot_deg,
            "kitti_t_rel_percent": kitti.map(|k| k.0),
            "kitti_r_rel_deg_per_100m": kitti.map(|k| k.1),
            "kitti_segment_lengths_m": if a.lengths.is_empty() {
                metrics::KITTI_SEGMENT_LENGTHS_M.to_vec()
            } else {
                a.lengths.to_vec()
            },
        });
        out!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    out!(
        "{} poses of {} against {} of {} ({} pairs), {} alignment (scale {:.4})",
        est.len(),
        a.est.display(),
        gt.len(),
        a.gt.display(),
        pairs.len(),
        a.align,
        ate.scale
    );
    let s = &ate.stats;
    out!(
        "ATE m:  rmse {:.4}  mean {:.4}  median {:.4}  max {:.4}",
        s.rmse,
        s.mean,
        s.median,
        s.max
    );
    out!(
        "RPE ({} frame{}): trans rmse {:.4} m, rot rmse {:.4} deg",
        a.delta,
        if a.delta == 1 { "" } else { "s" },
        rpe.trans.rmse,
        rpe.rot_deg.rmse
    );
    let lengths = if a.lengths.is_empty() {
        String::new()
    } else {
        format!(
            " over segments of {} m",
            a.lengths
                .iter()
                .map(|l| l.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    if let Some((t, r)) = kitti {
        out!("KITTI: t_rel {t:.2} %, r_rel {r:.2} deg/100 m{lengths}");
    } else if format == TrajectoryFormat::Kitti && a.lengths.is_empty() {
        out!("KITTI: t_rel / r_rel need a drive of at least 100 m (--lengths 10,20,30,40,50 measures shorter segments)");
    } else if format == TrajectoryFormat::Kitti {
        out!("KITTI: the drive is shorter than every segment{lengths}");
    }
    Ok(())
}

fn main() {
    // Log output on stderr: warnings by default, more with `RUST_LOG` (for example
    // `RUST_LOG=dkslam_track=debug`).
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(true)
        .init();
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Run(given) => {
            // Ctrl-C stops after the current frame; everything up to it is still written.
            let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
            let flag = stop.clone();
            if let Err(e) = ctrlc::set_handler(move || {
                flag.store(true, std::sync::atomic::Ordering::SeqCst);
            }) {
                eprintln!("dkslam: Ctrl-C handler not installed: {e}");
            }
            let opts = RunOptions {
                stop: Some(stop),
                ..given.clone()
            };
            runner::run(&opts).map(|s| {
                out!("{}", s.text.trim_end());
                if s.interrupted {
                    // The conventional status of a process ended by SIGINT, after a clean
                    // shutdown.
                    std::process::exit(130);
                }
            })
        }
        Command::Config {
            command: ConfigCommand::Defaults,
        } => {
            out!("{}", SlamConfig::default().to_toml().trim_end());
            Ok(())
        }
        Command::Config {
            command: ConfigCommand::Check { file },
        } => SlamConfig::from_file(file)
            .map(|_| out!("{}: valid", file.display()))
            .map_err(Into::into),
        Command::Map {
            command: MapCommand::Info { file },
        } => map_info(file),
        Command::Eval {
            gt,
            est,
            format,
            align,
            delta,
            max_diff,
            lengths,
            json,
        } => eval(&EvalArgs {
            gt,
            est,
            format: format.as_deref(),
            align,
            delta: *delta,
            max_diff: *max_diff,
            lengths,
            json: *json,
        }),
        Command::SetupOrt { dest, force } => setup_ort(dest.as_deref(), *force),
    };
    if let Err(e) = result {
        eprintln!("dkslam: error: {}", runner::describe_error(&e));
        std::process::exit(1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_options_default_to_what_the_command_line_defaults_to() {
        let cli = Cli::try_parse_from(["dkslam", "run"]).expect("parse");
        let Command::Run(given) = cli.command else {
            panic!("not a run");
        };
        assert_eq!(format!("{given:?}"), format!("{:?}", RunOptions::default()));
        let cli =
            Cli::try_parse_from(["dkslam", "run", "--async", "--frames", "3"]).expect("parse");
        let Command::Run(given) = cli.command else {
            panic!("not a run");
        };
        assert!(given.async_mode && given.frames == Some(3));
    }
}
