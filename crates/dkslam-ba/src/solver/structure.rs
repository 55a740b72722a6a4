//! The sparsity structure of the reduced camera system (which camera pairs share points, where each term goes) and the gauge that fixes the first pose and the scale.

use super::*;

/// One term `S[slot] -= Y_a W_b^T` of the reduced camera system (observation positions).
#[derive(Clone, Copy)]
pub(super) struct Term {
    pub(super) a: u32,
    pub(super) b: u32,
    pub(super) slot: u32,
}

/// Everything about the structure that stays the same for the whole solve.
///
/// Observations are kept internally in point-major order (`order[pos]` is the problem's
/// observation index), so that a point's observations are contiguous and the Schur complement
/// streams through memory.
pub(super) struct Structure {
    /// observations in internal order
    pub(super) obs: Vec<Observation>,
    /// reduced index of each camera, if variable
    pub(super) cam_var: Vec<Option<usize>>,
    /// problem camera of each reduced camera
    pub(super) var_cams: Vec<usize>,
    /// dimensions of each variable camera held at zero (fixed pose or fixed intrinsics)
    pub(super) locked: Vec<[bool; 9]>,
    /// variable index of each point, if variable
    pub(super) pt_var: Vec<Option<usize>>,
    pub(super) var_pts: Vec<usize>,
    /// observations (positions) of variable point p: point_offsets[p]..point_offsets[p + 1]
    pub(super) point_offsets: Vec<usize>,
    /// observations (positions) of each variable camera
    pub(super) obs_of_cam: Groups,
    /// blocks (i >= j) of the reduced system
    pub(super) blocks: Vec<(usize, usize)>,
    /// terms of block `slot`: term_offsets[slot]..term_offsets[slot + 1], in point order
    pub(super) term_offsets: Vec<usize>,
    pub(super) terms: Vec<Term>,
}

pub(super) fn build_structure<const CD: usize>(
    problem: &BaProblem,
    pose_fixed: &[bool],
) -> Structure {
    let mut cam_var = vec![None; problem.cameras.len()];
    let mut var_cams = Vec::new();
    let mut locked = Vec::new();
    let mut observed_cam = vec![false; problem.cameras.len()];
    let mut observed_pt = vec![false; problem.points.len()];
    for o in &problem.observations {
        observed_cam[o.camera.0] = true;
        observed_pt[o.point.0] = true;
    }
    for (i, c) in problem.cameras.iter().enumerate() {
        let mut lock = [true; 9];
        if !pose_fixed[i] {
            lock[..6].fill(false);
        }
        if CD == 9 && matches!(c.intrinsics, Intrinsics::Bal { .. }) && !c.intrinsics_fixed {
            lock[6..9].fill(false);
        }
        if observed_cam[i] && lock[..CD].iter().any(|l| !l) {
            cam_var[i] = Some(var_cams.len());
            var_cams.push(i);
            locked.push(lock);
        }
    }
    let mut pt_var = vec![None; problem.points.len()];
    let mut var_pts = Vec::new();
    for (i, p) in problem.points.iter().enumerate() {
        if !p.fixed && observed_pt[i] {
            pt_var[i] = Some(var_pts.len());
            var_pts.push(i);
        }
    }
    // Point-major order: variable points first (in order), then the rest; by camera within.
    let mut order: Vec<usize> = (0..problem.observations.len()).collect();
    let key = |k: usize| {
        let o = &problem.observations[k];
        (
            pt_var[o.point.0].unwrap_or(usize::MAX),
            o.point.0,
            o.camera.0,
            k,
        )
    };
    order.par_sort_unstable_by_key(|&k| key(k));
    let obs: Vec<Observation> = order.iter().map(|&k| problem.observations[k]).collect();
    let mut point_offsets = vec![0usize; var_pts.len() + 1];
    for o in &obs {
        if let Some(p) = pt_var[o.point.0] {
            point_offsets[p + 1] += 1;
        }
    }
    for p in 0..var_pts.len() {
        point_offsets[p + 1] += point_offsets[p];
    }
    let obs_of_cam = Groups::new(
        var_cams.len(),
        obs.iter()
            .enumerate()
            .filter_map(|(k, o)| cam_var[o.camera.0].map(|c| (c, k))),
    );
    // Blocks: every diagonal and every camera pair sharing a variable point.
    let pairs_of = |p: usize| {
        let range = point_offsets[p]..point_offsets[p + 1];
        let mut out = Vec::new();
        for a in range.clone() {
            let Some(ca) = cam_var[obs[a].camera.0] else {
                continue;
            };
            for b in range.clone() {
                let Some(cb) = cam_var[obs[b].camera.0] else {
                    continue;
                };
                if ca >= cb {
                    out.push((ca, cb, a, b));
                }
            }
        }
        out
    };
    let per_point: Vec<Vec<(usize, usize, usize, usize)>> =
        (0..var_pts.len()).into_par_iter().map(pairs_of).collect();
    let mut blocks: Vec<(usize, usize)> = (0..var_cams.len()).map(|c| (c, c)).collect();
    for list in &per_point {
        blocks.extend(list.iter().map(|&(ca, cb, _, _)| (ca, cb)));
    }
    blocks.par_sort_unstable();
    blocks.dedup();
    let mut terms = Vec::new();
    for list in &per_point {
        for &(ca, cb, a, b) in list {
            let slot = blocks.binary_search(&(ca, cb)).unwrap_or(0);
            terms.push(Term {
                a: a as u32,
                b: b as u32,
                slot: slot as u32,
            });
        }
    }
    // Group by block, keeping point order within a block (positions increase): each block
    // streams through the point-major Y and W arrays.
    terms.par_sort_by_key(|t| (t.slot, t.a, t.b));
    let mut term_offsets = vec![0usize; blocks.len() + 1];
    for t in &terms {
        term_offsets[t.slot as usize + 1] += 1;
    }
    for k in 0..blocks.len() {
        term_offsets[k + 1] += term_offsets[k];
    }
    Structure {
        obs,
        cam_var,
        var_cams,
        locked,
        pt_var,
        var_pts,
        point_offsets,
        obs_of_cam,
        blocks,
        term_offsets,
        terms,
    }
}

