//! The `dkslam` command line: run a dataset end to end, print the configuration defaults,
//! describe a map file.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use dkslam::{ExtractorKind, Slam, SlamConfig};
use dkslam_data::dataset::{Dataset, EurocMav, KittiOdometry, TumRgbd};
use dkslam_data::metrics::{associate, ate, kitti_odometry, Association};
use dkslam_data::trajectory::{write_trajectory, Trajectory, TrajectoryFormat};
use dkslam_geom::{AlignmentKind, Se3};
use dkslam_map::Map;

#[derive(Parser, Debug)]
#[command(name = "dkslam", version, about = "DK-SLAM monocular visual SLAM")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Kind {
    Kitti,
    Euroc,
    Tum,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Runs a sequence end to end; without --dataset, the bundled synthetic sequence.
    Run {
        /// Dataset kind and folder: `--dataset kitti PATH` (a KITTI odometry sequence folder
        /// with image_0, times.txt, calib.txt), `euroc PATH` (mav0/), `tum PATH`.
        #[arg(long, num_args = 2, value_names = ["KIND", "PATH"])]
        dataset: Option<Vec<String>>,
        /// Configuration file (`dkslam config defaults` prints every field).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Output folder.
        #[arg(long, default_value = "out/run")]
        out: PathBuf,
        /// Process at most this many frames.
        #[arg(long)]
        frames: Option<usize>,
        /// Use the learned extractor (the bundled model unless the configuration names one).
        #[arg(long)]
        learned: bool,
        /// Switch loop closing off.
        #[arg(long)]
        no_loop: bool,
    },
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

/// The bundled synthetic sequence (KITTI layout), relative to the workspace root.
const BUNDLED: &str = "fixtures/synth/city-loop";

fn bundled_sequence() -> Result<PathBuf> {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(BUNDLED);
    for p in [PathBuf::from(BUNDLED), here] {
        if p.join("times.txt").is_file() {
            return Ok(p);
        }
    }
    bail!("the bundled sequence {BUNDLED} was not found; run from the repository root or pass --dataset")
}

fn open_dataset(dataset: &Option<Vec<String>>) -> Result<Box<dyn Dataset>> {
    let (kind, path) = match dataset {
        None => (Kind::Kitti, bundled_sequence()?),
        Some(v) => {
            let kind = Kind::from_str(&v[0], true).map_err(|_| {
                anyhow::anyhow!(
                    "--dataset: unknown kind `{}` (expected kitti, euroc or tum)",
                    v[0]
                )
            })?;
            (kind, PathBuf::from(&v[1]))
        }
    };
    if !path.is_dir() {
        bail!("--dataset: {} is not a folder", path.display());
    }
    Ok(match kind {
        Kind::Kitti => Box::new(
            KittiOdometry::open(&path).with_context(|| format!("opening {}", path.display()))?,
        ),
        Kind::Euroc => {
            Box::new(EurocMav::open(&path).with_context(|| format!("opening {}", path.display()))?)
        }
        Kind::Tum => Box::new(
            TumRgbd::open(&path, None).with_context(|| format!("opening {}", path.display()))?,
        ),
    })
}

/// A trajectory with the input frame indices as its frame numbers (written as the index column
/// of the KITTI format, which kitti-odom-eval and evo accept).
fn to_trajectory(poses: &[(u64, i64, Se3)]) -> Trajectory {
    let mut t = Trajectory::from_se3(poses.iter().map(|&(i, t, p)| (i, Some(t), p)));
    t.explicit_frames = true;
    t
}

