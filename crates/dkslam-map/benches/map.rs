//! Criterion benchmarks of the map store on a synthetic map of 200 keyframes (1000 keypoints
//! each) and 40 000 landmarks: serialising and parsing (with the invariant check), the check
//! alone, the covisibility and local-map queries tracking makes per frame, a landmark insertion
//! and removal, and a local-BA export.
//!
//! `cargo bench -p dkslam-map` (or `cargo xtask bench map`, which first prints the memory and
//! save/load table of `examples/bench_map.rs` at 1000 keyframes and 200 000 landmarks).

use criterion::{criterion_group, criterion_main, Criterion};
use dkslam_map::synthetic::{synthetic_map, SyntheticMapSpec};
use dkslam_map::{BaExportOptions, BaSelection, KeyframeId, Map};
use nalgebra::Vector3;

fn bench(c: &mut Criterion) {
    let spec = SyntheticMapSpec {
        keyframes: 200,
        landmarks: 40_000,
        keypoints_per_keyframe: 1000,
        ..Default::default()
    };
    let map = synthetic_map(&spec).expect("synthetic map");
    let bytes = map.to_bytes();
    let mut group = c.benchmark_group("map 200 kf 40k landmarks");
    group.sample_size(20);
    group.bench_function("to_bytes", |b| b.iter(|| map.to_bytes().len()));
    group.bench_function("from_bytes (parse + check)", |b| {
        b.iter(|| Map::from_bytes(&bytes, "bench".as_ref()).map(|m| m.num_landmarks()))
    });
    group.bench_function("check", |b| b.iter(|| map.check().is_ok()));
    let k = KeyframeId(100);
    group.bench_function("covisible_keyframes", |b| {
        b.iter(|| map.covisible_keyframes(k).map(|v| v.len()))
    });
    group.bench_function("local_map (10 keyframes)", |b| {
        b.iter(|| map.local_map(k, 10).map(|l| l.landmarks.len()))
    });
    group.bench_function("export local BA", |b| {
        b.iter(|| {
            let sel = BaSelection::local(&map, k, 1).expect("local");
            map.export_ba(&sel, &BaExportOptions::default())
                .map(|e| e.problem.observations.len())
        })
    });
    let mut m = Map::from_bytes(&bytes, "bench".as_ref()).expect("copy");
    // Free keypoints of three neighbouring keyframes (the fillers after the observations).
    let free: Vec<(KeyframeId, u32)> = (100..103)
        .map(|i| {
            let id = KeyframeId(i);
            let slot = m
                .keyframe(id)
                .and_then(|kf| kf.landmarks().iter().rposition(|l| l.is_none()))
                .expect("a free keypoint");
            (id, slot as u32)
        })
        .collect();
    group.bench_function("add + remove a 3-view landmark", |b| {
        b.iter(|| {
            let l = m
                .add_landmark(Vector3::new(0.0, 0.0, 60.0), &free)
                .expect("add");
            m.remove_landmark(l).expect("remove");
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
