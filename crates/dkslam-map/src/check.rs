//! The invariant check ([`Map::check`]).

use std::collections::{BTreeSet, HashMap};

use petgraph::Direction;

use crate::ids::{KeyframeId, LandmarkId};
use crate::map::Map;

/// The first broken invariant [`Map::check`] found.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("map invariant broken: {0}")]
pub struct InvariantViolation(pub String);

impl Map {
    /// Checks every invariant listed on [`Map`] and reports the first broken one. Costs a pass
    /// over all observations (tests, debugging, and every load).
    ///
    /// # Errors
    /// [`InvariantViolation`] describing what is broken and where.
    pub fn check(&self) -> Result<(), InvariantViolation> {
        let fail = |s: String| Err(InvariantViolation(s));
        // Keypoint slots -> landmarks.
        for (&k, kf) in &self.keyframes {
            stored_id(k, k.0, kf.id.0, self.next_keyframe)?;
            if kf.landmarks.len() != kf.data.keypoints.len() {
                return fail(format!(
                    "{k}: {} landmark slots for {} keypoints",
                    kf.landmarks.len(),
                    kf.data.keypoints.len()
                ));
            }
            if let Err(e) = kf.data.validate() {
                return fail(format!("{k}: {e}"));
            }
            for (i, slot) in kf.landmarks.iter().enumerate() {
                if let Some(l) = slot {
                    let Some(lm) = self.landmarks.get(l) else {
                        return fail(format!("{k} keypoint {i} observes missing {l}"));
                    };
                    if lm.observation_in(k) != Some(i as u32) {
                        return fail(format!(
                            "{k} keypoint {i} observes {l}, which does not list it"
                        ));
                    }
                }
            }
            if let Some(image) = kf.data.bow_image {
                if self.bow_images.get(&image) != Some(&k) {
                    return fail(format!("{k}: BoW image {image} is not indexed to it"));
                }
            }
        }
        if self.bow_images.len()
            != self
                .keyframes
                .values()
                .filter(|k| k.data.bow_image.is_some())
                .count()
        {
            return fail("the BoW image index has entries of removed keyframes".into());
        }
        // Landmarks -> keypoint slots, and the covisibility counts.
        // Counted in a hash map (few distinct pairs, many increments), compared sorted.
        let mut counts: HashMap<(KeyframeId, KeyframeId), u32> = HashMap::new();
        for (&l, lm) in &self.landmarks {
            stored_id(l, l.0, lm.id.0, self.next_landmark)?;
            if lm.observations.is_empty() {
                return fail(format!("{l} has no observations"));
            }
            if lm.observations.windows(2).any(|w| w[0].0 >= w[1].0) {
                return fail(format!(
                    "{l}: observations not sorted by keyframe or repeated"
                ));
            }
            if !lm.point_in_world.iter().all(|v| v.is_finite()) {
                return fail(format!("{l}: position is not finite"));
            }
            if lm.observation_in(lm.reference).is_none() {
                return fail(format!(
                    "{l}: reference {} does not observe it",
                    lm.reference
                ));
            }
            for &(k, i) in &lm.observations {
                let Some(kf) = self.keyframes.get(&k) else {
                    return fail(format!("{l} is observed by missing {k}"));
                };
                if kf.landmarks.get(i as usize).copied().flatten() != Some(l) {
                    return fail(format!(
                        "{l} lists {k} keypoint {i}, which does not observe it"
                    ));
                }
            }
            for (a, &(ka, _)) in lm.observations.iter().enumerate() {
                for &(kb, _) in &lm.observations[a + 1..] {
                    *counts.entry((ka, kb)).or_insert(0) += 1;
                }
            }
        }
        let mut counts: Vec<((KeyframeId, KeyframeId), u32)> = counts.into_iter().collect();
        counts.sort_unstable();
        let edges = self.all_covisibility_edges();
        if edges.len() != counts.len() {
            return fail(format!(
                "covisibility graph has {} edges, the landmarks give {}",
                edges.len(),
                counts.len()
            ));
        }
        for ((a, b, w), &((ca, cb), cw)) in edges.iter().zip(&counts) {
            if (*a, *b, *w) != (ca, cb, cw) {
                return fail(format!(
                    "covisibility edge ({}, {}) weight {w}, expected edge ({}, {}) weight {cw}",
                    a.0, b.0, ca.0, cb.0
                ));
            }
        }
        // Graph nodes.
        for (name, nodes) in [
            ("covisibility", self.covisibility.node_count()),
            ("spanning tree", self.tree.node_count()),
            ("loop", self.loops.node_count()),
        ] {
            if nodes != self.keyframes.len() {
                return fail(format!(
                    "{name} graph has {nodes} nodes for {} keyframes",
                    self.keyframes.len()
                ));
            }
        }
        for k in self.keyframes.keys() {
            if !(self.covisibility.contains_node(*k)
                && self.tree.contains_node(*k)
                && self.loops.contains_node(*k))
            {
                return fail(format!("{k} is missing from a graph"));
            }
        }
        // Spanning tree.
        match self.root {
            None if !self.keyframes.is_empty() => {
                return fail("keyframes but no root".into());
            }
            Some(r) if !self.keyframes.contains_key(&r) => {
                return fail(format!("the root {r} is not in the map"));
            }
            _ => {}
        }
        for &k in self.keyframes.keys() {
            let parents = self.tree.neighbors_directed(k, Direction::Incoming).count();
            let expected = usize::from(Some(k) != self.root);
            if parents != expected {
                return fail(format!("{k} has {parents} parents, expected {expected}"));
            }
        }
        if let Some(r) = self.root {
            let mut seen = BTreeSet::from([r]);
            let mut stack = vec![r];
            while let Some(k) = stack.pop() {
                for c in self.tree.neighbors_directed(k, Direction::Outgoing) {
                    if !seen.insert(c) {
                        return fail(format!("{c} is reached twice in the spanning tree"));
                    }
                    stack.push(c);
                }
            }
            if seen.len() != self.keyframes.len() {
                let missing = self.keyframes.keys().find(|k| !seen.contains(k));
                return fail(format!(
                    "spanning tree reaches {} of {} keyframes (first missing: {:?})",
                    seen.len(),
                    self.keyframes.len(),
                    missing.map(|k| k.0)
                ));
            }
        }
        // Frames.
        for (i, f) in self.frames.iter().enumerate() {
            if let Some(p) = &f.pose {
                if !self.keyframes.contains_key(&p.reference) {
                    return fail(format!("frame {i} refers to missing {}", p.reference));
                }
            }
        }
        Ok(())
    }

    /// Landmarks observed by `keyframe`, with keypoint indices (used by the culling rules).
    pub(crate) fn observed(&self, keyframe: KeyframeId) -> Vec<(u32, LandmarkId)> {
        self.keyframe(keyframe)
            .map(|kf| {
                kf.landmarks
                    .iter()
                    .enumerate()
                    .filter_map(|(i, l)| l.map(|l| (i as u32, l)))
                    .collect()
            })
            .unwrap_or_default()
    }
}

/// An entry stored under `key` (displayed as `name`) has the id `stored`, below `next`.
fn stored_id(
    name: impl std::fmt::Display,
    key: u64,
    stored: u64,
    next: u64,
) -> Result<(), InvariantViolation> {
    if stored != key {
        return Err(InvariantViolation(format!(
            "{name} is stored with id {stored}"
        )));
    }
    if key >= next {
        return Err(InvariantViolation(format!(
            "{name} is not below the next id {next}"
        )));
    }
    Ok(())
}
