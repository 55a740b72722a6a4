//! Where the map lives while a tracker runs: the map itself (or, while it is on the mapping
//! thread, the snapshot tracked against and the journal of what tracking wrote meanwhile), the
//! maps given up, local mapping's state between keyframes (the recent landmarks, the loop
//! result of the last keyframe) and the local-BA and mapping threads. Tracking reads the map
//! through [`super::fine::View`] and writes into it only through this.

use std::collections::VecDeque;

use dkslam_geom::{PinholeCamera, Se3};
use dkslam_map::{
    BaImportReport, BaWorker, KeyframeId, LandmarkId, LoopResult, Map, MapBow, UpkeepTimes,
};

use crate::config::TrackerConfig;
use crate::error::{Result, TrackError};
use crate::frame::Frame;
use crate::mapping;
use crate::mapping_thread::MappingThread;

/// A keyframe whose local mapping finished, with its BoW loop result.
pub(crate) type MappedKeyframe = (KeyframeId, Option<LoopResult>);

/// An empty map with a BoW database.
pub(crate) fn fresh_map() -> Result<Map> {
    let mut map = Map::new();
    map.set_bow(Some(
        MapBow::new(dkslam_map::BowParams::default()).map_err(dkslam_map::MapError::from)?,
    ));
    Ok(map)
}

/// What is kept of a map given up after tracking was lost ([`Mapper::archived_maps`]): its
/// trajectory, its keyframes' poses and its sizes always; the map itself only for the newest
/// [`TrackerConfig::archived_maps_kept_whole`] maps given up, so that memory stays bounded
/// over a long run that keeps losing track (each whole map costs megabytes, its trajectory a
/// few kilobytes).
#[derive(Debug)]
pub struct ArchivedMap {
    trajectory: Vec<(i64, Option<Se3>)>,
    keyframe_trajectory: Vec<(i64, Se3)>,
    keyframes: usize,
    landmarks: usize,
    bow_upkeep: Option<UpkeepTimes>,
    map: Option<Map>,
}

impl ArchivedMap {
    fn new(map: Map) -> Self {
        Self {
            trajectory: map.trajectory(),
            keyframe_trajectory: map.keyframe_trajectory(),
            keyframes: map.num_keyframes(),
            landmarks: map.num_landmarks(),
            bow_upkeep: map.bow().map(|b| b.index().upkeep_times()),
            map: Some(map),
        }
    }

    /// Every frame recorded in the map with its `world_from_cam` in the map's own coordinate
    /// frame and scale (`None` for lost frames), as [`Map::trajectory`] gave it when the map
    /// was given up.
    pub fn trajectory(&self) -> &[(i64, Option<Se3>)] {
        &self.trajectory
    }

    /// The keyframes' timestamps and `world_from_cam`, as [`Map::keyframe_trajectory`].
    pub fn keyframe_trajectory(&self) -> &[(i64, Se3)] {
        &self.keyframe_trajectory
    }

    /// Keyframes in the map when it was given up.
    pub fn num_keyframes(&self) -> usize {
        self.keyframes
    }

    /// Landmarks in the map when it was given up.
    pub fn num_landmarks(&self) -> usize {
        self.landmarks
    }

    /// What its BoW database's upkeep cost ([`UpkeepTimes`]); `None` without a database.
    pub fn bow_upkeep(&self) -> Option<UpkeepTimes> {
        self.bow_upkeep
    }

    /// The whole map, while it is among the newest
    /// [`TrackerConfig::archived_maps_kept_whole`]; `None` once it was dropped.
    pub fn map(&self) -> Option<&Map> {
        self.map.as_ref()
    }

    /// Takes the whole map out (see [`ArchivedMap::map`]).
    pub fn take_map(&mut self) -> Option<Map> {
        self.map.take()
    }
}

/// What the tracker wrote into the snapshot while the map was on the mapping thread.
struct Away {
    /// Frames of the snapshot's trajectory before it was taken.
    frames_before: usize,
    /// Visibility (`false`) and found (`true`) counts, landmark by landmark.
    counts: Vec<(LandmarkId, bool)>,
}

/// The owner of the map: the map itself (or, while it is on the mapping thread, the snapshot
/// tracked against), the maps given up, local mapping's state between keyframes and its
/// threads, and every write that tracking makes into the map. A [`crate::Tracker`] takes it in
/// each call that tracks; the caller (the `dkslam` back end) keeps it, and with it the map.
pub struct Mapper {
    pub(crate) map: Map,
    pub(crate) archived: Vec<ArchivedMap>,
    /// Landmarks created by the last keyframes, for recent-landmark culling.
    recent_landmarks: Vec<LandmarkId>,
    /// The BoW loop result of the keyframe mapped in place, for the frame's report.
    pub(crate) last_loop_result: Option<LoopResult>,
    /// The thread that solves each keyframe's local BA; `None`: local BA runs in place.
    pub(crate) local_ba: Option<BaWorker>,
    /// The keyframe whose local BA is in flight.
    local_ba_for: Option<KeyframeId>,
    /// The local-mapping thread.
    pub(crate) mapping_thread: Option<MappingThread>,
    /// While the map is on the mapping thread: what was written into the snapshot tracked
    /// against meanwhile, to replay on the map when it comes back.
    away: Option<Away>,
    /// Time spent handing the map over with the mapping thread since the last frame's report
    /// ([`crate::StageTimes::handover`]).
    pub(crate) handover: std::time::Duration,
    /// Keyframes whose map came back without being reported yet, oldest first.
    pub(crate) unreported: VecDeque<MappedKeyframe>,
    /// A failure of the mapping thread noticed outside a frame, for the next frame.
    pub(crate) mapping_error: Option<TrackError>,
}

