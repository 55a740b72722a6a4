//! The async mode: extraction, tracking (with local mapping), loop closing and the global BA
//! on their own threads, over bounded channels.
//!
//! ```text
//! caller --images (2)--> extraction --features (2)--> tracking --outcomes--> caller
//!                                                      |  ^    |  ^
//!              map copy + candidates, essential graph  |  |    |  | solved global BA, merged
//!                                                      v  |    v  | before a later frame
//!                                verified loop, solved graph   global BA
//!                                            loop closing
//! ```
//!
//! Extraction and tracking of consecutive frames overlap, so the rate is set by the slower of
//! the two instead of their sum. With [`crate::ExtractorSettings::workers`] above 1 there are
//! that many extraction threads, each with its own extractor, taking the frames in turn (and
//! tracking takes their features in the same turn, so in frame order): the rate is then set by
//! tracking or by the extraction time over the workers, as far as the cores allow.
//!
//! By default local mapping (triangulation, fusion, culling) stays on the tracking thread,
//! between frames; its local BA stays there too unless
//! [`crate::SlamConfig::local_ba_thread`] is set, which solves it on a mapping thread
//! ([`dkslam_track::Tracker::set_local_ba_thread`]) and writes it back before the next frame
//! is tracked. With [`crate::SlamConfig::mapping_thread`] the whole of local mapping runs on a
//! mapping thread instead, ORB-SLAM's way ([`dkslam_track::Tracker::set_mapping_thread`]):
//! the map goes there with each new keyframe, the next frames are tracked against a snapshot
//! of it, and what they wrote is replayed on the map when it comes back; meanwhile the global
//! BA merge and the loop write-back wait for it. With the two cores of the reference machine
//! the extraction thread keeps one busy and tracking with local mapping the other, so neither
//! mapping thread raises the rate there (docs/benchmarks.md, "Mapping thread").
//!
//! Loop closing ([`crate::SlamConfig::loop_thread`], on by default; [`dkslam_loop::LoopWorker`]):
//! the tracking thread selects each keyframe's loop candidates; when there are some, it copies
//! the map (without its BoW database) for the loop thread, which verifies them. A verified
//! loop's essential graph is built on the tracking thread before a later frame, solved on the
//! loop thread, and written back (with the fusion and the loop edge) before a later frame
//! again; keyframes made meanwhile follow their spanning-tree ancestor's correction. The global
//! BA that follows is exported on the tracking thread, solved on its own thread
//! ([`dkslam_map::BaWorker`]) while tracking goes on, and merged with what was added meanwhile
//! ([`dkslam_map::Map::import_ba_merged`]); a later loop closure supersedes a BA still running.
//!
//! Without loop closures (and without the mapping thread) an async run gives exactly the sync
//! run's results; with them, when a loop and its global BA land depends on timing.

use std::sync::mpsc::{self, Receiver, SyncSender};
use std::thread::JoinHandle;
use std::time::Instant;

use dkslam_features::FeatureExtractor;
use dkslam_map::{map_ba_options, BaExportOptions, BaImportReport, BaSelection, BaWorker, Map};
use dkslam_track::LostReason;
use image::GrayImage;

use crate::slam::{
    build_extractor, extract, Core, Extracted, FrameOutcome, InputCheck, Slam, SlamError,
};
use crate::{LocalMapping, SlamConfig};

/// Frames waiting for each extraction worker, and extracted frames of each waiting for
/// tracking.
pub const QUEUE_FRAMES: usize = 2;

/// Exports a global BA of `map` (the `epoch`-th map) and hands it to `worker`.
pub(crate) fn start_global_ba(
    worker: &mut BaWorker,
    map: &Map,
    epoch: usize,
    iterations: usize,
) -> crate::Result<()> {
    let export = map.export_ba(&BaSelection::global(map), &BaExportOptions::default())?;
    Ok(worker.start(export, epoch, map_ba_options(iterations))?)
}

