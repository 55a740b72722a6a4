//! The tracker's side of the mapping and local-BA threads: switching them on and off, taking
//! the map back, and writing the local BA into it.

use dkslam_map::{BaImportReport, BaWorker, KeyframeId};

use super::home::{MappedKeyframe, Mapper};
use super::Tracker;
use crate::error::Result;
use crate::mapping_thread::MappingThread;
#[cfg(doc)]
use crate::FrameReport;
#[cfg(doc)]
use dkslam_map::Map;

impl Tracker {
    /// Runs the whole of each keyframe's local mapping on a mapping thread when `on` (the
    /// `mapping_thread` of `dkslam`'s async mode, ORB-SLAM's `LocalMapping` thread): the map
    /// goes to the thread with the new keyframe (BoW vector, culling, triangulation, fusion,
    /// local BA, keyframe culling), and the frames that come meanwhile are tracked against a
    /// snapshot of the map as it was at the keyframe ([`Map::snapshot`]). When the map comes
    /// back (checked at each frame, [`Tracker::poll_mapping`]), the frames tracked meanwhile
    /// go into its trajectory relative to their reference keyframes, so they follow the local
    /// BA, and the keyframe is reported as [`FrameReport::mapped`] with its loop result.
    /// A frame that should become a keyframe while the map is away is not made one, unless
    /// tracking is fading, when it waits for the map; a lost frame also waits for it (to
    /// relocalise with the BoW database). Results then depend on timing. It supersedes
    /// [`Tracker::set_local_ba_thread`]. Off (the default), local mapping runs in
    /// [`Tracker::track`]; switching it off waits for the map.
    ///
    /// # Errors
    /// [`dkslam_map::MapError::Thread`] when the thread cannot be started or has stopped;
    /// errors of the local mapping that was in flight.
    pub fn set_mapping_thread(&mut self, home: &mut Mapper, on: bool) -> Result<()> {
        match (on, home.mapping_thread.is_some()) {
            (true, false) => {
                self.merge_local_ba(home)?;
                home.mapping_thread = Some(MappingThread::spawn(self.config, self.camera)?);
            }
            (false, true) => {
                self.bring_map_back(home, true)?;
                home.mapping_thread = None;
            }
            _ => {}
        }
        Ok(())
    }

    /// Takes the map back from the mapping thread if it is done with it (`wait`: waiting for
    /// it), replays on it what was tracked meanwhile, and returns the keyframe it mapped with
    /// that keyframe's loop result (also when it came back in [`Tracker::map_mut`] since the
    /// last report). `None` without the thread or while it still works.
    ///
    /// # Errors
    /// [`dkslam_map::MapError::Thread`] when the thread has stopped (its map is lost; tracking
    /// goes on in the snapshot); an error of the local mapping itself, after the map is back.
    pub fn poll_mapping(
        &mut self,
        home: &mut Mapper,
        wait: bool,
    ) -> Result<Option<MappedKeyframe>> {
        if let Some(e) = home.mapping_error.take() {
            return Err(e);
        }
        if let Some(m) = home.unreported.pop_front() {
            return Ok(Some(m));
        }
        self.collect_map(home, wait)
    }

    /// The map back from the thread when it is done with it (`wait`: waiting for it), with
    /// the keyframe it mapped; `None` without the thread, or while it works and `wait` is
    /// false.
    pub(super) fn collect_map(
        &mut self,
        home: &mut Mapper,
        wait: bool,
    ) -> Result<Option<MappedKeyframe>> {
        let back = home.collect(wait)?;
        if let Some((k, _)) = &back {
            self.map_came_back(home, *k);
        }
        Ok(back)
    }

    /// The map back from the thread (`wait`: waiting for it), its keyframe kept for the next
    /// report.
    pub(super) fn bring_map_back(&mut self, home: &mut Mapper, wait: bool) -> Result<()> {
        if let Some(m) = self.collect_map(home, wait)? {
            home.unreported.push_back(m);
        }
        Ok(())
    }

    /// The map back from the thread later in a frame (`wait`: waiting for it): its keyframe
    /// goes into `mapped`, this frame's report, unless that report already has one
    /// (`reported`, or `mapped` already set), when the next report has it.
    pub(super) fn collect_map_in_frame(
        &mut self,
        home: &mut Mapper,
        wait: bool,
        mapped: &mut Option<MappedKeyframe>,
        reported: bool,
    ) -> Result<()> {
        if let Some(m) = self.collect_map(home, wait)? {
            if reported || mapped.is_some() {
                home.unreported.push_back(m);
            } else {
                *mapped = Some(m);
            }
        }
        Ok(())
    }

    /// The map is back from the mapping thread with keyframe `k` mapped: the keyframe's
    /// frame, when it is still the last one, takes its new matches (as after local mapping in
    /// place), and the last frame is re-read from the map.
    pub(super) fn map_came_back(&mut self, home: &Mapper, k: KeyframeId) {
        if let (Some(last), Some(k)) = (self.last.as_mut(), home.map.keyframe(k)) {
            if last.timestamp_ns == k.timestamp_ns() && last.landmarks.len() == k.len() {
                last.landmarks = k.landmarks().to_vec();
            }
        }
        self.reread_last_frame(home);
    }

    /// Takes the map back from the mapping thread if it is done with it, without waiting;
    /// the keyframe it mapped is reported with the next frame. Returns whether the map is here
    /// (always, without the thread).
    ///
    /// # Errors
    /// As [`Tracker::poll_mapping`].
    pub fn take_map_back(&mut self, home: &mut Mapper) -> Result<bool> {
        self.bring_map_back(home, false)?;
        Ok(!home.mapping_busy())
    }

    /// Solves each new keyframe's local BA on a mapping thread when `on` (the async mode of
    /// `dkslam`): local mapping triangulates, fuses and culls as before, exports the local BA
    /// and hands it to the thread, and [`Tracker::track`] returns; the solution is written
    /// back ([`Map::import_ba`]) when the next frame comes, before it is tracked (waiting for
    /// it if needed), so the BA overlaps with what the caller does between frames (loop
    /// closing, observers, the next extraction) and the results do not depend on timing.
    /// (Writing it back later, while frames go on being tracked against the landmarks it
    /// will move, lost the scale on the KITTI 06 snippet: 0.13 m ATE became 1.2-8 m.)
    /// A loop correction ([`Tracker::map_corrected`]) or a new map drops the one in flight.
    /// Off (the default), local BA runs before [`Tracker::track`] returns; switching it off
    /// writes back the one in flight first.
    ///
    /// # Errors
    /// [`dkslam_map::MapError::Thread`] when the thread cannot be started or has stopped;
    /// map errors from the write-back.
    pub fn set_local_ba_thread(&mut self, home: &mut Mapper, on: bool) -> Result<()> {
        match (on, home.local_ba.is_some()) {
            (true, false) => home.local_ba = Some(BaWorker::spawn("local BA")?),
            (false, true) => {
                self.merge_local_ba(home)?;
                home.local_ba = None;
            }
            _ => {}
        }
        Ok(())
    }

    /// Writes the local-BA thread's solution into the map (waiting for it), culls the
    /// keyframe's neighbourhood, and re-reads the last frame's pose from the map's trajectory.
    pub(super) fn merge_local_ba(&mut self, home: &mut Mapper) -> Result<Option<BaImportReport>> {
        let (report, changed) = home.merge_local_ba(&self.config)?;
        if changed {
            self.reread_last_frame(home);
        }
        Ok(report)
    }
}
