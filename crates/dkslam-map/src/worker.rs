//! A thread that solves exported BA problems while the map goes on changing: the local BA of
//! each keyframe (the mapping thread of an async run) and the global BA after a loop closure.
//! The map stays on the caller's thread; problems go out as [`BaExport`]s and come back solved
//! for [`Map::import_ba`] or [`Map::import_ba_merged`].

use dkslam_base::thread::Worker;

use dkslam_ba::{solve, BaError, BaOptions, BaProblem, BaReport};

use crate::ba::BaExport;
use crate::error::{MapError, Result};
#[cfg(doc)]
use crate::Map;

struct Job {
    generation: u64,
    epoch: usize,
    export: BaExport,
    options: BaOptions,
}

/// A problem solved by a [`BaWorker`], with what it needs to go back into the map.
#[derive(Debug)]
pub struct Solved {
    /// The `epoch` it was started with (which map of a run it belongs to).
    pub epoch: usize,
    /// The export it was solved from.
    pub export: BaExport,
    /// The solved problem.
    pub problem: BaProblem,
    /// The solver's report (usable: [`BaReport::is_usable`]).
    pub report: BaReport,
}

struct Done {
    generation: u64,
    epoch: usize,
    export: BaExport,
    problem: BaProblem,
    report: std::result::Result<BaReport, BaError>,
}

/// A thread that solves exported BA problems (the global BA after a loop closure, and each
/// keyframe's local BA) while tracking goes on; results come back in order, and those of jobs
/// superseded by a later [`BaWorker::start`] or by [`BaWorker::invalidate`] are dropped.
/// Dropping it stops the thread after the job it is solving.
pub struct BaWorker {
    what: &'static str,
    worker: Worker<Job, Done>,
    /// Of the latest job started (or of the latest invalidation); older results are dropped.
    generation: u64,
    in_flight: usize,
}

impl std::fmt::Debug for BaWorker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BaWorker")
            .field("what", &self.what)
            .field("in_flight", &self.in_flight)
            .finish()
    }
}

impl BaWorker {
    /// Starts the thread; `what` names it in thread names and messages (`global BA`, `local
    /// BA`).
    ///
    /// # Errors
    /// [`MapError::Thread`] when the thread cannot be started.
    pub fn spawn(what: &'static str) -> Result<Self> {
        let name = what.replace(' ', "-").to_lowercase();
        let worker = Worker::spawn(&name, 2, |job: Job| {
            let mut problem = job.export.problem.clone();
            let report = solve(&mut problem, &job.options);
            Done {
                generation: job.generation,
                epoch: job.epoch,
                export: job.export,
                problem,
                report,
            }
        })
        .map_err(|e| MapError::Thread(format!("cannot start the {what} thread: {e}")))?;
        Ok(Self {
            what,
            worker,
            generation: 0,
            in_flight: 0,
        })
    }

    /// Jobs handed over whose result has not been taken yet.
    pub fn in_flight(&self) -> usize {
        self.in_flight
    }

    /// Hands `export` (of the `epoch`-th map of the run) to the thread; results of the jobs
    /// before it will be dropped. An export without points is not started.
    ///
    /// # Errors
    /// [`MapError::Thread`] when the thread has stopped.
    pub fn start(&mut self, export: BaExport, epoch: usize, options: BaOptions) -> Result<()> {
        if export.problem.points.is_empty() {
            return Ok(());
        }
        self.generation += 1;
        let job = Job {
            generation: self.generation,
            epoch,
            export,
            options,
        };
        let what = self.what;
        self.worker
            .send(job)
            .map_err(|_| MapError::Thread(format!("the {what} thread stopped")))?;
        self.in_flight += 1;
        Ok(())
    }

    /// Drops the results of every job started so far (the map moved under them: a loop
    /// correction, a merged global BA).
    pub fn invalidate(&mut self) {
        self.generation += 1;
    }

    /// The latest finished result that is still current, for the `epoch`-th map; older and
    /// superseded ones are dropped, as are unusable solutions and refused problems (logged).
    /// `wait` blocks until no job is in flight.
    ///
    /// # Errors
    /// [`MapError::Thread`] when the thread has stopped.
    pub fn finished(&mut self, epoch: usize, wait: bool) -> Result<Option<Solved>> {
        let what = self.what;
        let stopped = || MapError::Thread(format!("the {what} thread stopped"));
        let mut latest = None;
        while self.in_flight > 0 {
            let Some(done) = self.worker.next(wait).map_err(|_| stopped())? else {
                break;
            };
            self.in_flight -= 1;
            if done.generation != self.generation || done.epoch != epoch {
                tracing::debug!(
                    generation = done.generation,
                    "{what} superseded by a later one, a correction or a new map; dropped"
                );
                continue;
            }
            match done.report {
                Ok(report) if report.is_usable() => {
                    latest = Some(Solved {
                        epoch: done.epoch,
                        export: done.export,
                        problem: done.problem,
                        report,
                    });
                }
                Ok(report) => {
                    tracing::warn!(?report.termination, "{what} not usable; map unchanged");
                }
                Err(e) => tracing::warn!(%e, "{what} refused its problem; map unchanged"),
            }
        }
        Ok(latest)
    }
}
