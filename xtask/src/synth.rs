//! `cargo xtask synth`: render a synthetic sequence (KITTI and EuRoC layouts, ground truth,
//! loop ground truth) into a folder.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use dkslam_data::synth::{self, Layouts, Preset, Sequence, SequenceSpec};

/// Options of `cargo xtask synth`.
#[derive(Debug, Clone, clap::Args)]
pub struct SynthOptions {
    /// Sequence: city-loop, room-orbit, pure-rotation, static, textureless-corridor,
    /// exposure-jump, fast-motion.
    #[arg(long)]
    pub preset: String,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the scene, textures, path and noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Image size WIDTHxHEIGHT (default 640x480).
    #[arg(long)]
    pub size: Option<String>,
    /// KITTI-like camera: 1226x370 with KITTI's intrinsics.
    #[arg(long = "kitti")]
    pub kitti_like: bool,
    /// Number of frames (default: the preset's).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Speed multiplier of the preset's path (2 = same path in half the frames).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Layouts to write: kitti, euroc or both.
    #[arg(long, default_value = "both")]
    pub layout: String,
    /// Texture tile size in texels (power of two).
    #[arg(long, default_value_t = 512)]
    pub texture_size: usize,
    /// Sensor noise standard deviation, gray levels.
    #[arg(long, default_value_t = 1.5)]
    pub noise: f32,
}

fn parse_size(s: &str) -> Result<(u32, u32)> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .with_context(|| format!("--size '{s}': expected WIDTHxHEIGHT, e.g. 640x480"))?;
    let w: u32 = w
        .trim()
        .parse()
        .with_context(|| format!("--size '{s}': width is not a number"))?;
    let h: u32 = h
        .trim()
        .parse()
        .with_context(|| format!("--size '{s}': height is not a number"))?;
    Ok((w, h))
}

/// The spec the options describe.
pub fn spec_of(o: &SynthOptions) -> Result<SequenceSpec> {
    let preset: Preset = o.preset.parse()?;
    let mut spec = SequenceSpec::new(preset);
    spec.seed = o.seed;
    spec.frames = o.frames;
    spec.speed = o.speed;
    spec.texture_size = o.texture_size;
    spec.noise_sigma = o.noise;
    if o.kitti_like {
        if o.size.is_some() {
            bail!("--kitti and --size exclude each other");
        }
        spec = spec.kitti_like();
    } else if let Some(s) = &o.size {
        (spec.width, spec.height) = parse_size(s)?;
    }
    if !spec.texture_size.is_power_of_two() || spec.texture_size < 16 {
        bail!(
            "--texture-size {} must be a power of two of at least 16",
            spec.texture_size
        );
    }
    Ok(spec)
}

/// Runs `cargo xtask synth`.
pub fn run(o: &SynthOptions) -> Result<()> {
    let spec = spec_of(o)?;
    let layouts = match o.layout.as_str() {
        "kitti" => Layouts {
            kitti: true,
            euroc: false,
        },
        "euroc" => Layouts {
            kitti: false,
            euroc: true,
        },
        "both" => Layouts::default(),
        other => bail!("--layout '{other}': expected kitti, euroc or both"),
    };
    let seq = Sequence::new(&spec)?;
    println!(
        "rendering {} ({} frames, {}x{}, seed {}) into {}",
        spec.preset,
        seq.len(),
        spec.width,
        spec.height,
        spec.seed,
        o.out.display()
    );
    let start = Instant::now();
    let step = (seq.len() / 10).max(1);
    let written = synth::write_sequence(&seq, &o.out, layouts, |done, total| {
        if done % step == 0 || done == total {
            eprintln!("  {done}/{total} frames");
        }
    })?;
    let secs = start.elapsed().as_secs_f64();
    println!(
        "wrote {} frames ({:.1} MB of PNG per layout), {} loop pairs, in {:.1} s ({:.1} frames/s including PNG encoding)",
        written.frames,
        written.image_bytes as f64 / 1e6,
        written.loop_pairs,
        secs,
        written.frames as f64 / secs.max(1e-9)
    );
    Ok(())
}
