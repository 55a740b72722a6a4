//! The `dkslam` binary: outputs of a short run, and clear errors with a non-zero status.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn dkslam() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dkslam"))
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// `dkslam run ARGS --out DIR/OUT`.
fn run_in(dir: &Path, args: &[&str], out: &str) -> Output {
    dkslam()
        .arg("run")
        .args(args)
        .arg("--out")
        .arg(dir.join(out))
        .output()
        .expect("dkslam runs")
}

/// `dkslam run ARGS --out DIR/OUT`, which must succeed; returns its `summary.json`.
fn run_ok(dir: &Path, args: &[&str], out: &str) -> serde_json::Value {
    assert_success(&run_in(dir, args, out));
    let summary = std::fs::read_to_string(dir.join(out).join("summary.json")).expect("summary");
    serde_json::from_str(&summary).expect("summary.json is JSON")
}

/// A run of the first `frames` frames into DIR/first, then `dkslam run FLAG MAP ARGS` into
/// DIR/second with the map the first run saved: both `summary.json`s.
fn saved_map_runs(
    dir: &Path,
    frames: &str,
    flag: &str,
    args: &[&str],
) -> (serde_json::Value, serde_json::Value) {
    let first = run_ok(dir, &["--frames", frames], "first");
    let map = dir.join("first/map.dkmap");
    let mut second_args = vec![flag, map.to_str().expect("a UTF-8 temporary path")];
    second_args.extend_from_slice(args);
    (first, run_ok(dir, &second_args, "second"))
}

/// Every file a run writes.
const OUTPUTS: [&str; 7] = [
    "trajectory_tum.txt",
    "trajectory_kitti.txt",
    "keyframes_tum.txt",
    "map.dkmap",
    "timings.csv",
    "summary.txt",
    "summary.json",
];

/// Asserts that the run into `out` wrote every one of [`OUTPUTS`].
fn assert_every_output(out: &Path) {
    for f in OUTPUTS {
        assert!(out.join(f).is_file(), "{f} missing in {}", out.display());
    }
}

