//! `dkslam-train`: runs one training configuration (detector, label or joint stage).
//!
//! ```text
//! dkslam-train --config training/configs/lite-1-magicpoint.toml [--resume] [--until STEP]
//! dkslam-train --export run/checkpoints/step-0001000.safetensors --architecture lite --out m.onnx
//! dkslam-train --config training/configs/lite-6-label-bsds500.toml --restore-images
//! ```

use std::path::PathBuf;
use std::process::ExitCode;

use burn::module::Module;
use burn::tensor::Device;
use clap::Parser;
use dkslam_features::model::Architecture;
use dkslam_maml::config::{Stage, TrainConfig};
use dkslam_maml::export::export_onnx;
use dkslam_maml::model::KeypointNet;
use dkslam_maml::train::{compute_device, label_on, load_weights, restore_images, Trainer};
use dkslam_maml::TrainError;

/// Train dkslam's keypoint network (DK-SLAM section III.A).
#[derive(Parser, Debug)]
#[command(name = "dkslam-train", version)]
struct Cli {
    /// The training configuration (TOML).
    #[arg(long, required_unless_present = "export")]
    config: Option<PathBuf>,
    /// Instead of training: export these weights (a `.safetensors` checkpoint) as an ONNX
    /// model for dkslam-features.
    #[arg(long, conflicts_with = "config", requires = "out")]
    export: Option<PathBuf>,
    /// Architecture of the exported weights.
    #[arg(long, default_value = "lite")]
    architecture: String,
    /// The exported model file.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue from the newest checkpoint in the run's output folder.
    #[arg(long)]
    resume: bool,
    /// Stop after this step (checkpointed), to be resumed later.
    #[arg(long)]
    until: Option<usize>,
    /// For a label configuration whose pool keeps its labels (`index.tsv`) but not its
    /// images: restore the images by replaying the label stage's random draws (seconds, no
    /// teacher), checked against the pool's `checksums.tsv`.
    #[arg(long)]
    restore_images: bool,
    /// Compute device: cpu, cuda, cuda:N (cargo feature `cuda`) or wgpu (feature `wgpu`).
    #[arg(long, default_value = "cpu")]
    device: String,
}

fn export(cli: &Cli, weights: &std::path::Path) -> Result<(), TrainError> {
    let arch = Architecture::from_name(&cli.architecture).ok_or_else(|| {
        TrainError::Data(format!(
            "unknown architecture {:?} (expected lite or superpoint-bn)",
            cli.architecture
        ))
    })?;
    let net = load_weights(KeypointNet::new(arch, &Device::flex()), weights)?;
    let run = format!("export({})", weights.display());
    let (bytes, _) = export_onnx(&net.valid(), arch, &run).map_err(TrainError::Data)?;
    let out = cli
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("model.onnx"));
    dkslam_data::write_atomic(&out, &bytes).map_err(|e| TrainError::Data(e.to_string()))?;
    println!("wrote {}", out.display());
    Ok(())
}

fn run(cli: &Cli) -> Result<(), TrainError> {
    if let Some(w) = &cli.export {
        return export(cli, w);
    }
    let Some(config) = &cli.config else {
        return Err(TrainError::Data("give --config FILE (or --export)".into()));
    };
    let cfg = TrainConfig::load(config)?;
    let device = compute_device(&cli.device)?;
    match cfg.stage {
        Stage::Label if cli.restore_images => {
            let s = restore_images(&cfg)?;
            println!(
                "{}: {} images restored, {} already present and equal to the replay{}; pool at {}",
                cfg.name,
                s.written,
                s.verified,
                if s.checksums_written {
                    ", checksums.tsv written"
                } else {
                    ", all equal to checksums.tsv"
                },
                cfg.output.display()
            );
        }
        _ if cli.restore_images => {
            return Err(TrainError::Data(format!(
                "{}: --restore-images needs a label configuration (stage = \"label\")",
                config.display()
            )));
        }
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
