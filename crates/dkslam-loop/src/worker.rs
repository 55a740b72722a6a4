//! The loop-closing thread of the async mode: [`LoopWorker`].
//!
//! ORB-SLAM's loop closer runs on its own thread and locks the map only to write its
//! correction. Here the map stays on the caller's (tracking) thread, as with
//! [`dkslam_map::BaWorker`], and the work goes out in two jobs:
//!
//! 1. **Verification.** [`LoopWorker::submit`] selects the candidates on the caller's thread
//!    (cheap: the BoW result and the covisibility). Only when there are candidates to verify
//!    does it copy the map ([`Map::snapshot`], without the BoW database) and hand the copy to
//!    the thread, which verifies them ([`crate::verify()`], the same as the sync mode).
//! 2. **Essential graph.** When a loop verifies, [`LoopWorker::poll`] (on the caller's thread,
//!    before a later frame) propagates the Sim(3) to the current keyframe's neighbourhood on the
//!    map as it is then, searches the fusions only to predict the loop connections, builds the
//!    Sim(3) essential graph and hands it to the thread.
//! 3. **Write-back.** When the graph is solved, a later [`LoopWorker::poll`] applies it: every
//!    keyframe of the graph takes the graph's change of its pose (relative to its pose at the
//!    export, so a local or global BA written back meanwhile is kept), a keyframe made since
//!    then follows its nearest ancestor in the spanning tree, landmarks follow their keyframes
//!    ([`Map::apply_sim3_correction`]); then the loop landmarks are fused into the corrected
//!    neighbourhood, and the loop edge is added. The global BA is left to the caller
//!    ([`crate::LoopClosure::global_ba_deferred`]), which solves it on a
//!    [`dkslam_map::BaWorker`].
//!
//! Differences from the sync mode ([`crate::LoopCloser::process`]), each because the tracking
//! thread goes on: the loop is closed some frames after its keyframe (the verification and the
//! graph take their time on the thread); the fusion follows the graph instead of preceding it,
//! so the graph's loop connections are the predicted ones (each fused keyframe linked to the
//! fused landmarks' observers); once a loop is accepted, verifications of later keyframes that
//! were started on the older map are dropped (they would close the same loop again), as is
//! everything started on a map the tracker has given up since (the `epoch`).

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use dkslam_ba::Sim3PoseGraph;
use dkslam_base::thread::Worker;
use dkslam_bow::LoopResult;
use dkslam_geom::Sim3;
use dkslam_map::{KeyframeId, Map, MapError};

use crate::closer::{new_closure, verify_candidates, Candidates, LoopCloser};
use crate::config::LoopConfig;
use crate::correct::{
    essential_graph_problem, fuse, fusion_actions, predicted_connections, propagate,
    solve_essential_graph,
};
use crate::error::{LoopError, Result};
use crate::outcome::{LoopClosure, LoopOutcome, LoopTimings, Rejection};
use crate::verify::VerifiedLoop;

/// Jobs waiting for the thread.
const QUEUE: usize = 4;

enum Job {
    Verify {
        generation: u64,
        epoch: usize,
        map: Box<Map>,
        current: KeyframeId,
        candidates: Vec<KeyframeId>,
        score: f64,
        timings: LoopTimings,
    },
    Graph {
        generation: u64,
        epoch: usize,
        ids: Vec<KeyframeId>,
        graph: Box<Sim3PoseGraph>,
        iterations: usize,
    },
}

enum Done {
    Verified {
        generation: u64,
        epoch: usize,
        current: KeyframeId,
        verified: Option<(KeyframeId, Box<VerifiedLoop>)>,
        rejected: Vec<(KeyframeId, Rejection)>,
        score: f64,
        timings: LoopTimings,
    },
    Graph {
        generation: u64,
        epoch: usize,
        solved: BTreeMap<KeyframeId, Sim3>,
        time: Duration,
    },
}

/// A loop whose essential graph is on the thread.
struct Pending {
    generation: u64,
    epoch: usize,
    verified: Box<VerifiedLoop>,
    closure: Box<LoopClosure>,
    /// The graph's keyframes' `world_from_cam` at the export.
    exported: BTreeMap<KeyframeId, Sim3>,
}

