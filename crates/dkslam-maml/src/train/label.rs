//! The detector's heatmap and keypoints of an image, the compute device, and the label stage (homographic adaptation of a teacher over a pool).

use super::*;

/// The detector's heatmap of one image: `semi` decoded (softmax, dustbin removed,
/// depth-to-space) as a [`Map`] of the image's size.
pub fn heatmap(net: &KeypointNet, image: &Map, device: &Device) -> Map {
    let (semi, _) = net.forward(data::stack(&[image], device));
    let [_, _, hc, wc] = semi.dims();
    let v = semi.into_data().try_to_vec::<f32>().unwrap_or_default();
    let hm =
        dkslam_features::detect::decode_semi(&v, hc, wc, dkslam_features::detect::SemiKind::Logits);
    hm.map_or_else(
        || Map {
            width: image.width,
            height: image.height,
            data: vec![0.0; image.width * image.height],
        },
        |h| Map {
            width: h.width,
            height: h.height,
            data: h.data,
        },
    )
}

/// Keypoints of a heatmap: above `threshold`, 4 px from the border, non-maximum suppressed,
/// at most `max` (best first).
pub fn keypoints_of(
    map: &Map,
    threshold: f32,
    nms_radius: usize,
    max: usize,
) -> Vec<dkslam_geom::Vector2<f64>> {
    let hm = dkslam_features::detect::Heatmap {
        width: map.width,
        height: map.height,
        data: map.data.clone(),
    };
    let c = dkslam_features::detect::candidates(&hm, threshold, 4, map.width, map.height);
    let mut c = dkslam_features::detect::nms(c, nms_radius, map.width, map.height);
    c.truncate(max);
    c.iter()
        .map(|c| dkslam_geom::Vector2::new(c.x as f64, c.y as f64))
        .collect()
}

/// The compute device named `name`: `cpu` (burn's flex backend, always built), `cuda` or
/// `cuda:N` (the `cuda` cargo feature), `wgpu` (the `wgpu` cargo feature, the best adapter).
///
/// # Errors
/// An unknown name, or a GPU backend this build does not include.
pub fn compute_device(name: &str) -> Result<Device, TrainError> {
    let missing = |feature: &str| {
        TrainError::Data(format!(
            "device {name:?}: this build has no {feature} backend; rebuild dkslam-maml with \
             `--features {feature}`"
        ))
    };
    match name {
        "cpu" => Ok(Device::flex()),
        n if n == "cuda" || n.starts_with("cuda:") => {
            let index: usize = n
                .strip_prefix("cuda:")
                .map_or(Ok(0), str::parse)
                .map_err(|_| TrainError::Data(format!("device {name:?}: bad GPU index")))?;
            #[cfg(feature = "cuda")]
            {
                Ok(Device::cuda(index))
            }
            #[cfg(not(feature = "cuda"))]
            {
                let _ = index;
                Err(missing("cuda"))
            }
        }
        "wgpu" => {
            #[cfg(feature = "wgpu")]
            {
                Ok(Device::wgpu(Default::default()))
            }
            #[cfg(not(feature = "wgpu"))]
            {
                Err(missing("wgpu"))
            }
        }
        other => Err(TrainError::Data(format!(
            "unknown device {other:?}: expected cpu, cuda, cuda:N or wgpu"
        ))),
    }
}

/// Summary of a label run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LabelSummary {
    /// Images labelled.
    pub images: usize,
    /// Mean keypoints per image.
    pub mean_keypoints: f64,
    /// Wall seconds.
    pub seconds: f64,
}

/// The label stage: homographic adaptation of the teacher over `cfg.label.images` images of
/// the configured source, written as a pool to `cfg.output`.
///
/// # Errors
/// A wrong stage, an unreadable teacher or source, or failing writes.
pub fn label(cfg: &TrainConfig) -> Result<LabelSummary, TrainError> {
    label_on(cfg, &Device::flex())
}

/// [`label`] on `device` (a device without autodiff).
///
/// # Errors
/// As [`label`].
pub fn label_on(cfg: &TrainConfig, device: &Device) -> Result<LabelSummary, TrainError> {
    let Some(lc) = &cfg.label else {
        return Err(TrainError::Data(
            "the configuration has no [label] table".into(),
        ));
    };
    let (w, h) = (cfg.data.width, cfg.data.height);
    let source = match &cfg.data.source {
        DataSource::Synth { presets, seeds } => ImageSource::synth(presets, seeds, w, h)?,
        DataSource::Folder { path } => ImageSource::folder(path)?,
        _ => {
            return Err(TrainError::Data(
                "the label stage reads a \"synth\" or \"folder\" source".into(),
            ))
        }
    };
    if cfg.output.join(data::POOL_INDEX).exists() {
        return Err(TrainError::Data(format!(
            "{} already holds a pool: choose another `output` or remove it",
            cfg.output.display()
        )));
    }
    let teacher = load_weights(KeypointNet::new(cfg.arch(), device), &lc.teacher)?.valid();
    let mut rng = Rng::new(cfg.seed ^ 0x1abe1);
    let params = cfg.homography.params();
    let started = Instant::now();
    let mut items = Vec::with_capacity(lc.images);
    let mut total = 0usize;
    for i in 0..lc.images {
        let image = source.sample(w, h, &mut rng)?;
        let agg = homographic_adaptation(&image, lc.warps, &params, &mut rng, |m| {
            heatmap(&teacher, m, device)
        });
        let keypoints = keypoints_of(&agg, lc.threshold, lc.nms_radius, lc.max_keypoints);
        total += keypoints.len();
        items.push(Labelled { image, keypoints });
        if (i + 1) % 50 == 0 || i + 1 == lc.images {
            eprintln!(
                "[{}] labelled {}/{} images, {:.1} keypoints per image, {:.2} s per image",
                cfg.name,
                i + 1,
                lc.images,
                total as f64 / (i + 1) as f64,
                started.elapsed().as_secs_f64() / (i + 1) as f64
            );
        }
    }
    Pool { items }.write(&cfg.output)?;
    let text = toml::to_string(cfg).map_err(|e| TrainError::Data(e.to_string()))?;
    let p = cfg.output.join("config.toml");
    fs::write(&p, text).map_err(|e| TrainError::io(&p, e))?;
    Ok(LabelSummary {
        images: lc.images,
        mean_keypoints: total as f64 / lc.images.max(1) as f64,
        seconds: started.elapsed().as_secs_f64(),
    })
}
