//! Tests of the training configuration: parsing, defaults and the refusals that name their field.

use super::*;

/// A configuration of the run `name` at `stage`, with the `[data]` size and source given,
/// the shared `[schedule]`, and the `extra` tables after it.
fn config(
    name: &str,
    stage: &str,
    (width, height): (u32, u32),
    source: &str,
    extra: &str,
) -> String {
    format!(
        r#"
version = 1
name = "{name}"
stage = "{stage}"
architecture = "lite"
seed = 3
output = "runs/{name}"
[data]
width = {width}
height = {height}
source = {source}
[schedule]
steps = 10
batch = 8
lr = 0.001
checkpoint_every = 5
log_every = 1
{extra}"#
    )
}

fn detector() -> String {
    config("t", "detector", (160, 120), r#"{ kind = "shapes" }"#, "")
}

/// `text` written to the file `name` in a new folder, and loaded from there.
fn load_written(text: &str, name: &str) -> (tempfile::TempDir, TrainConfig) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join(name);
    std::fs::write(&p, text).unwrap();
    let c = TrainConfig::load(&p).unwrap();
    (dir, c)
}

/// Asserts that `text`, parsed as the file `name`, is refused with a message naming every
/// one of `names`.
fn assert_parse_error(text: &str, name: &str, names: &[&str]) {
    let e = TrainConfig::parse(text, Path::new(name))
        .unwrap_err()
        .to_string();
    assert!(names.iter().all(|n| e.contains(n)), "{e}");
}

#[test]
fn a_detector_config_parses_with_defaults() {
    let c = TrainConfig::parse(&detector(), Path::new("t.toml")).unwrap();
    assert_eq!(c.stage, Stage::Detector);
    assert_eq!(
        c.data.source,
        DataSource::Shapes {
            blur_sigma: 0.7,
            noise_sigma: 3.0
        }
    );
    assert_eq!(c.loss, LossConfig::default());
    assert!(c.maml.is_none());
}

#[test]
fn unknown_keys_and_bad_values_are_named() {
    // (text replaced, replacement, what the error must name)
    let cases: [(&str, &str, &[&str]); 5] = [
        (
            "lr = 0.001",
            "lr = 0.001\nlearning_rate = 2",
            &["t.toml", "learning_rate"],
        ),
        ("version = 1", "version = 2", &["`version`"]),
        ("width = 160", "width = 150", &["data.width", "150x120"]),
        ("\"lite\"", "\"vgg\"", &["architecture", "vgg"]),
        ("\"detector\"", "\"joint\"", &["data.source.kind"]),
    ];
    for (from, to, names) in cases {
        assert_parse_error(&detector().replace(from, to), "t.toml", names);
    }
}

fn joint() -> String {
    config(
        "j",
        "joint",
        (64, 48),
        r#"{ kind = "pools", paths = ["a", "b"] }"#,
        "[loss]\nhard_negative_weight = 0.5\n[maml]\nenabled = true\ntask_by = \"environment\"\n",
    )
}

#[test]
fn pools_and_environment_tasks_parse_and_need_each_other() {
    let (dir, c) = load_written(&joint(), "j.toml");
    assert_eq!(
        c.data.source,
        DataSource::Pools {
            paths: vec![dir.path().join("a"), dir.path().join("b")]
        }
    );
    assert_eq!(c.maml.as_ref().unwrap().task_by, TaskBy::Environment);
    assert_eq!(c.loss.hard_negative_weight, 0.5);
    assert!(c.loss.hard_across_images);
    let one = joint().replace(
        r#"{ kind = "pools", paths = ["a", "b"] }"#,
        r#"{ kind = "pool", path = "a" }"#,
    );
    assert_parse_error(&one, "j.toml", &["maml.task_by"]);
    let none = joint().replace(r#"["a", "b"]"#, "[]");
    assert_parse_error(&none, "j.toml", &["data.source.paths"]);
    let neg = joint().replace("hard_negative_weight = 0.5", "hard_negative_weight = -1.0");
    assert_parse_error(&neg, "j.toml", &["hard_negative_weight"]);
}

#[test]
fn relative_paths_follow_the_config_file() {
    let (dir, c) = load_written(&detector(), "c.toml");
    assert_eq!(c.output, dir.path().join("runs/t"));
}

#[test]
fn the_learning_rate_decays_after_each_milestone() {
    let c = TrainConfig::parse(&detector(), Path::new("t.toml")).unwrap();
    let s = c.schedule.unwrap();
    assert!(s.lr_milestones.is_empty());
    assert_eq!((s.lr_at(0), s.lr_at(10_000)), (0.001, 0.001));
    let text = detector().replace("log_every = 1", "log_every = 1\nlr_milestones = [4, 8]");
    let s = TrainConfig::parse(&text, Path::new("t.toml"))
        .unwrap()
        .schedule
        .unwrap();
    let rates: Vec<f64> = (0..10).map(|d| s.lr_at(d)).collect();
    for (d, r) in rates.iter().enumerate() {
        let want = match d {
            0..=3 => 1e-3,
            4..=7 => 1e-4,
            _ => 1e-5,
        };
        assert!((r - want).abs() < 1e-12, "after {d} steps: {r}");
    }
    let cases: [(&str, &[&str]); 3] = [
        ("lr_milestones = [8, 4]", &["schedule.lr_milestones", "8"]),
        ("lr_gamma = 0", &["schedule.lr_gamma"]),
        ("lr_gamma = 1.5", &["schedule.lr_gamma", "1.5"]),
    ];
    for (extra, names) in cases {
        let text = detector().replace("log_every = 1", &format!("log_every = 1\n{extra}"));
        assert_parse_error(&text, "t.toml", names);
    }
}
