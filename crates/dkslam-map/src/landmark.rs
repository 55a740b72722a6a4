//! Landmarks (map points).

use nalgebra::Vector3;

use crate::ids::{KeyframeId, LandmarkId};
use crate::keyframe::Descriptor256;

/// A landmark in the map.
#[derive(Clone, Debug, PartialEq)]
pub struct Landmark {
    pub(crate) id: LandmarkId,
    pub(crate) point_in_world: Vector3<f64>,
    /// `(keyframe, keypoint index)`, sorted by keyframe, at most one per keyframe.
    pub(crate) observations: Vec<(KeyframeId, u32)>,
    pub(crate) descriptor: Descriptor256,
    pub(crate) normal: Vector3<f64>,
    pub(crate) min_distance: f64,
    pub(crate) max_distance: f64,
    pub(crate) visible: u32,
    pub(crate) found: u32,
    pub(crate) reference: KeyframeId,
    pub(crate) first_keyframe: KeyframeId,
}

impl Landmark {
    /// Its id.
    pub fn id(&self) -> LandmarkId {
        self.id
    }
    /// Position in the world.
    pub fn point_in_world(&self) -> &Vector3<f64> {
        &self.point_in_world
    }
    /// `(keyframe, keypoint index)` of every observation, sorted by keyframe.
    pub fn observations(&self) -> &[(KeyframeId, u32)] {
        &self.observations
    }
    /// Number of keyframes that observe it.
    pub fn num_observations(&self) -> usize {
        self.observations.len()
    }
    /// The keypoint of `keyframe` that observes it.
    pub fn observation_in(&self, keyframe: KeyframeId) -> Option<u32> {
        self.observations
            .binary_search_by_key(&keyframe, |o| o.0)
            .ok()
            .map(|i| self.observations[i].1)
    }
    /// The representative descriptor: of the observing keypoints' descriptors, the one with the
    /// least median Hamming distance to the others (ORB-SLAM's distinctive descriptor).
    pub fn descriptor(&self) -> &Descriptor256 {
        &self.descriptor
    }
    /// Mean viewing direction (unit vector, world frame, from the cameras towards the point).
    pub fn normal(&self) -> &Vector3<f64> {
        &self.normal
    }
    /// The nearest distance (metres, map units) at which it can be detected: the distance at
    /// which its reference observation would fall on the coarsest pyramid level.
    pub fn min_distance(&self) -> f64 {
        self.min_distance
    }
    /// The farthest distance at which it can be detected (the reference observation on level 0).
    pub fn max_distance(&self) -> f64 {
        self.max_distance
    }
    /// Frames in which it was predicted in view (tracking's counter, for culling).
    pub fn visible(&self) -> u32 {
        self.visible
    }
    /// Frames in which it was matched.
    pub fn found(&self) -> u32 {
        self.found
    }
    /// `found / visible` (1 when never counted visible).
    pub fn found_ratio(&self) -> f64 {
        if self.visible == 0 {
            1.0
        } else {
            f64::from(self.found) / f64::from(self.visible)
        }
    }
    /// The reference keyframe (the first observer still in the map): its observation fixes the
    /// valid distance range.
    pub fn reference(&self) -> KeyframeId {
        self.reference
    }
    /// The keyframe that created it (culling counts keyframes since then).
    pub fn first_keyframe(&self) -> KeyframeId {
        self.first_keyframe
    }

    /// Whether a camera at distance `distance` (map units) is inside the valid range, with
    /// ORB-SLAM's tolerance (0.8 of the minimum, 1.2 of the maximum).
    pub fn in_distance_range(&self, distance: f64) -> bool {
        distance >= DISTANCE_RANGE_LOW * self.min_distance
            && distance <= DISTANCE_RANGE_HIGH * self.max_distance
    }