/// Asserts that `o` succeeded, showing its stderr when not.
fn assert_success(o: &Output) {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// Asserts that `o` ended with status 1 and that its stderr contains every one of `expect`.
fn assert_refused(o: &Output, expect: &[&str]) {
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(expect.iter().all(|e| err.contains(e)), "{err}");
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
    assert_success(&status);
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
    // The sequence's ground truth (poses.txt with times.txt) beside the estimate, for evo: the
    // whole sequence, with the timestamps of times.txt.
    let gt = std::fs::read_to_string(out.path().join("groundtruth_tum.txt")).unwrap();
    let times = std::fs::read_to_string(root().join("fixtures/synth/city-loop/times.txt")).unwrap();
    assert_eq!(gt.lines().count(), times.lines().count());
    let first_time: f64 = times.lines().nth(1).unwrap().trim().parse().unwrap();
    let gt_time: f64 = gt
        .lines()
        .nth(1)
        .unwrap()
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        (first_time - gt_time).abs() < 1e-6,
        "{first_time} against {gt_time}"
    );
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

#[test]
fn eval_reports_ate_rpe_and_kitti_errors_and_names_bad_files() {
    let demo = root().join("fixtures/demo");
    // `dkslam eval FLAGS --gt gt_kitti.txt --est EST` on the demo files.
    let eval = |flags: &[&str], est: &str| {
        dkslam()
            .arg("eval")
            .args(flags)
            .arg("--gt")
            .arg(demo.join("gt_kitti.txt"))
            .arg("--est")
            .arg(demo.join(est))
            .output()
            .unwrap()
    };
    let run = |est: &str| {
        let out = eval(&["--json"], est);
        assert_success(&out);
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()
    };
    let v = run("est_kitti.txt");
    assert_eq!(v["pairs"], 600);
    let ate = v["ate_m"]["rmse"].as_f64().unwrap();
    assert!(ate > 0.1 && ate < 10.0, "ATE {ate}");
    assert!(v["kitti_t_rel_percent"].as_f64().unwrap() > 0.1);
    // The ground truth against itself: no error at all.
    let v = run("gt_kitti.txt");
    assert!(v["ate_m"]["rmse"].as_f64().unwrap() < 1e-9);
    assert!(v["kitti_t_rel_percent"].as_f64().unwrap() < 1e-9);
    // The text report names every metric.
    let text = eval(&[], "est_kitti.txt");
    let text = String::from_utf8_lossy(&text.stdout);
    for what in ["ATE m:", "RPE (1 frame)", "KITTI: t_rel"] {
        assert!(text.contains(what), "{what} missing in\n{text}");
    }
    // Shorter segments than the devkit's (drives under 100 m), and a bad length named.
    let short = |lengths: &str| eval(&["--json", "--lengths", lengths], "est_kitti.txt");
    let out = short("10,20");
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        v["kitti_segment_lengths_m"],
        serde_json::json!([10.0, 20.0])
    );
    let t_short = v["kitti_t_rel_percent"].as_f64().unwrap();
    assert!(t_short > 0.0 && t_short.is_finite());
    assert_refused(&short("10,0"), &["segment length 0"]);
    // Missing file, wrong format: status 1 and the file named once.
    let out = dkslam()
        .args(["eval", "--gt", "/nonexistent/gt.txt", "--est"])
        .arg(demo.join("est_kitti.txt"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.matches("No such file").count(), 1, "{err}");
    assert!(err.contains("/nonexistent/gt.txt"), "{err}");
    assert_refused(
        &eval(&["--format", "tum"], "est_kitti.txt"),
        &["gt_kitti.txt:1"],
    );
}

#[test]
fn sync_runs_are_byte_identical_with_one_and_two_threads() {
    // RAYON_NUM_THREADS sets the pool of the BA solver, the matcher, the H/F RANSAC and the
    // renderer; none of them may change a result.
    let run = |threads: &str| {
        let out = tempfile::tempdir().unwrap();
        let status = dkslam()
            .env("RAYON_NUM_THREADS", threads)
            .args([
                "run",
                "--synthetic",
                "room-orbit",
                "--frames",
                "40",
                "--out",
            ])
            .arg(out.path())
            .output()
            .unwrap();
        assert_success(&status);
        let read = |f: &str| std::fs::read(out.path().join(f)).unwrap();
        [
            "trajectory_tum.txt",
            "trajectory_kitti.txt",
            "keyframes_tum.txt",
            "map.dkmap",
        ]
        .map(read)
    };
    let one = run("1");
    let two = run("2");
    let again = run("2");
    assert!(one.iter().all(|f| !f.is_empty()));
    for (k, name) in ["trajectory_tum", "trajectory_kitti", "keyframes_tum", "map"]
        .iter()
        .enumerate()
    {
        assert!(one[k] == two[k], "{name} differs between 1 and 2 threads");
        assert!(two[k] == again[k], "{name} differs between two runs");
    }
}

#[test]
fn an_orbslam3_settings_file_gives_the_camera() {
    let dir = tempfile::tempdir().unwrap();
    // The bundled city loop's camera (320x240, f = 249.6), as ORB-SLAM3 settings 1.0.
    let settings = dir.path().join("city.yaml");
    let text = "%YAML:1.0\nFile.version: \"1.0\"\nCamera.type: \"PinHole\"\nCamera1.fx: 249.6\nCamera1.fy: 249.6\nCamera1.cx: 159.5\nCamera1.cy: 119.5\nCamera.width: 320\nCamera.height: 240\nCamera.fps: 10\nORBextractor.nFeatures: 1000\n";
    std::fs::write(&settings, text).unwrap();
    let run = |settings: &Path| {
        dkslam()
            .args(["run", "--dataset", "kitti"])
            .arg(root().join("fixtures/synth/city-loop"))
            .args(["--frames", "3", "--camera"])
            .arg(settings)
            .arg("--out")
            .arg(dir.path().join("out"))
            .output()
            .unwrap()
    };
    let ok = run(&settings);
    assert_success(&ok);
    // A camera for other images is refused, naming the file and both sizes.
    let wrong = dir.path().join("wrong.yaml");
    std::fs::write(&wrong, text.replace("320", "640")).unwrap();
    assert_refused(&run(&wrong), &["wrong.yaml", "640x240", "320x240"]);
    // A fisheye camera is refused with the line.
    let fisheye = dir.path().join("fisheye.yaml");
    std::fs::write(&fisheye, text.replace("PinHole", "KannalaBrandt8")).unwrap();
    assert_refused(&run(&fisheye), &["fisheye.yaml:3", "KannalaBrandt8"]);
}

#[test]
fn localisation_tracks_in_a_saved_map_without_changing_it() {
    let dir = tempfile::tempdir().unwrap();
    let (mapping, loc) = saved_map_runs(dir.path(), "60", "--localize-in", &["--frames", "60"]);
    // Every frame is placed (the mapping run needs a few frames to initialise), and the map
    // gains no keyframe.
    assert!(loc["tracked"].as_u64().unwrap() >= 57, "{loc}");
    assert_eq!(loc["keyframes"], mapping["keyframes"]);
    assert_eq!(loc["loops"], 0);
    // The poses are in the saved map's frame: no alignment needed.
    let e = dkslam()
        .args(["eval", "--json", "--align", "none", "--gt"])
        .arg(dir.path().join("first/trajectory_tum.txt"))
        .arg("--est")
        .arg(dir.path().join("second/trajectory_tum.txt"))
        .output()
        .unwrap();
    assert_success(&e);
    let v: serde_json::Value = serde_json::from_slice(&e.stdout).unwrap();
    let rmse = v["ate_m"]["rmse"].as_f64().unwrap();
    assert!(
        rmse < 0.05,
        "localised poses {rmse} map units from the mapping run's"
    );
    // A missing map is an error naming it.
    let o = run_in(
        dir.path(),
        &["--frames", "2", "--localize-in", "/nonexistent/map.dkmap"],
        "x",
    );
    assert_refused(&o, &["/nonexistent/map.dkmap"]);
}

#[test]
fn a_run_goes_on_in_a_saved_map_from_a_later_frame() {
    let dir = tempfile::tempdir().unwrap();
    let (first, more) = saved_map_runs(
        dir.path(),
        "30",
        "--load-map",
        &["--start", "30", "--frames", "20"],
    );
    assert_eq!(more["frames"], 20);
    assert_eq!(more["maps"], 1, "{more}");
    assert!(more["tracked"].as_u64().unwrap() >= 18, "{more}");
    assert!(
        more["keyframes"].as_u64().unwrap() > first["keyframes"].as_u64().unwrap(),
        "{first} {more}"
    );
    // The trajectory holds the new frames only, their timestamps after the first run's.
    let traj = std::fs::read_to_string(dir.path().join("second/trajectory_tum.txt")).unwrap();
    let first_t: f64 = traj
        .lines()
        .find(|l| !l.starts_with('#'))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|t| t.parse().ok())
        .unwrap();
    assert!(first_t >= 30.0 / 20.0 - 1e-6, "{first_t}");
    // A start past the end is an error that says so.
    let o = run_in(dir.path(), &["--start", "100000"], "x");
    assert_refused(&o, &["--start 100000"]);
}

