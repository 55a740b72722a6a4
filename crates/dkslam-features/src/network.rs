//! The learned keypoint extractor: a SuperPoint-like network run by ONNX Runtime on every level
//! of the pyramid.

use std::path::{Path, PathBuf};

use image::GrayImage;
use ort::session::builder::GraphOptimizationLevel;
use ort::session::Session;
use ort::value::TensorRef;

use crate::describe::describe_into;
use crate::detect::{
    decode_candidates, distribute, nms, Candidate, SemiKind, CELL, DETECTOR_CHANNELS,
};
use crate::extractor::{ExtractorConfig, FeatureExtractor, StageTimes, Stopwatch};
use crate::model::{keys, Architecture, Manifest, MODEL_FORMAT};
use crate::pyramid::{level_quotas, resize_factors, ImageF32, PyramidBuffers};
use crate::{FeatureError, Features, Keypoint, Result, DESCRIPTOR_DIM};

/// Where the model comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum ModelSource {
    /// ONNX bytes in memory (for example a model embedded in the binary); the name is used in
    /// error messages.
    Bytes(String, Vec<u8>),
    /// An ONNX file.
    File(PathBuf),
}

impl ModelSource {
    /// The model embedded in the crate ([`crate::model::DEFAULT_MODEL`]).
    pub fn embedded_default() -> Self {
        ModelSource::Bytes(
            "embedded default model".into(),
            crate::model::DEFAULT_MODEL.to_vec(),
        )
    }

    fn label(&self) -> PathBuf {
        match self {
            ModelSource::Bytes(name, _) => PathBuf::from(format!("<{name}>")),
            ModelSource::File(p) => p.clone(),
        }
    }
}

/// The network extractor.
#[derive(Debug)]
pub struct NetworkExtractor {
    session: Session,
    /// The pyramid's buffers and taps, kept between frames.
    pyramid: Box<PyramidBuffers>,
    manifest: Manifest,
    config: ExtractorConfig,
    source: PathBuf,
}

