//! The facade on a short rendered sequence: outcomes, determinism, input errors, map file.

use dkslam::{Observer, Slam, SlamConfig, SlamError};
use dkslam_data::synth::{Preset, Sequence, SequenceSpec};
use dkslam_track::TrackingState;

fn sequence(frames: usize) -> Sequence {
    let mut spec = SequenceSpec::new(Preset::RoomOrbit);
    spec.width = 640;
    spec.height = 480;
    spec.frames = Some(frames);
    spec.texture_size = 512;
    Sequence::new(&spec).expect("sequence")
}

#[derive(Default)]
struct Counter {
    frames: usize,
    keyframes: usize,
    changes: Vec<String>,
}

struct Shared(std::sync::Arc<std::sync::Mutex<Counter>>);

impl Observer for Shared {
    fn frame(&mut self, _: &dkslam::FrameOutcome) {
        self.0.lock().expect("lock").frames += 1;
    }
    fn keyframe_inserted(&mut self, _: dkslam_map::KeyframeId, _: &dkslam_map::Map) {
        self.0.lock().expect("lock").keyframes += 1;
    }
    fn state_changed(&mut self, _: &TrackingState, to: &TrackingState) {
        let kind = format!("{to:?}");
        let kind = kind.split(['(', ' ']).next().unwrap_or("").to_string();
        self.0.lock().expect("lock").changes.push(kind);
    }
}

fn run(seq: &Sequence) -> (Slam, Vec<dkslam::FrameOutcome>) {
    let mut slam = Slam::new(SlamConfig::default(), seq.camera).expect("slam");
    let textures = seq.textures();
    let mut renderer = seq.renderer(&textures);
    let mut out = Vec::new();
    for i in 0..seq.len() {
        let image = seq.render_frame(&mut renderer, i);
        out.push(slam.process(&image, seq.timestamps_ns[i]).expect("frame"));
    }
    (slam, out)
}

#[test]
fn tracks_a_short_sequence_deterministically_and_saves_the_map() {
    let seq = sequence(30);
    let counter = std::sync::Arc::new(std::sync::Mutex::new(Counter::default()));
    let mut slam = Slam::new(SlamConfig::default(), seq.camera).unwrap();
    slam.add_observer(Box::new(Shared(counter.clone())));
    let textures = seq.textures();
    let mut renderer = seq.renderer(&textures);
    let mut outcomes = Vec::new();
    for i in 0..seq.len() {
        let image = seq.render_frame(&mut renderer, i);
        outcomes.push(slam.process(&image, seq.timestamps_ns[i]).unwrap());
    }
    let tracked = outcomes
        .iter()
        .filter(|o| o.report.state.is_tracked())
        .count();
    assert!(tracked >= 20, "tracked {tracked} of 30");
    assert!(slam.map().num_keyframes() >= 2);
    let c = counter.lock().unwrap();
    assert_eq!(c.frames, 30);
    assert!(c.keyframes >= 1);
    assert_eq!(
        c.changes.first().map(String::as_str),
        Some("NotInitialised")
    );
    assert!(c.changes.iter().any(|k| k == "Ok"), "{:?}", c.changes);
    // Every frame is in the trajectory; tracked ones have poses.
    let traj = slam.trajectory();
    assert!(traj.iter().filter(|(_, p)| p.is_some()).count() >= 20);
    // The same input gives the same trajectory, bit for bit.
    let (again, _) = run(&seq);
    assert_eq!(again.trajectory(), traj);
    assert_eq!(again.map(), slam.map());
    // The map file round-trips.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("map.dkmap");
    slam.save_map(&path).unwrap();
    assert_eq!(&dkslam_map::Map::load(&path).unwrap(), slam.map());
}

