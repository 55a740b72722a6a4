//! The loop closer: candidate selection from the BoW database's result, verification, and the
//! correction, for one keyframe at a time (the facade calls it after local mapping, in sync mode
//! before the next frame).

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use dkslam_bow::{LoopResult, NoLoopReason};
use dkslam_geom::Sim3;
use dkslam_map::{KeyframeId, Map};

use crate::config::LoopConfig;
use crate::correct::correct;
use crate::error::Result;
use crate::outcome::{LoopClosure, LoopOutcome, LoopTimings, Rejection};
use crate::verify::{verify, VerifiedLoop};

pub(crate) enum Candidates {
    Some(Vec<KeyframeId>, f64),
    None(NoLoopReason),
    AllCovisible(Vec<(KeyframeId, Rejection)>),
}

/// Loop closing over one map (see the crate docs).
#[derive(Clone, Debug)]
pub struct LoopCloser {
    config: LoopConfig,
    closures: Vec<(KeyframeId, KeyframeId)>,
    defer_global_ba: bool,
}

impl LoopCloser {
    /// A loop closer; the configuration is validated.
    ///
    /// # Errors
    /// [`crate::LoopError::InvalidConfig`].
    pub fn new(config: LoopConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            config,
            closures: Vec::new(),
            defer_global_ba: false,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &LoopConfig {
        &self.config
    }

    /// `(current, loop keyframe)` of every loop closed so far.
    pub fn closures(&self) -> &[(KeyframeId, KeyframeId)] {
        &self.closures
    }

    /// Records a loop closed elsewhere (the loop thread's write-back).
    pub(crate) fn record(&mut self, current: KeyframeId, loop_keyframe: KeyframeId) {
        self.closures.push((current, loop_keyframe));
    }

    /// The keyframes to verify for `current`, best first: the BoW candidate's image, then the
    /// rest of its island by distance to it, without `current`, its covisible keyframes and
    /// keyframes no longer in the map.
    pub(crate) fn candidates(
        &self,
        map: &Map,
        current: KeyframeId,
        bow: &LoopResult,
    ) -> Candidates {
        let c = match bow {
            LoopResult::NoLoop(r) => return Candidates::None(*r),
            LoopResult::Loop(c) => *c,
        };
        let covisible: BTreeSet<KeyframeId> = map
            .covisible_above(current, self.config.min_neighbour_weight)
            .unwrap_or_default()
            .into_iter()
            .collect();
        let mut images: Vec<u32> = (c.island.0..=c.island.1).collect();
        images.sort_by_key(|&i| (i.abs_diff(c.image), i));
        let mut out = Vec::new();
        let mut rejected = Vec::new();
        for i in images {
            let Some(k) = map.keyframe_of_bow_image(i) else {
                continue;
            };
            if k == current || out.contains(&k) {
                continue;
            }
            if covisible.contains(&k) {
                rejected.push((k, Rejection::Covisible));
                continue;
            }
            out.push(k);
            if out.len() >= self.config.max_candidates {
                break;
            }
        }
        if out.is_empty() {
            return Candidates::AllCovisible(rejected);
        }
        Candidates::Some(out, c.score)
    }

    /// Leaves the global BA that follows a correction to the caller (the async mode solves
    /// it on its own thread and merges it with [`dkslam_map::Map::import_ba_merged`]); the
    /// closure then says [`LoopClosure::global_ba_deferred`]. Off by default.
    pub fn set_defer_global_ba(&mut self, defer: bool) {
        self.defer_global_ba = defer;
    }

    /// Runs loop closing for the keyframe `current` just added to `map`, given the loop result
    /// the BoW database returned when the keyframe's descriptors were added. On a verified loop
    /// the map is corrected in place (poses, landmarks, fused observations, the loop edge,
    /// frame trajectory through the keyframes).
    ///
    /// # Errors
    /// Only when the map refuses an operation of the correction (an inconsistency of the map
    /// itself); a loop that does not verify is a [`LoopOutcome::Rejected`], not an error.
    pub fn process(
        &mut self,
        map: &mut Map,
        current: KeyframeId,
        bow: &LoopResult,
    ) -> Result<LoopOutcome> {
        if !self.config.enabled {
            return Ok(LoopOutcome::Disabled);
        }
        let mut timings = LoopTimings::default();
        let t0 = Instant::now();
        let (candidates, score) = match self.candidates(map, current, bow) {
            Candidates::Some(c, score) => (c, score),
            Candidates::None(reason) => return Ok(LoopOutcome::NoCandidate(reason)),
            Candidates::AllCovisible(candidates) => {
                timings.detect = t0.elapsed();
                return Ok(LoopOutcome::Rejected {
                    candidates,
                    timings,
                });
            }
        };
        timings.detect = t0.elapsed();
        let Verification {
            verified,
            rejected,
            time,
        } = verify_candidates(map, current, &candidates, &self.config);
        timings.verify = time;
        if let Some((k, v)) = verified {
            let mut closure = new_closure(map, current, k, &v, score, timings);
            if self.defer_global_ba && self.config.global_ba {
                let config = LoopConfig {
                    global_ba: false,
                    ..self.config
                };
                correct(map, &v, &config, &mut closure)?;
                closure.global_ba_deferred = true;
            } else {
                correct(map, &v, &self.config, &mut closure)?;
            }
            self.closures.push((current, k));
            tracing::info!(%current, loop_keyframe = %k, matches = closure.matches, scale = closure.correction.scale, "loop closed");
            return Ok(LoopOutcome::Closed(Box::new(closure)));
        }
        Ok(LoopOutcome::Rejected {
            candidates: rejected,
            timings,
        })
    }
}

/// What [`verify_candidates`] found.
pub(crate) struct Verification {
    /// The first candidate that verified, with its loop.
    pub(crate) verified: Option<(KeyframeId, VerifiedLoop)>,
    /// The candidates rejected before it, with their reasons.
    pub(crate) rejected: Vec<(KeyframeId, Rejection)>,
    /// The time spent.
    pub(crate) time: Duration,
}

/// Verifies `candidates` against `current` in order until one verifies.
pub(crate) fn verify_candidates(
    map: &Map,
    current: KeyframeId,
    candidates: &[KeyframeId],
    config: &LoopConfig,
) -> Verification {
    let t = Instant::now();
    let mut rejected = Vec::new();
    for &k in candidates {
        match verify(map, current, k, config) {
            Ok(v) => {
                return Verification {
                    verified: Some((k, v)),
                    rejected,
                    time: t.elapsed(),
                }
            }
            Err(r) => {
                tracing::debug!(%current, candidate = %k, reason = %r, "loop rejected");
                rejected.push((k, r));
            }
        }
    }
    Verification {
        verified: None,
        rejected,
        time: t.elapsed(),
    }
}

/// The closure of the verified loop `v` between `current` and `k`, before its correction:
/// the verification's figures and the correction of the current keyframe's pose in `map`.
pub(crate) fn new_closure(
    map: &Map,
    current: KeyframeId,
    k: KeyframeId,
    v: &VerifiedLoop,
    score: f64,
    timings: LoopTimings,
) -> LoopClosure {
    let before = map
        .keyframe(current)
        .map(|kf| Sim3::from_se3(kf.world_from_cam()))
        .unwrap_or_else(Sim3::identity);
    LoopClosure {
        current,
        loop_keyframe: k,
        score,
        gms_inliers: v.gms_inliers,
        ransac_inliers: v.ransac_inliers,
        sim3_inliers: v.sim3_inliers,
        matches: v.matches.len(),
        correction: v
            .corrected_cam_from_world
            .inverse()
            .compose(&before.inverse()),
        corrected_keyframes: 0,
        fused: 0,
        loop_connections: 0,
        essential_keyframes: 0,
        essential_edges: 0,
        global_ba: false,
        global_ba_deferred: false,
        timings,
    }
}
