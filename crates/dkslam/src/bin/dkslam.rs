//! The `dkslam` command line: run a dataset end to end, print the configuration defaults,
//! describe a map file.

use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::{Parser, Subcommand};
use dkslam::runner::{self, RunOptions};
use dkslam::SlamConfig;
use dkslam_map::Map;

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
    Run {
        /// Dataset kind and folder: `--dataset kitti PATH` (a KITTI odometry sequence folder
        /// with image_0, times.txt, calib.txt), `euroc PATH` (mav0/), `tum PATH`.
        #[arg(long, num_args = 2, value_names = ["KIND", "PATH"])]
        dataset: Option<Vec<String>>,
        /// The built-in synthetic sequence to render when no --dataset is given: room-orbit,
        /// city-loop, exposure-jump, fast-motion, pure-rotation, static, textureless-corridor.
        #[arg(long, default_value = "room-orbit")]
        synthetic: String,
        /// Speed factor of the synthetic sequence (frames scale with 1/speed).
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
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
        /// Switch the photometric coarse stage on (the paper's coarse-to-fine tracking; off by
        /// default, see docs/benchmarks.md "Tracking").
        #[arg(long)]
        coarse: bool,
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
            synthetic,
            speed,
            config,
            out,
            frames,
            learned,
            no_loop,
            coarse,
        } => {
            // Ctrl-C stops after the current frame; everything up to it is still written.
            let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
            let flag = stop.clone();
            if let Err(e) = ctrlc::set_handler(move || {
                flag.store(true, std::sync::atomic::Ordering::SeqCst);
            }) {
                eprintln!("dkslam: Ctrl-C handler not installed: {e}");
            }
            let opts = RunOptions {
                dataset: dataset.clone(),
                synthetic: synthetic.clone(),
                speed: *speed,
                config: config.clone(),
                out: out.clone(),
                frames: *frames,
                learned: *learned,
                no_loop: *no_loop,
                coarse: *coarse,
                stop: Some(stop),
            };
            runner::run(&opts).map(|s| {
                print!("{}", s.text);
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