#[test]
fn bad_input_is_refused_with_a_reason() {
    let seq = sequence(2);
    let mut slam = Slam::new(SlamConfig::default(), seq.camera).unwrap();
    let wrong = image::GrayImage::new(100, 80);
    let e = slam.process(&wrong, 0).unwrap_err();
    assert!(
        matches!(
            e,
            SlamError::ImageSize {
                width: 100,
                height: 80,
                ..
            }
        ),
        "{e}"
    );
    let textures = seq.textures();
    let mut renderer = seq.renderer(&textures);
    let image = seq.render_frame(&mut renderer, 0);
    slam.process(&image, 1000).unwrap();
    let e = slam.process(&image, 1000).unwrap_err();
    assert!(matches!(e, SlamError::Timestamp { .. }), "{e}");
    assert!(e.to_string().contains("1000"));
    // A configuration error names the field.
    let mut config = SlamConfig::default();
    config.extractor.levels = 0;
    let e = Slam::new(config, seq.camera).unwrap_err();
    assert!(e.to_string().contains("extractor.levels"), "{e}");
}

/// Submits every frame of `seq`, collecting the outcomes that are ready meanwhile.
fn submit_all(
    slam: &mut dkslam::AsyncSlam,
    seq: &Sequence,
    renderer: &mut dkslam_data::synth::Renderer<'_>,
) -> Vec<dkslam::FrameOutcome> {
    let mut outcomes = Vec::new();
    for i in 0..seq.len() {
        let image = seq.render_frame(renderer, i);
        slam.submit(image, seq.timestamps_ns[i]).expect("submit");
        while let Some(o) = slam.try_recv() {
            outcomes.push(o.expect("frame"));
        }
    }
    outcomes
}

#[test]
fn async_mode_gives_the_sync_results_and_refuses_bad_input_at_once() {
    let seq = sequence(40);
    let (sync, sync_out) = run(&seq);
    let counter = std::sync::Arc::new(std::sync::Mutex::new(Counter::default()));
    // Local BA on the tracking thread (the default): then an async run without loops is the
    // sync run.
    let mut slam = Slam::new(SlamConfig::default(), seq.camera).expect("slam");
    slam.add_observer(Box::new(Shared(counter.clone())));
    let mut slam = dkslam::AsyncSlam::from_slam(slam).expect("async");
    let textures = seq.textures();
    let mut renderer = seq.renderer(&textures);
    let mut outcomes = submit_all(&mut slam, &seq, &mut renderer);
    // Bad input is refused at once, and the pipeline goes on.
    let last = seq.timestamps_ns[seq.len() - 1];
    assert!(matches!(
        slam.submit(image::GrayImage::new(10, 10), last + 1),
        Err(SlamError::ImageSize { index: 40, .. })
    ));
    let again = seq.render_frame(&mut renderer, 0);
    assert!(matches!(
        slam.submit(again, last),
        Err(SlamError::Timestamp { index: 40, .. })
    ));
    assert_eq!(slam.frames(), seq.len());
    let (slam, rest) = slam.finish().expect("finish");
    outcomes.extend(rest);
    assert_eq!(outcomes.len(), seq.len());
    for (a, s) in outcomes.iter().zip(&sync_out) {
        assert_eq!(a.report.index, s.report.index);
        assert_eq!(a.report.state, s.report.state, "frame {}", s.report.index);
        assert_eq!(a.report.world_from_cam, s.report.world_from_cam);
        assert_eq!(a.report.keyframe, s.report.keyframe);
        assert_eq!(a.report.tracked, s.report.tracked);
        assert_eq!(a.map_keyframes, s.map_keyframes);
        assert!(a.report.times.extract > std::time::Duration::ZERO);
    }
    assert!(
        outcomes
            .iter()
            .filter(|o| o.report.state.is_tracked())
            .count()
            > 30
    );
    // Without loops an async run is the sync run.
    assert_eq!(slam.trajectory(), sync.trajectory());
    assert_eq!(slam.map().num_landmarks(), sync.map().num_landmarks());
    assert_eq!(slam.frames(), seq.len());
    let c = counter.lock().expect("lock");
    assert_eq!(c.frames, seq.len());
    assert_eq!(
        c.keyframes,
        sync_out
            .iter()
            .filter(|o| o.report.keyframe.is_some())
            .count()
    );
}

