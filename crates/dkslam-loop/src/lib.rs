//! Loop closing for the dkslam monocular SLAM (DK-SLAM, paper section III.C).
//!
//! For each new keyframe, [`LoopCloser::process`] takes the loop result that the map's online
//! BoW database ([`dkslam_bow`]) returned when the keyframe was added, and:
//!
//! 1. **Detection**: the candidate image and the rest of its temporal island (the database
//!    already skips the recent window and asks for temporal consistency), without keyframes
//!    covisible with the current one.
//! 2. **Verification** ([`verify()`]): brute-force mutual Hamming matches filtered by GMS
//!    (fewer than `min_gms_inliers`, the paper's 20, rejects); a seeded Sim(3) RANSAC on the
//!    matches with landmarks on both sides (Umeyama on 3 points, inliers by reprojection in
//!    both images); Sim(3)-guided matching; [`dkslam_ba::optimize_sim3`]; the loop keyframe's
//!    neighbourhood projected into the current keyframe with the corrected pose, which must
//!    match `min_total_matches` landmarks.
//! 3. **Correction**: the Sim(3) is propagated to the current keyframe's covisible keyframes,
//!    the loop landmarks are fused into them, new covisibility links across the loop become
//!    loop connections, the essential graph (spanning tree, strong covisibility, loop edges and
//!    the new connections) is optimised in Sim(3) with the loop keyframe fixed, every keyframe
//!    and landmark follows its similarity ([`dkslam_map::Map::apply_sim3_correction`], which
//!    also moves the frame trajectory), the loop edge is added, and a global BA runs.
//!
//! Every rejection has a typed reason ([`Rejection`]) and every outcome a [`LoopOutcome`].
//!
//! [`LoopCloser::process`] does all of it in place before it returns (the sync mode).
//! [`LoopWorker`] runs the verification and the essential graph on a thread of its own while
//! the caller goes on changing the map, and writes the correction back in
//! [`LoopWorker::poll`] (the async mode of the `dkslam` facade; see its module docs for what
//! differs).
//!
//! Depends on `dkslam-geom`, `dkslam-features` (the Hamming and GMS matchers), `dkslam-ba`
//! (Sim(3) optimisation, the Sim(3) pose graph, global BA), `dkslam-map` and `dkslam-bow` in the
//! workspace; externally on `nalgebra`, `serde` with `toml` (the configuration), `thiserror` and
//! `tracing`. The crate's
//! [README](https://github.com/dkslam/dkslam/blob/main/crates/dkslam-loop/README.md)
//! (`crates/dkslam-loop/README.md`) shows it with the tracker and on its own thread.
//!
//! # Examples
//!
//! The configuration, and a keyframe for which the BoW database found no candidate:
//!
//! ```
//! use dkslam_bow::{LoopResult, NoLoopReason};
//! use dkslam_loop::{LoopCloser, LoopConfig, LoopOutcome};
//! use dkslam_map::{KeyframeId, Map};
//!
//! // TOML with every field optional; unknown fields are refused.
//! let config = LoopConfig::from_toml("min_gms_inliers = 30\n", "loop.toml").unwrap();
//! assert_eq!(config.min_gms_inliers, 30);
//! assert!(LoopConfig::from_toml("min_gms_inlier = 30\n", "loop.toml").is_err());
//!
//! let mut closer = LoopCloser::new(config).unwrap();
//! let mut map = Map::new();
//! let bow = LoopResult::NoLoop(NoLoopReason::NoCandidate);
//! let outcome = closer.process(&mut map, KeyframeId(0), &bow).unwrap();
//! assert!(matches!(outcome, LoopOutcome::NoCandidate(NoLoopReason::NoCandidate)));
//! assert!(closer.closures().is_empty());
//! ```
//!
//! Every outcome, for a keyframe of a map that the tracker built (`no_run`: it needs such a
//! map; `synthetic::run_loop` builds one with a drifted loop in memory, which takes seconds):
//!
//! ```no_run
//! use dkslam_loop::{LoopCloser, LoopConfig, LoopOutcome};
//! # fn run(map: &mut dkslam_map::Map, kf: dkslam_map::KeyframeId, bow: dkslam_bow::LoopResult) -> dkslam_loop::Result<()> {
//! let mut closer = LoopCloser::new(LoopConfig::default())?;
//! match closer.process(map, kf, &bow)? {
//!     LoopOutcome::Closed(c) => println!("loop {} -> {}: scale {:.3}", c.current, c.loop_keyframe, c.correction.scale),
//!     LoopOutcome::Rejected { candidates, .. } => {
//!         for (k, why) in candidates {
//!             println!("candidate {k} rejected: {why}");
//!         }
//!     }
//!     LoopOutcome::NoCandidate(reason) => println!("no candidate: {reason:?}"),
//!     LoopOutcome::Disabled => {}
//! }
//! # Ok(()) }
//! ```

mod closer;
mod config;
mod correct;
mod error;
mod outcome;
pub mod synthetic;
mod verify;
mod worker;

pub use closer::LoopCloser;
pub use config::{LoopConfig, LOOP_CONFIG_VERSION};
pub use error::{LoopError, Result};
pub use outcome::{LoopClosure, LoopOutcome, LoopTimings, Rejection};
pub use verify::{verify, VerifiedLoop};
pub use worker::LoopWorker;
