//! The tracker on rendered synthetic sequences: refusals with reasons on the degenerate ones,
//! initialisation and tracking with a bounded error on the room orbit.

use dkslam_data::metrics::{associate, ate, Association, AteResult};
use dkslam_data::synth::{Preset, Sequence, SequenceSpec};
use dkslam_data::trajectory::Trajectory;
use dkslam_features::{ExtractorConfig, OrbExtractor};
use dkslam_geom::AlignmentKind;
use dkslam_track::two_view::TwoViewFailure;
use dkslam_track::{FrameReport, InitStatus, Mapper, Tracker, TrackerConfig, TrackingState};

fn run(
    preset: Preset,
    width: u32,
    height: u32,
    frames: usize,
    keypoints: usize,
) -> (Sequence, Mapper, Vec<FrameReport>) {
    run_with(
        preset,
        width,
        height,
        frames,
        keypoints,
        TrackerConfig::default(),
    )
}

fn run_with(
    preset: Preset,
    width: u32,
    height: u32,
    frames: usize,
    keypoints: usize,
    config: TrackerConfig,
) -> (Sequence, Mapper, Vec<FrameReport>) {
    let seq = sequence(preset, width, height, frames);
    let mut tracker = Tracker::new(config, seq.camera).expect("tracker");
    let mut mapper = Mapper::new().expect("mapper");
    let mut reports = Vec::new();
    track_each(&seq, keypoints, &mut tracker, &mut mapper, |_, r, _, _| {
        reports.push(r)
    });
    (seq, mapper, reports)
}

/// Renders every frame of `seq`, tracks it with ORB (`keypoints`) and hands its report, with
/// the tracker and the mapper, to `each`.
fn track_each(
    seq: &Sequence,
    keypoints: usize,
    tracker: &mut Tracker,
    mapper: &mut Mapper,
    mut each: impl FnMut(usize, FrameReport, &mut Tracker, &mut Mapper),
) {
    let textures = seq.textures();
    let mut renderer = seq.renderer(&textures);
    let (mut extractor, pyramid) = orb(keypoints);
    for i in 0..seq.len() {
        let image = seq.render_frame(&mut renderer, i);
        let r = tracker
            .track_image(
                mapper,
                &mut extractor,
                &image,
                seq.timestamps_ns[i],
                pyramid,
            )
            .expect("track");
        each(i, r, tracker, mapper);
    }
}

/// The Sim(3)-aligned ATE of the map's trajectory against `gt`.
fn sim3_ate(gt: &Trajectory, map: &dkslam_map::Map, association: Association) -> AteResult {
    let est = Trajectory::from_frame_poses(map.trajectory());
    let pairs = associate(gt, &est, association).expect("associate");
    ate(&pairs, Some(AlignmentKind::Sim3)).expect("ate")
}

/// Asserts that at least 90 % of the frames from the initialisation on are tracked; returns
/// them.
fn tracked_after_init(reports: &[FrameReport]) -> &[FrameReport] {
    let init = reports
        .iter()
        .position(|r| matches!(r.state, TrackingState::Initialised))
        .expect("initialised");
    let after = &reports[init..];
    let tracked = after.iter().filter(|r| r.state.is_tracked()).count();
    assert!(
        tracked as f64 >= 0.9 * after.len() as f64,
        "{tracked} of {}",
        after.len()
    );
    after
}

/// A rendered sequence (textures of 256 texels).
fn sequence(preset: Preset, width: u32, height: u32, frames: usize) -> Sequence {
    let mut spec = SequenceSpec::new(preset);
    spec.width = width;
    spec.height = height;
    spec.frames = Some(frames);
    spec.texture_size = 256;
    Sequence::new(&spec).expect("sequence")
}

/// ORB with 8 levels and `keypoints` keypoints, one thread, and its pyramid.
fn orb(keypoints: usize) -> (OrbExtractor, dkslam_map::Pyramid) {
    let ex = ExtractorConfig {
        levels: 8,
        max_keypoints: keypoints,
        threads: 1,
        ..Default::default()
    };
    (
        OrbExtractor::new(ex).expect("orb"),
        dkslam_track::pyramid_of(&ex),
    )
}

