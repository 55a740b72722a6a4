//! Tracks a rendered synthetic sequence with the ORB extractor and prints ATE (Sim(3)), the
//! share of tracked frames and the stage times.
//!
//! ```text
//! cargo run --release -p dkslam-track --example run_synthetic -- [--preset room-orbit]
//!     [--frames N] [--width 640 --height 480] [--keypoints 1000] [--coarse | --no-coarse] [--min-parallax DEG]
//!     [--config TRACKER.toml] [--speed S] [--loop] [--verbose]
//! ```

use std::time::Duration;

use dkslam_data::metrics::{associate, ate, Association};
use dkslam_data::synth::{Preset, Sequence, SequenceSpec};
use dkslam_data::trajectory::Trajectory;
use dkslam_features::{ExtractorConfig, OrbExtractor};
use dkslam_geom::AlignmentKind;
use dkslam_track::{Mapper, Tracker, TrackerConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut preset = Preset::RoomOrbit;
    let mut frames: Option<usize> = None;
    let (mut width, mut height) = (640u32, 480u32);
    let mut keypoints = 1000usize;
    let mut config = TrackerConfig::default();
    let mut verbose = false;
    let mut loop_closing = false;
    let mut speed = 1.0f64;
    let mut levels = 8usize;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--preset" => preset = args.next().ok_or("--preset NAME")?.parse()?,
            "--frames" => frames = Some(args.next().ok_or("--frames N")?.parse()?),
            "--width" => width = args.next().ok_or("--width W")?.parse()?,
            "--height" => height = args.next().ok_or("--height H")?.parse()?,
            "--keypoints" => keypoints = args.next().ok_or("--keypoints N")?.parse()?,
            "--coarse" => config.coarse_stage = true,
            "--no-coarse" => config.coarse_stage = false,
            "--min-parallax" => {
                config.init.two_view.min_parallax_deg =
                    args.next().ok_or("--min-parallax DEG")?.parse()?
            }
            "--config" => {
                let path = args.next().ok_or("--config FILE")?;
                let text = std::fs::read_to_string(&path)?;
                config = TrackerConfig::from_toml(&text, &path)?;
            }
            "--loop" => loop_closing = true,
            "--speed" => speed = args.next().ok_or("--speed S")?.parse()?,
            "--verbose" => verbose = true,
            "--levels" => levels = args.next().ok_or("--levels N")?.parse()?,
            other => return Err(format!("unknown argument {other}").into()),
        }
    }
    let mut spec = SequenceSpec::new(preset);
    spec.width = width;
    spec.height = height;
    spec.frames = frames;
    spec.texture_size = 512;
    spec.speed = speed;
    let seq = Sequence::new(&spec)?;
    let textures = seq.textures();
    let mut renderer = seq.renderer(&textures);
    let ex_config = ExtractorConfig {
        levels,
        max_keypoints: keypoints,
        threads: 1,
        ..Default::default()
    };
    let pyramid = dkslam_track::pyramid_of(&ex_config);
    let mut extractor = OrbExtractor::new(ex_config)?;
    let mut tracker = Tracker::new(config, seq.camera)?;
    let mut mapper = Mapper::new()?;
    let mut closer = dkslam_loop::LoopCloser::new(dkslam_loop::LoopConfig {
        enabled: loop_closing,
        ..Default::default()
    })?;
    let mut loops = 0usize;
    let truth_pairs: std::collections::BTreeSet<(usize, usize)> =
        seq.loop_pairs().into_iter().collect();
    let mut tracked = 0usize;
    let mut sums = [Duration::ZERO; 6];
    let mut counted = 0u32;
    let mut online: Vec<f64> = Vec::new();
    let mut prev: Option<(usize, dkslam_geom::Se3)> = None;
    for i in 0..seq.len() {
        let image = seq.render_frame(&mut renderer, i);
        let r = tracker.track_image(
            &mut mapper,
            &mut extractor,
            &image,
            seq.timestamps_ns[i],
            pyramid,
        )?;
        if r.state.is_tracked() {
            tracked += 1;
        }
        if let (Some(kf), true) = (r.keyframe, verbose) {
            let cov = mapper.map().covisible_keyframes(kf).unwrap_or_default();
            if let Some(old) = cov.iter().min_by_key(|c| c.0) {
                println!(
                    "frame {i}: keyframe {kf} oldest covisible {} (weight {})",
                    old.0, old.1
                );
            }
        }
        if let (Some(kf), Some(q)) = (r.mapped, r.loop_query.as_ref()) {
            let outcome = closer.process(tracker.map_mut(&mut mapper), kf, q)?;
            match &outcome {
                dkslam_loop::LoopOutcome::Closed(c) => {
                    tracker.map_corrected(&mut mapper, c.correction.scale);
                    loops += 1;
                    // Against the sequence's loop ground truth: the loop keyframe's frame
                    // must be one that frame i revisits.
                    let loop_frame = mapper.map().keyframe(c.loop_keyframe).and_then(|k| {
                        seq.timestamps_ns
                            .iter()
                            .position(|&t| t == k.timestamp_ns())
                    });
                    let truth = match loop_frame {
                        Some(f) if truth_pairs.contains(&(i, f)) => {
                            format!("frame {f}, a true revisit")
                        }
                        Some(f) => format!("frame {f}, NOT a revisit by the ground truth"),
                        None => "frame unknown".into(),
                    };
                    println!(
                        "frame {i}: loop {} -> {} ({truth}; matches {}, scale {:.3}, {:.0} ms)",
                        c.current,
                        c.loop_keyframe,
                        c.matches,
                        c.correction.scale,
                        c.timings.total().as_secs_f64() * 1e3
                    );
                }
                dkslam_loop::LoopOutcome::Rejected { candidates, .. } if verbose => {
                    for (k, why) in candidates {
                        println!("frame {i}: loop candidate {k} rejected: {why}");
                    }
                    if candidates.is_empty() {
                        println!("frame {i}: loop candidates all culled: {q:?}");
                    }
                }
                dkslam_loop::LoopOutcome::NoCandidate(reason) if verbose => {
                    println!("frame {i}: no loop candidate: {reason:?}");
                }
                _ => {}
            }
        }
        if let Some(p) = r.world_from_cam {
            if let Some((j, q)) = prev {
                let est = q.inverse().compose(&p);
                let gt = seq.poses[j].inverse().compose(&seq.poses[i]);
                online.push((est.rotation.inverse() * gt.rotation).angle().to_degrees());
            }
            prev = Some((i, p));
        }
        if verbose && matches!(r.state, dkslam_track::TrackingState::Initialised) {
            let kfs: Vec<_> = mapper.map().keyframes().collect();
            let (a, b) = (kfs[0], kfs[1]);
            let ia = seq
                .timestamps_ns
                .iter()
                .position(|&t| t == a.timestamp_ns())
                .unwrap_or(0);
            let gt_rel = seq.poses[ia].inverse().compose(&seq.poses[i]);
            let est_rel = a.world_from_cam().inverse().compose(b.world_from_cam());
            println!(
                "init frames {ia}->{i}: est t {:?} gt t {:?}, rot err {:.4} deg",
                est_rel.translation.normalize().as_slice(),
                gt_rel.translation.normalize().as_slice(),
                (est_rel.rotation.inverse() * gt_rel.rotation)
                    .angle()
                    .to_degrees()
            );
        }
        if matches!(r.state, dkslam_track::TrackingState::Ok) {
            let t = r.times;
            for (s, d) in
                sums.iter_mut()
                    .zip([t.extract, t.init, t.coarse, t.fine, t.local_map, t.keyframe])
            {
                *s += d;
            }
            counted += 1;
        }
        if verbose {
            println!(
                "{i:4} {:?} kp {} tracked {} kf {:?} map {} kf / {} lm",
                r.state,
                r.keypoints,
                r.tracked,
                r.keyframe.map(|k| k.0),
                mapper.map().num_keyframes(),
                mapper.map().num_landmarks()
            );
        }
    }
    online.sort_by(f64::total_cmp);
    if verbose && !online.is_empty() {
        println!(
            "online frame-to-frame rotation error deg: median {:.4} p90 {:.4}",
            online[online.len() / 2],
            online[online.len() * 9 / 10]
        );
    }
    let map = mapper.map();
    let est = Trajectory::from_frame_poses(map.trajectory());
    let gt = seq.ground_truth();
    let pairs = associate(&gt, &est, Association::by_timestamp(1_000_000)).unwrap_or_default();
    println!(
        "{preset} {width}x{height}, {} frames, coarse stage {}: tracked {tracked} ({:.1} %), {} keyframes, {} landmarks",
        seq.len(),
        config.coarse_stage,
        100.0 * tracked as f64 / seq.len() as f64,
        map.num_keyframes(),
        map.num_landmarks()
    );
    if pairs.len() >= 3 {
        let a = ate(&pairs, Some(AlignmentKind::Sim3))?;
        let length: f64 = seq
            .poses
            .windows(2)
            .map(|w| (w[1].translation - w[0].translation).norm())
            .sum();
        println!(
            "ATE Sim(3) rmse {:.4} m over {} poses (path {:.1} m), scale {:.3}",
            a.stats.rmse,
            pairs.len(),
            length,
            a.scale
        );
    }
    if verbose {
        let kf_est = Trajectory::from_se3(
            map.keyframe_trajectory()
                .into_iter()
                .enumerate()
                .map(|(i, (t, p))| (i as u64, Some(t), p)),
        );
        let kp = associate(&gt, &kf_est, Association::by_timestamp(1_000_000))?;
        if kp.len() >= 3 {
            let a = ate(&kp, Some(AlignmentKind::Sim3))?;
            let e: Vec<String> = a.errors.iter().map(|e| format!("{:.3}", e)).collect();
            println!(
                "keyframes: ATE {:.4} m over {}: {}",
                a.stats.rmse,
                kp.len(),
                e.join(" ")
            );
        }
    }
    if verbose {
        // Frame-to-frame rotation error (scale-free).
        let traj = map.trajectory();
        let mut errs = Vec::new();
        for w in traj.windows(2) {
            if let ((t0, Some(p0)), (t1, Some(p1))) = (w[0], w[1]) {
                let i0 = seq.timestamps_ns.iter().position(|&t| t == t0);
                let i1 = seq.timestamps_ns.iter().position(|&t| t == t1);
                if let (Some(i0), Some(i1)) = (i0, i1) {
                    let est = p0.inverse().compose(&p1);
                    let gt = seq.poses[i0].inverse().compose(&seq.poses[i1]);
                    errs.push((est.rotation.inverse() * gt.rotation).angle().to_degrees());
                }
            }
        }
        errs.sort_by(f64::total_cmp);
        if !errs.is_empty() {
            println!(
                "frame-to-frame rotation error deg: median {:.4} p90 {:.4} max {:.4}",
                errs[errs.len() / 2],
                errs[errs.len() * 9 / 10],
                errs[errs.len() - 1]
            );
        }
    }
    if verbose && pairs.len() >= 8 {
        for frac in [0.25, 0.5, 0.75] {
            let n = ((pairs.len() as f64) * frac) as usize;
            let sub = dkslam_data::metrics::PosePairs {
                gt: pairs.gt[..n].to_vec(),
                est: pairs.est[..n].to_vec(),
                gt_index: pairs.gt_index[..n].to_vec(),
                est_index: pairs.est_index[..n].to_vec(),
            };
            let a = ate(&sub, Some(AlignmentKind::Sim3))?;
            println!(
                "  first {n} poses: ATE {:.4} m, scale {:.3}",
                a.stats.rmse, a.scale
            );
            if frac == 0.25 {
                let e: Vec<String> = a.errors.iter().map(|e| format!("{:.3}", e)).collect();
                println!("    errors {}", e.join(" "));
            }
        }
    }
    if counted > 0 {
        let ms = |d: Duration| d.as_secs_f64() * 1e3 / f64::from(counted);
        println!(
            "mean ms per tracked frame: extract {:.2}, coarse {:.2}, fine {:.2}, local map {:.2}, keyframe {:.2}",
            ms(sums[0]),
            ms(sums[2]),
            ms(sums[3]),
            ms(sums[4]),
            ms(sums[5])
        );
    }
    if loop_closing {
        println!("loops closed: {loops}");
    }
    Ok(())
}