/// Applies the gauge to the fixed flags; returns the scale anchor (camera a fixed, camera b
/// whose distance to a is held) for [`Gauge::FixFirstPoseAndScale`].
pub(super) fn apply_gauge(
    problem: &BaProblem,
    gauge: Gauge,
    pose_fixed: &mut [bool],
) -> Result<Option<(usize, usize, f64)>> {
    let need = |n: usize| {
        if problem.cameras.len() < n {
            Err(BaError::InvalidProblem(format!(
                "gauge {gauge:?} needs at least {n} cameras, the problem has {}",
                problem.cameras.len()
            )))
        } else {
            Ok(())
        }
    };
    match gauge {
        Gauge::AsMarked => Ok(None),
        Gauge::AsMarkedHoldScale => {
            let fixed = pose_fixed.iter().filter(|&&f| f).count();
            let scale_free = problem.cameras.len() >= 2
                && !problem.points.iter().any(|p| p.fixed)
                && (fixed == 0 || (fixed == 1 && pose_fixed[0]));
            if !scale_free {
                return Ok(None);
            }
            // No baseline to hold: leave the scale to the damping, as AsMarked does.
            let Some(d) = first_baseline(problem) else {
                return Ok(None);
            };
            pose_fixed[0] = true;
            Ok(Some((0, 1, d)))
        }
        Gauge::FixFirstPose => {
            need(1)?;
            pose_fixed[0] = true;
            Ok(None)
        }
        Gauge::FixFirstTwoPoses => {
            need(2)?;
            pose_fixed[0] = true;
            pose_fixed[1] = true;
            Ok(None)
        }
        Gauge::FixFirstPoseAndScale => {
            need(2)?;
            if let Some(i) = problem.points.iter().position(|p| p.fixed) {
                return Err(BaError::InvalidProblem(format!(
                    "gauge FixFirstPoseAndScale rescales the scene, but point {i} is fixed"
                )));
            }
            pose_fixed[0] = true;
            let d = first_baseline(problem).ok_or_else(|| {
                BaError::InvalidProblem(
                    "gauge FixFirstPoseAndScale: cameras 0 and 1 share their centre".into(),
                )
            })?;
            Ok(Some((0, 1, d)))
        }
    }
}