impl std::fmt::Debug for Mapper {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mapper")
            .field("map", &self.map)
            .field("archived", &self.archived.len())
            .field("mapping_busy", &self.mapping_busy())
            .finish()
    }
}

impl Mapper {
    /// A mapper with an empty map (and its BoW database), for [`crate::Tracker::new`].
    ///
    /// # Errors
    /// [`TrackError::Map`] when the BoW database cannot be made.
    pub fn new() -> Result<Self> {
        Ok(Self::from_map(fresh_map()?))
    }

    /// A mapper of `map` (for example a map loaded from a file, for
    /// [`crate::Tracker::localize_in`] or [`crate::Tracker::continue_in`]).
    pub fn from_map(map: Map) -> Self {
        Self {
            map,
            archived: Vec::new(),
            recent_landmarks: Vec::new(),
            last_loop_result: None,
            local_ba: None,
            local_ba_for: None,
            mapping_thread: None,
            away: None,
            handover: std::time::Duration::ZERO,
            unreported: VecDeque::new(),
            mapping_error: None,
        }
    }

    /// The map. While the map is on the mapping thread ([`Mapper::mapping_busy`]), the
    /// snapshot tracked against meanwhile: the map as it was when the keyframe being mapped
    /// was inserted, without its BoW database, plus the frames tracked since.
    pub fn map(&self) -> &Map {
        &self.map
    }

    /// Maps given up after tracking was lost for too long (oldest first): their trajectories
    /// always, the maps themselves for the newest [`TrackerConfig::archived_maps_kept_whole`].
    pub fn archived_maps(&self) -> &[ArchivedMap] {
        &self.archived
    }

    /// Whether the map is on the mapping thread ([`crate::Tracker::set_mapping_thread`]).
    pub fn mapping_busy(&self) -> bool {
        self.mapping_thread
            .as_ref()
            .is_some_and(MappingThread::busy)
    }

    /// Takes the map out, waiting for the mapping thread to give it back (should that thread
    /// have failed, the snapshot tracked against).
    pub fn into_map(mut self) -> Map {
        if let Err(e) = self.collect(true) {
            tracing::warn!(%e, "local mapping failed at the end");
        }
        std::mem::take(&mut self.map)
    }

    /// The epoch of the current map: the number of maps given up before it. Worker jobs carry
    /// it, and results for a map given up since are dropped.
    pub fn epoch(&self) -> usize {
        self.archived.len()
    }

    /// A new map made by the initialiser.
    pub(crate) fn install(&mut self, map: Map) {
        self.map = map;
        self.recent_landmarks.clear();
    }

    /// Gives the map up (kept in `archived`) for a fresh one; of the maps given up, only the
    /// newest `keep_whole` stay whole.
    pub(crate) fn archive(&mut self, keep_whole: usize) -> Result<()> {
        let old = std::mem::replace(&mut self.map, fresh_map()?);
        self.archived.push(ArchivedMap::new(old));
        let n = self.archived.len();
        for a in &mut self.archived[..n.saturating_sub(keep_whole)] {
            a.map = None;
        }
        self.last_loop_result = None;
        self.recent_landmarks.clear();
        if let Some(w) = self.local_ba.as_mut() {
            w.invalidate();
        }
        self.local_ba_for = None;
        Ok(())
    }

    /// The map back from the thread when it is done with it (`wait`: waiting for it), with
    /// the journal replayed on it, and the keyframe it mapped; `None` without the thread, or
    /// while it works and `wait` is false.
    pub(crate) fn collect(&mut self, wait: bool) -> Result<Option<MappedKeyframe>> {
        let Some(thread) = self.mapping_thread.as_mut() else {
            return Ok(None);
        };
        let m = match thread.poll(wait) {
            Ok(Some(m)) => m,
            Ok(None) => return Ok(None),
            Err(e) => {
                self.away = None;
                return Err(e);
            }
        };
        let t = std::time::Instant::now();
        let snapshot = std::mem::replace(&mut self.map, *m.map);
        let away = self.away.take();
        if let Some(a) = away {
            for record in snapshot.frames().iter().skip(a.frames_before) {
                match self.map.append_frame_record(*record) {
                    Ok(()) => {}
                    Err(dkslam_map::MapError::UnknownKeyframe(_)) => {
                        // Its reference keyframe was culled on the thread: record it against
                        // the keyframe just mapped (or the newest), at its tracked pose.
                        let world = snapshot.world_from_frame(record);
                        let reference = Some(m.keyframe)
                            .filter(|k| self.map.keyframe(*k).is_some())
                            .or_else(|| self.map.last_keyframe().map(|k| k.id()));
                        match (world, reference) {
                            (Some(w), Some(r)) => {
                                self.map.record_frame(record.timestamp_ns, &w, r)?;
                            }
                            _ => self.map.record_lost_frame(record.timestamp_ns),
                        }
                    }
                    Err(e) => return Err(e.into()),
                }
            }
            for (l, found) in a.counts {
                let _ = if found {
                    self.map.increase_found(l, 1)
                } else {
                    self.map.increase_visible(l, 1)
                };
            }
        }
        drop(snapshot);
        self.handover += t.elapsed();
        if let Some(e) = m.error {
            return Err(e);
        }
        self.recent_landmarks = m.recent;
        tracing::debug!(keyframe = %m.keyframe, time = ?m.time, "local mapping back from its thread");
        Ok(Some((m.keyframe, m.loop_result)))
    }