/// Sim(3) ATE of a trajectory against the sequence's ground truth.
fn ate_sim3(seq: &Sequence, traj: &[(i64, Option<dkslam_geom::Se3>)]) -> f64 {
    use dkslam_data::metrics::{associate, ate, Association};
    use dkslam_data::Trajectory;
    let gt = Trajectory::from_se3(
        seq.poses
            .iter()
            .enumerate()
            .map(|(i, p)| (i as u64, Some(seq.timestamps_ns[i]), *p)),
    );
    let est = Trajectory::from_frame_poses(traj.iter().copied());
    let pairs = associate(&gt, &est, Association::default()).expect("pairs");
    ate(&pairs, Some(dkslam_geom::AlignmentKind::Sim3))
        .expect("ate")
        .stats
        .rmse
}

/// Runs `seq` in async mode with `config`: the system after `finish`, and every frame's
/// outcome.
fn run_async(seq: &Sequence, config: SlamConfig) -> (Slam, Vec<dkslam::FrameOutcome>) {
    let mut slam = dkslam::AsyncSlam::new(config, seq.camera).expect("async");
    let textures = seq.textures();
    let mut renderer = seq.renderer(&textures);
    let mut outcomes = submit_all(&mut slam, seq, &mut renderer);
    let (slam, rest) = slam.finish().expect("finish");
    outcomes.extend(rest);
    assert_eq!(outcomes.len(), seq.len());
    (slam, outcomes)
}

/// Frames tracked.
fn tracked(outcomes: &[dkslam::FrameOutcome]) -> usize {
    outcomes
        .iter()
        .filter(|o| o.report.state.is_tracked())
        .count()
}

type Run = (Slam, Vec<dkslam::FrameOutcome>);

/// The first 60 frames in sync mode, and in async mode with `config`: the sequence and the two
/// runs.
fn sync_and_async(config: SlamConfig) -> (Sequence, Run, Run) {
    let seq = sequence(60);
    let sync = run(&seq);
    let async_run = run_async(&seq, config);
    (seq, sync, async_run)
}

/// Asserts that the async run tracks more than 50 frames and at most `slack` fewer than the
/// sync one, with an ATE below `factor * sync ATE + margin`.
fn assert_async_close_to_sync(
    seq: &Sequence,
    (slam, outcomes): (&Slam, &[dkslam::FrameOutcome]),
    (sync, sync_out): (&Slam, &[dkslam::FrameOutcome]),
    slack: usize,
    (factor, margin): (f64, f64),
) {
    let (a, s) = (tracked(outcomes), tracked(sync_out));
    assert!(a + slack >= s && a > 50, "async tracked {a}, sync {s}");
    let (ate_async, ate_sync) = (
        ate_sim3(seq, &slam.trajectory()),
        ate_sim3(seq, &sync.trajectory()),
    );
    assert!(
        ate_async < factor * ate_sync + margin,
        "ATE async {ate_async:.4} m, sync {ate_sync:.4} m"
    );
}

/// The default configuration in async mode with the loop thread and this local mapping.
fn async_with(local_mapping: dkslam::LocalMapping) -> SlamConfig {
    SlamConfig {
        threading: dkslam::Threading::Async {
            local_mapping,
            loop_thread: true,
        },
        ..SlamConfig::default()
    }
}

#[test]
fn async_mode_solves_local_ba_on_the_mapping_thread() {
    let (seq, (sync, sync_out), (slam, outcomes)) =
        sync_and_async(async_with(dkslam::LocalMapping::LocalBaThread));
    let keyframes = outcomes
        .iter()
        .filter(|o| o.report.keyframe.is_some())
        .count();
    let merged = outcomes
        .iter()
        .filter(|o| o.report.local_ba_merged.is_some())
        .count();
    assert!(keyframes >= 5, "{keyframes} keyframes");
    // Every keyframe after the initial map asks for a local BA; all but the last one are
    // written back during the run (the last at `finish`).
    assert!(
        merged + 2 >= keyframes,
        "{merged} local BAs merged for {keyframes} keyframes"
    );
    assert!(outcomes
        .iter()
        .filter_map(|o| o.report.local_ba_merged.as_ref())
        .all(|r| r.keyframes > 0 && r.landmarks > 0));
    assert!(sync_out.iter().all(|o| o.report.local_ba_merged.is_none()));
    // As good as sync mode on this sequence.
    assert_async_close_to_sync(&seq, (&slam, &outcomes), (&sync, &sync_out), 3, (1.5, 0.02));
}

