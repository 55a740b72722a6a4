//! The table behind `cargo xtask bench ba`: BAL and synthetic problems with 1 and 2 threads,
//! and the pose graphs of `../shared/data/posegraph`.
//!
//! ```text
//! cargo run --release -p dkslam-ba --example bench_ba -- [--data ../shared/data] [--repeat 3]
//! ```

use std::path::PathBuf;
use std::time::Duration;

use dkslam_ba::synthetic::{generate, SyntheticModel, SyntheticSpec};
use dkslam_ba::{io, solve, BaOptions, BaProblem, BaReport, PoseGraphOptions};

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// The initial and final cost columns.
fn costs(initial: f64, last: f64) -> String {
    format!("{initial:.6e} | {last:.6e}")
}

/// The iterations column: all of them, the successful ones in brackets.
fn iterations(all: usize, successful: usize) -> String {
    format!("{all} ({successful})")
}

fn solve_once(name: &str, problem: &BaProblem, threads: usize) -> (BaReport, BaProblem) {
    let mut p = problem.clone();
    let options = BaOptions {
        threads,
        ..Default::default()
    };
    match solve(&mut p, &options) {
        Ok(r) => (r, p),
        Err(e) => {
            eprintln!("{name}: {e}");
            std::process::exit(1);
        }
    }
}

/// Best of `repeat` runs with 1 and with 2 threads, interleaved (the machine is shared, so
/// slow phases hit both settings alike); also whether both give bit-identical results.
fn run_pair(name: &str, problem: &BaProblem, repeat: usize) -> (BaReport, BaReport, bool) {
    let mut best: [Option<(BaReport, BaProblem)>; 2] = [None, None];
    for _ in 0..repeat {
        for (k, threads) in [1, 2].into_iter().enumerate() {
            let r = solve_once(name, problem, threads);
            if best[k]
                .as_ref()
                .is_none_or(|b| r.0.timings.total < b.0.timings.total)
            {
                best[k] = Some(r);
            }
        }
    }
    let [Some(one), Some(two)] = best else {
        std::process::exit(1);
    };
    let identical = one.1 == two.1 && one.0.final_cost.to_bits() == two.0.final_cost.to_bits();
    (one.0, two.0, identical)
}

fn print_row(name: &str, problem: &BaProblem, threads: usize, r: &BaReport) {
    let t = &r.timings;
    println!(
        "| {name} | {}/{}/{} | {threads} | {} | {} | {:?} | {:.1} | {:.2} | {:.2} / {:.2} / {:.2} / {:.2} / {:.2} | {} |",
        problem.cameras.len(),
        problem.points.len(),
        problem.observations.len(),
        costs(r.initial_cost, r.final_cost),
        iterations(r.iterations, r.successful_iterations),
        r.termination,
        ms(t.total),
        ms(r.time_per_iteration()),
        ms(t.linearize),
        ms(t.schur),
        ms(t.factorize),
        ms(t.back_substitute),
        ms(t.evaluate),
        if r.supernodal { "supernodal" } else { "simplicial" },
    );
}

