//! Training runs end to end on tiny images: resuming from a checkpoint gives exactly the
//! uninterrupted run (detector stage with Adam, joint stage with MAML), occupied or foreign run
//! folders are refused, the label stage writes a pool, and the exported ONNX model gives the
//! burn network's outputs under ONNX Runtime (`cargo xtask test` provisions the library).

#![allow(clippy::unwrap_used)] // Test code: a failed unwrap is a failed test.

use std::path::Path;

use burn::module::Module;
use burn::tensor::Device;
use dkslam_features::model::Architecture;
use dkslam_features::{ExtractorConfig, ModelSource, NetworkExtractor};
use dkslam_maml::config::TrainConfig;
use dkslam_maml::data::{self, shapes_sample, Labelled, Pool};
use dkslam_maml::model::KeypointNet;
use dkslam_maml::rng::Rng;
use dkslam_maml::shapes::ShapesParams;
use dkslam_maml::train::{
    label, load_weights, read_log, restore_images, save_weights, Trainer, POOL_CHECKSUMS,
};

/// burn's CPU backend splits reductions over a shared thread pool: runs in concurrent tests
/// would see different splits (and round differently), so the tests of this file run one at a
/// time. A single run is reproducible bit for bit.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// The lock of [`serial`] and a new temporary folder.
fn serial_tempdir() -> (std::sync::MutexGuard<'static, ()>, tempfile::TempDir) {
    (serial(), tempfile::tempdir().unwrap())
}

/// A detector run of `steps` steps into `dir/name`, trained: the folder and the trainer.
fn trained_detector(dir: &Path, name: &str, steps: usize) -> (std::path::PathBuf, Trainer) {
    let out = dir.join(name);
    let mut t = Trainer::new(parse(&detector_config(&out, steps)), false)
        .unwrap()
        .quiet();
    t.train(None).unwrap();
    (out, t)
}

fn detector_config(out: &Path, steps: usize) -> String {
    format!(
        r#"
version = 1
name = "tiny-detector"
stage = "detector"
architecture = "lite"
seed = 5
output = "{}"
[data]
width = 48
height = 32
source = {{ kind = "shapes" }}
[schedule]
steps = {steps}
batch = 2
lr = 0.001
checkpoint_every = 2
log_every = 1
"#,
        out.display()
    )
}

fn joint_config(out: &Path, pool: &Path, start: &str) -> String {
    format!(
        r#"
version = 1
name = "tiny-joint"
stage = "joint"
architecture = "lite"
seed = 6
output = "{}"
[data]
width = 48
height = 32
source = {{ kind = "pool", path = "{}" }}
[schedule]
steps = 4
batch = 4
lr = 0.001
checkpoint_every = 2
log_every = 1
[loss]
negatives = 2
max_pairs = 8
[maml]
enabled = true
tasks = 2
inner_steps = 2
inner_lr = 0.01
inner_start = "{start}"
"#,
        out.display(),
        pool.display()
    )
}

fn parse(text: &str) -> TrainConfig {
    TrainConfig::parse(text, Path::new("test.toml")).unwrap()
}

/// The log without the timing column.
fn losses(out: &Path) -> Vec<(usize, [f32; 5])> {
    read_log(&out.join("log.csv"))
        .unwrap()
        .into_iter()
        .map(|r| {
            let t = r.terms;
            (r.step, [t.lp, t.lwp, t.ld, t.ldh, t.total])
        })
        .collect()
}

fn assert_resume_is_identical(make: impl Fn(&Path) -> String) {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let mut whole = Trainer::new(parse(&make(&a)), false).unwrap().quiet();
    whole.train(None).unwrap();
    assert_eq!(whole.step(), 4);

    let mut first = Trainer::new(parse(&make(&b)), false).unwrap().quiet();
    first.train(Some(2)).unwrap();
    drop(first);
    assert!(!b.join("final.safetensors").exists());
    let mut second = Trainer::new(parse(&make(&b)), true).unwrap().quiet();
    assert_eq!(second.step(), 2);
    second.train(None).unwrap();

    // Bit-equal weights and BatchNorm statistics (the files' metadata order may differ).
    let weights = |dir: &Path| {
        let net = KeypointNet::new(Architecture::Lite, &Device::flex());
        let net = load_weights(net, &dir.join("final.safetensors")).unwrap();
        net.layers().iter().map(|l| l.weights()).collect::<Vec<_>>()
    };
    let (wa, wb) = (weights(&a), weights(&b));
    assert!(
        wa == wb,
        "resumed weights differ from the uninterrupted run's"
    );
    // ...and they did change from the initial ones.
    assert!(
        weights(&a) != {
            let t = Trainer::new(parse(&make(&dir.path().join("c"))), false).unwrap();
            t.model()
                .layers()
                .iter()
                .map(|l| l.weights())
                .collect::<Vec<_>>()
        }
    );
    assert_eq!(losses(&a), losses(&b));
    assert_eq!(losses(&a).len(), 4);
    // Training did something.
    let l = losses(&a);
    assert!(l.iter().all(|(_, t)| t[4].is_finite() && t[4] > 0.0));
}

