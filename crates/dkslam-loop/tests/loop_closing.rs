//! Loop closing on the drifted synthetic loop of `dkslam_loop::synthetic`: a camera circles
//! past a textured cylinder wall, the estimate drifts in rotation, translation and scale, and
//! the second lap re-observes the first lap's points under new landmark ids (as a tracker that
//! does not know it is back).

use dkslam_bow::{LoopResult, NoLoopReason};
use dkslam_loop::synthetic::{run_loop, run_loop_with, LoopMode, LoopRun, LoopSceneSpec};
use dkslam_loop::{LoopCloser, LoopConfig, LoopOutcome, Rejection};

fn spec(keyframes: usize, seed: u64) -> LoopSceneSpec {
    LoopSceneSpec {
        keyframes,
        seed,
        ..Default::default()
    }
}

#[test]
fn closes_the_loop_at_the_right_place_and_removes_the_drift() {
    let s = spec(80, 3);
    let off = LoopConfig {
        enabled: false,
        ..Default::default()
    };
    let no_loop = run_loop(&s, off).unwrap();
    let with_loop = run_loop(&s, LoopConfig::default()).unwrap();
    let (k, closure) = with_loop
        .outcomes
        .iter()
        .find_map(|(k, o, _)| o.closure().map(|c| (*k, c.clone())))
        .expect("no loop closed");
    // The loop keyframe shows the same place: the two cameras look within 36 degrees of each
    // other (the views then share most of their wall; 6 degrees per keyframe), and it is a
    // revisit, more than half a lap earlier.
    let per_lap = s.per_lap;
    let loop_index = with_loop
        .ids
        .iter()
        .position(|i| *i == closure.loop_keyframe)
        .unwrap();
    let d = (k % per_lap).abs_diff(loop_index % per_lap);
    let gap_deg = d.min(per_lap - d) * 360 / per_lap;
    assert!(
        k - loop_index > per_lap / 2 && gap_deg <= 36,
        "closed {k} with {loop_index}"
    );
    assert!(closure.gms_inliers >= 20 && closure.sim3_inliers >= 20 && closure.matches >= 40);
    assert!(closure.global_ba);
    with_loop.map.check().unwrap();
    assert_eq!(
        with_loop.map.loop_edges(closure.current).unwrap(),
        vec![closure.loop_keyframe]
    );
    // The same keyframes without loop closing against with it.
    let mut truncated = run_loop(
        &LoopSceneSpec {
            keyframes: with_loop.ids.len(),
            ..s
        },
        off,
    )
    .unwrap();
    truncated.ids.truncate(with_loop.ids.len());
    let before = truncated.ate(per_lap).unwrap();
    let after = with_loop.ate(per_lap).unwrap();
    eprintln!(
        "loop {k} -> {loop_index}: gms {} ransac {} sim3 {} matches {} fused {} connections {} \
         scale {:.4}; ATE {before:.3} m -> {after:.3} m; {:?}",
        closure.gms_inliers,
        closure.ransac_inliers,
        closure.sim3_inliers,
        closure.matches,
        closure.fused,
        closure.loop_connections,
        closure.correction.scale,
        closure.timings
    );
    assert!(after * 3.0 <= before, "ATE {before:.3} m -> {after:.3} m");
    // Without loop closing nothing is closed and the outcomes say so.
    assert!(no_loop
        .outcomes
        .iter()
        .all(|(_, o, _)| matches!(o, LoopOutcome::Disabled)));
}

#[test]
fn no_loop_before_the_revisit_and_rejections_are_typed() {
    let r = run_loop(&spec(45, 5), LoopConfig::default()).unwrap();
    assert!(r.outcomes.iter().all(|(_, o, _)| o.closure().is_none()));
    assert!(r
        .outcomes
        .iter()
        .any(|(_, o, _)| matches!(o, LoopOutcome::NoCandidate(_))));
    // A candidate of a different place (keyframe 10 for keyframe 40) fails verification.
    let v = dkslam_loop::verify(&r.map, r.ids[40], r.ids[10], &LoopConfig::default());
    assert!(
        matches!(
            v,
            Err(Rejection::TooFewGmsInliers { .. } | Rejection::TooFewLandmarkMatches { .. })
        ),
        "{v:?}"
    );
    // A covisible neighbour is not a loop.
    let mut closer = LoopCloser::new(LoopConfig::default()).unwrap();
    let mut map = r.map;
    let image = map.keyframe(r.ids[39]).unwrap().bow_image().unwrap();
    let fake = LoopResult::Loop(dkslam_bow::LoopCandidate {
        image,
        score: 0.5,
        island: (image, image),
        island_score: 0.5,
    });
    let o = closer.process(&mut map, r.ids[40], &fake).unwrap();
    assert!(
        matches!(&o, LoopOutcome::Rejected { candidates, .. } if candidates == &vec![(r.ids[39], Rejection::Covisible)]),
        "{o:?}"
    );
}

#[test]
fn the_same_input_gives_the_same_correction() {
    let a = run_loop(&spec(80, 11), LoopConfig::default()).unwrap();
    let b = run_loop(&spec(80, 11), LoopConfig::default()).unwrap();
    assert_eq!(a.map, b.map);
    let strip = |o: &LoopOutcome| match o {
        LoopOutcome::Closed(c) => Some((c.current, c.loop_keyframe, c.matches, c.fused)),
        _ => None,
    };
    let sa: Vec<_> = a.outcomes.iter().map(|(_, o, _)| strip(o)).collect();
    let sb: Vec<_> = b.outcomes.iter().map(|(_, o, _)| strip(o)).collect();
    assert_eq!(sa, sb);
    assert!(sa.iter().any(Option::is_some));
}

