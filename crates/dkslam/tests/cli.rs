//! The `dkslam` binary: outputs of a short run, and clear errors with a non-zero status.

use std::path::PathBuf;
use std::process::Command;

fn dkslam() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dkslam"))
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[test]
fn a_short_run_writes_every_output() {
    let out = tempfile::tempdir().unwrap();
    let status = dkslam()
        .args(["run", "--dataset", "kitti"])
        .arg(root().join("fixtures/synth/city-loop"))
        .args(["--frames", "12", "--out"])
        .arg(out.path())
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    for f in [
        "trajectory_tum.txt",
        "keyframes_tum.txt",
        "map.dkmap",
        "timings.csv",
        "summary.txt",
        "summary.json",
    ] {
        assert!(out.path().join(f).is_file(), "{f} missing");
    }
    let timings = std::fs::read_to_string(out.path().join("timings.csv")).unwrap();
    assert_eq!(timings.lines().count(), 13, "header + one line per frame");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.path().join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["frames"], 12);
    // KITTI: one line per input frame once anything was tracked.
    if summary["final_map_frames"].as_u64().unwrap_or(0) > 0 {
        let kitti = std::fs::read_to_string(out.path().join("trajectory_kitti.txt")).unwrap();
        assert_eq!(kitti.lines().count(), 12);
    }
    // The map it wrote loads and describes itself.
    let info = dkslam()
        .args(["map", "info"])
        .arg(out.path().join("map.dkmap"))
        .output()
        .unwrap();
    assert!(info.status.success());
    assert!(String::from_utf8_lossy(&info.stdout).contains("keyframes"));
}

#[test]
fn bad_input_ends_with_a_message_and_status_1() {
    let dir = tempfile::tempdir().unwrap();
    let check = |args: &[&str], expect: &str| {
        let o = dkslam().args(args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains(expect), "{args:?}: {err}");
    };
    let missing = dir.path().join("nowhere");
    check(
        &["run", "--dataset", "kitti", missing.to_str().unwrap()],
        "is not a folder",
    );
    check(
        &["run", "--dataset", "kinect", dir.path().to_str().unwrap()],
        "unknown kind `kinect`",
    );
    let config = dir.path().join("typo.toml");
    std::fs::write(&config, "version = 1\n[loop_closing]\nmin_gms_inlier = 5\n").unwrap();
    check(
        &["run", "--config", config.to_str().unwrap()],
        "min_gms_inlier",
    );
    let map = dir.path().join("corrupt.dkmap");
    std::fs::write(&map, b"DKSLMMAP garbage").unwrap();
    check(&["map", "info", map.to_str().unwrap()], "corrupt.dkmap");
    check(&["run", "--synthetic", "moon-walk"], "moon-walk");
}

#[test]
fn the_printed_defaults_are_a_valid_configuration() {
    let o = dkslam().args(["config", "defaults"]).output().unwrap();
    assert!(o.status.success());
    let text = String::from_utf8(o.stdout).unwrap();
    let parsed = dkslam::SlamConfig::from_toml(&text, "defaults").unwrap();
    assert_eq!(parsed, dkslam::SlamConfig::default());
}