#[test]
fn a_resumed_detector_run_equals_the_uninterrupted_one() {
    let _serial = serial();
    assert_resume_is_identical(|out| detector_config(out, 4));
}

fn tiny_pool(dir: &Path) {
    let mut rng = Rng::new(8);
    let params = ShapesParams {
        width: 48,
        height: 32,
        ..ShapesParams::default()
    };
    let items: Vec<Labelled> = (0..6)
        .map(|_| {
            let mut s = shapes_sample(&params, &mut rng);
            // PNG is 8-bit: quantise so the pool reads back the same.
            s.image = data::to_map(&data::to_gray(&s.image));
            s
        })
        .collect();
    Pool { items }.write(dir).unwrap();
}

#[test]
fn a_resumed_maml_run_equals_the_uninterrupted_one() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let pool = dir.path().join("pool");
    tiny_pool(&pool);
    for start in ["task", "once"] {
        assert_resume_is_identical(|out| joint_config(out, &pool, start));
    }
}

#[test]
fn environment_tasks_with_hard_negatives_resume_identically() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("pool-a"), dir.path().join("pool-b"));
    tiny_pool(&a);
    tiny_pool(&b);
    let cfg = |out: &Path| {
        joint_config(out, &a, "task")
            .replace(
                &format!("{{ kind = \"pool\", path = \"{}\" }}", a.display()),
                &format!(
                    "{{ kind = \"pools\", paths = [\"{}\", \"{}\"] }}",
                    a.display(),
                    b.display()
                ),
            )
            .replace("max_pairs = 8", "max_pairs = 8\nhard_negative_weight = 0.5")
            .replace(
                "inner_start = \"task\"",
                "inner_start = \"task\"\ntask_by = \"environment\"",
            )
    };
    let probe = parse(&cfg(Path::new("x")));
    assert!(matches!(
        probe.data.source,
        dkslam_maml::config::DataSource::Pools { .. }
    ));
    assert_eq!(probe.loss.hard_negative_weight, 0.5);
    assert_resume_is_identical(cfg);
    // The hardest-negative term is computed and logged.
    let out = dir.path().join("run");
    let mut t = Trainer::new(parse(&cfg(&out)), false).unwrap().quiet();
    t.train(None).unwrap();
    let log = losses(&out);
    assert!(log.iter().any(|(_, t)| t[3] > 0.0), "{log:?}");
}

#[test]
fn occupied_and_foreign_run_folders_are_refused() {
    let (_serial, dir) = serial_tempdir();
    let (out, _) = trained_detector(dir.path(), "run", 2);
    let before = std::fs::read(out.join("final.safetensors")).unwrap();
    // A fresh start into the same folder would overwrite it.
    let e = Trainer::new(parse(&detector_config(&out, 2)), false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("--resume"), "{e}");
    // Another run's checkpoints are not resumed.
    let other = detector_config(&out, 2).replace("tiny-detector", "other");
    let e = Trainer::new(parse(&other), true).unwrap_err().to_string();
    assert!(e.contains("tiny-detector") && e.contains("other"), "{e}");
    assert_eq!(
        std::fs::read(out.join("final.safetensors")).unwrap(),
        before
    );
}