#[allow(clippy::too_many_arguments)]
fn run(
    dataset: &Option<Vec<String>>,
    config: &Option<PathBuf>,
    out: &Path,
    frames: Option<usize>,
    learned: bool,
    no_loop: bool,
) -> Result<()> {
    let mut cfg = match config {
        Some(p) => SlamConfig::from_file(p)?,
        None => SlamConfig::default(),
    };
    if learned {
        cfg.extractor.kind = ExtractorKind::Learned;
    }
    if no_loop {
        cfg.loop_closing.enabled = false;
    }
    let data = open_dataset(dataset)?;
    let camera = *data.camera();
    let mut slam = Slam::new(cfg.clone(), camera)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let n = frames.unwrap_or(data.len()).min(data.len());
    eprintln!(
        "dkslam: {} ({n} frames, {}x{}), extractor {}, loop closing {}",
        data.name(),
        camera.width,
        camera.height,
        slam.extractor_name(),
        if cfg.loop_closing.enabled {
            "on"
        } else {
            "off"
        }
    );
    let timings_path = out.join("timings.csv");
    let mut timings = std::io::BufWriter::new(
        std::fs::File::create(&timings_path)
            .with_context(|| format!("creating {}", timings_path.display()))?,
    );
    writeln!(
        timings,
        "frame,timestamp_ns,state,keypoints,tracked,keyframe,extract_ms,init_ms,coarse_ms,fine_ms,local_map_ms,keyframe_ms,loop_ms"
    )?;
    let start = Instant::now();
    let mut index_of: BTreeMap<i64, u64> = BTreeMap::new();
    let mut tracked = 0usize;
    for (k, frame) in data.frames().take(n).enumerate() {
        let image = frame.load_gray().with_context(|| format!("frame {k}"))?;
        let o = slam.process(&image, frame.timestamp_ns)?;
        index_of.insert(frame.timestamp_ns, frame.index as u64);
        tracked += usize::from(o.state.is_tracked());
        let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
        let state = format!("{:?}", o.state);
        let kind = state.split(['(', ' ']).next().unwrap_or("");
        writeln!(
            timings,
            "{},{},{kind},{},{},{},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3}",
            o.index,
            o.timestamp_ns,
            o.keypoints,
            o.tracked,
            o.keyframe.map(|k| k.0.to_string()).unwrap_or_default(),
            ms(o.times.extract),
            ms(o.times.init),
            ms(o.times.coarse),
            ms(o.times.fine),
            ms(o.times.local_map),
            ms(o.times.keyframe),
            ms(o.loop_time)
        )?;
        if let Some(c) = &o.loop_closure {
            eprintln!(
                "  frame {k}: loop closed, {} -> {} ({} matches, scale {:.3})",
                c.current, c.loop_keyframe, c.matches, c.correction.scale
            );
        }
        if (k + 1) % 50 == 0 || k + 1 == n {
            let fps = (k + 1) as f64 / start.elapsed().as_secs_f64();
            eprintln!(
                "  {}/{n} frames, {fps:.1} frames/s, {kind}, {} keyframes, {} loops",
                k + 1,
                slam.map().num_keyframes(),
                slam.loops().len()
            );
        }
    }
    timings.flush()?;
    let wall = start.elapsed().as_secs_f64();
    // Trajectories: the final map's frames (earlier maps are in other coordinate frames).
    let poses: Vec<(u64, i64, Se3)> = slam
        .trajectory()
        .into_iter()
        .filter_map(|(t, p)| Some((*index_of.get(&t)?, t, p?)))
        .collect();
    let est = to_trajectory(&poses);
    write_trajectory(&out.join("trajectory_tum.txt"), &est, TrajectoryFormat::Tum)?;
    // KITTI: one line per input frame, as kitti-odom-eval and evo's `kitti` mode expect; a frame
    // without a pose in the final map (untracked, or in an earlier map) repeats the previous
    // pose (the first pose for frames before it). TUM: tracked frames only, with timestamps.
    let by_index: BTreeMap<u64, Se3> = poses.iter().map(|&(i, _, p)| (i, p)).collect();
    if let Some(&first) = by_index.values().next() {
        let mut last = first;
        let mut every = Vec::with_capacity(n);
        for (i, t) in data
            .frames()
            .take(n)
            .map(|f| (f.index as u64, f.timestamp_ns))
        {
            if let Some(p) = by_index.get(&i) {
                last = *p;
            }
            every.push((i, t, last));
        }
        let mut kitti = to_trajectory(&every);
        kitti.explicit_frames = false;
        write_trajectory(
            &out.join("trajectory_kitti.txt"),
            &kitti,
            TrajectoryFormat::Kitti,
        )?;
    }
    let kfs: Vec<(u64, i64, Se3)> = slam
        .keyframe_trajectory()
        .into_iter()
        .filter_map(|(t, p)| Some((*index_of.get(&t)?, t, p)))
        .collect();
    write_trajectory(
        &out.join("keyframes_tum.txt"),
        &to_trajectory(&kfs),
        TrajectoryFormat::Tum,
    )?;
    slam.save_map(&out.join("map.dkmap"))?;
    let mut summary = format!(
        "sequence {}\nframes {n}\ntracked {tracked} ({:.1} %)\nmaps {}\nframes in the final map {}\nkeyframes {}\nlandmarks {}\nloops {}\nwall {:.1} s ({:.2} frames/s)\n",
        data.name(),
        100.0 * tracked as f64 / n.max(1) as f64,
        slam.archived_maps().len() + 1,
        poses.len(),
        slam.map().num_keyframes(),
        slam.map().num_landmarks(),
        slam.loops().len(),
        wall,
        n as f64 / wall.max(1e-9)
    );
    if let Some(gt) = data.ground_truth() {
        let pairs = associate(gt, &est, Association::Frame);
        let pairs = if gt.has_timestamps() {
            associate(gt, &est, Association::default())
        } else {
            pairs
        };
        match pairs.and_then(|p| ate(&p, Some(AlignmentKind::Sim3))) {
            Ok(a) => summary.push_str(&format!(
                "ATE Sim(3) rmse {:.4} m over {} poses (scale {:.4})\n",
                a.stats.rmse,
                a.errors.len(),
                a.scale
            )),
            Err(e) => summary.push_str(&format!("ATE: {e}\n")),
        }
        if data.name().starts_with("kitti") {
            match kitti_odometry(gt, &est, Some(AlignmentKind::Sim3)) {
                Ok(k) if !k.segments.is_empty() => summary.push_str(&format!(
                    "KITTI t_rel {:.3} %, r_rel {:.3} deg/100 m ({} segments)\n",
                    k.t_rel_percent,
                    k.r_rel_deg_per_100m,
                    k.segments.len()
                )),
                Ok(_) => summary.push_str("KITTI t_rel/r_rel: the path is shorter than 100 m\n"),
                Err(e) => summary.push_str(&format!("KITTI t_rel/r_rel: {e}\n")),
            }
        }
    }
    std::fs::write(out.join("summary.txt"), &summary)
        .with_context(|| format!("writing {}", out.join("summary.txt").display()))?;
    print!("{summary}");
    eprintln!("wrote {}", out.display());
    Ok(())
}

fn map_info(path: &Path) -> Result<()> {
    let map = Map::load(path)?;
    let m = map.memory_usage();
    let traj = map.trajectory();
    println!(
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
    Ok(())
}

fn main() {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Run {
            dataset,
            config,
            out,
            frames,
            learned,
            no_loop,
        } => run(dataset, config, out, *frames, *learned, *no_loop),
        Command::Config {
            command: ConfigCommand::Defaults,
        } => {
            print!("{}", SlamConfig::default().to_toml());
            Ok(())
        }
        Command::Config {
            command: ConfigCommand::Check { file },
        } => SlamConfig::from_file(file)
            .map(|_| println!("{}: valid", file.display()))
            .map_err(Into::into),
        Command::Map {
            command: MapCommand::Info { file },
        } => map_info(file),
    };
    if let Err(e) = result {
        eprintln!("dkslam: error: {e:#}");
        std::process::exit(1);
    }
}