#[test]
fn a_loop_result_without_candidate_passes_the_reason_on() {
    let r = run_loop(&spec(3, 1), LoopConfig::default()).unwrap();
    let mut closer = LoopCloser::new(LoopConfig::default()).unwrap();
    let mut map = r.map;
    let reason = NoLoopReason::NoCandidate;
    let o = closer
        .process(&mut map, r.ids[2], &LoopResult::NoLoop(reason))
        .unwrap();
    assert_eq!(o, LoopOutcome::NoCandidate(reason));
}

/// The first closure of a run: the keyframe number at which it came out, the scene numbers of
/// its two keyframes, and the closure.
fn first_closure(r: &LoopRun) -> (usize, usize, usize, dkslam_loop::LoopClosure) {
    let (at, c) = r
        .outcomes
        .iter()
        .find_map(|(k, o, _)| o.closure().map(|c| (*k, c.clone())))
        .expect("no loop closed");
    let index = |id| {
        r.ids
            .iter()
            .position(|i| *i == id)
            .expect("a keyframe of the run")
    };
    (at, index(c.current), index(c.loop_keyframe), c)
}

#[test]
fn the_loop_thread_closes_the_loop_the_sync_mode_closes() {
    let s = spec(80, 3);
    let sync = run_loop(&s, LoopConfig::default()).unwrap();
    let thread = run_loop_with(&s, LoopConfig::default(), LoopMode::Thread { wait: true }).unwrap();
    let (_, sc, sl, _) = first_closure(&sync);
    let (at, tc, tl, c) = first_closure(&thread);
    // Waiting after every keyframe, the thread's loop is written back before the next one.
    assert_eq!((at, tc, tl), (sc, sc, sl));
    assert!(c.global_ba_deferred && c.global_ba && c.fused > 0 && c.loop_connections >= 1);
    thread.map.check().unwrap();
    assert_eq!(
        thread.map.loop_edges(c.current).unwrap(),
        vec![c.loop_keyframe]
    );
    let (a_sync, a_thread) = (sync.ate(s.per_lap).unwrap(), thread.ate(s.per_lap).unwrap());
    eprintln!(
        "loop {tc} -> {tl}: ATE sync {a_sync:.4} m, loop thread {a_thread:.4} m; {:?}",
        c.timings
    );
    // The fusion follows the graph on the thread, so the two differ a little.
    assert!(
        a_thread <= 1.5 * a_sync + 0.01,
        "sync {a_sync:.4}, thread {a_thread:.4}"
    );
}

#[test]
fn keyframes_made_while_the_loop_thread_works_follow_its_correction() {
    let s = spec(80, 3);
    let thread =
        run_loop_with(&s, LoopConfig::default(), LoopMode::Thread { wait: false }).unwrap();
    let (at, current, loop_index, c) = first_closure(&thread);
    eprintln!("loop {current} -> {loop_index} written back at keyframe {at}");
    let per_lap = s.per_lap;
    let d = (current % per_lap).abs_diff(loop_index % per_lap);
    assert!(current - loop_index > per_lap / 2 && d.min(per_lap - d) <= 6);
    assert!(at >= current && c.global_ba);
    thread.map.check().unwrap();
    // Every keyframe, those made after the loop's keyframe included, is corrected.
    let mut drifted = run_loop(
        &LoopSceneSpec {
            keyframes: thread.ids.len(),
            ..s
        },
        LoopConfig {
            enabled: false,
            ..Default::default()
        },
    )
    .unwrap();
    drifted.ids.truncate(thread.ids.len());
    let (before, after) = (drifted.ate(per_lap).unwrap(), thread.ate(per_lap).unwrap());
    eprintln!("ATE {before:.3} m -> {after:.3} m");
    assert!(after * 3.0 <= before, "ATE {before:.3} m -> {after:.3} m");
}

#[test]
fn a_correction_for_a_map_given_up_is_dropped_and_detection_goes_on() {
    // The map up to keyframe 56, which closes on keyframe 0 in the sync run.
    let off = LoopConfig {
        enabled: false,
        ..Default::default()
    };
    let r = run_loop(&spec(57, 3), off).unwrap();
    let mut map = r.map;
    let (current, old) = (r.ids[56], r.ids[0]);
    let image = map.keyframe(old).unwrap().bow_image().unwrap();
    let bow = LoopResult::Loop(dkslam_bow::LoopCandidate {
        image,
        score: 0.5,
        island: (image, image),
        island_score: 0.5,
    });
    let mut worker = dkslam_loop::LoopWorker::spawn(LoopConfig::default()).unwrap();
    // Verified on the thread, then its essential graph goes out: the worker is correcting.
    assert!(worker.submit(&map, 0, current, &bow).unwrap().is_none());
    let start = std::time::Instant::now();
    while !worker.correcting() {
        let out = worker.poll(&mut map, 0, false).unwrap();
        assert!(out.is_empty(), "{out:?}");
        assert!(start.elapsed().as_secs() < 60, "the loop never verified");
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    let before = map.to_bytes();
    // The tracker starts a new map (epoch 1) meanwhile: the correction is not written back.
    assert!(worker.submit(&map, 1, current, &bow).unwrap().is_none());
    assert!(!worker.correcting());
    let out = worker.poll(&mut map, 1, true).unwrap();
    // The keyframe submitted for the new map is verified (not left waiting) and closes.
    assert_eq!(out.len(), 1, "{out:?}");
    assert!(
        matches!(&out[0], LoopOutcome::Closed(c) if c.current == current && c.loop_keyframe == old)
    );
    assert_ne!(map.to_bytes(), before);
    assert_eq!(worker.closures(), &[(current, old)]);
    assert_eq!(worker.in_flight(), 0);
}