    /// Counts a landmark as visible (`found` false) or found in a frame, also for the map on
    /// the mapping thread.
    pub(crate) fn count(&mut self, l: LandmarkId, found: bool) {
        let r = if found {
            self.map.increase_found(l, 1)
        } else {
            self.map.increase_visible(l, 1)
        };
        if r.is_ok() {
            if let Some(a) = self.away.as_mut() {
                a.counts.push((l, found));
            }
        }
    }

    /// Writes the local-BA thread's solution into the map, waiting for it if it is still in
    /// flight, then culls the keyframe's neighbourhood (as local mapping does after an
    /// in-place BA; also when the BA was dropped or not usable). Returns the import report and
    /// whether the map changed.
    pub(crate) fn merge_local_ba(
        &mut self,
        config: &TrackerConfig,
    ) -> Result<(Option<BaImportReport>, bool)> {
        let epoch = self.epoch();
        let solved = match self.local_ba.as_mut() {
            Some(w) => w.finished(epoch, true)?,
            None => None,
        };
        let report = match solved {
            Some(s) => Some(
                self.map
                    .import_ba(&s.export, &s.problem, &s.report.outliers)?,
            ),
            None => None,
        };
        let culled = match self.local_ba_for.take() {
            Some(kf) => {
                mapping::cull_keyframes(&mut self.map, kf, config)?;
                true
            }
            None => false,
        };
        let changed = report.is_some() || culled;
        Ok((report, changed))
    }

    /// Makes `frame` a keyframe with `parent` as its spanning-tree parent and maps it: in
    /// place (local BA on the local-BA thread when there is one), or on the mapping thread,
    /// which takes the map while tracking goes on in a snapshot. In place, the frame's
    /// matches and pose follow what local mapping did to the keyframe.
    pub(crate) fn insert_keyframe(
        &mut self,
        frame: &mut Frame,
        parent: Option<KeyframeId>,
        camera: &PinholeCamera,
        config: &TrackerConfig,
    ) -> Result<KeyframeId> {
        let kf = self.map.add_keyframe(frame.to_keyframe(camera), parent)?;
        for (i, l) in frame.landmarks.iter().enumerate() {
            if let Some(l) = l {
                if self.map.landmark(*l).is_some() {
                    let _ = self.map.add_observation(*l, kf, i as u32);
                }
            }
        }
        self.map.reparent_to_best_covisible(kf)?;
        let recent = std::mem::take(&mut self.recent_landmarks);
        if let Some(thread) = self.mapping_thread.as_mut() {
            // The map goes to the thread; tracking goes on in a snapshot of it.
            let t = std::time::Instant::now();
            let snapshot = self.map.snapshot();
            let frames_before = snapshot.frames().len();
            let map = std::mem::replace(&mut self.map, snapshot);
            self.handover += t.elapsed();
            if let Err(map) = thread.start(Box::new(map), kf, recent) {
                self.map = *map;
                return Err(crate::mapping_thread::stopped());
            }
            self.away = Some(Away {
                frames_before,
                counts: Vec::new(),
            });
            self.last_loop_result = None;
            return Ok(kf);
        }
        let (recent, loop_result) = mapping::local_mapping(
            &mut self.map,
            kf,
            recent,
            config,
            camera,
            self.local_ba.is_none(),
        )?;
        let epoch = self.epoch();
        if let Some(w) = self.local_ba.as_mut() {
            if self.map.keyframe(kf).is_some() {
                let export = mapping::export_local_ba(&self.map, kf, config)?;
                if export.problem.points.is_empty() {
                    mapping::cull_keyframes(&mut self.map, kf, config)?;
                } else {
                    self.local_ba_for = Some(kf);
                }
                w.start(
                    export,
                    epoch,
                    dkslam_map::map_ba_options(config.mapping.local_ba_iterations),
                )?;
            }
        }
        self.recent_landmarks = recent;
        self.last_loop_result = loop_result;
        // The frame's matches follow fusions and removals made by local mapping.
        if let Some(k) = self.map.keyframe(kf) {
            frame.landmarks = k.landmarks().to_vec();
            frame.world_from_cam = *k.world_from_cam();
        }
        Ok(kf)
    }
}