fn main() {
    let mut data = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data"));
    let mut repeat = 3;
    let mut export: Option<PathBuf> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--data" => data = args.next().map(PathBuf::from).unwrap_or(data),
            "--repeat" => repeat = args.next().and_then(|v| v.parse().ok()).unwrap_or(repeat),
            "--export" => export = args.next().map(PathBuf::from),
            other => {
                eprintln!("unknown argument `{other}` (use --data DIR, --repeat N, --export DIR)");
                std::process::exit(2);
            }
        }
    }
    println!("Bundle adjustment (best of {repeat}; LM defaults: max 50 iterations, function tolerance 1e-6)\n");
    println!("| problem | cams/points/obs | threads | initial cost | final cost | iterations (accepted) | termination | wall ms | ms/iteration | linearize / schur / factorize / back-subst / evaluate ms | Cholesky |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    let mut problems: Vec<(String, BaProblem)> = Vec::new();
    let bal = data.join("bal/problem-49-7776-pre.txt");
    match io::read_bal(&bal) {
        Ok(p) => problems.push(("BAL problem-49-7776-pre".into(), p)),
        Err(e) => eprintln!("skipping the BAL file: {e}"),
    }
    for (cams, pts, track) in [(16, 22106, 3.8), (21, 11315, 3.2), (49, 7776, 4.1)] {
        let spec = SyntheticSpec {
            cameras: cams,
            points: pts,
            mean_track_length: track,
            model: SyntheticModel::Bal,
            seed: 42,
            ..Default::default()
        };
        let problem = generate(&spec).problem;
        if let Some(dir) = &export {
            let path = dir.join(format!("synthetic-{cams}-{pts}.txt"));
            let written = std::fs::create_dir_all(dir)
                .map_err(|e| e.to_string())
                .and_then(|_| io::write_bal(&problem, &path).map_err(|e| e.to_string()));
            if let Err(e) = written {
                eprintln!("cannot export {}: {e}", path.display());
                std::process::exit(1);
            }
            println!("wrote {}", path.display());
        }
        problems.push((format!("synthetic BAL-model {cams}/{pts}"), problem));
    }
    if export.is_some() {
        return;
    }
    {
        // The SLAM's local BA: pinhole, 10 keyframes, 2000 points, the two oldest fixed.
        let mut local = generate(&SyntheticSpec {
            cameras: 10,
            points: 2000,
            seed: 3,
            ..Default::default()
        })
        .problem;
        local.cameras[0].pose_fixed = true;
        local.cameras[1].pose_fixed = true;
        problems.push(("local BA (pinhole, 2 fixed)".into(), local));
    }
    for (name, p) in &problems {
        let (one, two, identical) = run_pair(name, p, repeat);
        print_row(name, p, 1, &one);
        print_row(name, p, 2, &two);
        println!(
            "| {name}: 2-thread speed-up | | | | | | bit-identical: {} | {:.2}x | {:.2}x | | |",
            if identical { "yes" } else { "NO" },
            one.timings.total.as_secs_f64() / two.timings.total.as_secs_f64(),
            one.time_per_iteration().as_secs_f64() / two.time_per_iteration().as_secs_f64()
        );
    }

    // How well this machine runs two threads right now: a trivially parallel floating-point
    // loop, timed like the solves (interleaved, best of `repeat`).
    let kernel = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .ok()?;
        let t = std::time::Instant::now();
        let v: f64 = pool.install(|| {
            use rayon::prelude::*;
            (0..20_000_000usize)
                .into_par_iter()
                .with_min_len(10_000)
                .map(|i| ((i as f64) * 1e-7).sin().abs().sqrt())
                .sum()
        });
        Some((t.elapsed(), v))
    };
    let mut best = [Duration::MAX; 2];
    for _ in 0..repeat {
        for (k, threads) in [1, 2].into_iter().enumerate() {
            if let Some((d, _)) = kernel(threads) {
                best[k] = best[k].min(d);
            }
        }
    }
    println!(
        "\nMachine reference (trivially parallel loop, best of {repeat}): 1 thread {:.1} ms, 2 threads {:.1} ms, speed-up {:.2}x",
        ms(best[0]),
        ms(best[1]),
        best[0].as_secs_f64() / best[1].as_secs_f64()
    );

    println!("\nPose graphs (SE(3), LM defaults: max 100 iterations, function tolerance 1e-9)\n");
    println!("| graph | nodes/edges | initial cost | final cost | cost at ground truth | iterations | termination | wall ms |");
    println!("|---|---|---|---|---|---|---|---|");
    let truth = io::read_pose_graph(&data.join("posegraph/gtsam_sphere2500_groundtruth.txt")).ok();
    for file in [
        "gtsam_sphere2500.txt",
        "slambook_3D_parking-garage.g2o",
        "slambook_3D_sphere_bignoise_vertex3.g2o",
        "slambook_3D_torus3D.g2o",
        "slambook_3D_cubicle.g2o",
    ] {
        let loaded = match io::read_pose_graph(&data.join("posegraph").join(file)) {
            Ok(g) => g,
            Err(e) => {
                eprintln!("skipping {file}: {e}");
                continue;
            }
        };
        let truth_cost = match (&truth, file) {
            (Some(t), "gtsam_sphere2500.txt") => {
                let mut g = loaded.graph.clone();
                g.nodes = t.graph.nodes.clone();
                format!("{:.6e}", g.cost())
            }
            _ => "-".into(),
        };
        let mut g = loaded.graph.clone();
        match g.optimize(&PoseGraphOptions::default()) {
            Ok(r) => println!(
                "| {file} | {}/{} | {} | {truth_cost} | {} | {:?} | {:.1} |",
                g.nodes.len(),
                g.edges.len(),
                costs(r.initial_cost, r.final_cost),
                iterations(r.iterations, r.successful_iterations),
                r.termination,
                ms(r.total_time)
            ),
            Err(e) => eprintln!("{file}: {e}"),
        }
    }
}