/// Merges the latest finished global BA of `worker` into `map` (the `epoch`-th map) with
/// [`Map::import_ba_merged`]; `wait` blocks until none is in flight.
pub(crate) fn merge_global_ba(
    worker: &mut BaWorker,
    map: &mut Map,
    epoch: usize,
    wait: bool,
) -> crate::Result<Option<BaImportReport>> {
    let Some(s) = worker.finished(epoch, wait)? else {
        return Ok(None);
    };
    let r = map.import_ba_merged(&s.export, &s.problem, &s.report.outliers)?;
    tracing::info!(
        keyframes = r.keyframes,
        landmarks = r.landmarks,
        "global BA merged"
    );
    Ok(Some(r))
}

/// What the caller hands to the extraction thread.
struct Input {
    index: usize,
    timestamp_ns: i64,
    /// When it was handed over.
    submitted: Instant,
    /// The timestamps of the frames dropped just before it ([`AsyncSlam::try_submit`]), whose
    /// outcomes come out first.
    dropped: Vec<i64>,
    item: Item,
}

/// A frame's image, or why it has none.
enum Item {
    Image(GrayImage),
    Skip(LostReason),
}

/// What the extraction thread hands to the tracking thread.
struct Work {
    /// As [`Input::dropped`].
    dropped: Vec<i64>,
    job: Job,
}

/// A frame extracted, or one to record untracked (timestamp, why).
enum Job {
    Frame(Extracted),
    Skip(i64, LostReason),
}

/// The SLAM system in async mode: [`AsyncSlam::submit`] hands an image over and returns at
/// once (it blocks only while [`QUEUE_FRAMES`] images wait for the extraction worker whose turn
/// it is); the outcomes come
/// back in frame order through [`AsyncSlam::try_recv`] / [`AsyncSlam::recv`];
/// [`AsyncSlam::finish`] waits for the rest and gives back the [`Slam`] (trajectory, map,
/// save). Observers added to the [`Slam`] before [`AsyncSlam::from_slam`] run on the tracking
/// thread.
///
/// ```no_run
/// use dkslam::{AsyncSlam, SlamConfig};
/// # fn run(camera: dkslam_geom::PinholeCamera, images: Vec<(i64, image::GrayImage)>) -> dkslam::Result<()> {
/// let mut slam = AsyncSlam::new(SlamConfig::default(), camera)?;
/// for (t_ns, image) in images {
///     slam.submit(image, t_ns)?;
///     while let Some(out) = slam.try_recv() {
///         println!("{} {:?}", out?.report.index, t_ns);
///     }
/// }
/// let (slam, rest) = slam.finish()?;
/// println!("{} more, {} frames in all", rest.len(), slam.trajectory().len());
/// # Ok(()) }
/// ```
pub struct AsyncSlam {
    input: InputCheck,
    extractor_name: String,
    /// One queue per extraction worker ([`crate::ExtractorSettings::workers`]).
    images: Option<Vec<SyncSender<Input>>>,
    /// The worker that takes the next frame.
    next_worker: usize,
    outcomes: Receiver<crate::Result<FrameOutcome>>,
    extraction: Vec<JoinHandle<Box<dyn FeatureExtractor>>>,
    tracking: Option<JoinHandle<Core>>,
    pending: usize,
    /// Frames [`AsyncSlam::try_submit`] dropped since the last frame handed over.
    dropped: Vec<i64>,
}

impl std::fmt::Debug for AsyncSlam {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AsyncSlam")
            .field("frames", &self.input.frames())
            .field("pending", &self.pending)
            .finish()
    }
}

impl AsyncSlam {
    /// [`Slam::new`], then [`AsyncSlam::from_slam`].
    ///
    /// # Errors
    /// As [`Slam::new`]; [`SlamError::Pipeline`] when a thread cannot be started.
    pub fn new(config: SlamConfig, camera: dkslam_geom::PinholeCamera) -> crate::Result<Self> {
        Self::from_slam(Slam::new(config, camera)?)
    }

