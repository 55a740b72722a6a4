//! Criterion benchmarks of the SLAM-sized problems: local BA (10 keyframes, 2000 points, the
//! two oldest keyframes fixed as ORB-SLAM's fixed neighbours) and pose-only refinement (500
//! matches, 10 % outliers), plus one full solve of a synthetic 49/7776 BAL-model problem.
//!
//! `cargo bench -p dkslam-ba` (or `cargo xtask bench ba`, which also prints the BAL table).

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use dkslam_ba::synthetic::{generate, SyntheticModel, SyntheticSpec};
use dkslam_ba::{
    optimize_pose, solve, BaOptions, Intrinsics, PoseMatch, PoseOnlyOptions, RobustKernel,
};
use dkslam_geom::rng::SplitMix64;
use dkslam_geom::{Se3, Vector6};
use nalgebra::{Vector2, Vector3};

fn local_ba(c: &mut Criterion) {
    let mut s = generate(&SyntheticSpec {
        cameras: 10,
        points: 2000,
        seed: 3,
        ..Default::default()
    });
    s.problem.cameras[0].pose_fixed = true;
    s.problem.cameras[1].pose_fixed = true;
    let options = BaOptions {
        kernel: RobustKernel::Huber {
            delta: 5.991f64.sqrt(),
        },
        max_iterations: 10,
        threads: 2,
        ..Default::default()
    };
    let obs = s.problem.observations.len();
    let one = BaOptions {
        threads: 1,
        ..options
    };
    for (options, threads) in [(options, "2 threads"), (one, "1 thread")] {
        c.bench_function(
            &format!("local BA 10 kf / 2000 pts / {obs} obs, {threads}"),
            |b| {
                b.iter_batched(
                    || s.problem.clone(),
                    |mut p| solve(&mut p, &options).map(|r| r.final_cost),
                    BatchSize::LargeInput,
                )
            },
        );
    }
}

fn pose_only(c: &mut Criterion) {
    let mut rng = SplitMix64::new(11);
    let intr = Intrinsics::Pinhole {
        fx: 718.0,
        fy: 718.0,
        cx: 607.0,
        cy: 185.0,
    };
    let truth = Se3::exp(&Vector6::new(0.1, 0.0, 0.5, 0.02, -0.03, 0.01));
    let mut matches = Vec::new();
    while matches.len() < 500 {
        let pc = Vector3::new(
            rng.range(-10.0, 10.0),
            rng.range(-3.0, 3.0),
            rng.range(5.0, 40.0),
        );
        let Some(px) = dkslam_ba::project(&intr, &pc) else {
            continue;
        };
        let pixel = if rng.uniform() < 0.1 {
            px + Vector2::new(rng.range(-40.0, 40.0), rng.range(-40.0, 40.0))
        } else {
            px + Vector2::new(rng.normal(), rng.normal())
        };
        matches.push(PoseMatch {
            point_in_world: truth.inverse().transform_point(&pc),
            pixel,
            information: 1.0,
        });
    }
    let start = Se3::exp(&Vector6::new(0.05, -0.03, 0.1, 0.01, 0.0, -0.01)) * truth;
    let options = PoseOnlyOptions::default();
    c.bench_function("pose-only 500 matches (4 rounds x 10 iterations)", |b| {
        b.iter(|| optimize_pose(&intr, &start, &matches, &options).map(|r| r.num_inliers))
    });
}

fn full_solve(c: &mut Criterion) {
    let problem = generate(&SyntheticSpec {
        cameras: 49,
        points: 7776,
        model: SyntheticModel::Bal,
        seed: 42,
        ..Default::default()
    })
    .problem;
    let mut group = c.benchmark_group("synthetic BAL-model 49/7776");
    group.sample_size(10);
    for threads in [1, 2] {
        let options = BaOptions {
            threads,
            ..Default::default()
        };
        group.bench_function(format!("full solve, {threads} thread(s)"), |b| {
            b.iter_batched(
                || problem.clone(),
                |mut p| solve(&mut p, &options).map(|r| r.final_cost),
                BatchSize::LargeInput,
            )
        });
    }
    group.finish();
}

criterion_group!(benches, local_ba, pose_only, full_solve);
criterion_main!(benches);
