//! Training data: image sources, the pseudo-labelled pool, homographic pairs and batches.

use std::fs;
use std::path::{Path, PathBuf};

use burn::tensor::{Device, Tensor, TensorData};
use dkslam_data::synth::{Sequence, SequenceSpec, TextureSet};
use dkslam_geom::{Matrix3, Vector2};
use image::GrayImage;

use crate::adaptation::Map;
use crate::homography::{sample_homography, warp_points, HomographyParams};
use crate::loss::DescriptorPairs;
use crate::rng::Rng;
use crate::shapes::{render, ShapeKind, ShapesParams};
use crate::TrainError;

/// A gray image as a [`Map`] with values in [0, 1].
pub fn to_map(img: &GrayImage) -> Map {
    Map {
        width: img.width() as usize,
        height: img.height() as usize,
        data: img.as_raw().iter().map(|&v| v as f32 / 255.0).collect(),
    }
}

/// A [`Map`] in [0, 1] as an 8-bit image (clamped).
pub fn to_gray(map: &Map) -> GrayImage {
    let data = map
        .data
        .iter()
        .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
        .collect();
    GrayImage::from_raw(map.width as u32, map.height as u32, data)
        .unwrap_or_else(|| GrayImage::new(map.width as u32, map.height as u32))
}

/// A random crop of `img` with the aspect ratio of `width x height`, covering 60-100 % of the
/// largest such crop, resized to `width x height`.
pub fn random_crop(img: &GrayImage, width: usize, height: usize, rng: &mut Rng) -> Map {
    let (iw, ih) = (img.width() as f64, img.height() as f64);
    let aspect = width as f64 / height as f64;
    let (mut cw, mut ch) = if iw / ih > aspect {
        (ih * aspect, ih)
    } else {
        (iw, iw / aspect)
    };
    let s = rng.range(0.6, 1.0);
    cw = (cw * s).max(1.0);
    ch = (ch * s).max(1.0);
    let x0 = rng.range(0.0, (iw - cw).max(0.0)) as u32;
    let y0 = rng.range(0.0, (ih - ch).max(0.0)) as u32;
    let crop = image::imageops::crop_imm(img, x0, y0, cw as u32, ch as u32).to_image();
    let resized = image::imageops::resize(
        &crop,
        width as u32,
        height as u32,
        image::imageops::FilterType::Triangle,
    );
    to_map(&resized)
}

/// Photometric augmentation: gain in [0.7, 1.3], bias in [-0.1, 0.1], Gaussian noise with a
/// standard deviation up to 0.02, clamped to [0, 1].
pub fn augment(map: &mut Map, rng: &mut Rng) {
    let gain = rng.range(0.7, 1.3) as f32;
    let bias = rng.range(-0.1, 0.1) as f32;
    let sigma = rng.range(0.0, 0.02);
    for v in &mut map.data {
        *v = (*v * gain + bias + (rng.normal() * sigma) as f32).clamp(0.0, 1.0);
    }
}

/// An image with keypoint labels (exact or pseudo).
#[derive(Clone, Debug, PartialEq)]
pub struct Labelled {
    /// The image, values in [0, 1].
    pub image: Map,
    /// Keypoints, pixels.
    pub keypoints: Vec<Vector2<f64>>,
}

/// A synthetic shapes image of a random family.
pub fn shapes_sample(params: &ShapesParams, rng: &mut Rng) -> Labelled {
    let kind = ShapeKind::ALL[rng.below(ShapeKind::ALL.len())];
    let l = render(kind, params, rng);
    Labelled {
        image: to_map(&l.image),
        keypoints: l.corners,
    }
}

/// Where images to be pseudo-labelled come from.
#[derive(Debug)]
pub enum ImageSource {
    /// Frames of synthetic sequences rendered at the training size.
    Synth(Vec<(Sequence, TextureSet)>),
    /// Image files.
    Folder(Vec<PathBuf>),
}