#[test]
fn async_mode_runs_local_mapping_on_the_mapping_thread() {
    let (seq, (sync, sync_out), (slam, outcomes)) =
        sync_and_async(async_with(dkslam::LocalMapping::MappingThread));
    let inserted: Vec<_> = outcomes
        .iter()
        .filter(|o| !matches!(o.report.state, TrackingState::Initialised))
        .filter_map(|o| o.report.keyframe)
        .collect();
    let mapped: Vec<_> = outcomes
        .iter()
        .filter(|o| !matches!(o.report.state, TrackingState::Initialised))
        .filter_map(|o| o.report.mapped)
        .collect();
    assert!(inserted.len() >= 5, "{} keyframes", inserted.len());
    // Each keyframe comes back once, in order, at its frame or later; the last may come back
    // at `finish`.
    assert!(
        mapped == inserted || mapped[..] == inserted[..inserted.len() - 1],
        "mapped {mapped:?}, inserted {inserted:?}"
    );
    // In sync mode each keyframe is mapped at its own frame.
    assert!(sync_out
        .iter()
        .all(|o| o.report.mapped == o.report.keyframe));
    slam.map().check().expect("map invariants");
    assert_eq!(slam.trajectory().len(), seq.len());
    // Tracking against the snapshot costs accuracy (docs/benchmarks.md, "Mapping thread");
    // the bound catches a broken merge, not a target.
    assert_async_close_to_sync(&seq, (&slam, &outcomes), (&sync, &sync_out), 5, (3.0, 0.05));
}

#[test]
fn a_loaded_map_goes_on_growing_in_its_own_frame() {
    let seq = sequence(45);
    let (whole, _) = run(&seq);
    let textures = seq.textures();
    let mut renderer = seq.renderer(&textures);
    // The first 25 frames, saved.
    let mut first = Slam::new(SlamConfig::default(), seq.camera).expect("slam");
    for i in 0..25 {
        let image = seq.render_frame(&mut renderer, i);
        first.process(&image, seq.timestamps_ns[i]).expect("frame");
    }
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("first.dkmap");
    first.save_map(&path).expect("save");
    let keyframes = first.map().num_keyframes();
    assert!(keyframes >= 3, "{keyframes} keyframes");
    // The rest, in the loaded map.
    let mut more = Slam::load_map(&path, SlamConfig::default()).expect("load");
    assert_eq!(more.camera(), &seq.camera);
    let mut outcomes = Vec::new();
    for i in 25..seq.len() {
        let image = seq.render_frame(&mut renderer, i);
        outcomes.push(more.process(&image, seq.timestamps_ns[i]).expect("frame"));
    }
    assert_eq!(
        outcomes[0].report.state,
        TrackingState::Ok,
        "the first frame is placed in the loaded map"
    );
    assert!(outcomes.iter().all(|o| o.report.state.is_tracked()));
    assert!(outcomes.iter().any(|o| o.report.keyframe.is_some()));
    assert!(more.map().num_keyframes() > keyframes);
    assert!(more.archived_maps().is_empty());
    // Poses in the map's frame: close to those of one run over all the frames.
    let traj = more.trajectory();
    assert_eq!(traj.len(), seq.len(), "the loaded frames and the new ones");
    let whole: std::collections::BTreeMap<i64, dkslam_geom::Se3> = whole
        .trajectory()
        .into_iter()
        .filter_map(|(t, p)| Some((t, p?)))
        .collect();
    let mut worst = 0.0f64;
    for (t, p) in &traj[25..] {
        let (Some(p), Some(w)) = (p, whole.get(t)) else {
            continue;
        };
        worst = worst.max((p.translation - w.translation).norm());
    }
    let path_length = (whole.values().last().expect("pose").translation
        - whole.values().next().expect("pose").translation)
        .norm();
    eprintln!(
        "continued: {} keyframes -> {}, worst {worst:.4} against a path of {path_length:.4}",
        keyframes,
        more.map().num_keyframes()
    );
    assert!(
        worst < 0.1 * path_length.max(1e-3),
        "{worst} against a path of {path_length}"
    );
    // A map without keyframes is refused with a reason.
    let empty = dir.path().join("empty.dkmap");
    dkslam_map::Map::new().save(&empty).expect("save");
    let e = Slam::load_map(&empty, SlamConfig::default()).unwrap_err();
    assert!(e.to_string().contains("no keyframes"), "{e}");
}