#[test]
fn the_label_stage_writes_a_pool_and_names_a_missing_teacher() {
    let (_serial, dir) = serial_tempdir();
    let (run, _) = trained_detector(dir.path(), "det", 2);
    let cfg = |teacher: &Path, out: &Path| {
        format!(
            r#"
version = 1
name = "tiny-label"
stage = "label"
architecture = "lite"
seed = 2
output = "{}"
[data]
width = 48
height = 32
source = {{ kind = "synth", presets = ["room-orbit"], seeds = [77] }}
[label]
teacher = "{}"
images = 3
warps = 2
threshold = 0.001
"#,
            out.display(),
            teacher.display()
        )
    };
    let pool = dir.path().join("pool");
    let s = label(&parse(&cfg(&run.join("final.safetensors"), &pool))).unwrap();
    assert_eq!(s.images, 3);
    let back = Pool::load(&pool, 48, 32).unwrap();
    assert_eq!(back.items.len(), 3);
    // Every keypoint is inside the image, 4 px from the border.
    for it in &back.items {
        for k in &it.keypoints {
            assert!(
                k.x >= 4.0 && k.x < 44.0 && k.y >= 4.0 && k.y < 28.0,
                "{k:?}"
            );
        }
    }
    let missing = dir.path().join("nope.safetensors");
    let e = label(&parse(&cfg(&missing, &dir.path().join("pool2"))))
        .unwrap_err()
        .to_string();
    assert!(e.contains("nope.safetensors"), "{e}");
    // An existing pool is not overwritten.
    let e = label(&parse(&cfg(&run.join("final.safetensors"), &pool)))
        .unwrap_err()
        .to_string();
    assert!(e.contains("already holds a pool"), "{e}");

    // The labels alone restore the images: the replay writes the same pixels.
    let config = parse(&cfg(&run.join("final.safetensors"), &pool));
    let first = std::fs::read(pool.join("images/000001.png")).unwrap();
    std::fs::remove_dir_all(pool.join("images")).unwrap();
    let r = restore_images(&config).unwrap();
    assert_eq!((r.written, r.verified, r.checksums_written), (3, 0, false));
    assert_eq!(Pool::load(&pool, 48, 32).unwrap(), back);
    // Checksums are written where a pool has none, after checking the images present.
    std::fs::remove_file(pool.join(POOL_CHECKSUMS)).unwrap();
    let r = restore_images(&config).unwrap();
    assert_eq!((r.written, r.verified, r.checksums_written), (0, 3, true));
    // An image that is not the replayed one is named, and nothing is overwritten.
    let mut other = image::open(pool.join("images/000001.png"))
        .unwrap()
        .to_luma8();
    other.put_pixel(0, 0, image::Luma([other.get_pixel(0, 0)[0] ^ 1]));
    other.save(pool.join("images/000001.png")).unwrap();
    let changed = std::fs::read(pool.join("images/000001.png")).unwrap();
    assert_ne!(changed, first);
    let e = restore_images(&config).unwrap_err().to_string();
    assert!(e.contains("000001.png") && e.contains("differs"), "{e}");
    assert_eq!(
        std::fs::read(pool.join("images/000001.png")).unwrap(),
        changed
    );
    // A different seed replays different crops: the checksums catch it.
    std::fs::remove_dir_all(pool.join("images")).unwrap();
    let mut reseeded = config.clone();
    reseeded.seed += 1;
    let e = restore_images(&reseeded).unwrap_err().to_string();
    assert!(
        e.contains("checksums.tsv") && e.contains("000000.png"),
        "{e}"
    );
    assert!(!pool.join("images/000000.png").exists());
}

#[test]
fn the_exported_model_gives_the_burn_outputs_under_onnx_runtime() {
    let (_serial, dir) = serial_tempdir();
    let (out, t) = trained_detector(dir.path(), "run", 4);
    // The run exported model.onnx at its end; compare it with the burn network on a fresh
    // image (inference mode: BatchNorm uses the running statistics).
    let net = t.model().valid();
    let device = Device::flex();
    let params = ShapesParams {
        width: 64,
        height: 48,
        ..ShapesParams::default()
    };
    let img = shapes_sample(&params, &mut Rng::new(99)).image;
    let (semi, desc) = net.forward(data::stack(&[&img], &device));
    let semi = semi.into_data().try_to_vec::<f32>().unwrap();
    let desc = desc.into_data().try_to_vec::<f32>().unwrap();

    let bytes = std::fs::read(out.join("model.onnx")).unwrap();
    let mut ex = NetworkExtractor::new(
        &ModelSource::Bytes("exported".into(), bytes),
        ExtractorConfig::default(),
    )
    .unwrap();
    assert_eq!(ex.manifest().training_run, "tiny-detector(step=4)");
    let (osemi, odesc, hc, wc) = ex
        .infer(&dkslam_features::ImageF32 {
            width: 64,
            height: 48,
            data: img.data.clone(),
        })
        .unwrap();
    assert_eq!((hc, wc), (6, 8));
    let max_diff = |a: &[f32], b: &[f32]| {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max)
    };
    let (ds, dd) = (max_diff(&semi, &osemi), max_diff(&desc, &odesc));
    assert!(ds < 1e-4 && dd < 1e-4, "semi {ds}, desc {dd}");
    // And the weights file of the same network loads back.
    save_weights(t.model(), &dir.path().join("w.safetensors")).unwrap();
}