impl ImageSource {
    /// Synthetic sequences of `presets` x `seeds` at `width x height`.
    ///
    /// # Errors
    /// An unknown preset or a sequence that cannot be built.
    pub fn synth(
        presets: &[String],
        seeds: &[u64],
        width: usize,
        height: usize,
    ) -> Result<Self, TrainError> {
        let mut seqs = Vec::new();
        for p in presets {
            let preset = p
                .parse()
                .map_err(|e: dkslam_data::DataError| TrainError::Data(e.to_string()))?;
            for &seed in seeds {
                let mut spec = SequenceSpec::new(preset);
                spec.seed = seed;
                spec.width = width as u32;
                spec.height = height as u32;
                spec.texture_size = 256;
                let seq = Sequence::new(&spec).map_err(|e| TrainError::Data(e.to_string()))?;
                let tex = seq.textures();
                seqs.push((seq, tex));
            }
        }
        Ok(Self::Synth(seqs))
    }

    /// Every `.png`, `.jpg` and `.jpeg` under `dir`, recursively, in sorted order.
    ///
    /// # Errors
    /// An unreadable folder, or one without images.
    pub fn folder(dir: &Path) -> Result<Self, TrainError> {
        let mut files = Vec::new();
        let mut stack = vec![dir.to_path_buf()];
        while let Some(d) = stack.pop() {
            let entries = fs::read_dir(&d).map_err(|e| TrainError::io(&d, e))?;
            for e in entries {
                let p = e.map_err(|e| TrainError::io(&d, e))?.path();
                if p.is_dir() {
                    stack.push(p);
                } else if p.extension().and_then(|x| x.to_str()).is_some_and(|x| {
                    matches!(x.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg")
                }) {
                    files.push(p);
                }
            }
        }
        files.sort();
        if files.is_empty() {
            return Err(TrainError::Data(format!(
                "{}: no .png, .jpg or .jpeg images found (searched recursively)",
                dir.display()
            )));
        }
        Ok(Self::Folder(files))
    }

    /// A random image at `width x height`.
    ///
    /// # Errors
    /// An image file that cannot be decoded.
    pub fn sample(&self, width: usize, height: usize, rng: &mut Rng) -> Result<Map, TrainError> {
        match self {
            Self::Synth(seqs) => {
                let (seq, tex) = &seqs[rng.below(seqs.len())];
                let mut r = seq.renderer(tex);
                Ok(to_map(&seq.render_frame(&mut r, rng.below(seq.len()))))
            }
            Self::Folder(files) => {
                let f = &files[rng.below(files.len())];
                let img = image::open(f)
                    .map_err(|e| TrainError::Data(format!("{}: {e}", f.display())))?
                    .to_luma8();
                Ok(random_crop(&img, width, height, rng))
            }
        }
    }
}

/// The index file of a pool.
pub const POOL_INDEX: &str = "index.tsv";

/// A pseudo-labelled pool: images and their keypoints.
#[derive(Clone, Debug, PartialEq)]
pub struct Pool {
    /// The items.
    pub items: Vec<Labelled>,
}

impl Pool {
    /// Writes the pool under `dir`: `images/NNNNNN.png` and `index.tsv` (one line per image:
    /// the file name, a tab, then `x,y` pairs separated by spaces).
    ///
    /// # Errors
    /// I/O errors, naming the file.
    pub fn write(&self, dir: &Path) -> Result<(), TrainError> {
        let images = dir.join("images");
        fs::create_dir_all(&images).map_err(|e| TrainError::io(&images, e))?;
        let mut index = String::from("# dkslam pseudo-label pool v1: image<TAB>x,y x,y ...\n");
        for (i, item) in self.items.iter().enumerate() {
            let name = format!("{i:06}.png");
            let path = images.join(&name);
            to_gray(&item.image)
                .save(&path)
                .map_err(|e| TrainError::Data(format!("{}: {e}", path.display())))?;
            let pts: Vec<String> = item
                .keypoints
                .iter()
                .map(|p| format!("{:.2},{:.2}", p.x, p.y))
                .collect();
            index.push_str(&format!("images/{name}\t{}\n", pts.join(" ")));
        }
        dkslam_data::write_atomic(&dir.join(POOL_INDEX), index.as_bytes())
            .map_err(|e| TrainError::Data(e.to_string()))
    }