#[test]
fn the_mapping_thread_flag_runs_async_with_local_ba_on_its_thread() {
    let dir = tempfile::tempdir().unwrap();
    // An async run of 30 frames with the two thread flags as given.
    let async_run = |flags: &[&str], out: &str, local_ba_thread: bool, mapping_thread: bool| {
        let mut args = vec!["--frames", "30"];
        args.extend_from_slice(flags);
        let s = run_ok(dir.path(), &args, out);
        assert_eq!(s["mode"], "async", "{s}");
        assert_eq!(s["local_ba_thread"], local_ba_thread, "{s}");
        assert_eq!(s["mapping_thread"], mapping_thread, "{s}");
        assert!(s["tracked"].as_u64().unwrap() >= 25, "{s}");
        assert!(s["keyframes"].as_u64().unwrap() >= 3, "{s}");
    };
    async_run(&["--local-ba-thread"], "lba", true, false);
    // Without the flag it is off.
    let s = run_ok(dir.path(), &["--frames", "3"], "plain");
    assert_eq!(s["local_ba_thread"], false, "{s}");
    assert_eq!(s["mapping_thread"], false, "{s}");
    // --mapping-thread: the whole local mapping on its thread (it supersedes the local BA one).
    async_run(
        &["--mapping-thread", "--local-ba-thread"],
        "lm",
        false,
        true,
    );
}