#[cfg(feature = "rerun")]
#[test]
fn the_rerun_observer_writes_a_recording() {
    let seq = sequence(12);
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("run.rrd");
    let mut slam = Slam::new(SlamConfig::default(), seq.camera).expect("slam");
    slam.add_observer(Box::new(
        dkslam::RerunObserver::create(&path, &seq.camera, 1).expect("recording"),
    ));
    let textures = seq.textures();
    let mut renderer = seq.renderer(&textures);
    for i in 0..seq.len() {
        let image = seq.render_frame(&mut renderer, i);
        slam.process(&image, seq.timestamps_ns[i]).expect("frame");
    }
    drop(slam);
    // The images are 12 x 300 kB before the recording's compression (about 290 kB each for
    // rendered frames).
    let size = std::fs::metadata(&path).expect("file").len();
    assert!(size > 12 * 100_000, "{size} bytes");
    // A folder that does not exist is an error naming the file.
    let bad = dir.path().join("missing/run.rrd");
    let e = dkslam::RerunObserver::create(&bad, &seq.camera, 1).unwrap_err();
    assert!(e.to_string().contains("missing"), "{e}");
}

#[test]
fn a_bad_image_mid_run_is_refused_then_skipped_and_tracking_goes_on() {
    let seq = sequence(40);
    let bad = 25;
    let config = || SlamConfig {
        loop_closing: dkslam_loop::LoopConfig {
            enabled: false,
            ..Default::default()
        },
        ..SlamConfig::default()
    };
    let textures = seq.textures();
    let mut renderer = seq.renderer(&textures);
    let images: Vec<_> = (0..seq.len())
        .map(|i| seq.render_frame(&mut renderer, i))
        .collect();
    let ts = &seq.timestamps_ns;

    // Sync: the library refuses the bad image with a typed error and stays as it was.
    let mut slam = Slam::new(config(), seq.camera).unwrap();
    let mut outcomes = Vec::new();
    for (i, image) in images.iter().enumerate() {
        if i == bad {
            let small = image::GrayImage::new(10, 10);
            match slam.process(&small, ts[i]) {
                Err(SlamError::ImageSize { index, .. }) => assert_eq!(index, bad),
                other => panic!("{other:?}"),
            }
            assert_eq!(slam.frames(), bad, "the refused image took no index");
            outcomes.push(slam.skip_frame(ts[i], "unreadable").unwrap());
            continue;
        }
        outcomes.push(slam.process(image, ts[i]).unwrap());
    }
    let skipped = &outcomes[bad].report;
    assert_eq!(skipped.index, bad);
    assert!(matches!(
        &skipped.state,
        TrackingState::Lost(dkslam_track::LostReason::BadFrame { reason }) if reason == "unreadable"
    ));
    // Tracking goes on across the gap.
    assert!(outcomes[bad + 1..]
        .iter()
        .all(|o| o.report.state.is_tracked()));
    let trajectory = slam.trajectory();
    assert_eq!(trajectory.len(), seq.len(), "every frame keeps its place");
    assert_eq!(trajectory[bad], (ts[bad], None));
    // A skipped frame must still come in time order.
    assert!(matches!(
        slam.skip_frame(ts[bad], "again"),
        Err(SlamError::Timestamp { .. })
    ));

    // Async: the same frames give the same trajectory.
    let mut run = dkslam::AsyncSlam::new(config(), seq.camera).unwrap();
    for (i, image) in images.iter().enumerate() {
        if i == bad {
            run.skip_frame(ts[i], "unreadable").unwrap();
        } else {
            run.submit(image.clone(), ts[i]).unwrap();
        }
    }
    let (async_slam, _) = run.finish().unwrap();
    assert_eq!(async_slam.trajectory(), trajectory);
}

