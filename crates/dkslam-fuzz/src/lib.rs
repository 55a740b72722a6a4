//! Fuzz targets for every loader of dkslam: each function takes arbitrary bytes as the content
//! of one file and must never panic. Where a file loads, what it gives must be consistent: a
//! loaded map passes its invariant check and survives a save/load round trip unchanged, and so
//! do a BoW database and a configuration.
//!
//! The libFuzzer binaries (`fuzz_targets/`, feature `libfuzzer`) call these functions:
//!
//! ```text
//! cargo install cargo-fuzz
//! cd crates/dkslam-fuzz
//! cargo +nightly fuzz run map_file --features libfuzzer seeds/map_file -- -max_total_time=600
//! ```
//!
//! On stable, the replay test (`tests/replay.rs`) runs every target over its seed corpus
//! (`seeds/<target>/`, crashes found by fuzzing are kept there as regression inputs) and over
//! a few thousand deterministic mutations of it, in CI. `docs/fuzzing.md` reports the
//! executions per target and what was found.
//!
//! Depends on `dkslam` (the configuration), `dkslam-bow`, `dkslam-data` and `dkslam-map` in the
//! workspace, and on `libfuzzer-sys` with the feature.

use std::path::Path;

use dkslam_data::{calib, dataset::fuzzing as lists, trajectory, TrajectoryFormat};

/// Size of the image the model targets extract from.
const MODEL_IMAGE: (u32, u32) = (64, 48);

/// A small keypoint model that keeps the model contract (input `image` [1, 1, H, W]; outputs
/// `semi` with 65 channels and `desc` with 256 at 1/8 of the image, by 8x8 convolutions of
/// stride 8), with `metadata` as its ONNX `metadata_props`: the seed of `model_file`, and the
/// model `model_manifest` writes its manifests into. With a valid manifest it loads and
/// extracts.
pub fn small_model(metadata: &[(String, String)]) -> Vec<u8> {
    use dkslam_features::model::onnx::{Attr, Dim, Graph};
    let mut g = Graph::default();
    g.input(
        "image",
        &[
            Dim::Fixed(1),
            Dim::Fixed(1),
            Dim::Dynamic("h"),
            Dim::Dynamic("w"),
        ],
    );
    for (name, channels) in [("semi", 65usize), ("desc", 256)] {
        let weights: Vec<f32> = (0..channels * 64)
            .map(|i| ((i * 7919 % 1000) as f32 / 1000.0 - 0.5) * 0.1)
            .collect();
        let w = format!("{name}.w");
        g.initializer(&w, &[channels as i64, 1, 8, 8], &weights);
        g.node(
            "Conv",
            &format!("{name}/Conv"),
            &["image", &w],
            &[name],
            &[
                Attr::Ints("kernel_shape", vec![8, 8]),
                Attr::Ints("strides", vec![8, 8]),
            ],
        );
        g.output(
            name,
            &[
                Dim::Fixed(1),
                Dim::Fixed(channels as i64),
                Dim::Dynamic("hc"),
                Dim::Dynamic("wc"),
            ],
        );
    }
    g.to_model("fuzz", metadata)
}