#[test]
fn the_configurations_in_docs_are_valid() {
    let dir = root().join("docs/configs");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let config = dkslam::SlamConfig::from_file(&path);
            assert!(config.is_ok(), "{}: {:?}", path.display(), config.err());
            n += 1;
        }
    }
    assert!(n >= 1, "no configuration in {}", dir.display());
}

/// An installed `dkslam` (a copy outside the checkout, run from another folder, with no cargo
/// target folder and no python3 around) finds ONNX Runtime in the per-user cache that
/// `dkslam setup-ort` installs into, and says where it looked when it is not there.
#[cfg(unix)]
#[test]
fn an_installed_dkslam_finds_onnxruntime_in_the_user_cache() {
    let lib = dkslam_features::runtime::find_onnxruntime()
        .expect("ONNX Runtime for the tests: run `cargo xtask setup-ort` (cargo xtask test does)");
    // .../onnxruntime/capi/libonnxruntime.so.X: the package folder is two levels up.
    let package = lib.parent().and_then(|p| p.parent()).unwrap().to_path_buf();
    let tmp = tempfile::tempdir().unwrap();
    let bin = tmp.path().join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let exe = bin.join("dkslam");
    std::fs::copy(env!("CARGO_BIN_EXE_dkslam"), &exe).unwrap();
    let home = tmp.path().join("home");
    let empty_path = tmp.path().join("no-tools");
    std::fs::create_dir_all(&empty_path).unwrap();
    let run = |out: &str| {
        Command::new(&exe)
            .args(["run", "--learned", "--frames", "2", "--out", out])
            .current_dir(tmp.path())
            .env_clear()
            .env("HOME", &home)
            .env("PATH", &empty_path)
            .output()
            .unwrap()
    };
    let o = run("out1");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "ran without any ONNX Runtime: {err}");
    let cache = home.join(".cache/dkslam/onnxruntime");
    assert!(
        err.contains("per-user cache") && err.contains(&cache.display().to_string()),
        "{err}"
    );
    assert!(err.contains("dkslam setup-ort"), "{err}");
    std::fs::create_dir_all(&cache).unwrap();
    std::os::unix::fs::symlink(&package, cache.join("onnxruntime")).unwrap();
    let o = run("out2");
    assert_success(&o);
    assert!(tmp.path().join("out2/summary.json").is_file());
}

/// The room orbit rendered at `width x height`, `frames` frames, in KITTI layout under
/// `dir/seq`.
fn room_orbit_kitti(dir: &Path, (width, height): (u32, u32), frames: usize) -> PathBuf {
    use dkslam_data::synth::{write_sequence, Layouts, Preset, Sequence, SequenceSpec};
    let mut spec = SequenceSpec::new(Preset::RoomOrbit);
    (spec.width, spec.height, spec.frames, spec.texture_size) = (width, height, Some(frames), 256);
    let seq = Sequence::new(&spec).expect("sequence");
    let dst = dir.join("seq");
    let layouts = Layouts {
        kitti: true,
        euroc: false,
    };
    write_sequence(&seq, &dst, layouts, |_, _| {}).expect("rendered");
    dst
}