    /// Runs `slam` (new, localising, or part-way through a sequence) on threads.
    ///
    /// # Errors
    /// [`SlamError::Pipeline`] when a thread cannot be started.
    pub fn from_slam(slam: Slam) -> crate::Result<Self> {
        let extractor_name = slam.extractor_name();
        let (input, extractor, mut core) = slam.into_parts();
        // One extractor per worker: the Slam's, and copies built from the configuration.
        let workers = core.config.extractor.extraction_workers();
        let ex_config = core
            .config
            .extractor
            .extractor_config(core.camera.width, core.camera.height);
        let mut extractors = vec![extractor];
        for _ in 1..workers {
            extractors.push(build_extractor(&core.config, ex_config)?);
        }
        if core.config.loop_closing.enabled && core.config.loop_closing.global_ba {
            core.run_global_ba_on_a_thread()?;
        }
        // `AsyncSlam` is async whatever the configuration says; its thread choices apply.
        let (local_mapping, loop_thread) = core.config.threading.async_threads();
        if core.config.loop_closing.enabled && loop_thread {
            core.run_loop_closing_on_a_thread()?;
        }
        match local_mapping {
            LocalMapping::InPlace => {}
            LocalMapping::LocalBaThread => core.run_local_ba_on_a_thread()?,
            LocalMapping::MappingThread => core.run_local_mapping_on_a_thread()?,
        }
        let spawn_error = |what: &str, e: std::io::Error| {
            SlamError::Pipeline(format!("cannot start the {what} thread: {e}"))
        };
        let (mut images, mut feature_rxs, mut extraction) = (vec![], vec![], vec![]);
        for (k, extractor) in extractors.into_iter().enumerate() {
            let (image_tx, image_rx) = mpsc::sync_channel::<Input>(QUEUE_FRAMES);
            let (features, feature_rx) = mpsc::sync_channel::<crate::Result<Work>>(QUEUE_FRAMES);
            let name = if workers == 1 {
                "extract".to_string()
            } else {
                format!("extract-{k}")
            };
            let handle = dkslam_base::thread::spawn(&name, move || {
                extraction_worker(extractor, &image_rx, &features)
            })
            .map_err(|e| spawn_error("extraction", e))?;
            images.push(image_tx);
            feature_rxs.push(feature_rx);
            extraction.push(handle);
        }
        let (outcome_tx, outcomes) = mpsc::channel();
        let tracking = dkslam_base::thread::spawn("track", move || {
            // The workers took the frames in turn; take their features in the same turn.
            for e in feature_rxs.iter().cycle().map_while(|rx| rx.recv().ok()) {
                let out = e.and_then(|w| {
                    // The frames dropped before this one come out first, in their order.
                    for t in w.dropped {
                        let _ = outcome_tx.send(Ok(core.skip(t, LostReason::Dropped)));
                    }
                    match w.job {
                        Job::Frame(e) => core.process(e),
                        Job::Skip(timestamp_ns, reason) => Ok(core.skip(timestamp_ns, reason)),
                    }
                });
                let failed = out.is_err();
                if outcome_tx.send(out).is_err() || failed {
                    break;
                }
            }
            core
        })
        .map_err(|e| spawn_error("tracking", e))?;
        Ok(Self {
            input,
            extractor_name,
            images: Some(images),
            next_worker: 0,
            outcomes,
            extraction,
            tracking: Some(tracking),
            pending: 0,
            dropped: Vec::new(),
        })
    }

    /// The extractor's name (for reports).
    pub fn extractor_name(&self) -> &str {
        &self.extractor_name
    }

    /// Frames submitted.
    pub fn frames(&self) -> usize {
        self.input.frames()
    }

    /// Frames submitted whose outcome has not been received yet.
    pub fn pending(&self) -> usize {
        self.pending
    }