/// Loop closing on its own thread (see the module docs): detection on the caller's thread,
/// verification and the essential graph on the loop thread, the write-back on the caller's
/// thread in [`LoopWorker::poll`]. Dropping it stops the thread after its current job.
///
/// ```no_run
/// use dkslam_loop::{LoopConfig, LoopOutcome, LoopWorker};
/// # fn run(map: &mut dkslam_map::Map, kf: dkslam_map::KeyframeId, bow: dkslam_bow::LoopResult) -> dkslam_loop::Result<()> {
/// let mut worker = LoopWorker::spawn(LoopConfig::default())?;
/// // After each keyframe (epoch 0: the first map of the run):
/// worker.submit(map, 0, kf, &bow)?;
/// // Before each frame, and with `wait` at the end:
/// for outcome in worker.poll(map, 0, false)? {
///     if let LoopOutcome::Closed(c) = outcome {
///         println!("loop {} -> {} written back", c.current, c.loop_keyframe);
///     }
/// }
/// # Ok(()) }
/// ```
pub struct LoopWorker {
    closer: LoopCloser,
    worker: Worker<Job, Done>,
    /// Of the latest accepted loop (or invalidation); older results are dropped.
    generation: u64,
    in_flight: usize,
    pending: Option<Pending>,
    /// Keyframes submitted while a loop's graph was on the thread, with their epoch: they are
    /// detected again on the corrected map once it is written back.
    deferred: Vec<(usize, KeyframeId, LoopResult)>,
}

impl std::fmt::Debug for LoopWorker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LoopWorker")
            .field("in_flight", &self.in_flight)
            .field("graph_pending", &self.pending.is_some())
            .field("closures", &self.closer.closures().len())
            .finish()
    }
}

fn stopped() -> LoopError {
    LoopError::Map(MapError::Thread("the loop-closing thread stopped".into()))
}

fn run_job(job: Job, config: &LoopConfig) -> Done {
    match job {
        Job::Verify {
            generation,
            epoch,
            map,
            current,
            candidates,
            score,
            mut timings,
        } => {
            let found = verify_candidates(&map, current, &candidates, config);
            timings.verify = found.time;
            Done::Verified {
                generation,
                epoch,
                current,
                verified: found.verified.map(|(k, v)| (k, Box::new(v))),
                rejected: found.rejected,
                score,
                timings,
            }
        }
        Job::Graph {
            generation,
            epoch,
            ids,
            graph,
            iterations,
        } => {
            let t = Instant::now();
            let solved = solve_essential_graph(&ids, *graph, iterations);
            Done::Graph {
                generation,
                epoch,
                solved,
                time: t.elapsed(),
            }
        }
    }
}