#[test]
fn static_camera_and_pure_rotation_never_initialise() {
    for preset in [Preset::Static, Preset::PureRotation] {
        let (_, mapper, reports) = run(preset, 320, 240, 20, 500);
        assert!(mapper.map().is_empty(), "{preset}: a map was made");
        let mut rotation = 0;
        for r in &reports {
            match &r.state {
                TrackingState::NotInitialised(InitStatus::TwoView(
                    TwoViewFailure::PureRotation { .. },
                )) => rotation += 1,
                TrackingState::NotInitialised(_) => {}
                other => panic!("{preset} frame {}: {other:?}", r.index),
            }
            assert!(r.world_from_cam.is_none());
        }
        assert!(rotation > 0, "{preset}: never refused as a rotation");
    }
}

#[test]
fn textureless_corridor_reports_too_few_keypoints() {
    let (_, mapper, reports) = run(Preset::TexturelessCorridor, 320, 240, 10, 500);
    assert!(mapper.map().is_empty());
    assert!(reports.iter().any(|r| matches!(
        r.state,
        TrackingState::NotInitialised(InitStatus::TooFewKeypoints { .. })
    )));
}

#[test]
fn room_orbit_initialises_and_tracks() {
    let (seq, mapper, reports) = run(Preset::RoomOrbit, 640, 480, 60, 1000);
    let after = tracked_after_init(&reports);
    let init = reports.len() - after.len();
    assert!(init < 15, "initialised at frame {init}");
    let map = mapper.map();
    map.check().expect("map invariants");
    assert!(
        map.num_keyframes() >= 4,
        "{} keyframes",
        map.num_keyframes()
    );
    let a = sim3_ate(
        &seq.ground_truth(),
        map,
        Association::by_timestamp(1_000_000),
    );
    // Measured 0.062 m on this 2.3 m path (see docs/benchmarks.md); the bound catches a broken
    // tracker, not the target.
    assert!(a.stats.rmse < 0.12, "ATE {} m", a.stats.rmse);
}

/// Tracks the room orbit at 640x480 with frame `black` replaced by a black image; returns the
/// reports and the number of archived maps.
fn room_orbit_with_a_black_frame(config: TrackerConfig, black: usize) -> (Vec<FrameReport>, usize) {
    let (reports, mapper) = room_orbit_with_black_frames(config, &[black], black + 3);
    (reports, mapper.archived_maps().len())
}

/// Tracks `frames` frames of the room orbit at 640x480 with the frames `black` replaced by
/// black images; returns the reports and the mapper.
fn room_orbit_with_black_frames(
    config: TrackerConfig,
    black: &[usize],
    frames: usize,
) -> (Vec<FrameReport>, Mapper) {
    let seq = sequence(Preset::RoomOrbit, 640, 480, frames);
    let mut tracker = Tracker::new(config, seq.camera).expect("tracker");
    let mut mapper = Mapper::new().expect("mapper");
    let textures = seq.textures();
    let mut renderer = seq.renderer(&textures);
    let (mut extractor, pyramid) = orb(1000);
    let mut reports = Vec::new();
    for i in 0..seq.len() {
        let mut image = seq.render_frame(&mut renderer, i);
        if black.contains(&i) {
            image = image::GrayImage::new(image.width(), image.height());
        }
        let r = tracker
            .track_image(
                &mut mapper,
                &mut extractor,
                &image,
                seq.timestamps_ns[i],
                pyramid,
            )
            .expect("track");
        reports.push(r);
    }
    (reports, mapper)
}

