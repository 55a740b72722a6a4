//! Local mapping on its own thread (ORB-SLAM's `LocalMapping` thread), for
//! [`crate::Tracker::set_mapping_thread`]: the map itself goes to the thread with the new
//! keyframe, the thread runs the whole of [`mapping::local_mapping`] on it (BoW vector,
//! culling, triangulation, fusion, local BA, keyframe culling) and sends it back. Meanwhile the
//! tracker tracks against a [`Map::snapshot`] taken when the keyframe was inserted, and keeps
//! a journal of what it writes (frames, visibility counters) to replay on the map when it
//! comes back.

use std::time::{Duration, Instant};

use dkslam_base::thread::Worker;

use dkslam_geom::PinholeCamera;
use dkslam_map::LoopResult;
use dkslam_map::{KeyframeId, LandmarkId, Map, MapError};

use crate::config::TrackerConfig;
use crate::error::{Result, TrackError};
use crate::mapping;

struct Job {
    map: Box<Map>,
    keyframe: KeyframeId,
    recent: Vec<LandmarkId>,
}

/// A map back from the mapping thread.
pub(crate) struct Mapped {
    pub(crate) map: Box<Map>,
    pub(crate) keyframe: KeyframeId,
    /// The landmarks still recent after this keyframe; empty when mapping failed.
    pub(crate) recent: Vec<LandmarkId>,
    pub(crate) loop_result: Option<LoopResult>,
    /// How long local mapping took on the thread.
    pub(crate) time: Duration,
    /// A failure of local mapping (a bug); the map is still the one sent, in whatever state
    /// the failed step left it.
    pub(crate) error: Option<TrackError>,
}

/// The thread; one keyframe at a time (the map is either here or there).
pub(crate) struct MappingThread {
    worker: Worker<Job, Mapped>,
    busy: bool,
}

pub(crate) fn stopped() -> TrackError {
    TrackError::Map(MapError::Thread(
        "the local-mapping thread stopped (it panicked); the map it held is lost".into(),
    ))
}

impl MappingThread {
    pub(crate) fn spawn(config: TrackerConfig, camera: PinholeCamera) -> Result<Self> {
        let worker = Worker::spawn("mapping", 1, move |mut job: Job| {
            let t = Instant::now();
            let r = mapping::local_mapping(
                &mut job.map,
                job.keyframe,
                job.recent,
                &config,
                &camera,
                true,
            );
            let time = t.elapsed();
            let (recent, loop_result, error) = match r {
                Ok((recent, q)) => (recent, q, None),
                Err(e) => (Vec::new(), None, Some(e)),
            };
            Mapped {
                map: job.map,
                keyframe: job.keyframe,
                recent,
                loop_result,
                time,
                error,
            }
        })
        .map_err(|e| {
            TrackError::Map(MapError::Thread(format!(
                "cannot start the local-mapping thread: {e}"
            )))
        })?;
        Ok(Self {
            worker,
            busy: false,
        })
    }

    /// Whether the map is on the thread.
    pub(crate) fn busy(&self) -> bool {
        self.busy
    }

    /// Sends `map` to the thread to map `keyframe`; it must not be busy. Should the thread
    /// have stopped, the map comes back as the error.
    pub(crate) fn start(
        &mut self,
        map: Box<Map>,
        keyframe: KeyframeId,
        recent: Vec<LandmarkId>,
    ) -> std::result::Result<(), Box<Map>> {
        debug_assert!(!self.busy, "one keyframe at a time");
        let job = Job {
            map,
            keyframe,
            recent,
        };
        self.worker.send(job).map_err(|job| job.map)?;
        self.busy = true;
        Ok(())
    }

    /// The map back, when the thread is done with it; `wait` blocks until it is. Should the
    /// thread have stopped, the error (once; the map it held is lost).
    pub(crate) fn poll(&mut self, wait: bool) -> Result<Option<Mapped>> {
        if !self.busy {
            return Ok(None);
        }
        let m = match self.worker.next(wait) {
            Ok(None) => return Ok(None),
            Ok(Some(m)) => Some(m),
            Err(_) => None,
        };
        // Back, or lost with the thread: either way nothing is in flight any more.
        self.busy = false;
        m.map(Some).ok_or_else(stopped)
    }
}