/// A valid manifest for [`small_model`] (`lite`, logits).
pub fn valid_manifest() -> Vec<(String, String)> {
    use dkslam_features::model::{keys, ARCH_VERSION, MODEL_FORMAT};
    [
        (keys::FORMAT, MODEL_FORMAT.to_string()),
        (keys::ARCHITECTURE, "lite".to_string()),
        (keys::ARCH_VERSION, ARCH_VERSION.to_string()),
        (keys::SEMI, "logits".to_string()),
        (keys::TRAINING_RUN, "fuzz".to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

/// Loads `bytes` as a keypoint model and, when it loads, extracts from a small textured image;
/// the number of keypoints, or why not. Used by the model targets, and by the replay test to
/// check that ONNX Runtime is there (without it every model is refused, and the targets would
/// test nothing).
///
/// # Errors
/// The loader's or the extraction's error message.
pub fn load_and_extract(bytes: &[u8]) -> Result<usize, String> {
    use dkslam_features::{ExtractorConfig, FeatureExtractor, ModelSource, NetworkExtractor};
    let source = ModelSource::Bytes("fuzz-input".into(), bytes.to_vec());
    let config = ExtractorConfig {
        max_keypoints: 50,
        threads: 1,
        ..ExtractorConfig::default()
    };
    let mut ex = NetworkExtractor::new(&source, config).map_err(|e| e.to_string())?;
    let (w, h) = MODEL_IMAGE;
    let pixels = (0..w * h)
        .map(|i| (((i % w) * 37) ^ ((i / w) * 91)) as u8)
        .collect();
    let image = dkslam::GrayImage::from_raw(w, h, pixels).ok_or("image size")?;
    let f = ex.extract(&image).map_err(|e| e.to_string())?;
    Ok(f.keypoints.len())
}

/// The keypoint model loader ([`dkslam_features::NetworkExtractor::new`], the ONNX file
/// parsed by ONNX Runtime, then the manifest and the inputs and outputs checked) on arbitrary
/// bytes as the model file; a model that loads also extracts. Errors are fine, panics are not.
pub fn model_file(data: &[u8]) {
    let _ = load_and_extract(data);
}

/// The model manifest: `key=value` lines of the input become the metadata of
/// [`small_model`], so that every input reaches the manifest checks behind a valid ONNX file.
pub fn model_manifest(data: &[u8]) {
    let metadata: Vec<(String, String)> = text(data)
        .lines()
        .filter_map(|l| l.split_once('='))
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    let _ = load_and_extract(&small_model(&metadata));
}

/// The name every target's errors give the input.
fn input() -> &'static Path {
    Path::new("fuzz-input")
}

/// The map file loader ([`dkslam_map::Map::from_bytes`]): as a whole file, and as a payload
/// behind a valid header and checksum, with and without the BoW flag (so that mutations reach
/// the parser and the invariant check instead of stopping at the checksum).
pub fn map_file(data: &[u8]) {
    use dkslam_map::{fuzzing, Map};
    let loads = |bytes: &[u8]| {
        if let Ok(map) = Map::from_bytes(bytes, input()) {
            if let Err(e) = map.check() {
                panic!("a loaded map breaks an invariant: {e}");
            }
            let again = Map::from_bytes(&map.to_bytes(), input()).expect("a loaded map reloads");
            assert!(again == map, "round trip changed the map");
        }
    };
    loads(data);
    let payload = fuzzing::payload(data).unwrap_or(data);
    loads(&fuzzing::wrap(payload, false));
    loads(&fuzzing::wrap(payload, true));
    loads(&fuzzing::wrap(data, false));
}

/// The BoW database loader ([`dkslam_bow::BowDatabase::from_bytes`], 256-bit words).
pub fn bow_file(data: &[u8]) {
    use dkslam_bow::BowDatabase;
    if let Ok(db) = BowDatabase::<4>::from_bytes(data, input()) {
        let bytes = db.to_bytes();
        let again =
            BowDatabase::<4>::from_bytes(&bytes, input()).expect("a loaded database reloads");
        assert!(again.to_bytes() == bytes, "round trip changed the database");
    }
}

fn text(data: &[u8]) -> std::borrow::Cow<'_, str> {
    String::from_utf8_lossy(data)
}

/// The run configuration ([`dkslam::SlamConfig::from_toml`], versions 1 and 2).
pub fn slam_config(data: &[u8]) {
    if let Ok(c) = dkslam::SlamConfig::from_toml(&text(data), "fuzz-input") {
        let again = dkslam::SlamConfig::from_toml(&c.to_toml(), "again")
            .expect("a valid configuration's own TOML is valid");
        assert!(again == c, "round trip changed the configuration");
    }
}

/// An ORB-SLAM3 settings file ([`calib::parse_orbslam3_settings`]).
pub fn orbslam3_settings(data: &[u8]) {
    let _ = calib::parse_orbslam3_settings(&text(data), input());
}

/// A KITTI `calib.txt` ([`calib::parse_kitti_calib`]), for a KITTI-sized and a tiny image.
pub fn kitti_calib(data: &[u8]) {
    let t = text(data);
    let _ = calib::parse_kitti_calib(&t, input(), 1241, 376);
    let _ = calib::parse_kitti_calib(&t, input(), 1, 1);
}

/// A EuRoC `sensor.yaml` ([`calib::parse_euroc_sensor_yaml`]).
pub fn euroc_sensor_yaml(data: &[u8]) {
    let _ = calib::parse_euroc_sensor_yaml(&text(data), input());
}

/// A trajectory file in each format ([`trajectory::parse_trajectory`]).
pub fn trajectory(data: &[u8]) {
    let t = text(data);
    for f in [
        TrajectoryFormat::Tum,
        TrajectoryFormat::Kitti,
        TrajectoryFormat::Euroc,
    ] {
        let _ = trajectory::parse_trajectory(&t, input(), f);
    }
}

/// A KITTI `times.txt`; timestamps that load are strictly increasing.
pub fn kitti_times(data: &[u8]) {
    if let Ok(times) = lists::kitti_times(&text(data), input()) {
        assert!(
            times.windows(2).all(|w| w[0] < w[1]),
            "times not increasing"
        );
    }
}

/// A EuRoC `cam0/data.csv` (images looked up in a folder that does not exist).
pub fn euroc_csv(data: &[u8]) {
    let _ = lists::euroc_image_index(&text(data), input(), Path::new("fuzz-no-images"));
}

/// A TUM `rgb.txt` (images looked up in a folder that does not exist).
pub fn tum_list(data: &[u8]) {
    let _ = lists::tum_rgb_list(&text(data), input(), Path::new("fuzz-no-images"));
}

/// A fuzz target: the content of one file in, a panic when the loader misbehaves.
pub type Target = fn(&[u8]);

/// Every target, by name (the names of `fuzz_targets/` and `seeds/`).
pub const TARGETS: [(&str, Target); 12] = [
    ("map_file", map_file),
    ("bow_file", bow_file),
    ("slam_config", slam_config),
    ("orbslam3_settings", orbslam3_settings),
    ("kitti_calib", kitti_calib),
    ("euroc_sensor_yaml", euroc_sensor_yaml),
    ("trajectory", trajectory),
    ("kitti_times", kitti_times),
    ("euroc_csv", euroc_csv),
    ("tum_list", tum_list),
    ("model_file", model_file),
    ("model_manifest", model_manifest),
];