#[test]
fn only_the_newest_maps_given_up_stay_whole_and_every_one_keeps_its_trajectory() {
    // Three black frames, each while the map is young, give up three maps.
    let black = [8, 20, 32];
    let run = |keep| {
        let config = TrackerConfig {
            archived_maps_kept_whole: keep,
            ..TrackerConfig::default()
        };
        room_orbit_with_black_frames(config, &black, 34)
    };
    let (reports_one, one) = run(1);
    let (reports_all, all) = run(usize::MAX);
    let outcome = |r: &FrameReport| (r.state.clone(), r.world_from_cam);
    assert!(
        reports_one
            .iter()
            .map(outcome)
            .eq(reports_all.iter().map(outcome)),
        "the bound changes no frame"
    );
    assert_eq!(one.archived_maps().len(), 3);
    assert_eq!(all.archived_maps().len(), 3);
    for (k, (a, b)) in one
        .archived_maps()
        .iter()
        .zip(all.archived_maps())
        .enumerate()
    {
        assert_eq!(a.map().is_some(), k == 2, "map {k} whole");
        let whole = b.map().expect("kept whole without a bound");
        assert_eq!(a.trajectory(), whole.trajectory().as_slice());
        assert_eq!(
            a.keyframe_trajectory(),
            whole.keyframe_trajectory().as_slice()
        );
        assert_eq!(a.num_keyframes(), whole.num_keyframes());
        assert_eq!(a.num_landmarks(), whole.num_landmarks());
        assert!(
            a.trajectory().iter().filter(|(_, p)| p.is_some()).count() >= 3,
            "map {k} tracked frames"
        );
    }
}

#[test]
fn a_map_lost_soon_after_initialisation_is_started_again_at_once() {
    // The room orbit initialises at frame 1-3 and has at most 5 keyframes by frame 8.
    let black = 8;
    let (reports, archived) = room_orbit_with_a_black_frame(TrackerConfig::default(), black);
    assert!(
        reports[..black].iter().any(|r| r.state.is_tracked()),
        "never initialised before the black frame"
    );
    assert!(
        matches!(reports[black].state, TrackingState::Lost(_)),
        "{:?}",
        reports[black].state
    );
    assert_eq!(archived, 1, "the young map is archived");
    assert!(
        matches!(reports[black + 1].state, TrackingState::NotInitialised(_)),
        "{:?}",
        reports[black + 1].state
    );
    // With the rule off, the map waits for relocalisation instead.
    let off = TrackerConfig {
        reset_young_map_keyframes: 0,
        ..TrackerConfig::default()
    };
    let (reports, archived) = room_orbit_with_a_black_frame(off, black);
    assert_eq!(archived, 0);
    assert!(
        !matches!(reports[black + 1].state, TrackingState::NotInitialised(_)),
        "{:?}",
        reports[black + 1].state
    );
}

#[test]
fn the_mapping_thread_maps_every_keyframe_once_and_keeps_every_frame() {
    let seq = sequence(Preset::RoomOrbit, 640, 480, 60);
    let mut tracker = Tracker::new(TrackerConfig::default(), seq.camera).expect("tracker");
    let mut mapper = Mapper::new().expect("mapper");
    tracker
        .set_mapping_thread(&mut mapper, true)
        .expect("thread");
    let (mut inserted, mut mapped) = (Vec::new(), Vec::new());
    let mut waited = 0;
    let mut tracked = 0;
    track_each(
        &seq,
        1000,
        &mut tracker,
        &mut mapper,
        |i, r, tracker, mapper| {
            tracked += usize::from(r.state.is_tracked());
            if let Some(k) = r.keyframe {
                // the two keyframes of the initial map are mapped in place, without loop results
                if !matches!(r.state, TrackingState::Initialised) {
                    inserted.push(k);
                }
            }
            match r.mapped {
                Some(k) if matches!(r.state, TrackingState::Initialised) => {
                    assert_eq!(r.keyframe, Some(k), "the initial map is mapped in place");
                }
                Some(k) => {
                    assert!(
                        r.loop_query.is_some(),
                        "keyframe {k} mapped without its BoW query"
                    );
                    mapped.push(k);
                }
                None => {}
            }
            if i % 7 == 0 && mapper.mapping_busy() {
                // `map_mut` waits for the map; the keyframe comes with the next report
                let _ = tracker.map_mut(mapper);
                assert!(!mapper.mapping_busy());
                waited += 1;
            }
        },
    );
    if let Some((k, q)) = tracker
        .poll_mapping(&mut mapper, true)
        .expect("last keyframe")
    {
        assert!(q.is_some());
        mapped.push(k);
    }
    assert!(!mapper.mapping_busy());
    assert!(inserted.len() >= 4, "{} keyframes", inserted.len());
    assert_eq!(mapped, inserted, "every keyframe mapped once, in order");
    assert!(tracked >= 50, "{tracked} of 60 frames tracked");
    let map = mapper.map();
    map.check().expect("map invariants after the map came back");
    let traj = map.trajectory();
    assert_eq!(
        traj.iter().map(|(t, _)| *t).collect::<Vec<_>>(),
        seq.timestamps_ns,
        "every frame in the trajectory once, in order (waited {waited} times)"
    );
    // The new landmarks come from triangulation on the thread: more than the two-view map.
    assert!(
        map.num_landmarks() > 300,
        "{} landmarks",
        map.num_landmarks()
    );
    let a = sim3_ate(&seq.ground_truth(), map, Association::default());
    // In place the same frames give 0.06 m; tracking against the snapshot costs some of it.
    assert!(a.stats.rmse < 0.2, "ATE {} m", a.stats.rmse);
    // Switching the thread off hands the map back for good; mapping goes on in place.
    tracker.set_mapping_thread(&mut mapper, false).expect("off");
    let map = mapper.into_map();
    map.check().expect("map invariants");
}