#[test]
fn a_corrupt_frame_mid_run_is_skipped_or_ends_the_run_with_every_output_written() {
    let dir = tempfile::tempdir().unwrap();
    // 640x480: the room orbit initialises at frame 1-3 there. At 320x240 (about 220 keypoints
    // a frame) it initialises anywhere from frame 2 to frame 39 depending on the seed and on
    // small changes to the extractor (docs/benchmarks.md, "Keypoints"), which this test is
    // not about.
    let seq = room_orbit_kitti(dir.path(), (640, 480), 44);
    // Frame 36 is cut short, as a copy interrupted mid-file leaves it.
    let png = seq.join("image_0/000036.png");
    let bytes = std::fs::read(&png).unwrap();
    std::fs::write(&png, &bytes[..bytes.len() / 3]).unwrap();
    let seq_arg = seq.to_str().unwrap();

    // skip (the default): a warning, the frame lost with its reason, the run goes on.
    let o = run_in(dir.path(), &["--dataset", "kitti", seq_arg], "skip");
    assert_success(&o);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("warning") && err.contains("000036.png"),
        "{err}"
    );
    let out = dir.path().join("skip");
    let timings = std::fs::read_to_string(out.join("timings.csv")).unwrap();
    assert_eq!(timings.lines().count(), 45, "header + one line per frame");
    let row = timings.lines().nth(37).unwrap();
    assert!(
        row.starts_with("36,") && row.contains(",Lost,") && row.contains("BadFrame"),
        "{row}"
    );
    assert_eq!(row.split(',').count(), 15, "one reason field: {row}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["frames"], 44);
    assert_eq!(summary["bad_frames_skipped"], 1);
    // Tracking goes on across the gap: once initialised, every frame but the bad one is
    // tracked.
    let init = timings
        .lines()
        .skip(1)
        .position(|r| !r.contains(",NotInitialised,"))
        .expect("initialised");
    assert!(init < 30, "initialised only at frame {init}");
    assert_eq!(
        summary["tracked"].as_u64().unwrap(),
        (44 - init - 1) as u64,
        "{summary}"
    );
    for row in timings.lines().skip(1 + init + 1) {
        if !row.starts_with("36,") {
            assert!(row.contains(",Ok,"), "after initialisation: {row}");
        }
    }
    let kitti = std::fs::read_to_string(out.join("trajectory_kitti.txt")).unwrap();
    assert_eq!(
        kitti.lines().count(),
        44,
        "one line per frame, the bad one too"
    );

    // stop: status 1 naming the frame, after every output of the frames before it.
    let o = run_in(
        dir.path(),
        &["--dataset", "kitti", seq_arg, "--on-bad-frame", "stop"],
        "stop",
    );
    assert_refused(&o, &["000036.png", "--on-bad-frame stop"]);
    let out = dir.path().join("stop");
    assert_every_output(&out);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["frames"], 36);
    let kitti = std::fs::read_to_string(out.join("trajectory_kitti.txt")).unwrap();
    assert_eq!(kitti.lines().count(), 36);
}

/// Replaces the KITTI-layout frames `frames` of `seq` by black images of the same size.
fn blacken(seq: &Path, frames: impl IntoIterator<Item = usize>) {
    let first = image::open(seq.join("image_0/000000.png"))
        .expect("the first frame")
        .to_luma8();
    let black = image::GrayImage::new(first.width(), first.height());
    for i in frames {
        black
            .save(seq.join(format!("image_0/{i:06}.png")))
            .expect("a black frame written");
    }
}