    /// Reads a pool written by [`Pool::write`]; every image must be `width x height`.
    ///
    /// # Errors
    /// A missing or malformed index (with its line), an unreadable image, or a size mismatch.
    pub fn load(dir: &Path, width: usize, height: usize) -> Result<Self, TrainError> {
        let index = dir.join(POOL_INDEX);
        let text = fs::read_to_string(&index).map_err(|e| TrainError::io(&index, e))?;
        let mut items = Vec::new();
        for (n, line) in text.lines().enumerate() {
            if line.starts_with('#') || line.trim().is_empty() {
                continue;
            }
            let bad = |m: String| TrainError::Format {
                path: index.clone(),
                line: n + 1,
                message: m,
            };
            let (file, pts) = line
                .split_once('\t')
                .ok_or_else(|| bad("expected `image<TAB>points`".into()))?;
            let mut keypoints = Vec::new();
            for tok in pts.split_whitespace() {
                let (x, y) = tok
                    .split_once(',')
                    .ok_or_else(|| bad(format!("point {tok:?} is not `x,y`")))?;
                let x: f64 = x
                    .parse()
                    .map_err(|_| bad(format!("point {tok:?}: bad x")))?;
                let y: f64 = y
                    .parse()
                    .map_err(|_| bad(format!("point {tok:?}: bad y")))?;
                keypoints.push(Vector2::new(x, y));
            }
            let path = dir.join(file);
            let img = image::open(&path)
                .map_err(|e| TrainError::Data(format!("{}: {e}", path.display())))?
                .to_luma8();
            if img.width() as usize != width || img.height() as usize != height {
                return Err(bad(format!(
                    "{} is {}x{}, the configuration trains at {width}x{height}",
                    path.display(),
                    img.width(),
                    img.height()
                )));
            }
            items.push(Labelled {
                image: to_map(&img),
                keypoints,
            });
        }
        if items.is_empty() {
            return Err(TrainError::Data(format!(
                "{}: the pool has no images",
                index.display()
            )));
        }
        Ok(Self { items })
    }
}

/// An image, its homographic warp and the labels of both.
#[derive(Clone, Debug, PartialEq)]
pub struct Pair {
    /// The image.
    pub image: Map,
    /// Its warp by `h`.
    pub warped: Map,
    /// Keypoints of the image.
    pub keypoints: Vec<Vector2<f64>>,
    /// Keypoints of the warped image (those of the image that stay inside).
    pub warped_keypoints: Vec<Vector2<f64>>,
    /// The descriptor-loss pairs.
    pub pairs: DescriptorPairs,
    /// `warped ~ h * image`.
    pub h: Matrix3<f64>,
}

/// Settings of [`make_pair`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairParams {
    /// The warps.
    pub homography: HomographyParams,
    /// `M`.
    pub negatives: usize,
    /// Distance range of the negatives, pixels.
    pub negative_distance: (f64, f64),
    /// `N` at most.
    pub max_pairs: usize,
    /// Photometric augmentation of both images.
    pub augment: bool,
}

/// A training pair from a labelled image: a sampled homography, the warped image, the warped
/// keypoints and up to `max_pairs` descriptor pairs (random keypoints that stay inside).
pub fn make_pair(item: &Labelled, p: &PairParams, rng: &mut Rng) -> Pair {
    let (w, h) = (item.image.width, item.image.height);
    let s = sample_homography(w as u32, h as u32, &p.homography, rng);
    let hm = s.map_or_else(Matrix3::identity, |s| s.h);
    let mut warped = item.image.warped(&hm).unwrap_or_else(|| item.image.clone());
    let inside = warp_points(&hm, &item.keypoints, w as u32, h as u32);
    let warped_keypoints: Vec<_> = inside.iter().map(|(_, q)| *q).collect();
    // A random subset of the matched keypoints (partial Fisher-Yates).
    let mut order: Vec<usize> = (0..inside.len()).collect();
    let n = p.max_pairs.min(order.len());
    for i in 0..n {
        let j = i + rng.below(order.len() - i);
        order.swap(i, j);
    }
    let anchors = order[..n]
        .iter()
        .map(|&k| item.keypoints[inside[k].0])
        .collect();
    let positives = order[..n].iter().map(|&k| inside[k].1).collect();
    let pairs = DescriptorPairs::with_neighbour_negatives(
        anchors,
        positives,
        p.negatives,
        p.negative_distance,
        (w, h),
        rng,
    );
    let mut image = item.image.clone();
    if p.augment {
        augment(&mut image, rng);
        augment(&mut warped, rng);
    }
    Pair {
        image,
        warped,
        keypoints: item.keypoints.clone(),
        warped_keypoints,
        pairs,
        h: hm,
    }
}

