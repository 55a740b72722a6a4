//! The detector's heatmap and keypoints of an image, the compute device, and the label stage (homographic adaptation of a teacher over a pool).

use super::*;
use crate::homography::sample_homography;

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
    let source = label_source(cfg)?;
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
    write_checksums(
        &cfg.output,
        items
            .iter()
            .map(|it| image_checksum(&data::to_gray(&it.image))),
    )?;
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

/// The image source of a label configuration.
fn label_source(cfg: &TrainConfig) -> Result<ImageSource, TrainError> {
    let (w, h) = (cfg.data.width, cfg.data.height);
    match &cfg.data.source {
        DataSource::Synth { presets, seeds } => ImageSource::synth(presets, seeds, w, h),
        DataSource::Folder { path } => ImageSource::folder(path),
        _ => Err(TrainError::Data(
            "the label stage reads a \"synth\" or \"folder\" source".into(),
        )),
    }
}

/// The file beside a pool's `index.tsv` that holds a checksum of every image's pixels.
pub const POOL_CHECKSUMS: &str = "checksums.tsv";

/// FNV-1a (64 bit) of an image's size and 8-bit pixels, as written in [`POOL_CHECKSUMS`].
pub fn image_checksum(img: &image::GrayImage) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let size = [img.width().to_le_bytes(), img.height().to_le_bytes()].concat();
    for &b in size.iter().chain(img.as_raw()) {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    h
}

fn write_checksums(dir: &Path, sums: impl Iterator<Item = u64>) -> Result<(), TrainError> {
    fs::create_dir_all(dir).map_err(|e| TrainError::io(dir, e))?;
    let mut text = String::from("# dkslam pool checksums v1: image<TAB>FNV-1a 64 of the pixels\n");
    for (i, sum) in sums.enumerate() {
        text.push_str(&format!("images/{i:06}.png\t{sum:016x}\n"));
    }
    dkslam_data::write_atomic(&dir.join(POOL_CHECKSUMS), text.as_bytes())
        .map_err(|e| TrainError::Data(e.to_string()))
}

/// What [`restore_images`] did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RestoreSummary {
    /// Images written (they were missing).
    pub written: usize,
    /// Images already present, checked equal to the replayed ones.
    pub verified: usize,
    /// Whether [`POOL_CHECKSUMS`] was written (it was missing).
    pub checksums_written: bool,
}

/// Restores the images of a pool whose labels (`index.tsv`) are kept but whose images are
/// not (they are large, and the repository keeps only the labels): the label stage's draws
/// are replayed from its seed (the image crops, and the warps' random draws without the
/// warps or the teacher), which takes seconds where labelling took an hour. Every replayed
/// image is checked against [`POOL_CHECKSUMS`] when the pool has one, and against the image
/// file when that is present; a missing checksum file is written.
///
/// # Errors
/// A configuration that is not a label stage, a pool without `index.tsv`, an index that does
/// not list `images/000000.png` ... in order for `label.images` images, and any replayed
/// image that differs from its checksum or its file (the source images changed): nothing is
/// overwritten then.
pub fn restore_images(cfg: &TrainConfig) -> Result<RestoreSummary, TrainError> {
    let Some(lc) = &cfg.label else {
        return Err(TrainError::Data(
            "the configuration has no [label] table".into(),
        ));
    };
    let (w, h) = (cfg.data.width, cfg.data.height);
    let index_path = cfg.output.join(data::POOL_INDEX);
    let index = fs::read_to_string(&index_path).map_err(|e| TrainError::io(&index_path, e))?;
    let names: Vec<&str> = index
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| l.split('\t').next().unwrap_or(""))
        .collect();
    if names.len() != lc.images {
        return Err(TrainError::Data(format!(
            "{}: {} images listed, the configuration labels {}",
            index_path.display(),
            names.len(),
            lc.images
        )));
    }
    let sums_path = cfg.output.join(POOL_CHECKSUMS);
    let sums: Option<Vec<u64>> = match fs::read_to_string(&sums_path) {
        Ok(text) => {
            let mut v = Vec::new();
            for (n, line) in text.lines().enumerate() {
                if line.starts_with('#') || line.trim().is_empty() {
                    continue;
                }
                let sum = line
                    .split_once('\t')
                    .and_then(|(_, s)| u64::from_str_radix(s.trim(), 16).ok())
                    .ok_or_else(|| TrainError::Format {
                        path: sums_path.clone(),
                        line: n + 1,
                        message: "expected `image<TAB>hex checksum`".into(),
                    })?;
                v.push(sum);
            }
            if v.len() != names.len() {
                return Err(TrainError::Data(format!(
                    "{}: {} checksums for {} images",
                    sums_path.display(),
                    v.len(),
                    names.len()
                )));
            }
            Some(v)
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => return Err(TrainError::io(&sums_path, e)),
    };
    let source = label_source(cfg)?;
    let params = cfg.homography.params();
    let mut rng = Rng::new(cfg.seed ^ 0x1abe1);
    let mut replayed = Vec::with_capacity(names.len());
    for (i, name) in names.iter().enumerate() {
        let expected = format!("images/{i:06}.png");
        if *name != expected {
            return Err(TrainError::Data(format!(
                "{}: entry {} is {name:?}, expected {expected:?}",
                index_path.display(),
                i + 1
            )));
        }
        let image = source.sample(w, h, &mut rng)?;
        // The same draws as `homographic_adaptation`, without warping or the teacher.
        for _ in 0..lc.warps {
            if sample_homography(w as u32, h as u32, &params, &mut rng).is_none() {
                break;
            }
        }
        let gray = data::to_gray(&image);
        let sum = image_checksum(&gray);
        if let Some(s) = &sums {
            if s[i] != sum {
                return Err(TrainError::Data(format!(
                    "{}: the replayed {name} differs from its checksum (were the source images changed?)",
                    sums_path.display()
                )));
            }
        }
        let path = cfg.output.join(name);
        let present = match image::open(&path) {
            Ok(img) => {
                if image_checksum(&img.to_luma8()) != sum {
                    return Err(TrainError::Data(format!(
                        "{}: differs from the replayed image (were the source images changed?)",
                        path.display()
                    )));
                }
                true
            }
            Err(_) if !path.exists() => false,
            Err(e) => return Err(TrainError::Data(format!("{}: {e}", path.display()))),
        };
        replayed.push((path, gray, sum, present));
    }
    let images_dir = cfg.output.join("images");
    fs::create_dir_all(&images_dir).map_err(|e| TrainError::io(&images_dir, e))?;
    let mut summary = RestoreSummary {
        written: 0,
        verified: 0,
        checksums_written: false,
    };
    for (path, gray, _, present) in &replayed {
        if *present {
            summary.verified += 1;
        } else {
            gray.save(path)
                .map_err(|e| TrainError::Data(format!("{}: {e}", path.display())))?;
            summary.written += 1;
        }
    }
    if sums.is_none() {
        write_checksums(&cfg.output, replayed.iter().map(|(_, _, sum, _)| *sum))?;
        summary.checksums_written = true;
    }
    Ok(summary)
}