#[test]
fn the_frames_of_a_map_given_up_are_written_too() {
    let dir = tempfile::tempdir().unwrap();
    let seq = room_orbit_kitti(dir.path(), (640, 480), 24);
    // Frames 8 and 9 black: the young map is lost and given up, a new one starts after.
    blacken(&seq, [8, 9]);
    let summary = run_ok(
        dir.path(),
        &["--dataset", "kitti", seq.to_str().unwrap()],
        "reset",
    );
    assert!(summary["maps"].as_u64().unwrap() >= 2, "{summary}");
    let earlier = summary["earlier_map_frames"].as_array().expect("a list");
    let first_map = earlier[0].as_u64().unwrap() as usize;
    assert!(first_map >= 4, "{summary}");
    let out = dir.path().join("reset");
    let lines = |p: &Path| std::fs::read_to_string(p).unwrap().lines().count();
    let map0 = out.join("earlier_maps/map_000_trajectory_tum.txt");
    assert_eq!(lines(&map0), first_map);
    // Every frame tracked is in one of the trajectories (each map's first frame, its
    // initialisation reference, is posed there as well).
    let written = lines(&out.join("trajectory_tum.txt"))
        + earlier
            .iter()
            .map(|f| f.as_u64().unwrap() as usize)
            .sum::<usize>();
    assert!(
        written >= summary["tracked"].as_u64().unwrap() as usize,
        "{summary}"
    );
    // The first map's frames come before the black ones.
    let last_t: f64 = std::fs::read_to_string(&map0)
        .unwrap()
        .lines()
        .last()
        .and_then(|l| l.split(' ').next()?.parse().ok())
        .unwrap();
    assert!(last_t < 8.0 * 0.05 + 1e-6, "{last_t}");
}

#[test]
fn a_run_that_tracks_nothing_still_writes_every_output() {
    let dir = tempfile::tempdir().unwrap();
    let seq = room_orbit_kitti(dir.path(), (320, 240), 6);
    // Every frame black: nothing to track.
    blacken(&seq, 0..6);
    let summary = run_ok(
        dir.path(),
        &["--dataset", "kitti", seq.to_str().unwrap()],
        "black",
    );
    assert_eq!(summary["tracked"], 0);
    let out = dir.path().join("black");
    assert_every_output(&out);
    // No pose to repeat: the KITTI file is there, empty, rather than made up.
    assert_eq!(
        std::fs::read_to_string(out.join("trajectory_kitti.txt")).unwrap(),
        ""
    );
}

#[test]
fn the_given_camera_opens_a_tum_folder_of_any_name_and_size() {
    let dir = tempfile::tempdir().unwrap();
    // A TUM-layout folder (rgb.txt, rgb/) whose name says no freiburg sensor, of 320x240 images
    // (no TUM sensor has that size).
    let seq = dir.path().join("my_desk");
    std::fs::create_dir_all(seq.join("rgb")).unwrap();
    let src = root().join("fixtures/synth/city-loop/image_0");
    let mut list = String::from("# color images\n# timestamp filename\n");
    for i in 0..5 {
        let t = format!("1305031102.{:06}", 100_000 + 33_333 * i);
        std::fs::copy(
            src.join(format!("{i:06}.png")),
            seq.join(format!("rgb/{t}.png")),
        )
        .unwrap();
        list.push_str(&format!("{t} rgb/{t}.png\n"));
    }
    std::fs::write(seq.join("rgb.txt"), list).unwrap();
    let settings = dir.path().join("cam.yaml");
    std::fs::write(
        &settings,
        "%YAML:1.0\nCamera.type: \"PinHole\"\nCamera1.fx: 249.6\nCamera1.fy: 249.6\nCamera1.cx: 159.5\nCamera1.cy: 119.5\nCamera.width: 320\nCamera.height: 240\n",
    )
    .unwrap();
    let seq_arg = seq.to_str().unwrap();
    // Without a camera the name is the problem, and the message says so.
    let o = run_in(dir.path(), &["--dataset", "tum", seq_arg], "none");
    assert_refused(&o, &["freiburg"]);
    // With one, the folder opens at its own size.
    let summary = run_ok(
        dir.path(),
        &[
            "--dataset",
            "tum",
            seq_arg,
            "--camera",
            settings.to_str().unwrap(),
        ],
        "given",
    );
    assert_eq!(summary["frames"], 5);
    // Renamed as a freiburg sequence, the given camera still wins over the name's 640x480.
    let fr1 = dir.path().join("rgbd_dataset_freiburg1_desk");
    std::fs::rename(&seq, &fr1).unwrap();
    let summary = run_ok(
        dir.path(),
        &[
            "--dataset",
            "tum",
            fr1.to_str().unwrap(),
            "--camera",
            settings.to_str().unwrap(),
        ],
        "fr1",
    );
    assert_eq!(summary["frames"], 5);
}