/// Stacks same-size maps into a `[B, 1, H, W]` tensor.
pub fn stack(maps: &[&Map], device: &Device) -> Tensor<4> {
    let (w, h) = maps.first().map_or((0, 0), |m| (m.width, m.height));
    let mut data = Vec::with_capacity(maps.len() * w * h);
    for m in maps {
        data.extend_from_slice(&m.data);
    }
    Tensor::<4>::from_data(TensorData::new(data, [maps.len(), 1, h, w]), device)
}

#[cfg(test)]
mod tests {
    use super::*;
    use dkslam_geom::homography::map_point;

    fn labelled() -> Labelled {
        let (w, h) = (64, 48);
        Labelled {
            image: Map {
                width: w,
                height: h,
                data: (0..w * h)
                    .map(|i| ((i * 37) % 101) as f32 / 100.0)
                    .collect(),
            },
            keypoints: (0..30)
                .map(|i| Vector2::new(2.0 * i as f64 + 1.0, (i % 40) as f64 + 3.0))
                .collect(),
        }
    }

    #[test]
    fn pairs_map_keypoints_through_the_homography() {
        let item = labelled();
        let p = PairParams {
            homography: HomographyParams::default(),
            negatives: 3,
            negative_distance: (8.0, 16.0),
            max_pairs: 10,
            augment: false,
        };
        let pair = make_pair(&item, &p, &mut Rng::new(5));
        assert!(pair.pairs.len() <= 10 && !pair.pairs.is_empty());
        for (a, b) in pair.pairs.anchors.iter().zip(&pair.pairs.positives) {
            let q = map_point(&pair.h, a).unwrap();
            assert!((q - b).norm() < 1e-9);
            assert!(item.keypoints.contains(a));
        }
        // The warped image shows the image through h: warped(q) = image(h^-1 q).
        let hinv = pair.h.try_inverse().unwrap();
        let q = Vector2::new(30.0, 20.0);
        let src = map_point(&hinv, &q).unwrap();
        let want = item.image.bilinear(src.x, src.y).unwrap();
        assert!((pair.warped.data[20 * 64 + 30] - want).abs() < 1e-5);
    }

    #[test]
    fn pools_round_trip_and_bad_lines_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let mut item = labelled();
        // PNG stores 8 bits: quantise first so the round trip is exact.
        item.image = to_map(&to_gray(&item.image));
        item.keypoints = vec![Vector2::new(1.25, 2.5), Vector2::new(10.0, 3.75)];
        let pool = Pool {
            items: vec![item.clone(), item],
        };
        pool.write(dir.path()).unwrap();
        let back = Pool::load(dir.path(), 64, 48).unwrap();
        assert_eq!(back, pool);
        let e = Pool::load(dir.path(), 32, 48).unwrap_err().to_string();
        assert!(e.contains("index.tsv") && e.contains("32x48"), "{e}");
        fs::write(dir.path().join(POOL_INDEX), "images/000000.png\t1,2 3;4\n").unwrap();
        let e = Pool::load(dir.path(), 64, 48).unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("3;4"), "{e}");
    }

    #[test]
    fn folders_without_images_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        fs::write(dir.path().join("notes.txt"), "x").unwrap();
        let e = ImageSource::folder(dir.path()).unwrap_err().to_string();
        assert!(e.contains("no .png"), "{e}");
        let sub = dir.path().join("a/b");
        fs::create_dir_all(&sub).unwrap();
        GrayImage::new(40, 30).save(sub.join("x.PNG")).unwrap();
        let jpeg = GrayImage::from_fn(64, 48, |x, y| image::Luma([(x * 4 + y) as u8]));
        jpeg.save(dir.path().join("y.jpg")).unwrap();
        let src = ImageSource::folder(dir.path()).unwrap();
        let ImageSource::Folder(files) = &src else {
            panic!("a folder source")
        };
        assert_eq!(files.len(), 2);
        let mut rng = Rng::new(1);
        for _ in 0..6 {
            let m = src.sample(16, 16, &mut rng).unwrap();
            assert_eq!((m.width, m.height), (16, 16));
        }
        // A file that is not an image is named in the error.
        std::fs::write(dir.path().join("z.jpeg"), b"not a jpeg").unwrap();
        let src = ImageSource::folder(dir.path()).unwrap();
        let e = (0..40)
            .find_map(|_| src.sample(16, 16, &mut rng).err())
            .unwrap()
            .to_string();
        assert!(e.contains("z.jpeg"), "{e}");
    }
}