    /// The pyramid level at which the landmark should appear from `distance`, clamped to the
    /// `levels` of a pyramid with `scale_factor` (ORB-SLAM's `PredictScale`).
    pub fn predict_level(&self, distance: f64, scale_factor: f32, levels: u8) -> u8 {
        if distance.is_nan() || distance <= 0.0 || levels == 0 {
            return 0;
        }
        let ratio = self.max_distance / distance;
        let level = (ratio.ln() / f64::from(scale_factor).ln()).ceil();
        level.clamp(0.0, f64::from(levels - 1)) as u8
    }

    /// Heap bytes held (capacity-based) plus the struct itself.
    pub fn memory_bytes(&self) -> usize {
        std::mem::size_of::<Self>()
            + self.observations.capacity() * std::mem::size_of::<(KeyframeId, u32)>()
    }
}

/// Lower tolerance of [`Landmark::in_distance_range`] (ORB-SLAM: 0.8).
pub const DISTANCE_RANGE_LOW: f64 = 0.8;
/// Upper tolerance of [`Landmark::in_distance_range`] (ORB-SLAM: 1.2).
pub const DISTANCE_RANGE_HIGH: f64 = 1.2;

/// Hamming distance of two 256-bit descriptors.
#[inline]
pub fn hamming(a: &Descriptor256, b: &Descriptor256) -> u32 {
    dkslam_base::hamming(a, b)
}

/// The descriptor with the least median Hamming distance to the others (`None` when empty).
/// Ties go to the earliest, so the result depends only on the order of `descriptors`.
pub fn representative_descriptor(descriptors: &[Descriptor256]) -> Option<Descriptor256> {
    let n = descriptors.len();
    if n <= 2 {
        return descriptors.first().copied();
    }
    let mut dist = vec![0u32; n * n];
    for i in 0..n {
        for j in i + 1..n {
            let d = hamming(&descriptors[i], &descriptors[j]);
            dist[i * n + j] = d;
            dist[j * n + i] = d;
        }
    }
    let mut best = (u32::MAX, 0usize);
    let mut row = vec![0u32; n];
    for i in 0..n {
        row.copy_from_slice(&dist[i * n..(i + 1) * n]);
        row.sort_unstable();
        // ORB-SLAM's median index: 0.5 * (n - 1) over the row that includes the zero to itself.
        let median = row[(n - 1) / 2];
        if median < best.0 {
            best = (median, i);
        }
    }
    Some(descriptors[best.1])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn representative_is_the_medoid() {
        // `a` is 1 bit from each of the others, which are 2 bits apart: its median is smallest.
        let bit = |i: u32| [1u64 << i, 0, 0, 0];
        let a = [0u64; 4];
        assert_eq!(
            representative_descriptor(&[bit(0), bit(1), bit(2), bit(3), a]),
            Some(a)
        );
        // Ties go to the earliest; one or two descriptors give the first.
        let far = [u64::MAX; 4];
        assert_eq!(representative_descriptor(&[far, a, bit(0)]), Some(a));
        assert_eq!(representative_descriptor(&[]), None);
        assert_eq!(representative_descriptor(&[bit(5), a]), Some(bit(5)));
    }

    #[test]
    fn predicted_level_follows_distance() {
        let lm = Landmark {
            id: LandmarkId(0),
            point_in_world: Vector3::zeros(),
            observations: vec![],
            descriptor: [0; 4],
            normal: Vector3::z(),
            min_distance: 10.0 / 1.2f64.powi(7),
            max_distance: 10.0,
            visible: 0,
            found: 0,
            reference: KeyframeId(0),
            first_keyframe: KeyframeId(0),
        };
        assert_eq!(lm.predict_level(10.0, 1.2, 8), 0);
        assert_eq!(lm.predict_level(10.0 / 1.2 / 1.1, 1.2, 8), 2);
        assert_eq!(lm.predict_level(0.001, 1.2, 8), 7);
        assert_eq!(lm.predict_level(100.0, 1.2, 8), 0);
        assert!(lm.in_distance_range(5.0));
        assert!(!lm.in_distance_range(13.0));
    }
}
