//! Descriptor matching: the initialisation window search and the projection search, with
//! absolute Hamming thresholds, a ratio test, one-to-one assignment and an optional rotation
//! consistency check.

use dkslam_map::{hamming, Descriptor256};

use crate::frame::Frame;

/// Bins of the rotation histogram (ORB-SLAM: 30).
const ROTATION_BINS: usize = 30;

/// Keeps the matches whose keypoint-angle difference falls in the three strongest histogram
/// bins (ORB-SLAM's rotation consistency); matches without angles are kept.
pub fn rotation_consistent(angle_diffs: &[Option<f32>]) -> Vec<bool> {
    let mut bins = vec![Vec::new(); ROTATION_BINS];
    for (i, d) in angle_diffs.iter().enumerate() {
        if let Some(d) = d {
            let mut rot = d.rem_euclid(std::f32::consts::TAU);
            if !rot.is_finite() {
                rot = 0.0;
            }
            let b = ((rot / std::f32::consts::TAU * ROTATION_BINS as f32) as usize)
                .min(ROTATION_BINS - 1);
            bins[b].push(i);
        }
    }
    let mut order: Vec<usize> = (0..ROTATION_BINS).collect();
    order.sort_by_key(|&b| std::cmp::Reverse(bins[b].len()));
    let top = bins[order[0]].len();
    let mut keep = vec![true; angle_diffs.len()];
    for (rank, &b) in order.iter().enumerate() {
        // ORB-SLAM keeps the second and third bins only when they hold at least 10 % of the first.
        let kept = rank == 0 || (rank < 3 && bins[b].len() as f32 >= 0.1 * top as f32);
        if !kept {
            for &i in &bins[b] {
                keep[i] = false;
            }
        }
    }
    keep
}

/// Each keypoint's best item so far (one-to-one matching: a keypoint keeps the closest item
/// that chose it).
struct BestPerKeypoint(Vec<Option<(usize, u32)>>);

impl BestPerKeypoint {
    fn new(keypoints: usize) -> Self {
        Self(vec![None; keypoints])
    }

    /// `item` chose keypoint `k` at distance `d`; kept when closer than the keypoint's best.
    fn offer(&mut self, item: usize, k: usize, d: u32) {
        if self.0[k].is_none_or(|(_, best)| d < best) {
            self.0[k] = Some((item, d));
        }
    }

    /// `(item, keypoint)` pairs from each keypoint's best item, sorted by item; with
    /// `check_orientation`, only the rotation-consistent ones (`angles(pair)` gives both
    /// angles).
    fn pairs(
        &self,
        check_orientation: bool,
        angles: impl Fn(&(usize, usize)) -> (Option<f32>, Option<f32>),
    ) -> Vec<(usize, usize)> {
        let mut pairs: Vec<(usize, usize)> = self
            .0
            .iter()
            .enumerate()
            .filter_map(|(k, b)| b.map(|(item, _)| (item, k)))
            .collect();
        pairs.sort_unstable();
        if check_orientation {
            keep_rotation_consistent(pairs, angles)
        } else {
            pairs
        }
    }
}

/// Keeps the pairs whose angle difference (`angles(pair)` gives both angles) passes
/// [`rotation_consistent`].
fn keep_rotation_consistent(
    pairs: Vec<(usize, usize)>,
    angles: impl Fn(&(usize, usize)) -> (Option<f32>, Option<f32>),
) -> Vec<(usize, usize)> {
    let diffs: Vec<Option<f32>> = pairs
        .iter()
        .map(|p| match angles(p) {
            (Some(a), Some(b)) => Some(b - a),
            _ => None,
        })
        .collect();
    let keep = rotation_consistent(&diffs);
    pairs
        .into_iter()
        .zip(keep)
        .filter_map(|(p, k)| k.then_some(p))
        .collect()
}

/// The best and second-best Hamming distance of `d` among `candidates`.
fn best_two(
    d: &Descriptor256,
    candidates: &[usize],
    binary: &[Descriptor256],
) -> Option<(usize, u32, u32)> {
    let mut best = (usize::MAX, u32::MAX, u32::MAX);
    for &c in candidates {
        let dist = hamming(d, &binary[c]);
        if dist < best.1 {
            best = (c, dist, best.1);
        } else if dist < best.2 {
            best.2 = dist;
        }
    }
    (best.0 != usize::MAX).then_some(best)
}