    /// Hands one image over (8-bit grayscale, the camera's size, timestamps increasing).
    ///
    /// # Errors
    /// [`SlamError::ImageSize`], [`SlamError::Timestamp`] at once; [`SlamError::Pipeline`]
    /// when the pipeline has stopped (the error that stopped it comes out of
    /// [`AsyncSlam::recv`] or [`AsyncSlam::finish`]).
    pub fn submit(&mut self, image: GrayImage, timestamp_ns: i64) -> crate::Result<()> {
        let (w, h) = (image.width(), image.height());
        let admit = |c: &mut InputCheck| c.admit(w, h, timestamp_ns);
        self.hand_over(timestamp_ns, admit, Item::Image(image), true)
            .map(|_| ())
    }

    /// Hands over a frame whose image could not be used, as [`Slam::skip_frame`] does: its
    /// outcome comes back in order, untracked.
    ///
    /// # Errors
    /// [`SlamError::Timestamp`] at once; [`SlamError::Pipeline`] when the pipeline has stopped.
    pub fn skip_frame(&mut self, timestamp_ns: i64, reason: &str) -> crate::Result<()> {
        let reason = LostReason::BadFrame {
            reason: reason.to_string(),
        };
        let admit = |c: &mut InputCheck| c.admit_skipped(timestamp_ns);
        self.hand_over(timestamp_ns, admit, Item::Skip(reason), true)
            .map(|_| ())
    }

    /// Hands one image over if the pipeline can take it now, without waiting: for a live
    /// camera that must not be held up. When [`QUEUE_FRAMES`] images already wait for
    /// the extraction worker whose turn it is, the frame is dropped instead and `Ok(false)` says so; it keeps its index and
    /// its place in the trajectory, and its outcome comes back in order, untracked, with
    /// [`LostReason::Dropped`]. Nothing is dropped silently, and the queues stay bounded.
    /// [`FrameOutcome::latency`] shows how long the frames that were taken waited.
    ///
    /// # Errors
    /// As [`AsyncSlam::submit`].
    pub fn try_submit(&mut self, image: GrayImage, timestamp_ns: i64) -> crate::Result<bool> {
        let (w, h) = (image.width(), image.height());
        let admit = |c: &mut InputCheck| c.admit(w, h, timestamp_ns);
        self.hand_over(timestamp_ns, admit, Item::Image(image), false)
    }

    /// Admits a frame and hands it to the extraction thread with the frames dropped before
    /// it; `wait`: block while the queue is full, else drop the frame then (`Ok(false)`).
    fn hand_over(
        &mut self,
        timestamp_ns: i64,
        admit: impl FnOnce(&mut InputCheck) -> crate::Result<usize>,
        item: Item,
        wait: bool,
    ) -> crate::Result<bool> {
        let stopped =
            || SlamError::Pipeline("the pipeline stopped; recv or finish gives the reason".into());
        let senders = self
            .images
            .as_ref()
            .ok_or_else(|| SlamError::Pipeline("finished".into()))?;
        let sender = &senders[self.next_worker];
        let mut check = self.input;
        let input = Input {
            index: admit(&mut check)?,
            timestamp_ns,
            submitted: Instant::now(),
            dropped: std::mem::take(&mut self.dropped),
            item,
        };
        let taken = if wait {
            sender.send(input).map_err(|_| stopped())?;
            true
        } else {
            match sender.try_send(input) {
                Ok(()) => true,
                Err(mpsc::TrySendError::Full(input)) => {
                    self.dropped = input.dropped;
                    self.dropped.push(timestamp_ns);
                    false
                }
                Err(mpsc::TrySendError::Disconnected(_)) => return Err(stopped()),
            }
        };
        self.input = check;
        self.pending += 1;
        if taken {
            self.next_worker = (self.next_worker + 1) % senders.len();
        }
        Ok(taken)
    }

    /// Frames dropped by [`AsyncSlam::try_submit`] whose outcome has not been handed to the
    /// pipeline yet (they go with the next frame taken, or at [`AsyncSlam::finish`]).
    pub fn dropped_pending(&self) -> usize {
        self.dropped.len()
    }