#[test]
fn coarse_stage_tracks_the_start_of_the_room_orbit() {
    let config = TrackerConfig {
        coarse_stage: true,
        ..Default::default()
    };
    let (_, mapper, reports) = run_with(Preset::RoomOrbit, 640, 480, 30, 1000, config);
    let after = tracked_after_init(&reports);
    // The stage ran on the tracked frames, and its report says what it did.
    assert!(after
        .iter()
        .skip(1)
        .any(|r| r.times.coarse > std::time::Duration::ZERO));
    assert!(after
        .iter()
        .skip(1)
        .filter(|r| r.state.is_tracked())
        .all(|r| r.coarse.is_some()));
    let coarse: Vec<&dkslam_track::CoarseReport> = after
        .iter()
        .skip(1)
        .filter_map(|r| r.coarse.as_ref())
        .collect();
    let used = coarse
        .iter()
        .filter(|c| c.verdict == dkslam_track::CoarseVerdict::Used)
        .count();
    assert!(
        used * 10 >= coarse.len() * 8,
        "used on {used} of {}",
        coarse.len()
    );
    // Where it was used, it lowered the photometric cost, and its pose is closer to the final
    // one than the constant-velocity prediction is (medians over the frames).
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let used: Vec<_> = coarse
        .iter()
        .filter(|c| c.verdict == dkslam_track::CoarseVerdict::Used)
        .collect();
    let lowered = used.iter().filter(|c| c.cost_after < c.cost_before).count();
    assert!(
        lowered * 10 >= used.len() * 8,
        "cost lowered on {lowered} of {}",
        used.len()
    );
    let err = median(
        used.iter()
            .map(|c| c.error.expect("tracked").translation)
            .collect(),
    );
    let pred = median(
        used.iter()
            .map(|c| c.prediction_error.expect("tracked").translation)
            .collect(),
    );
    assert!(err < pred, "stage {err} against prediction {pred}");
    mapper.map().check().expect("invariants");
}

#[test]
fn a_coarse_pose_that_fails_its_check_leaves_tracking_as_without_the_stage() {
    // No alignment lowers the cost by 99 %: every frame keeps the prediction, and the
    // trajectory is the one without the stage.
    let strict = TrackerConfig {
        coarse_stage: true,
        coarse: dkslam_track::CoarseParams {
            min_cost_reduction: 0.99,
            ..Default::default()
        },
        ..Default::default()
    };
    let (_, with, reports) = run_with(Preset::RoomOrbit, 640, 480, 20, 1000, strict);
    let (_, without, _) = run(Preset::RoomOrbit, 640, 480, 20, 1000);
    let verdicts: Vec<_> = reports
        .iter()
        .filter_map(|r| r.coarse.as_ref().map(|c| c.verdict))
        .collect();
    assert!(
        verdicts.len() > 10,
        "{} frames with the stage",
        verdicts.len()
    );
    assert!(verdicts
        .iter()
        .all(|v| *v != dkslam_track::CoarseVerdict::Used));
    assert!(verdicts.contains(&dkslam_track::CoarseVerdict::CostNotReduced));
    assert_eq!(with.map().trajectory(), without.map().trajectory());
}