/// ORB-SLAM's `SearchForInitialization`: each keypoint of `f1` is matched to the keypoints of
/// `f2` within `window` pixels of `prior[i]` (its last matched position, or its own position)
/// on the same or a neighbouring level; best distance `<= th`, ratio test, one-to-one, rotation
/// consistency. Returns `(i1, i2)` pairs sorted by `i1`.
pub fn search_for_initialization(
    f1: &Frame,
    f2: &Frame,
    prior: &[(f32, f32)],
    window: f32,
    th: u32,
    ratio: f32,
    check_orientation: bool,
) -> Vec<(usize, usize)> {
    let mut best = BestPerKeypoint::new(f2.len());
    for (i, kp) in f1.keypoints.iter().enumerate() {
        let (x, y) = prior.get(i).copied().unwrap_or((kp.x, kp.y));
        let levels = (kp.level.saturating_sub(1), kp.level.saturating_add(1));
        let candidates = f2.within(x, y, window, levels);
        let Some((j, d1, d2)) = best_two(&f1.binary[i], &candidates, &f2.binary) else {
            continue;
        };
        if d1 > th || (d1 as f32) >= ratio * d2 as f32 {
            continue;
        }
        best.offer(i, j, d1);
    }
    best.pairs(check_orientation, |&(i, k)| {
        (f1.keypoints[i].angle, f2.keypoints[k].angle)
    })
}

/// A landmark projected into a frame, to be matched.
#[derive(Clone, Copy, Debug)]
pub struct Projected {
    /// Index of the caller's item (landmark, or last-frame keypoint).
    pub item: usize,
    /// Predicted position, pixels.
    pub x: f32,
    /// Predicted position, pixels.
    pub y: f32,
    /// Predicted pyramid level (the search radius scales with it).
    pub level: u8,
    /// The descriptor to match.
    pub descriptor: Descriptor256,
    /// Orientation of the source keypoint, for the rotation check.
    pub angle: Option<f32>,
}

/// Matches projected items to free keypoints of `frame` within `radius_px x scale^level` (and
/// `level_window` levels around the predicted one): best distance `<= th`, ratio test, each
/// keypoint to its best item. Returns `(item, keypoint)` pairs sorted by item.
#[allow(clippy::too_many_arguments)]
pub fn search_by_projection(
    frame: &Frame,
    projected: &[Projected],
    radius_px: f32,
    level_window: u8,
    th: u32,
    ratio: f32,
    check_orientation: bool,
    skip_matched: bool,
) -> Vec<(usize, usize)> {
    let scale = frame.pyramid.scale_factor;
    let mut best = BestPerKeypoint::new(frame.len());
    for (pi, p) in projected.iter().enumerate() {
        let r = radius_px * scale.powi(i32::from(p.level));
        let levels = (
            p.level.saturating_sub(level_window),
            p.level.saturating_add(level_window),
        );
        let mut candidates = frame.within(p.x, p.y, r, levels);
        if skip_matched {
            candidates.retain(|&k| frame.landmarks[k].is_none());
        }
        let Some((k, d1, d2)) = best_two(&p.descriptor, &candidates, &frame.binary) else {
            continue;
        };
        if d1 > th || (d2 != u32::MAX && d1 as f32 >= ratio * d2 as f32) {
            continue;
        }
        best.offer(pi, k, d1);
    }
    best.pairs(check_orientation, |&(i, k)| {
        (projected[i].angle, frame.keypoints[k].angle)
    })
    .into_iter()
    .map(|(pi, k)| (projected[pi].item, k))
    .collect()
}

/// Matches items (`(index, descriptor, angle)`) to the keypoints of `frame` by descriptor only
/// (all keypoints are candidates): best distance `<= th`, ratio test, each keypoint to its best
/// item, rotation check. Returns `(item position, keypoint)` pairs sorted by item.
pub fn search_by_descriptor(
    frame: &Frame,
    items: &[(usize, Descriptor256, Option<f32>)],
    th: u32,
    ratio: f32,
    check_orientation: bool,
) -> Vec<(usize, usize)> {
    let all: Vec<usize> = (0..frame.len()).collect();
    let mut best = BestPerKeypoint::new(frame.len());
    for (pi, (_, d, _)) in items.iter().enumerate() {
        let Some((k, d1, d2)) = best_two(d, &all, &frame.binary) else {
            continue;
        };
        if d1 > th || (d2 != u32::MAX && d1 as f32 >= ratio * d2 as f32) {
            continue;
        }
        best.offer(pi, k, d1);
    }
    best.pairs(check_orientation, |&(pi, k)| {
        (items[pi].2, frame.keypoints[k].angle)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_histogram_keeps_the_dominant_bins() {
        // 20 matches rotated by 0.1 rad, 5 by 0.3, 1 stray at 3 rad, 2 without angles.
        let mut diffs: Vec<Option<f32>> = vec![Some(0.1); 20];
        diffs.extend(vec![Some(0.3); 5]);
        diffs.push(Some(3.0));
        diffs.extend([None, None]);
        let keep = rotation_consistent(&diffs);
        assert!(keep[..25].iter().all(|&k| k));
        assert!(!keep[25], "the stray bin has under 10 % of the first");
        assert!(keep[26] && keep[27], "matches without angles are kept");
    }
}