fn model_err(path: &Path, message: impl Into<String>) -> FeatureError {
    FeatureError::Model {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

impl NetworkExtractor {
    /// Loads a model and checks its manifest and its inputs and outputs against the contract.
    ///
    /// # Errors
    /// [`FeatureError::Runtime`] when ONNX Runtime is missing; [`FeatureError::Model`] for a
    /// missing or corrupt file, a missing or unknown manifest, or wrong input/output names or
    /// shapes; [`FeatureError::Config`] for a bad configuration.
    pub fn new(source: &ModelSource, config: ExtractorConfig) -> Result<Self> {
        config.validate()?;
        let label = source.label();
        let bytes = match source {
            ModelSource::Bytes(_, b) => b.clone(),
            ModelSource::File(p) => {
                std::fs::read(p).map_err(|e| model_err(p, format!("cannot read: {e}")))?
            }
        };
        if bytes.is_empty() {
            return Err(model_err(&label, "the file is empty"));
        }
        let env = crate::runtime::environment()?;
        let threads = if config.threads == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            config.threads
        };
        let build = || -> ort::Result<Session> {
            let builder = Session::builder(env)?;
            let builder = builder
                .with_optimization_level(GraphOptimizationLevel::Level3)
                .map_err(ort::Error::<()>::from)?;
            let mut builder = builder
                .with_intra_threads(threads)
                .map_err(ort::Error::<()>::from)?;
            builder.commit_from_memory(&bytes)
        };
        let session =
            build().map_err(|e| model_err(&label, format!("ONNX Runtime cannot load it: {e}")))?;
        let manifest = read_manifest(&session, &label)?;
        check_io(&session, &label)?;
        Ok(Self {
            session,
            pyramid: Box::default(),
            manifest,
            config,
            source: label,
        })
    }

    /// The model's manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The configuration.
    pub fn config(&self) -> &ExtractorConfig {
        &self.config
    }

    /// Runs the network on one image (`H`, `W` multiples of 8): the raw `semi` and `desc`
    /// outputs (channel-major, flattened) and the coarse size `(hc, wc)`.
    ///
    /// # Errors
    /// [`FeatureError::Inference`] when the runtime fails or an output has the wrong shape.
    pub fn infer(&mut self, img: &ImageF32) -> Result<(Vec<f32>, Vec<f32>, usize, usize)> {
        self.infer_with(img, |semi, desc, hc, wc| {
            (semi.to_vec(), desc.to_vec(), hc, wc)
        })
    }

    /// [`Self::infer`] without copying the outputs: `f` reads `semi` and `desc` where the
    /// runtime wrote them (at level 0 of a KITTI frame they are 9 MB together).
    fn infer_with<R>(
        &mut self,
        img: &ImageF32,
        f: impl FnOnce(&[f32], &[f32], usize, usize) -> R,
    ) -> Result<R> {
        let (h, w) = (img.height, img.width);
        let input = ndarray::ArrayView4::from_shape((1, 1, h, w), &img.data)
            .map_err(|e| FeatureError::Inference(e.to_string()))?;
        let tensor = TensorRef::from_array_view(input)
            .map_err(|e| FeatureError::Inference(e.to_string()))?;
        let outputs = self
            .session
            .run(ort::inputs!["image" => tensor])
            .map_err(|e| FeatureError::Inference(format!("{}: {e}", self.source.display())))?;
        let (hc, wc) = (h / CELL, w / CELL);
        let take = |name: &str, channels: usize| -> Result<&[f32]> {
            let v = outputs.get(name).ok_or_else(|| {
                FeatureError::Inference(format!("the model returned no '{name}' output"))
            })?;
            let (shape, data) = v
                .try_extract_tensor::<f32>()
                .map_err(|e| FeatureError::Inference(format!("output '{name}': {e}")))?;
            let dims: Vec<i64> = shape.iter().copied().collect();
            let expected = [1, channels as i64, hc as i64, wc as i64];
            if dims != expected {
                return Err(FeatureError::Inference(format!(
                    "output '{name}' has shape {dims:?}, expected {expected:?} for a {w}x{h} input"
                )));
            }
            Ok(data)
        };
        let semi = take("semi", DETECTOR_CHANNELS)?;
        let desc = take("desc", DESCRIPTOR_DIM)?;
        Ok(f(semi, desc, hc, wc))
    }
}

fn read_manifest(session: &Session, label: &Path) -> Result<Manifest> {
    let meta = session
        .metadata()
        .map_err(|e| model_err(label, format!("cannot read its metadata: {e}")))?;
    let get = |k: &str| meta.custom(k);
    match get(keys::FORMAT) {
        Some(f) if f == MODEL_FORMAT => {}
        Some(f) => {
            return Err(model_err(
                label,
                format!(
                    "manifest {} is '{f}', expected '{MODEL_FORMAT}'",
                    keys::FORMAT
                ),
            ))
        }
        None => {
            return Err(model_err(
                label,
                format!("no dkslam manifest (metadata key {} missing)", keys::FORMAT),
            ))
        }
    }
    let arch_name = get(keys::ARCHITECTURE)
        .ok_or_else(|| model_err(label, format!("manifest has no {}", keys::ARCHITECTURE)))?;
    let architecture = Architecture::from_name(&arch_name).ok_or_else(|| {
        model_err(
            label,
            format!(
                "manifest {} is '{arch_name}', expected superpoint-bn or lite",
                keys::ARCHITECTURE
            ),
        )
    })?;
    let architecture_version = get(keys::ARCH_VERSION)
        .and_then(|v| v.parse().ok())
        .ok_or_else(|| {
            model_err(
                label,
                format!("manifest {} missing or not a number", keys::ARCH_VERSION),
            )
        })?;
    let semi_is_logits = match get(keys::SEMI).as_deref() {
        Some("logits") => true,
        Some("probabilities") => false,
        other => {
            return Err(model_err(
                label,
                format!(
                    "manifest {} is {other:?}, expected 'logits' or 'probabilities'",
                    keys::SEMI
                ),
            ))
        }
    };
    Ok(Manifest {
        architecture,
        architecture_version,
        semi_is_logits,
        training_run: get(keys::TRAINING_RUN).unwrap_or_else(|| "unknown".into()),
    })
}

fn check_io(session: &Session, label: &Path) -> Result<()> {
    let inputs: Vec<&str> = session.inputs().iter().map(|i| i.name()).collect();
    if inputs != ["image"] {
        return Err(model_err(
            label,
            format!("inputs are {inputs:?}, expected exactly [\"image\"] ([1, 1, H, W] f32)"),
        ));
    }
    let outputs: Vec<&str> = session.outputs().iter().map(|o| o.name()).collect();
    for name in ["semi", "desc"] {
        if !outputs.contains(&name) {
            return Err(model_err(
                label,
                format!("outputs are {outputs:?}, expected 'semi' and 'desc'"),
            ));
        }
    }
    Ok(())
}

/// Pads an image to multiples of 8 by repeating its last row and column (borrowed as it is
/// when it needs no padding).
fn pad_to_cells(img: &ImageF32) -> std::borrow::Cow<'_, ImageF32> {
    let w = img.width.div_ceil(CELL) * CELL;
    let h = img.height.div_ceil(CELL) * CELL;
    if (w, h) == (img.width, img.height) {
        return std::borrow::Cow::Borrowed(img);
    }
    let mut data = Vec::with_capacity(w * h);
    let last_row = img.height.saturating_sub(1);
    for y in 0..h {
        // A row copied, then its last pixel repeated (what `at_clamped` reads).
        let start = y.min(last_row) * img.width;
        let row = &img.data[start..start + img.width];
        data.extend_from_slice(row);
        let edge = row.last().copied().unwrap_or(0.0);
        data.resize(data.len() + (w - img.width), edge);
    }
    std::borrow::Cow::Owned(ImageF32 {
        width: w,
        height: h,
        data,
    })
}