impl LoopWorker {
    /// Starts the thread; the configuration is validated.
    ///
    /// # Errors
    /// [`LoopError::InvalidConfig`]; [`LoopError::Map`] with [`MapError::Thread`] when the
    /// thread cannot be started.
    pub fn spawn(config: LoopConfig) -> Result<Self> {
        let closer = LoopCloser::new(config)?;
        let worker =
            Worker::spawn("loop", QUEUE, move |job: Job| run_job(job, &config)).map_err(|e| {
                LoopError::Map(MapError::Thread(format!(
                    "cannot start the loop-closing thread: {e}"
                )))
            })?;
        Ok(Self {
            closer,
            worker,
            generation: 0,
            in_flight: 0,
            pending: None,
            deferred: Vec::new(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &LoopConfig {
        self.closer.config()
    }

    /// Jobs on the thread whose result has not been taken yet.
    pub fn in_flight(&self) -> usize {
        self.in_flight
    }

    /// Whether a verified loop's correction is on the thread (keyframes submitted meanwhile
    /// wait for it).
    pub fn correcting(&self) -> bool {
        self.pending.is_some()
    }

    /// `(current, loop keyframe)` of every loop written back so far.
    pub fn closures(&self) -> &[(KeyframeId, KeyframeId)] {
        self.closer.closures()
    }

    fn send(&mut self, job: Job) -> Result<()> {
        self.worker.send(job).map_err(|_| stopped())?;
        self.in_flight += 1;
        Ok(())
    }

    /// Drops every result still to come (the tracker started a new map, or the map was
    /// replaced).
    pub fn invalidate(&mut self) {
        self.generation += 1;
        self.pending = None;
        self.deferred.clear();
    }

    /// Loop detection for the keyframe `current` just added to `map` (the `epoch`-th map of
    /// the run), given the loop result the BoW database returned for it. Returns the outcome
    /// when it is known at once (disabled, no candidate, every candidate covisible), or `None`
    /// when the candidates went to the thread for verification; their outcome comes out of a
    /// later [`LoopWorker::poll`]. While a loop's correction is on the thread, the keyframe
    /// waits for it and is detected on the corrected map (as ORB-SLAM's loop closer takes the
    /// keyframes queued during a correction afterwards); it then most likely sees its
    /// candidates as covisible, since the correction fused the loop into its neighbourhood.
    ///
    /// # Errors
    /// [`LoopError::Map`] when the thread has stopped.
    pub fn submit(
        &mut self,
        map: &Map,
        epoch: usize,
        current: KeyframeId,
        bow: &LoopResult,
    ) -> Result<Option<LoopOutcome>> {
        if !self.config().enabled {
            return Ok(Some(LoopOutcome::Disabled));
        }
        if self.pending.as_ref().is_some_and(|p| p.epoch != epoch) {
            // The tracker gave the corrected map up: its correction will not be written back.
            self.invalidate();
        }
        if self.pending.is_some() {
            self.deferred.push((epoch, current, *bow));
            return Ok(None);
        }
        let t = Instant::now();
        let (candidates, score) = match self.closer.candidates(map, current, bow) {
            Candidates::Some(c, score) => (c, score),
            Candidates::None(reason) => return Ok(Some(LoopOutcome::NoCandidate(reason))),
            Candidates::AllCovisible(candidates) => {
                return Ok(Some(LoopOutcome::Rejected {
                    candidates,
                    timings: LoopTimings {
                        detect: t.elapsed(),
                        ..Default::default()
                    },
                }));
            }
        };
        let snapshot = Box::new(map.snapshot());
        let timings = LoopTimings {
            detect: t.elapsed(),
            ..Default::default()
        };
        tracing::debug!(%current, candidates = candidates.len(), detect_and_copy = ?timings.detect, "loop candidates to verify");
        self.send(Job::Verify {
            generation: self.generation,
            epoch,
            map: snapshot,
            current,
            candidates,
            score,
            timings,
        })?;
        Ok(None)
    }

    /// Takes the thread's finished work for `map` (the `epoch`-th map): rejected candidates
    /// come out as [`LoopOutcome::Rejected`]; a verified loop starts its essential graph; a
    /// solved graph is written back and comes out as [`LoopOutcome::Closed`] (with the global
    /// BA deferred to the caller when the configuration asks for one). `wait` blocks until
    /// nothing is in flight (the end of a run).
    ///
    /// # Errors
    /// [`LoopError::Map`] when the thread has stopped or the map refuses the write-back.
    pub fn poll(&mut self, map: &mut Map, epoch: usize, wait: bool) -> Result<Vec<LoopOutcome>> {
        let mut out = Vec::new();
        while self.in_flight > 0 {
            let Some(done) = self.worker.next(wait).map_err(|_| stopped())? else {
                break;
            };
            self.in_flight -= 1;
            match done {
                Done::Verified {
                    generation,
                    epoch: e,
                    current,
                    verified,
                    rejected,
                    score,
                    timings,
                } => {
                    if generation != self.generation || e != epoch {
                        tracing::debug!(%current, "loop verification of an older map dropped");
                        continue;
                    }
                    match verified {
                        None => out.push(LoopOutcome::Rejected {
                            candidates: rejected,
                            timings,
                        }),
                        Some((k, v)) => {
                            if let Some(o) =
                                self.start_graph(map, epoch, current, k, v, score, timings)?
                            {
                                out.push(o);
                            }
                        }
                    }
                }
                Done::Graph {
                    generation,
                    epoch: e,
                    solved,
                    time,
                } => {
                    let Some(p) = self.pending.take_if(|p| p.generation == generation) else {
                        tracing::debug!("essential graph of a superseded loop dropped");
                        continue;
                    };
                    if p.epoch == e && e == epoch {
                        out.push(LoopOutcome::Closed(self.write_back(map, p, solved, time)?));
                    } else {
                        tracing::debug!("essential graph of an older map dropped");
                    }
                    for (e, current, bow) in std::mem::take(&mut self.deferred) {
                        if e != epoch || map.keyframe(current).is_none() {
                            continue;
                        }
                        if let Some(o) = self.submit(map, epoch, current, &bow)? {
                            out.push(o);
                        }
                    }
                }
            }
        }
        Ok(out)
    }

    /// A verified loop: the propagation, the predicted connections and the essential graph on
    /// `map` as it is now; the graph goes to the thread.
    #[allow(clippy::too_many_arguments)]
    fn start_graph(
        &mut self,
        map: &Map,
        epoch: usize,
        current: KeyframeId,
        k: KeyframeId,
        v: Box<VerifiedLoop>,
        score: f64,
        mut timings: LoopTimings,
    ) -> Result<Option<LoopOutcome>> {
        if map.keyframe(current).is_none() || map.keyframe(k).is_none() {
            return Ok(Some(LoopOutcome::Rejected {
                candidates: vec![(k, Rejection::Gone)],
                timings,
            }));
        }
        let t = Instant::now();
        let config = *self.config();
        let Some(p) = propagate(map, current, &v, &config)? else {
            return Ok(None);
        };
        let actions = fusion_actions(map, current, &v, &config, &p.corrected);
        let loop_pair = (current.min(k), current.max(k));
        let connections = predicted_connections(map, &actions, &p.connected, loop_pair);
        let (ids, graph) = essential_graph_problem(map, k, &config, &p, &connections);
        timings.correct = t.elapsed();
        let mut closure = Box::new(new_closure(map, current, k, &v, score, timings));
        closure.corrected_keyframes = p.corrected.len();
        closure.loop_connections = connections.len();
        closure.essential_keyframes = graph.nodes.len();
        closure.essential_edges = graph.edges.len();
        let exported = p
            .uncorrected
            .iter()
            .map(|(k, w)| (*k, Sim3::from_se3(w)))
            .collect();
        // Everything started on the map before this loop's correction is stale from now on.
        self.generation += 1;
        tracing::info!(%current, loop_keyframe = %k, keyframes = ids.len(), "loop verified; essential graph to the loop thread");
        self.send(Job::Graph {
            generation: self.generation,
            epoch,
            ids,
            graph: Box::new(graph),
            iterations: config.essential_iterations,
        })?;
        self.pending = Some(Pending {
            generation: self.generation,
            epoch,
            verified: v,
            closure,
            exported,
        });
        Ok(None)
    }

    /// Writes a solved essential graph back into `map` (see the module docs).
    fn write_back(
        &mut self,
        map: &mut Map,
        p: Pending,
        solved: BTreeMap<KeyframeId, Sim3>,
        graph_time: Duration,
    ) -> Result<Box<LoopClosure>> {
        let t = Instant::now();
        let config = *self.config();
        let mut closure = p.closure;
        closure.timings.essential_graph = graph_time;
        // Each solved keyframe's change since the export, applied to its pose now; a keyframe
        // made since the export follows its nearest solved ancestor.
        let mut delta: BTreeMap<KeyframeId, Sim3> = BTreeMap::new();
        for (k, s) in &solved {
            if let Some(e) = p.exported.get(k) {
                delta.insert(*k, s.compose(&e.inverse()));
            }
        }
        map.inherit_from_ancestors(&mut delta);
        let corrected: BTreeMap<KeyframeId, Sim3> = map
            .keyframes()
            .filter_map(|kf| {
                let d = delta.get(&kf.id())?;
                Some((kf.id(), d.compose(&Sim3::from_se3(kf.world_from_cam()))))
            })
            .collect();
        map.apply_sim3_correction(&corrected)?;
        let applied = t.elapsed();
        // The fusion, with the corrected poses.
        let current = closure.current;
        let k = closure.loop_keyframe;
        if map.keyframe(current).is_some() {
            let mut poses: BTreeMap<KeyframeId, Sim3> = BTreeMap::new();
            let neighbourhood = std::iter::once(current).chain(
                map.covisible_above(current, config.min_neighbour_weight.max(1))?
                    .into_iter()
                    .filter(|n| *n != k),
            );
            for n in neighbourhood {
                if let Some(kf) = map.keyframe(n) {
                    poses.insert(n, Sim3::from_se3(kf.world_from_cam()));
                }
            }
            closure.fused = fuse(map, current, &p.verified, &config, &poses)?;
            if map.keyframe(k).is_some() {
                map.add_loop_edge(current, k)?;
            }
        }
        tracing::debug!(?applied, total = ?t.elapsed(), "loop written back");
        closure.timings.correct += t.elapsed();
        closure.global_ba_deferred = config.global_ba;
        self.closer.record(current, k);
        tracing::info!(%current, loop_keyframe = %k, keyframes = corrected.len(), fused = closure.fused, scale = closure.correction.scale, "loop closed (written back)");
        Ok(closure)
    }
}
