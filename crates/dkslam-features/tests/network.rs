//! The network extractor end to end on ONNX Runtime, with models of fixed random weights
//! generated in the test: counts, spread, border rule, descriptors, and clear errors for bad
//! models. Needs the ONNX Runtime library: `cargo xtask test` provisions it.

#![allow(clippy::unwrap_used)] // Test code: a failed unwrap is a failed test.

use dkslam_data::synth::{Preset, Sequence, SequenceSpec};
use dkslam_features::model::onnx::{Dim, Graph};
use dkslam_features::model::{random_model, Architecture, Manifest, ARCH_VERSION};
use dkslam_features::{
    level_quotas, Descriptor256, DescriptorBits, ExtractorConfig, FeatureError, FeatureExtractor,
    ModelSource, NetworkExtractor, DESCRIPTOR_DIM,
};

fn frame(w: u32, h: u32) -> image::GrayImage {
    let spec = SequenceSpec {
        frames: Some(1),
        width: w,
        height: h,
        texture_size: 128,
        ..SequenceSpec::new(Preset::CityLoop)
    };
    let seq = Sequence::new(&spec).unwrap();
    let t = seq.textures();
    let mut r = seq.renderer(&t);
    seq.render_frame(&mut r, 0)
}

fn lite() -> ModelSource {
    let (bytes, _) = random_model(Architecture::Lite, 42);
    ModelSource::Bytes("random lite".into(), bytes)
}

#[test]
fn extraction_respects_quotas_border_and_descriptor_rules() {
    let cfg = ExtractorConfig {
        max_keypoints: 500,
        ..ExtractorConfig::default()
    };
    let mut ex = NetworkExtractor::new(&lite(), cfg).unwrap();
    assert_eq!(ex.manifest().architecture, Architecture::Lite);
    assert_eq!(ex.manifest().training_run, "random(seed=42)");
    assert_eq!(ex.name(), "network:lite");
    let img = frame(320, 240);
    let f = ex.extract(&img).unwrap();
    assert!(!f.is_empty());
    assert!(f.len() <= 500, "{}", f.len());
    assert_eq!(f.binary.len(), f.len());
    assert_eq!(f.descriptors.len(), f.len() * DESCRIPTOR_DIM);
    let quotas = level_quotas(500, 3, 1.2);
    for (level, q) in quotas.iter().enumerate() {
        let n = f
            .keypoints
            .iter()
            .filter(|k| k.level as usize == level)
            .count();
        assert!(n <= *q, "level {level}: {n} > quota {q}");
    }
    for (i, k) in f.keypoints.iter().enumerate() {
        let b = cfg.border as f32 * k.scale - 1.0;
        assert!(
            k.x >= b && k.y >= b && k.x <= 320.0 - b && k.y <= 240.0 - b,
            "keypoint {i} at {},{} level {}",
            k.x,
            k.y,
            k.level
        );
        let d = f.descriptor(i).unwrap();
        let n: f32 = d.iter().map(|x| x * x).sum::<f32>().sqrt();
        assert!((n - 1.0).abs() < 1e-4, "descriptor {i} has norm {n}");
        assert_eq!(f.binary[i], Descriptor256::from_signs(d));
    }
    // Deterministic: the same image gives the same features.
    let g = ex.extract(&img).unwrap();
    assert_eq!(f, g);
}

#[test]
fn superpoint_bn_runs_too() {
    let (bytes, _) = random_model(Architecture::SuperPointBn, 1);
    let mut ex = NetworkExtractor::new(
        &ModelSource::Bytes("random superpoint".into(), bytes),
        ExtractorConfig {
            levels: 1,
            max_keypoints: 200,
            ..ExtractorConfig::default()
        },
    )
    .unwrap();
    let f = ex.extract(&frame(160, 120)).unwrap();
    assert!(!f.is_empty() && f.len() <= 200);
}

/// A graph whose two outputs are copies of its one input (valid ONNX, wrong shapes).
fn identity_graph(input: &str, metadata: &[(String, String)]) -> Vec<u8> {
    let dims = [
        Dim::Fixed(1),
        Dim::Fixed(1),
        Dim::Dynamic("h"),
        Dim::Dynamic("w"),
    ];
    let mut g = Graph::default();
    g.input(input, &dims);
    g.node("Identity", "id", &[input], &["semi"], &[]);
    g.node("Identity", "id2", &[input], &["desc"], &[]);
    g.output("semi", &dims);
    g.output("desc", &dims);
    g.to_model("x", metadata)
}