/// A camera settings file for the 320x240 city-loop fixture.
fn fixture_camera(dir: &Path, width: u32) -> PathBuf {
    let settings = dir.join(format!("cam-{width}.yaml"));
    std::fs::write(
        &settings,
        format!("%YAML:1.0\nCamera.type: \"PinHole\"\nCamera1.fx: 249.6\nCamera1.fy: 249.6\nCamera1.cx: 159.5\nCamera1.cy: 119.5\nCamera.width: {width}\nCamera.height: 240\n"),
    )
    .expect("write the camera settings");
    settings
}

#[test]
fn the_given_camera_opens_kitti_and_euroc_folders_without_their_calibration() {
    let dir = tempfile::tempdir().unwrap();
    let src = root().join("fixtures/synth/city-loop");
    let settings = fixture_camera(dir.path(), 320);
    let wrong = fixture_camera(dir.path(), 640);
    // KITTI layout with image_0 and times.txt, but no calib.txt.
    let kitti = dir.path().join("kitti-no-calib");
    std::fs::create_dir_all(kitti.join("image_0")).unwrap();
    let mut times = String::new();
    for i in 0..5 {
        std::fs::copy(
            src.join(format!("image_0/{i:06}.png")),
            kitti.join(format!("image_0/{i:06}.png")),
        )
        .unwrap();
        times.push_str(&format!("{:.6}\n", 0.1 * f64::from(i)));
    }
    std::fs::write(kitti.join("times.txt"), &times).unwrap();
    let kitti_arg = kitti.to_str().unwrap();
    let o = run_in(dir.path(), &["--dataset", "kitti", kitti_arg], "none");
    assert_refused(&o, &["calib.txt"]);
    let given = ["--camera", settings.to_str().unwrap()];
    let summary = run_ok(
        dir.path(),
        &[&["--dataset", "kitti", kitti_arg][..], &given].concat(),
        "kitti",
    );
    assert_eq!(summary["frames"], 5);
    // A camera of another size than the images is refused, naming both.
    let o = run_in(
        dir.path(),
        &[
            "--dataset",
            "kitti",
            kitti_arg,
            "--camera",
            wrong.to_str().unwrap(),
        ],
        "wrong",
    );
    assert_refused(&o, &["000000.png", "320x240", "640x240"]);

    // EuRoC layout with cam0/data.csv and cam0/data/, but no sensor.yaml.
    let euroc = dir.path().join("euroc-no-yaml");
    let cam0 = euroc.join("mav0/cam0");
    std::fs::create_dir_all(cam0.join("data")).unwrap();
    let mut csv = String::from("#timestamp [ns],filename\n");
    for i in 0..5u64 {
        let t = 1_403_636_579_763_555_584 + 50_000_000 * i;
        std::fs::copy(
            src.join(format!("image_0/{i:06}.png")),
            cam0.join(format!("data/{t}.png")),
        )
        .unwrap();
        csv.push_str(&format!("{t},{t}.png\n"));
    }
    std::fs::write(cam0.join("data.csv"), csv).unwrap();
    let euroc_arg = euroc.to_str().unwrap();
    let o = run_in(dir.path(), &["--dataset", "euroc", euroc_arg], "enone");
    assert_refused(&o, &["sensor.yaml"]);
    let summary = run_ok(
        dir.path(),
        &[&["--dataset", "euroc", euroc_arg][..], &given].concat(),
        "euroc",
    );
    assert_eq!(summary["frames"], 5);
}
