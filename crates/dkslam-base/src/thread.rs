//! The one place where dkslam starts threads: [`spawn`] for a named thread, and [`Worker`],
//! a named thread that runs one kind of job from a bounded queue and sends each result back
//! in order. Every dkslam thread is started here (the pipeline's extraction and tracking
//! threads, the mapping thread, the BA and loop-closing workers, the BoW tree rebuilds), so
//! they share their naming (`dkslam-` plus the name), their shutdown (a worker's queue is
//! closed and its thread joined when it is dropped) and how a stopped thread is reported
//! ([`Stopped`]).
//!
//! ```
//! use dkslam_base::thread::Worker;
//! let squares = Worker::spawn("doc-squares", 2, |x: u64| x * x).unwrap();
//! squares.send(3).unwrap();
//! squares.send(4).unwrap();
//! assert_eq!(squares.recv(), Ok(9));
//! assert_eq!(squares.recv(), Ok(16));
//! assert_eq!(squares.try_recv(), Ok(None));
//! ```

use std::sync::mpsc::{self, Receiver, SyncSender, TryRecvError};
use std::thread::JoinHandle;

/// Starts a thread named `dkslam-{name}` running `f`.
///
/// # Errors
/// The operating system's error when the thread cannot be created.
pub fn spawn<T, F>(name: &str, f: F) -> std::io::Result<JoinHandle<T>>
where
    T: Send + 'static,
    F: FnOnce() -> T + Send + 'static,
{
    std::thread::Builder::new()
        .name(format!("dkslam-{name}"))
        .spawn(f)
}

/// A worker's thread has stopped: its job panicked (the job and its result are lost).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Stopped;

impl std::fmt::Display for Stopped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("the worker thread stopped")
    }
}

impl std::error::Error for Stopped {}

/// A named thread that runs `job` on each value sent to it, one at a time and in order, and
/// sends the results back in the same order. The queue holds `queue` jobs beyond the one
/// running ([`Worker::send`] blocks while it is full). Dropping the worker closes the queue and
/// waits for the thread to finish the jobs already sent.
pub struct Worker<J, R> {
    jobs: Option<SyncSender<J>>,
    results: Receiver<R>,
    thread: Option<JoinHandle<()>>,
}

impl<J, R> std::fmt::Debug for Worker<J, R> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let name = self
            .thread
            .as_ref()
            .and_then(|t| t.thread().name().map(str::to_owned));
        f.debug_struct("Worker").field("thread", &name).finish()
    }
}

impl<J: Send + 'static, R: Send + 'static> Worker<J, R> {
    /// Starts the thread `dkslam-{name}`.
    ///
    /// # Errors
    /// The operating system's error when the thread cannot be created.
    pub fn spawn<F>(name: &str, queue: usize, mut job: F) -> std::io::Result<Self>
    where
        F: FnMut(J) -> R + Send + 'static,
    {
        let (jobs, job_rx) = mpsc::sync_channel::<J>(queue);
        let (done, results) = mpsc::channel::<R>();
        let thread = spawn(name, move || {
            for j in job_rx {
                if done.send(job(j)).is_err() {
                    break;
                }
            }
        })?;
        Ok(Self {
            jobs: Some(jobs),
            results,
            thread: Some(thread),
        })
    }

    /// Queues a job; the job comes back as the error when the thread has stopped.
    ///
    /// # Errors
    /// The job itself, when the thread has stopped.
    pub fn send(&self, job: J) -> Result<(), J> {
        match self.jobs.as_ref() {
            Some(jobs) => jobs.send(job).map_err(|e| e.0),
            None => Err(job),
        }
    }

    /// The next result, waiting for it.
    ///
    /// # Errors
    /// [`Stopped`] when the thread has stopped with no result left.
    pub fn recv(&self) -> Result<R, Stopped> {
        self.results.recv().map_err(|_| Stopped)
    }

    /// The next result if there is one.
    ///
    /// # Errors
    /// [`Stopped`] when the thread has stopped with no result left.
    pub fn try_recv(&self) -> Result<Option<R>, Stopped> {
        match self.results.try_recv() {
            Ok(r) => Ok(Some(r)),
            Err(TryRecvError::Empty) => Ok(None),
            Err(TryRecvError::Disconnected) => Err(Stopped),
        }
    }

    /// [`Worker::recv`] when `wait`, else [`Worker::try_recv`].
    ///
    /// # Errors
    /// As those.
    pub fn next(&self, wait: bool) -> Result<Option<R>, Stopped> {
        if wait {
            self.recv().map(Some)
        } else {
            self.try_recv()
        }
    }
}

impl<J, R> Drop for Worker<J, R> {
    fn drop(&mut self) {
        self.jobs = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_come_back_in_order_and_a_panic_is_reported() {
        let w = Worker::spawn("test-order", 4, |x: u32| {
            assert!(x != 99, "job 99 fails");
            x + 1
        })
        .unwrap();
        for x in 0..5 {
            w.send(x).unwrap();
        }
        let got: Vec<u32> = (0..5).map(|_| w.recv().unwrap()).collect();
        assert_eq!(got, vec![1, 2, 3, 4, 5]);
        assert_eq!(w.try_recv(), Ok(None));
        w.send(99).unwrap();
        assert_eq!(w.recv(), Err(Stopped));
        // The stopped thread gives the job back.
        assert_eq!(w.send(7), Err(7));
        assert_eq!(w.next(false), Err(Stopped));
    }

    #[test]
    fn threads_are_named() {
        let t = spawn("test-name", || {
            std::thread::current().name().map(str::to_owned)
        })
        .unwrap();
        assert_eq!(t.join().unwrap().as_deref(), Some("dkslam-test-name"));
    }

    #[test]
    fn dropping_a_worker_finishes_the_jobs_sent() {
        let (tx, rx) = std::sync::mpsc::channel();
        let w = Worker::spawn("test-drop", 8, move |x: u32| {
            std::thread::sleep(std::time::Duration::from_millis(5));
            tx.send(x).unwrap();
        })
        .unwrap();
        for x in 0..3 {
            w.send(x).unwrap();
        }
        drop(w);
        assert_eq!(rx.try_iter().collect::<Vec<_>>(), vec![0, 1, 2]);
    }
}