impl NetworkExtractor {
    /// [`FeatureExtractor::extract`], with the time of each stage (benchmarks: `cargo xtask
    /// bench features`).
    ///
    /// # Errors
    /// [`FeatureError::Image`] for an image too small for the border; the inference errors.
    pub fn extract_timed(&mut self, image: &GrayImage) -> Result<(Features, StageTimes)> {
        let cfg = self.config;
        let min = 2 * cfg.border + CELL;
        if (image.width() as usize) < min || (image.height() as usize) < min {
            return Err(FeatureError::Image(format!(
                "{}x{} is too small (at least {min}x{min} with a border of {})",
                image.width(),
                image.height(),
                cfg.border
            )));
        }
        let mut watch = Stopwatch::start();
        // Taken out while the levels are read, since inference needs `self` mutably.
        let mut buffers = std::mem::take(&mut self.pyramid);
        let pyramid = buffers.build(image, cfg.levels, cfg.scale_factor);
        watch.lap("pyramid");
        let quotas = level_quotas(cfg.max_keypoints, pyramid.levels.len(), cfg.scale_factor);
        let kind = if self.manifest.semi_is_logits {
            SemiKind::Logits
        } else {
            SemiKind::Probabilities
        };
        let mut out = Features::default();
        // Room for every keypoint at once (no copies as the levels add theirs).
        out.keypoints.reserve(cfg.max_keypoints);
        out.descriptors.reserve(cfg.max_keypoints * DESCRIPTOR_DIM);
        out.binary.reserve(cfg.max_keypoints);
        // Only probabilities above the lower of the two thresholds are read.
        let floor = cfg.threshold.min(cfg.min_threshold);
        let level0 = (image.width() as usize, image.height() as usize);
        for (level, (img, &scale)) in pyramid.levels.iter().zip(&pyramid.scales).enumerate() {
            let (fx, fy, _) = resize_factors(level0, (img.width, img.height));
            let padded = pad_to_cells(img);
            let done = self.infer_with(&padded, |semi, desc, hc, wc| -> Result<()> {
                watch.lap("inference");
                let all =
                    decode_candidates(semi, hc, wc, kind, floor, cfg.border, img.width, img.height)
                        .ok_or_else(|| FeatureError::Inference("semi has the wrong size".into()))?;
                watch.lap("decode");
                let (w, h) = (wc * CELL, hc * CELL);
                let strong: Vec<Candidate> = all
                    .iter()
                    .filter(|c| c.score > cfg.threshold)
                    .copied()
                    .collect();
                let mut kept = nms(strong, cfg.nms_radius, w, h);
                if kept.len() < quotas[level] && cfg.min_threshold < cfg.threshold {
                    kept = nms(all, cfg.nms_radius, w, h);
                }
                watch.lap("NMS");
                let chosen = distribute(&kept, quotas[level], cfg.cell_px, img.width, img.height);
                watch.lap("spread");
                let pts: Vec<(f32, f32)> =
                    chosen.iter().map(|c| (c.x as f32, c.y as f32)).collect();
                describe_into(desc, hc, wc, &pts, &mut out.descriptors, &mut out.binary);
                for c in &chosen {
                    out.keypoints.push(Keypoint::at_level(
                        c.x,
                        c.y,
                        level,
                        scale,
                        (fx, fy),
                        c.score,
                        None,
                    ));
                }
                watch.lap("descriptors");
                Ok(())
            });
            if let Err(e) = done.and_then(|r| r) {
                self.pyramid = buffers;
                return Err(e);
            }
        }
        self.pyramid = buffers;
        Ok((out, watch.finish()))
    }
}

impl FeatureExtractor for NetworkExtractor {
    fn extract(&mut self, image: &GrayImage) -> Result<Features> {
        Ok(self.extract_timed(image)?.0)
    }

    fn name(&self) -> String {
        format!("network:{}", self.manifest.architecture.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn padding_repeats_the_last_row_and_column() {
        for (w, h) in [(13, 9), (16, 8), (8, 11), (21, 16)] {
            let img = ImageF32 {
                width: w,
                height: h,
                data: (0..w * h).map(|i| i as f32 * 0.5).collect(),
            };
            let p = pad_to_cells(&img);
            assert_eq!((p.width % CELL, p.height % CELL), (0, 0));
            assert!(p.width >= w && p.width < w + CELL && p.height >= h && p.height < h + CELL);
            for y in 0..p.height {
                for x in 0..p.width {
                    let want = img.at_clamped(x as isize, y as isize);
                    assert_eq!(
                        p.data[y * p.width + x].to_bits(),
                        want.to_bits(),
                        "{w}x{h} at {x},{y}"
                    );
                }
            }
        }
    }
}