    /// The next outcome if one is ready.
    pub fn try_recv(&mut self) -> Option<crate::Result<FrameOutcome>> {
        let r = self.outcomes.try_recv().ok()?;
        self.pending = self.pending.saturating_sub(1);
        Some(r)
    }

    /// The next outcome, waiting for it; `None` when every frame submitted has come out (or
    /// the pipeline stopped).
    pub fn recv(&mut self) -> Option<crate::Result<FrameOutcome>> {
        if self.pending == 0 {
            return None;
        }
        let r = self.outcomes.recv().ok()?;
        self.pending -= 1;
        Some(r)
    }

    /// Waits for every frame submitted and for a global BA in flight (merged into the map),
    /// stops the threads, and returns the [`Slam`] with the outcomes not received yet.
    ///
    /// # Errors
    /// The first error among those outcomes; [`SlamError::Pipeline`] when a thread panicked.
    pub fn finish(mut self) -> crate::Result<(Slam, Vec<FrameOutcome>)> {
        // Frames dropped after the last one taken still get their outcome.
        if let Some(senders) = self.images.as_ref() {
            let dropped = std::mem::take(&mut self.dropped);
            if let Some((&last, before)) = dropped.split_last() {
                let _ = senders[self.next_worker].send(Input {
                    index: usize::MAX,
                    timestamp_ns: last,
                    submitted: Instant::now(),
                    dropped: before.to_vec(),
                    item: Item::Skip(LostReason::Dropped),
                });
            }
        }
        self.images = None;
        let mut rest = Vec::new();
        let mut first_error = None;
        for r in self.outcomes.iter() {
            match r {
                Ok(o) => rest.push(o),
                Err(e) => {
                    first_error.get_or_insert(e);
                }
            }
        }
        let mut extractors = Vec::new();
        for handle in std::mem::take(&mut self.extraction) {
            extractors.extend(join(Some(handle), "extraction")?);
        }
        let core = join(self.tracking.take(), "tracking")?;
        if let Some(e) = first_error {
            return Err(e);
        }
        // The first worker's extractor is the Slam's own; the copies go.
        let (Some(extractor), Some(mut core)) = (extractors.into_iter().next(), core) else {
            return Err(SlamError::Pipeline("finished twice".into()));
        };
        if let Some(r) = core.finish_threads()? {
            tracing::info!(keyframes = r.keyframes, "last global BA merged at the end");
        }
        Ok((Slam::from_parts(self.input, extractor, core), rest))
    }
}

/// An extraction worker: extracts the frames of `images` in their order and sends each
/// result on; stops at the first error (sent on) or when either side has gone. Returns its
/// extractor.
fn extraction_worker(
    mut extractor: Box<dyn FeatureExtractor>,
    images: &Receiver<Input>,
    features: &SyncSender<crate::Result<Work>>,
) -> Box<dyn FeatureExtractor> {
    for input in images {
        let Input {
            index,
            timestamp_ns,
            submitted,
            dropped,
            item,
        } = input;
        let job = match item {
            Item::Image(image) => {
                extract(extractor.as_mut(), index, &image, timestamp_ns).map(|mut e| {
                    e.submitted = submitted;
                    Job::Frame(e)
                })
            }
            Item::Skip(reason) => Ok(Job::Skip(timestamp_ns, reason)),
        };
        let e = job.map(|job| Work { dropped, job });
        let failed = e.is_err();
        if features.send(e).is_err() || failed {
            break;
        }
    }
    extractor
}

/// Waits for a pipeline thread, if it was started; a panic becomes [`SlamError::Pipeline`]
/// naming the thread.
fn join<T>(handle: Option<JoinHandle<T>>, thread: &str) -> Result<Option<T>, SlamError> {
    handle
        .map(JoinHandle::join)
        .transpose()
        .map_err(|_| SlamError::Pipeline(format!("the {thread} thread panicked")))
}
