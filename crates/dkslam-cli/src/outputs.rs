//! Output files of `dkslam run` beside the main trajectory: the trajectories in the form the
//! writers take, and those of the maps given up during the run.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result};
use dkslam_data::trajectory::{write_trajectory, Trajectory, TrajectoryFormat};
use dkslam_geom::Se3;

/// A trajectory with the input frame indices as its frame numbers (written as the index column
/// of the KITTI format, which kitti-odom-eval and evo accept).
pub(crate) fn to_trajectory(poses: &[(u64, i64, Se3)]) -> Trajectory {
    let mut t = Trajectory::from_se3(poses.iter().map(|&(i, t, p)| (i, Some(t), p)));
    t.explicit_frames = true;
    t
}

/// The posed frames of a map's trajectory (`(timestamp, pose)` pairs) with their input frame
/// indices; frames without a pose, or not among the inputs, are left out.
pub(crate) fn indexed_poses(
    trajectory: impl IntoIterator<Item = (i64, Option<Se3>)>,
    index_of: &BTreeMap<i64, u64>,
) -> Vec<(u64, i64, Se3)> {
    trajectory
        .into_iter()
        .filter_map(|(t, p)| Some((*index_of.get(&t)?, t, p?)))
        .collect()
}

/// Writes `earlier_maps/map_NNN_trajectory_tum.txt` for each map given up during the run that
/// holds a tracked frame, in its own coordinate frame and scale, so that no tracked frame is
/// left out of the outputs; files of an earlier run in that folder go first. Returns the
/// frames of each map, in order.
pub(crate) fn write_earlier_maps(
    out: &Path,
    maps: &[dkslam::ArchivedMap],
    index_of: &BTreeMap<i64, u64>,
) -> Result<Vec<usize>> {
    let dir = out.join("earlier_maps");
    if let Ok(old) = std::fs::read_dir(&dir) {
        for f in old.flatten() {
            let name = f.file_name().to_string_lossy().into_owned();
            if name.starts_with("map_") && name.ends_with("_trajectory_tum.txt") {
                std::fs::remove_file(f.path())
                    .with_context(|| format!("removing {}", f.path().display()))?;
            }
        }
    }
    let mut frames = Vec::with_capacity(maps.len());
    for (k, map) in maps.iter().enumerate() {
        let poses = indexed_poses(map.trajectory().iter().copied(), index_of);
        frames.push(poses.len());
        if poses.is_empty() {
            continue;
        }
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        write_trajectory(
            &dir.join(format!("map_{k:03}_trajectory_tum.txt")),
            &to_trajectory(&poses),
            TrajectoryFormat::Tum,
        )?;
    }
    Ok(frames)
}

/// What the BoW databases' upkeep cost over the run, every map given up and the final one
/// together (`bow_upkeep` of `summary.json`).
pub(crate) fn bow_upkeep_json(slam: &dkslam::Slam) -> serde_json::Value {
    let mut all: Vec<dkslam_map::UpkeepTimes> = slam
        .archived_maps()
        .iter()
        .filter_map(dkslam::ArchivedMap::bow_upkeep)
        .collect();
    all.extend(slam.map().bow().map(|b| b.index().upkeep_times()));
    let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
    serde_json::json!({
        "trees_built": all.iter().map(|u| u.trees_built).sum::<u32>(),
        "foreground_ms": ms(all.iter().map(|u| u.foreground).sum()),
        "longest_foreground_ms": ms(all.iter().map(|u| u.longest_foreground).max().unwrap_or_default()),
        "background_ms": ms(all.iter().map(|u| u.background).sum()),
    })
}

/// The columns of `coarse.csv`: one row per frame the coarse stage ran on. Rotations in
/// degrees, translations in map units; `error` is the stage's pose against the final one,
/// `pred_error` the constant-velocity prediction's, `motion` the final pose against the last
/// frame's (empty when the frame was not tracked or the stage gave no pose).
pub(crate) const COARSE_CSV_HEADER: &str = "frame,state,verdict,points,patches,iterations,cost_before,cost_after,gain,bias,from_pred_rot_deg,from_pred_trans,error_rot_deg,error_trans,pred_error_rot_deg,pred_error_trans,motion_rot_deg,motion_trans";

/// One row of `coarse.csv`.
pub(crate) fn coarse_csv_row(frame: usize, state: &str, c: &dkslam_track::CoarseReport) -> String {
    let pair = |d: Option<dkslam_track::PoseDifference>| match d {
        Some(d) => format!("{:.4},{:.5}", d.rotation_deg, d.translation),
        None => ",".to_string(),
    };
    format!(
        "{frame},{state},{},{},{},{},{:.6},{:.6},{:.4},{:.4},{},{},{},{}",
        c.verdict.name(),
        c.points,
        c.patches,
        c.iterations,
        c.cost_before,
        c.cost_after,
        c.gain,
        c.bias,
        pair(Some(c.from_prediction)),
        pair(c.error),
        pair(c.prediction_error),
        pair(c.motion)
    )
}
