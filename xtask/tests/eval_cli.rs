//! `cargo xtask eval` end to end: reference values on the shared evo data, reports and plot
//! written, and clear refusals (non-zero exit, no panic) on bad input.

#![allow(clippy::unwrap_used)] // Test code: a failed unwrap is a failed test.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn xtask(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_xtask"))
        .args(args)
        .output()
        .expect("the xtask binary runs")
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// `xtask ARGS`, which must succeed; returns its stdout.
fn xtask_ok(args: &[&str]) -> String {
    let o = xtask(args);
    let (stdout, stderr) = text(&o);
    assert!(o.status.success(), "{stdout}\n{stderr}");
    stdout
}

/// `xtask eval --gt GT --est EST --out OUT`, which must succeed; returns its stdout.
fn eval_ok(gt: &Path, est: &Path, out: &Path) -> String {
    xtask_ok(&[
        "eval",
        "--gt",
        gt.to_str().unwrap(),
        "--est",
        est.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
}

fn shared_evo() -> Option<PathBuf> {
    dkslam_data::testdata::shared_data_at("eval-reference/evo")
}

#[test]
fn eval_prints_evo_reference_ate_and_writes_reports() {
    let Some(dir) = shared_evo() else { return };
    let out = tempfile::tempdir().unwrap();
    let gt = dir.join("KITTI_00_gt.txt");
    let est = dir.join("KITTI_00_ORB.txt");
    let stdout = eval_ok(&gt, &est, out.path());
    assert!(
        stdout.contains("ATE rmse, SE(3) aligned [m]") && stdout.contains("1.303450"),
        "{stdout}"
    );
    assert!(stdout.contains("0.937709"), "{stdout}");
    for f in ["report.json", "report.md", "trajectory.png"] {
        let p = out.path().join(f);
        assert!(
            p.is_file() && std::fs::metadata(&p).unwrap().len() > 100,
            "{} missing",
            p.display()
        );
    }
    let json: String = std::fs::read_to_string(out.path().join("report.json")).unwrap();
    assert!(json.contains("\"sim3_scale\""), "{json}");
    let png = std::fs::read(out.path().join("trajectory.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
}

#[test]
fn demo_runs_on_the_bundled_fixtures() {
    let out = tempfile::tempdir().unwrap();
    // 150 frames of the SLAM (the README's demo runs all 600) keep the test short.
    let stdout = xtask_ok(&[
        "demo",
        "--out",
        out.path().to_str().unwrap(),
        "--slam-frames",
        "150",
    ]);
    assert!(stdout.contains("sequence synthetic/room-orbit"), "{stdout}");
    assert!(stdout.contains("ATE Sim(3) rmse"), "{stdout}");
    assert!(out.path().join("slam/trajectory_tum.txt").is_file());
    assert!(stdout.contains("KITTI t_rel [%]"), "{stdout}");
    assert!(out.path().join("trajectory.png").is_file());
    assert!(
        stdout.contains("keypoints on the bundled sequence"),
        "{stdout}"
    );
    assert!(
        stdout.contains("network:lite") && stdout.contains("orb"),
        "{stdout}"
    );
}

fn write(dir: &Path, name: &str, body: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, body).unwrap();
    p.to_str().unwrap().to_string()
}

fn refuses(args: &[&str], expect: &str) {
    let o = xtask(args);
    let (stdout, stderr) = text(&o);
    assert!(!o.status.success(), "should fail: {args:?}\n{stdout}");
    assert_eq!(
        o.status.code(),
        Some(1),
        "a clean error exit, not a panic: {stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(stderr.contains(expect), "expected '{expect}' in: {stderr}");
}

#[test]
fn eval_refuses_bad_input_clearly() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("out");
    let out = out.to_str().unwrap();
    let row = "1 0 0 0 0 1 0 0 0 0 1 0\n";
    let gt = write(d.path(), "gt.txt", &row.repeat(5));
    let short = write(d.path(), "short.txt", &row.repeat(4));
    let cols = write(d.path(), "cols.txt", "1 0 0 0 0 1 0 0 0 0 1\n");
    let nan = write(
        d.path(),
        "nan.txt",
        &format!("{row}{row}1 0 0 nan 0 1 0 0 0 0 1 0\n"),
    );
    let missing = d.path().join("nope.txt");
    let missing = missing.to_str().unwrap();
    refuses(
        &["eval", "--gt", missing, "--est", &gt, "--out", out],
        "nope.txt: no such file",
    );
    refuses(
        &[
            "eval", "--gt", &gt, "--est", &cols, "--format", "kitti", "--out", out,
        ],
        "cols.txt:1: expected 12 numbers",
    );
    refuses(
        &["eval", "--gt", &gt, "--est", &nan, "--out", out],
        "nan.txt:3: column 4",
    );
    refuses(
        &["eval", "--gt", &gt, "--est", &short, "--out", out],
        "one line per ground-truth frame",
    );
    let tum_gt = write(
        d.path(),
        "gt.tum",
        "1.0 0 0 0 0 0 0 1\n2.0 1 0 0 0 0 0 1\n3.0 2 0 0 0 0 0 1\n",
    );
    let tum_est = write(
        d.path(),
        "est.tum",
        "100.0 0 0 0 0 0 0 1\n101.0 1 0 0 0 0 0 1\n102.0 2 0 0 0 0 0 1\n",
    );
    refuses(
        &["eval", "--gt", &tum_gt, "--est", &tum_est, "--out", out],
        "no timestamps could be associated",
    );
    refuses(&["eval", "--out", out], "needs --gt FILE and --est FILE");
    refuses(
        &[
            "eval",
            "kitti",
            "--root",
            d.path().to_str().unwrap(),
            "--results",
            missing,
        ],
        "not a directory",
    );
}

#[test]
fn synth_city_loop_loads_and_its_ground_truth_evaluates_to_zero() {
    let d = tempfile::tempdir().unwrap();
    let seq = d.path().join("city");
    let seq_s = seq.to_str().unwrap();
    let stdout = xtask_ok(&[
        "synth",
        "--preset",
        "city-loop",
        "--out",
        seq_s,
        "--frames",
        "30",
        "--size",
        "96x72",
        "--texture-size",
        "64",
    ]);
    assert!(stdout.contains("wrote 30 frames"), "{stdout}");
    for f in [
        "calib.txt",
        "times.txt",
        "poses.txt",
        "loops.txt",
        "image_0/000029.png",
        "mav0/cam0/data.csv",
    ] {
        assert!(seq.join(f).is_file(), "{f} missing");
    }
    let gt = seq.join("poses.txt");
    let out = d.path().join("eval");
    eval_ok(&gt, &gt, &out);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    for kind in ["se3", "sim3", "none"] {
        let rmse = json["ate_m"][kind]["rmse"].as_f64().unwrap();
        assert!(rmse < 1e-9, "{kind}: {rmse}");
    }
    assert!(json["rpe"]["trans_m"]["rmse"].as_f64().unwrap() < 1e-9);
    // 30 frames are shorter than the devkit's 100 m: the drift is over 10-50 m segments.
    assert!(json["kitti"].is_null());
    let short = &json["kitti_short_segments"];
    assert!(short["segments"].as_u64().unwrap() > 0, "{short}");
    assert!(short["t_rel_percent"].as_f64().unwrap() < 1e-9, "{short}");
    // A bad preset is refused clearly.
    let o = xtask(&["synth", "--preset", "city", "--out", seq_s]);
    let (_, stderr) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("unknown preset 'city'"), "{stderr}");
}

#[test]
fn the_shipped_model_beats_random_weights_on_churchill() {
    // The held-out real homography set (never used in training).
    if dkslam_data::testdata::shared_data_at("homography/churchill").is_none() {
        return;
    }
    let out = tempfile::tempdir().unwrap();
    xtask_ok(&[
        "eval",
        "features",
        "--extractor",
        "default,lite",
        "--out",
        out.path().to_str().unwrap(),
    ]);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.path().join("features.json")).unwrap())
            .unwrap();
    let score = |i: usize, k: &str| json[i]["churchill"][k].as_f64().unwrap();
    let (trained, random) = (score(0, "repeatability"), score(1, "repeatability"));
    // The default model names the training run it comes from.
    let weights = json[0]["weights"].as_str().unwrap();
    assert!(
        weights.starts_with("default: ")
            && weights.contains(dkslam_features::model::DEFAULT_MODEL_RUN),
        "{json}"
    );
    assert!(
        trained > random + 0.15,
        "repeatability {trained} vs random {random}"
    );
    assert!(
        score(0, "matching_score") > 2.0 * score(1, "matching_score"),
        "{json}"
    );
}
