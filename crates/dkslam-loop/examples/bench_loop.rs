//! Times loop closing on the synthetic loop of `dkslam_loop::synthetic`: detection and
//! verification per keyframe while the map grows, and the correction when the loop closes.
//!
//! ```text
//! cargo run --release -p dkslam-loop --example bench_loop -- [--per-lap 190] [--keyframes 240] [--seed 3]
//! ```

use std::time::Duration;

use dkslam_loop::synthetic::{run_loop, LoopSceneSpec};
use dkslam_loop::{LoopConfig, LoopOutcome};

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut spec = LoopSceneSpec {
        per_lap: 190,
        keyframes: 240,
        ..Default::default()
    };
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().ok_or(format!("{a} needs a value"));
        match a.as_str() {
            "--per-lap" => spec.per_lap = value()?.parse()?,
            "--keyframes" => spec.keyframes = value()?.parse()?,
            "--seed" => spec.seed = value()?.parse()?,
            other => return Err(format!("unknown argument {other}").into()),
        }
    }
    let run = run_loop(&spec, LoopConfig::default())?;
    let mut plain: Vec<f64> = Vec::new();
    let mut rejected: Vec<f64> = Vec::new();
    for (_, o, t) in &run.outcomes {
        match o {
            LoopOutcome::Rejected { .. } => rejected.push(ms(*t)),
            LoopOutcome::NoCandidate(_) => plain.push(ms(*t)),
            _ => {}
        }
    }
    let stats = |v: &[f64]| {
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        if s.is_empty() {
            return "-".to_string();
        }
        format!(
            "{} keyframes, mean {:.3} ms, max {:.3} ms",
            s.len(),
            s.iter().sum::<f64>() / s.len() as f64,
            s[s.len() - 1]
        )
    };
    println!(
        "synthetic loop: {} keyframes per lap, {} keyframes run, {} landmarks at the end",
        spec.per_lap,
        run.outcomes.len(),
        run.map.num_landmarks()
    );
    println!("no BoW candidate: {}", stats(&plain));
    println!("candidates verified and rejected: {}", stats(&rejected));
    let off = LoopConfig {
        enabled: false,
        ..Default::default()
    };
    let baseline = run_loop(
        &LoopSceneSpec {
            keyframes: run.ids.len(),
            ..spec
        },
        off,
    )?;
    match run
        .outcomes
        .iter()
        .find_map(|(k, o, t)| o.closure().map(|c| (k, c, t)))
    {
        Some((k, c, t)) => {
            let loop_index = run
                .ids
                .iter()
                .position(|i| *i == c.loop_keyframe)
                .unwrap_or(0);
            println!(
                "loop closed at keyframe {k} with keyframe {loop_index}: GMS {} RANSAC {} Sim(3) {} matches {} fused {} loop connections {} scale correction {:.4}",
                c.gms_inliers, c.ransac_inliers, c.sim3_inliers, c.matches, c.fused, c.loop_connections, c.correction.scale
            );
            println!(
                "  {} keyframes in the essential graph ({} edges); ms: detect {:.3} verify {:.2} correct {:.2} essential graph {:.1} global BA {:.1}, total {:.1} (process {:.1})",
                c.essential_keyframes,
                c.essential_edges,
                ms(c.timings.detect),
                ms(c.timings.verify),
                ms(c.timings.correct),
                ms(c.timings.essential_graph),
                ms(c.timings.global_ba),
                ms(c.timings.total()),
                ms(*t)
            );
            println!(
                "  keyframe ATE (Sim(3)): {:.3} m without loop closing, {:.3} m with",
                baseline.ate(spec.per_lap).unwrap_or(f64::NAN),
                run.ate(spec.per_lap).unwrap_or(f64::NAN)
            );
        }
        None => {
            println!("no loop closed; the last rejections:");
            for (k, o, _) in run.outcomes.iter().rev().take(5) {
                if let LoopOutcome::Rejected { candidates, .. } = o {
                    for (c, why) in candidates {
                        println!("  keyframe {k}: candidate {c}: {why}");
                    }
                }
            }
        }
    }
    Ok(())
}