fn err_of(source: &ModelSource) -> String {
    match NetworkExtractor::new(source, ExtractorConfig::default()) {
        Ok(_) => panic!("the model must be refused"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_models_are_refused_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.onnx");
    let e = err_of(&ModelSource::File(missing.clone()));
    assert!(
        e.contains("missing.onnx") && e.contains("cannot read"),
        "{e}"
    );
    let corrupt = dir.path().join("corrupt.onnx");
    std::fs::write(&corrupt, b"this is not a protobuf").unwrap();
    let e = err_of(&ModelSource::File(corrupt));
    assert!(
        e.contains("corrupt.onnx") && e.contains("cannot load"),
        "{e}"
    );

    // A valid graph without the manifest.
    let e = err_of(&ModelSource::Bytes(
        "no manifest".into(),
        identity_graph("image", &[]),
    ));
    assert!(e.contains("no dkslam manifest"), "{e}");

    // The manifest but the wrong input name.
    let manifest = Manifest {
        architecture: Architecture::Lite,
        architecture_version: ARCH_VERSION,
        semi_is_logits: true,
        training_run: "test".into(),
    };
    let e = err_of(&ModelSource::Bytes(
        "wrong input".into(),
        identity_graph("img", &manifest.entries()),
    ));
    assert!(e.contains("expected exactly [\"image\"]"), "{e}");

    // Right names, wrong output shapes: refused at the first extraction.
    let mut ex = NetworkExtractor::new(
        &ModelSource::Bytes(
            "wrong shapes".into(),
            identity_graph("image", &manifest.entries()),
        ),
        ExtractorConfig::default(),
    )
    .unwrap();
    match ex.extract(&frame(64, 48)) {
        Err(FeatureError::Inference(m)) => assert!(
            m.contains("output 'semi' has shape") && m.contains("expected [1, 65"),
            "{m}"
        ),
        other => panic!("expected a shape error, got {other:?}"),
    }

    // A bad configuration names its field.
    let e = NetworkExtractor::new(
        &lite(),
        ExtractorConfig {
            scale_factor: 0.5,
            ..ExtractorConfig::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("scale_factor"), "{e}");
}

#[test]
fn the_embedded_default_model_loads_with_its_manifest() {
    let mut ex = NetworkExtractor::new(
        &ModelSource::embedded_default(),
        ExtractorConfig {
            max_keypoints: 100,
            ..ExtractorConfig::default()
        },
    )
    .unwrap();
    assert_eq!(
        ex.manifest().architecture,
        dkslam_features::model::DEFAULT_ARCHITECTURE
    );
    // The shipped model is a trained one, not random weights.
    let run = &ex.manifest().training_run;
    assert!(
        run.contains(dkslam_features::model::DEFAULT_MODEL_RUN),
        "{run}"
    );
    assert!(ex.extract(&frame(128, 96)).unwrap().len() <= 100);
}

#[test]
fn the_fallback_threshold_fills_low_texture_levels_and_leaves_rich_ones_alone() {
    let source = ModelSource::embedded_default();
    let quota_total = 400;
    let run = |img: &image::GrayImage, min_threshold: f32| {
        let cfg = ExtractorConfig {
            max_keypoints: quota_total,
            min_threshold,
            ..ExtractorConfig::default()
        };
        NetworkExtractor::new(&source, cfg)
            .unwrap()
            .extract(img)
            .unwrap()
    };
    let quotas = level_quotas(quota_total, 3, 1.2);
    let per_level = |f: &dkslam_features::Features, level: u8| {
        f.keypoints.iter().filter(|k| k.level == level).count()
    };
    // A low-contrast image: a smooth ramp with faint squares. (At 6 grey levels the lite-6
    // model has no probability above even 0.0005 at level 2; at 8 it finds nothing above the
    // threshold on any level and fills 158 / 85 / 34 of the quotas 158 / 132 / 110 with the
    // fallback.)
    let low = image::GrayImage::from_fn(320, 240, |x, y| {
        let faint = u8::from((x / 40 + y / 40) % 2 == 0) * 8;
        image::Luma([100 + (x / 16) as u8 + faint])
    });
    let strict = run(&low, 0.015);
    let fallback = run(&low, 0.0005);
    for level in 0..3u8 {
        let (a, b) = (per_level(&strict, level), per_level(&fallback, level));
        assert!(b <= quotas[level as usize], "level {level}: {b} > quota");
        if a < quotas[level as usize] {
            assert!(b > a, "level {level}: fallback {b} not above {a}");
        }
    }
    assert!(
        fallback.len() > strict.len(),
        "{} vs {}",
        fallback.len(),
        strict.len()
    );
    // Invalid: above the threshold.
    let bad = ExtractorConfig {
        min_threshold: 0.02,
        ..ExtractorConfig::default()
    };
    assert!(matches!(
        NetworkExtractor::new(&source, bad),
        Err(FeatureError::Config {
            field: "min_threshold",
            ..
        })
    ));
    // A level that meets its quota at the threshold is not touched by the fallback.
    let rich = frame(320, 240);
    let (a, b) = (run(&rich, 0.015), run(&rich, 0.0005));
    eprintln!(
        "low: {:?} -> {:?}; rich: {:?} of {quotas:?}",
        (0..3).map(|l| per_level(&strict, l)).collect::<Vec<_>>(),
        (0..3).map(|l| per_level(&fallback, l)).collect::<Vec<_>>(),
        (0..3).map(|l| per_level(&a, l)).collect::<Vec<_>>()
    );
    let mut compared = 0;
    for level in 0..3u8 {
        if per_level(&a, level) == quotas[level as usize] {
            compared += 1;
            let pick = |f: &dkslam_features::Features| -> Vec<(u32, u32)> {
                f.keypoints
                    .iter()
                    .filter(|k| k.level == level)
                    .map(|k| (k.x.to_bits(), k.y.to_bits()))
                    .collect()
            };
            assert_eq!(pick(&a), pick(&b), "level {level}");
        }
    }
    assert!(compared > 0, "no level of the textured frame met its quota");
}

/// The int8 export of the default model (`cargo xtask quantize`, docs/benchmarks.md "The
/// network in int8") loads with its manifest and finds nearly the keypoints and descriptors of
/// the float model it came from: on a rendered frame, most of its keypoints lie within 2 px of a
/// float keypoint of the same level (560 of 600 when written), and the descriptors of those pairs
/// differ in a few bits (median 4 of 256 when written). When the default model changes, its
/// int8 export is made again with `cargo xtask quantize`.
#[test]
fn the_int8_model_finds_the_float_models_keypoints() {
    let run = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../training/runs")
        .join(dkslam_features::model::DEFAULT_MODEL_RUN);
    let float_file = run.join(dkslam_features::model::DEFAULT_MODEL_FILE);
    let int8_file = float_file.with_file_name(format!(
        "{}-int8.onnx",
        float_file.file_stem().unwrap().to_str().unwrap()
    ));
    let cfg = ExtractorConfig {
        max_keypoints: 600,
        ..ExtractorConfig::default()
    };
    let mut fx = NetworkExtractor::new(&ModelSource::File(float_file), cfg).unwrap();
    let mut qx = NetworkExtractor::new(&ModelSource::File(int8_file.clone()), cfg).unwrap();
    let (fm, qm) = (fx.manifest().clone(), qx.manifest().clone());
    assert_eq!(qm.architecture, fm.architecture);
    assert!(
        qm.training_run.starts_with(&fm.training_run) && qm.training_run.contains("quantized"),
        "{}: training run '{}'",
        int8_file.display(),
        qm.training_run
    );
    let img = frame(320, 240);
    let (f, q) = (fx.extract(&img).unwrap(), qx.extract(&img).unwrap());
    assert!(
        q.len() * 10 >= f.len() * 9,
        "{} against {}",
        q.len(),
        f.len()
    );
    let mut near = 0;
    let mut bits = Vec::new();
    for (i, k) in q.keypoints.iter().enumerate() {
        let best = f
            .keypoints
            .iter()
            .enumerate()
            .filter(|(_, g)| g.level == k.level)
            .map(|(j, g)| (j, (g.x - k.x).hypot(g.y - k.y)))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((j, _)) = best.filter(|&(_, d)| d <= 2.0) {
            near += 1;
            bits.push(q.binary[i].hamming(&f.binary[j]));
        }
    }
    assert!(
        near * 10 >= q.len() * 8,
        "{near} of {} int8 keypoints near a float one",
        q.len()
    );
    bits.sort_unstable();
    let median = bits[bits.len() / 2];
    assert!(median <= 16, "median Hamming distance {median} of 256 bits");
}