#[test]
fn compared_on_inliers_the_prediction_wins_where_the_stage_pose_searches_too_narrowly() {
    // A 1 px window around the stage's pose finds fewer matches than the 7 px window around
    // the prediction: with `compare_inliers` the prediction's result is kept on those frames
    // (verdict `FewerInliers`), and tracking goes on as well as with the stage alone.
    let narrow = |compare_inliers| TrackerConfig {
        coarse_stage: true,
        coarse: dkslam_track::CoarseParams {
            radius_px: 1.0,
            compare_inliers,
            ..Default::default()
        },
        ..Default::default()
    };
    let (_, compared, reports) = run_with(Preset::RoomOrbit, 640, 480, 20, 1000, narrow(true));
    let (_, _, alone) = run_with(Preset::RoomOrbit, 640, 480, 20, 1000, narrow(false));
    let verdicts: Vec<_> = reports
        .iter()
        .filter_map(|r| r.coarse.as_ref().map(|c| c.verdict))
        .collect();
    let kept = verdicts
        .iter()
        .filter(|v| **v == dkslam_track::CoarseVerdict::FewerInliers)
        .count();
    assert!(
        kept * 2 >= verdicts.len() && !verdicts.is_empty(),
        "the prediction kept on {kept} of {} frames",
        verdicts.len()
    );
    let tracked =
        |r: &[dkslam_track::FrameReport]| r.iter().filter(|r| r.state.is_tracked()).count();
    assert!(
        tracked(&reports) >= tracked(&alone),
        "{} frames tracked compared, {} with the stage alone",
        tracked(&reports),
        tracked(&alone)
    );
    compared.map().check().expect("invariants");
}

#[test]
fn configuration_reads_toml_and_refuses_unknown_fields() {
    let defaults = TrackerConfig::default();
    let text = toml::to_string(&defaults).expect("serialise");
    let back = TrackerConfig::from_toml(&text, "defaults.toml").expect("parse");
    assert_eq!(back, defaults);
    let err =
        TrackerConfig::from_toml("version = 1\nradius = 3\n", "bad.toml").expect_err("unknown");
    assert!(
        err.to_string().contains("bad.toml") && err.to_string().contains("radius"),
        "{err}"
    );
    let err = TrackerConfig::from_toml("version = 7\n", "v.toml").expect_err("version");
    assert!(err.to_string().contains("version"), "{err}");
    let err = TrackerConfig::from_toml("[matching]\nratio = 1.5\n", "r.toml").expect_err("range");
    assert!(err.to_string().contains("matching.ratio"), "{err}");
}

#[test]
fn kitti_06_snippet_is_tracked_end_to_end_within_the_target() {
    use dkslam_data::{Dataset, KittiOdometry};
    // `../shared/data/kitti/06-first51`; its absence fails on CI and is said on stderr elsewhere.
    let Some(dir) = dkslam_data::testdata::shared_data_at("kitti/06-first51") else {
        return;
    };
    let ds = KittiOdometry::open(&dir).expect("KITTI 06 snippet");
    let (mut extractor, pyramid) = orb(2000);
    let mut tracker = Tracker::new(TrackerConfig::default(), *ds.camera()).expect("tracker");
    let mut mapper = Mapper::new().expect("mapper");
    let mut states = Vec::new();
    for f in ds.frames() {
        let image = f.load_gray().expect("image");
        states.push(
            tracker
                .track_image(&mut mapper, &mut extractor, &image, f.timestamp_ns, pyramid)
                .expect("track")
                .state,
        );
    }
    let init = states
        .iter()
        .position(|s| matches!(s, TrackingState::Initialised))
        .expect("initialised");
    assert!(init <= 5, "initialised at frame {init}");
    for (i, s) in states.iter().enumerate().skip(init) {
        assert!(s.is_tracked(), "frame {i}: {s:?}");
    }
    let map = mapper.map();
    map.check().expect("invariants");
    let gt = ds.ground_truth().expect("ground truth");
    let a = sim3_ate(gt, map, Association::by_timestamp(1_000_000));
    // The target (libviso2: 0.30 m); measured 0.145 m from frame 0, 0.02-0.15 m from
    // the other start frames 2, 4, ..., 20 (docs/benchmarks.md).
    assert!(a.stats.rmse <= 0.15, "ATE {} m", a.stats.rmse);
}