/// Every frame of a flood of `try_submit`s comes out once, in order; each dropped one (not
/// `taken`) says so, and each taken one has waited.
fn assert_flood_outcomes(outcomes: &[dkslam::FrameOutcome], taken: &[bool]) {
    assert_eq!(outcomes.len(), taken.len());
    for (i, o) in outcomes.iter().enumerate() {
        assert_eq!(o.report.index, i);
        let is_dropped = matches!(
            o.report.state,
            TrackingState::Lost(dkslam_track::LostReason::Dropped)
        );
        assert_eq!(is_dropped, !taken[i], "frame {i}");
        if taken[i] {
            assert!(o.latency > std::time::Duration::ZERO, "frame {i}");
        }
    }
}

#[test]
fn try_submit_drops_frames_when_the_pipeline_is_busy_and_says_so() {
    let seq = sequence(30);
    let textures = seq.textures();
    let mut renderer = seq.renderer(&textures);
    let images: Vec<_> = (0..seq.len())
        .map(|i| seq.render_frame(&mut renderer, i))
        .collect();
    let mut run = dkslam::AsyncSlam::new(SlamConfig::default(), seq.camera).unwrap();
    // A flood: every frame offered at once, as a camera faster than the machine would.
    let mut taken = Vec::new();
    for (i, image) in images.into_iter().enumerate() {
        taken.push(run.try_submit(image, seq.timestamps_ns[i]).unwrap());
    }
    assert_eq!(run.pending(), seq.len());
    let (slam, outcomes) = run.finish().unwrap();
    let dropped = taken.iter().filter(|t| !**t).count();
    assert!(
        dropped > 0,
        "30 frames at once into a queue of 2 must drop some"
    );
    assert!(taken[0], "an idle pipeline takes the first frame");
    assert_flood_outcomes(&outcomes, &taken);
    // Once a map exists, the frames after its first keep their places (dropped ones too).
    let trajectory = slam.trajectory();
    if let Some(first) = trajectory.first() {
        let from = seq
            .timestamps_ns
            .iter()
            .position(|t| *t == first.0)
            .unwrap();
        assert_eq!(trajectory.len(), seq.len() - from);
    }
}

#[test]
fn extraction_workers_take_the_frames_in_turn_and_give_the_sync_results() {
    let seq = sequence(40);
    let (sync, sync_out) = run(&seq);
    let mut config = SlamConfig::default();
    config.extractor.workers = 3;
    let mut slam = dkslam::AsyncSlam::new(config.clone(), seq.camera).expect("async");
    let textures = seq.textures();
    let mut renderer = seq.renderer(&textures);
    let mut outcomes = submit_all(&mut slam, &seq, &mut renderer);
    let (slam, rest) = slam.finish().expect("finish");
    outcomes.extend(rest);
    assert_eq!(outcomes.len(), seq.len());
    for (a, s) in outcomes.iter().zip(&sync_out) {
        assert_eq!(a.report.index, s.report.index);
        assert_eq!(a.report.world_from_cam, s.report.world_from_cam);
        assert_eq!(a.report.keyframe, s.report.keyframe);
    }
    assert_eq!(slam.trajectory(), sync.trajectory());
    assert_eq!(slam.map().num_landmarks(), sync.map().num_landmarks());

    // A flood into two workers: every frame comes out once, in order, dropped ones marked.
    config.extractor.workers = 2;
    let images: Vec<_> = (0..seq.len())
        .map(|i| seq.render_frame(&mut renderer, i))
        .collect();
    let mut flood = dkslam::AsyncSlam::new(config.clone(), seq.camera).expect("async");
    let mut taken = Vec::new();
    for (i, image) in images.into_iter().enumerate() {
        taken.push(flood.try_submit(image, seq.timestamps_ns[i]).unwrap());
    }
    let (_, outcomes) = flood.finish().unwrap();
    assert!(taken.iter().any(|t| !*t), "a flood must drop some");
    assert_flood_outcomes(&outcomes, &taken);

    config.extractor.workers = dkslam::MAX_EXTRACTION_WORKERS + 1;
    let e = dkslam::AsyncSlam::new(config, seq.camera).unwrap_err();
    assert!(e.to_string().contains("extractor.workers"), "{e}");
}
