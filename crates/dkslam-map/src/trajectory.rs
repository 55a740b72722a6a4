//! Per-frame trajectory bookkeeping: every frame's pose is kept relative to its reference
//! keyframe, so a trajectory exported after a loop closure or a bundle adjustment reflects the
//! corrected keyframes (ORB-SLAM's `mlRelativeFramePoses`).

use dkslam_geom::Se3;

use crate::error::{MapError, Result};
use crate::ids::KeyframeId;
use crate::map::Map;

/// One input frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameRecord {
    /// Capture time, nanoseconds.
    pub timestamp_ns: i64,
    /// Its pose, when it was tracked.
    pub pose: Option<RelativePose>,
}

/// A frame's pose relative to a keyframe.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RelativePose {
    /// The reference keyframe.
    pub reference: KeyframeId,
    /// The camera's pose in the reference keyframe's camera frame.
    pub reference_from_cam: Se3,
}

impl FrameRecord {
    pub(crate) fn mark_lost(&mut self) {
        self.pose = None;
    }
}

/// [`MapError::InvalidValue`] for `world_from_cam` unless all its numbers are finite.
pub(crate) fn check_finite_pose(world_from_cam: &Se3) -> Result<()> {
    if !(world_from_cam.translation.iter().all(|v| v.is_finite())
        && world_from_cam.rotation.coords.iter().all(|v| v.is_finite()))
    {
        return Err(MapError::InvalidValue {
            field: "world_from_cam",
            reason: "is not finite".into(),
        });
    }
    Ok(())
}

impl Map {
    /// Records a tracked frame at `world_from_cam`, stored relative to `reference`. Frames are
    /// kept in the order they are recorded (which should be time order).
    ///
    /// # Errors
    /// [`MapError::UnknownKeyframe`]; [`MapError::InvalidValue`] for a non-finite pose.
    pub fn record_frame(
        &mut self,
        timestamp_ns: i64,
        world_from_cam: &Se3,
        reference: KeyframeId,
    ) -> Result<()> {
        check_finite_pose(world_from_cam)?;
        let kf = self
            .keyframe(reference)
            .ok_or(MapError::UnknownKeyframe(reference))?;
        let reference_from_cam = kf.cam_from_world().compose(world_from_cam);
        self.frames.push(FrameRecord {
            timestamp_ns,
            pose: Some(RelativePose {
                reference,
                reference_from_cam,
            }),
        });
        Ok(())
    }

    /// Appends a frame record as it is (a frame recorded on a [`Map::snapshot`] of this map
    /// while the map was away, on a mapping thread): its pose stays relative to its reference
    /// keyframe, so it follows whatever the map did to that keyframe meanwhile.
    ///
    /// # Errors
    /// [`MapError::UnknownKeyframe`] when the reference keyframe is not in this map (culled
    /// meanwhile): the caller records the frame against another keyframe.
    pub fn append_frame_record(&mut self, record: FrameRecord) -> Result<()> {
        if let Some(p) = &record.pose {
            if self.keyframe(p.reference).is_none() {
                return Err(MapError::UnknownKeyframe(p.reference));
            }
        }
        self.frames.push(record);
        Ok(())
    }

    /// Records a frame that was not tracked (lost); it stays in the trajectory without a pose.
    pub fn record_lost_frame(&mut self, timestamp_ns: i64) {
        self.frames.push(FrameRecord {
            timestamp_ns,
            pose: None,
        });
    }

    /// The recorded frames.
    pub fn frames(&self) -> &[FrameRecord] {
        &self.frames
    }

    /// Every recorded frame with its current `world_from_cam` (its reference keyframe's pose
    /// composed with the stored relative pose); `None` for lost frames.
    pub fn trajectory(&self) -> Vec<(i64, Option<Se3>)> {
        self.frames.iter().map(|f| self.frame_pose(f)).collect()
    }

    /// The last recorded frame with its current `world_from_cam`, as in
    /// [`Map::trajectory`] (without building the whole trajectory).
    pub fn last_frame(&self) -> Option<(i64, Option<Se3>)> {
        self.frames.last().map(|f| self.frame_pose(f))
    }

    fn frame_pose(&self, f: &FrameRecord) -> (i64, Option<Se3>) {
        (f.timestamp_ns, self.world_from_frame(f))
    }

    /// A frame record's current `world_from_cam` in this map (its reference keyframe's pose
    /// composed with the stored relative pose); `None` for a lost frame or an unknown
    /// reference keyframe.
    pub fn world_from_frame(&self, f: &FrameRecord) -> Option<Se3> {
        f.pose.and_then(|p| {
            self.keyframe(p.reference)
                .map(|kf| kf.world_from_cam().compose(&p.reference_from_cam))
        })
    }

    /// The keyframe trajectory: `(timestamp_ns, world_from_cam)` of every keyframe by id.
    pub fn keyframe_trajectory(&self) -> Vec<(i64, Se3)> {
        self.keyframes()
            .map(|k| (k.timestamp_ns(), *k.world_from_cam()))
            .collect()
    }

    /// Re-expresses frames that referred to `from` relative to `to`, given `to_from_from`.
    pub(crate) fn rebase_frames(&mut self, from: KeyframeId, to: KeyframeId, to_from_from: &Se3) {
        for f in &mut self.frames {
            if let Some(p) = &mut f.pose {
                if p.reference == from {
                    p.reference = to;
                    p.reference_from_cam = to_from_from.compose(&p.reference_from_cam);
                }
            }
        }
    }
}
