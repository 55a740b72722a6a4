//! `dkslam-train`: runs one training configuration (detector, label or joint stage).
//!
//! ```text
//! dkslam-train --config training/configs/lite-1-magicpoint.toml [--resume] [--until STEP]
//! ```

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use dkslam_maml::config::{Stage, TrainConfig};
use dkslam_maml::train::{compute_device, label_on, Trainer};
use dkslam_maml::TrainError;

/// Train dkslam's keypoint network (DK-SLAM section III.A).
#[derive(Parser, Debug)]
#[command(name = "dkslam-train", version)]
struct Cli {
    /// The training configuration (TOML).
    #[arg(long)]
    config: PathBuf,
    /// Continue from the newest checkpoint in the run's output folder.
    #[arg(long)]
    resume: bool,
    /// Stop after this step (checkpointed), to be resumed later.
    #[arg(long)]
    until: Option<usize>,
    /// Compute device: cpu, cuda, cuda:N (cargo feature `cuda`) or wgpu (feature `wgpu`).
    #[arg(long, default_value = "cpu")]
    device: String,
}

fn run(cli: &Cli) -> Result<(), TrainError> {
    let cfg = TrainConfig::load(&cli.config)?;
    let device = compute_device(&cli.device)?;
    match cfg.stage {
        Stage::Label => {
            let s = label_on(&cfg, &device)?;
            println!(
                "{}: labelled {} images, {:.1} keypoints per image, {:.0} s; pool at {}",
                cfg.name,
                s.images,
                s.mean_keypoints,
                s.seconds,
                cfg.output.display()
            );
        }
        Stage::Detector | Stage::Joint => {
            let mut t = Trainer::with_device(cfg, cli.resume, device.autodiff())?;
            let from = t.step();
            t.train(cli.until)?;
            let out = &t.config().output;
            println!(
                "{}: trained steps {from}..{}; run folder {}",
                t.config().name,
                t.step(),
                out.display()
            );
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(&cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("dkslam-train: error: {e}");
            ExitCode::FAILURE
        }
    }
}
