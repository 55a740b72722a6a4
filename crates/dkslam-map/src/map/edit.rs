//! Every change to the map: keyframes, the spanning tree and loop edges, landmarks and their observations, and the counters and geometry derived from them. Each keeps the invariants that [`Map::check`] verifies.

use super::*;

impl Map {
    // Keyframes.

    /// Adds a keyframe as a child of `parent` in the spanning tree (`None` only for the first
    /// keyframe, which becomes the root). Its keypoints observe no landmarks yet.
    ///
    /// # Errors
    /// [`MapError::InvalidKeyframe`] from [`NewKeyframe::validate`]; [`MapError::SpanningTree`]
    /// for a missing parent when the map is not empty, or a parent given to the first keyframe;
    /// [`MapError::UnknownKeyframe`] for a parent not in the map; [`MapError::InvalidValue`]
    /// when the BoW image id is already used by another keyframe.
    pub fn add_keyframe(
        &mut self,
        keyframe: NewKeyframe,
        parent: Option<KeyframeId>,
    ) -> Result<KeyframeId> {
        keyframe.validate()?;
        match (self.root, parent) {
            (None, Some(p)) => return Err(MapError::UnknownKeyframe(p)),
            (Some(_), None) => {
                return Err(MapError::SpanningTree(
                    "only the first keyframe may be added without a parent".into(),
                ))
            }
            (Some(_), Some(p)) => {
                self.kf(p)?;
            }
            (None, None) => {}
        }
        if let Some(image) = keyframe.bow_image {
            if let Some(other) = self.bow_images.get(&image) {
                return Err(MapError::InvalidValue {
                    field: "bow_image",
                    reason: format!("BoW image {image} already belongs to {other}"),
                });
            }
        }
        let id = KeyframeId(self.next_keyframe);
        self.next_keyframe += 1;
        let n = keyframe.keypoints.len();
        if let Some(image) = keyframe.bow_image {
            self.bow_images.insert(image, id);
        }
        self.keyframes.insert(
            id,
            Keyframe {
                id,
                data: keyframe,
                landmarks: vec![None; n],
            },
        );
        self.covisibility.add_node(id);
        self.tree.add_node(id);
        self.loops.add_node(id);
        match parent {
            Some(p) => {
                self.tree.add_edge(p, id, ());
            }
            None => self.root = Some(id),
        }
        Ok(id)
    }

    /// Moves a keyframe (and nothing else: landmarks stay where they are). The distance ranges
    /// and viewing directions of the landmarks it observes are updated.
    ///
    /// # Errors
    /// [`MapError::UnknownKeyframe`]; [`MapError::InvalidValue`] for a non-finite pose.
    pub fn set_keyframe_pose(&mut self, id: KeyframeId, world_from_cam: Se3) -> Result<()> {
        check_finite_pose(&world_from_cam)?;
        let kf = self
            .keyframes
            .get_mut(&id)
            .ok_or(MapError::UnknownKeyframe(id))?;
        kf.data.world_from_cam = world_from_cam;
        let seen: Vec<LandmarkId> = kf.landmarks.iter().flatten().copied().collect();
        for l in seen {
            self.refresh_geometry(l);
        }
        Ok(())
    }

    /// Adds keyframe `id`'s binary descriptors to the map's BoW database as a new image, and
    /// stores the image id and BoW vector on the keyframe ([`Map::set_keyframe_bow`]). Returns
    /// the database's loop result for the image (the input of loop closing), or `None` when the
    /// map has no BoW database.
    ///
    /// # Errors
    /// [`MapError::UnknownKeyframe`].
    pub fn add_keyframe_to_bow(
        &mut self,
        id: KeyframeId,
    ) -> Result<Option<dkslam_bow::LoopResult>> {
        let descriptors = self.kf(id)?.binary_descriptors().to_vec();
        let Some(bow) = self.bow_mut() else {
            return Ok(None);
        };
        let out = bow.add_image(&descriptors);
        let v = bow
            .bow_vector(out.image)
            .map(<[_]>::to_vec)
            .unwrap_or_default();
        self.set_keyframe_bow(id, out.image, v)?;
        Ok(Some(out.result))
    }

    /// Sets the BoW vector and BoW image id of a keyframe (after it was added to the database).
    ///
    /// # Errors
    /// [`MapError::UnknownKeyframe`]; [`MapError::InvalidValue`] when the image id belongs to
    /// another keyframe or the words are not strictly increasing.
    pub fn set_keyframe_bow(
        &mut self,
        id: KeyframeId,
        image: u32,
        bow: crate::keyframe::BowVector,
    ) -> Result<()> {
        self.kf(id)?;
        if let Some(&other) = self.bow_images.get(&image) {
            if other != id {
                return Err(MapError::InvalidValue {
                    field: "bow_image",
                    reason: format!("BoW image {image} already belongs to {other}"),
                });
            }
        }
        if bow.windows(2).any(|w| w[0].0 >= w[1].0) || bow.iter().any(|w| !w.1.is_finite()) {
            return Err(MapError::InvalidValue {
                field: "bow",
                reason: "words are not strictly increasing or a weight is not finite".into(),
            });
        }
        let kf = self
            .keyframes
            .get_mut(&id)
            .ok_or(MapError::UnknownKeyframe(id))?;
        if let Some(old) = kf.data.bow_image.replace(image) {
            self.bow_images.remove(&old);
        }
        kf.data.bow = Some(bow);
        self.bow_images.insert(image, id);
        Ok(())
    }

    /// Makes `parent` the parent of `child` in the spanning tree.
    ///
    /// # Errors
    /// [`MapError::UnknownKeyframe`]; [`MapError::SpanningTree`] when `child` is the root or
    /// `parent` lies in `child`'s subtree (the tree would get a cycle).
    pub fn set_parent(&mut self, child: KeyframeId, parent: KeyframeId) -> Result<()> {
        self.kf(child)?;
        self.kf(parent)?;
        if Some(child) == self.root {
            return Err(MapError::SpanningTree(format!(
                "{child} is the root and has no parent"
            )));
        }
        // Walk up from `parent`: meeting `child` means `parent` is in its subtree.
        let mut at = Some(parent);
        while let Some(k) = at {
            if k == child {
                return Err(MapError::SpanningTree(format!(
                    "{parent} is in the subtree of {child}"
                )));
            }
            at = self.tree.neighbors_directed(k, Direction::Incoming).next();
        }
        if let Some(old) = self
            .tree
            .neighbors_directed(child, Direction::Incoming)
            .next()
        {
            self.tree.remove_edge(old, child);
        }
        self.tree.add_edge(parent, child, ());
        Ok(())
    }

    /// Makes the keyframe's best covisible keyframe outside its own subtree its parent (what
    /// ORB-SLAM does when a new keyframe's connections are first known). Returns the parent.
    ///
    /// # Errors
    /// [`MapError::UnknownKeyframe`].
    pub fn reparent_to_best_covisible(&mut self, id: KeyframeId) -> Result<Option<KeyframeId>> {
        if Some(id) == self.root {
            return Ok(None);
        }
        for (candidate, _) in self.covisible_keyframes(id)? {
            if !self.in_subtree(candidate, id) {
                self.set_parent(id, candidate)?;
                return Ok(Some(candidate));
            }
        }
        self.parent(id)
    }

    /// Whether `k` lies in the subtree rooted at `top` (itself included).
    pub(super) fn in_subtree(&self, k: KeyframeId, top: KeyframeId) -> bool {
        let mut at = Some(k);
        while let Some(x) = at {
            if x == top {
                return true;
            }
            at = self.tree.neighbors_directed(x, Direction::Incoming).next();
        }
        false
    }

    /// Adds a loop edge between two keyframes (kept in the essential graph; their keyframes are
    /// never culled).
    ///
    /// # Errors
    /// [`MapError::UnknownKeyframe`]; [`MapError::InvalidValue`] for `a == b`.
    pub fn add_loop_edge(&mut self, a: KeyframeId, b: KeyframeId) -> Result<()> {
        self.kf(a)?;
        self.kf(b)?;
        if a == b {
            return Err(MapError::InvalidValue {
                field: "loop edge",
                reason: format!("{a} cannot close a loop with itself"),
            });
        }
        self.loops.add_edge(a, b, ());
        Ok(())
    }

    /// Removes a keyframe: its observations (landmarks left with none are removed too), its
    /// graph edges and loop edges. Its children in the spanning tree are re-attached as
    /// ORB-SLAM does: repeatedly, the child with the strongest covisibility to a keyframe
    /// already in the tree (the removed keyframe's parent, or a child re-attached before) takes
    /// that keyframe as parent; children with no such link go to the removed keyframe's
    /// parent. Trajectory records that referred to it are re-expressed relative to its parent,
    /// so no frame pose changes. Returns the landmarks that were removed with it.
    ///
    /// # Errors
    /// [`MapError::UnknownKeyframe`]; [`MapError::SpanningTree`] for the root while other
    /// keyframes remain.
    pub fn remove_keyframe(&mut self, id: KeyframeId) -> Result<Vec<LandmarkId>> {
        self.kf(id)?;
        let parent = self.parent(id)?;
        if parent.is_none() && self.keyframes.len() > 1 {
            return Err(MapError::SpanningTree(format!(
                "{id} is the root; it can only be removed last"
            )));
        }
        let observed: Vec<LandmarkId> = self.kf(id)?.landmarks.iter().flatten().copied().collect();
        let mut removed = Vec::new();
        for l in observed {
            if self.unlink(l, id) {
                removed.push(l);
            }
        }
        // Re-attach the children (weights are those before the removal of `id`'s edges; the
        // observations of `id` are gone, so these are the links among the others).
        if let Some(parent) = parent {
            let mut pending = self.children(id)?;
            let mut candidates = vec![parent];
            while !pending.is_empty() {
                let mut best: Option<(u32, usize, KeyframeId)> = None;
                for (ci, &c) in pending.iter().enumerate() {
                    for &cand in &candidates {
                        let w = self.covisibility_weight(c, cand);
                        if w > 0 && best.is_none_or(|(bw, _, _)| w > bw) {
                            best = Some((w, ci, cand));
                        }
                    }
                }
                match best {
                    Some((_, ci, cand)) => {
                        let c = pending.remove(ci);
                        self.tree.remove_edge(id, c);
                        self.tree.add_edge(cand, c, ());
                        candidates.push(c);
                    }
                    None => {
                        for c in pending.drain(..) {
                            self.tree.remove_edge(id, c);
                            self.tree.add_edge(parent, c, ());
                        }
                    }
                }
            }
            // Frames that referred to `id` now refer to its parent.
            let parent_from_cam = self
                .kf(parent)?
                .cam_from_world()
                .compose(self.kf(id)?.world_from_cam());
            self.rebase_frames(id, parent, &parent_from_cam);
        } else {
            self.root = None;
            self.frames.iter_mut().for_each(FrameRecord::mark_lost);
        }
        self.covisibility.remove_node(id);
        self.tree.remove_node(id);
        self.loops.remove_node(id);
        if let Some(kf) = self.keyframes.remove(&id) {
            if let Some(image) = kf.data.bow_image {
                self.bow_images.remove(&image);
                // Culled keyframes leave the BoW database too (ORB-SLAM's
                // KeyFrameDatabase::erase): its images and inverted index would otherwise
                // grow with every keyframe ever inserted (docs/benchmarks.md, "Long runs").
                if let Some(bow) = self.bow.as_mut() {
                    bow.remove_image(image);
                }
            }
        }
        Ok(removed)
    }

    // ----------------------------------------------------------------------------------------
    // Landmarks and observations.

    pub(super) fn check_free(&self, keyframe: KeyframeId, index: u32) -> Result<()> {
        let kf = self.kf(keyframe)?;
        match kf.landmarks.get(index as usize) {
            None => Err(MapError::KeypointOutOfRange {
                keyframe,
                index,
                len: kf.landmarks.len(),
            }),
            Some(Some(existing)) => Err(MapError::KeypointTaken {
                keyframe,
                index,
                existing: *existing,
            }),
            Some(None) => Ok(()),
        }
    }

    /// Adds a landmark at `point_in_world` observed by `observations` (`(keyframe, keypoint)`,
    /// at most one per keyframe). The first observation's keyframe is the creating (reference)
    /// keyframe. Its representative descriptor, viewing direction and distance range are
    /// computed.
    ///
    /// # Errors
    /// [`MapError::InvalidValue`] for a non-finite point or no observations;
    /// [`MapError::UnknownKeyframe`], [`MapError::KeypointOutOfRange`],
    /// [`MapError::KeypointTaken`], [`MapError::AlreadyObserved`] (two observations in one
    /// keyframe). Nothing is changed on error.
    pub fn add_landmark(
        &mut self,
        point_in_world: Vector3<f64>,
        observations: &[(KeyframeId, u32)],
    ) -> Result<LandmarkId> {
        if !point_in_world.iter().all(|v| v.is_finite()) {
            return Err(MapError::InvalidValue {
                field: "point_in_world",
                reason: "is not finite".into(),
            });
        }
        let Some(&(reference, _)) = observations.first() else {
            return Err(MapError::InvalidValue {
                field: "observations",
                reason: "a landmark needs at least one observation".into(),
            });
        };
        let id = LandmarkId(self.next_landmark);
        for (i, &(k, kp)) in observations.iter().enumerate() {
            self.check_free(k, kp)?;
            if let Some(&(_, other)) = observations[..i].iter().find(|o| o.0 == k) {
                return Err(MapError::AlreadyObserved {
                    landmark: id,
                    keyframe: k,
                    index: other,
                });
            }
        }
        self.next_landmark += 1;
        self.landmarks.insert(
            id,
            Box::new(Landmark {
                id,
                point_in_world,
                observations: Vec::with_capacity(observations.len()),
                descriptor: [0; 4],
                normal: Vector3::zeros(),
                min_distance: 0.0,
                max_distance: 0.0,
                visible: 1,
                found: 1,
                reference,
                first_keyframe: reference,
            }),
        );
        for &(k, kp) in observations {
            self.link(id, k, kp);
        }
        self.refresh(id);
        Ok(id)
    }

    /// Adds an observation of `landmark` by keypoint `index` of `keyframe`, and updates the
    /// landmark's descriptor, viewing direction and the covisibility weights.
    ///
    /// # Errors
    /// [`MapError::UnknownLandmark`], [`MapError::UnknownKeyframe`],
    /// [`MapError::KeypointOutOfRange`], [`MapError::KeypointTaken`],
    /// [`MapError::AlreadyObserved`].
    pub fn add_observation(
        &mut self,
        landmark: LandmarkId,
        keyframe: KeyframeId,
        index: u32,
    ) -> Result<()> {
        let lm = self.lm(landmark)?;
        if let Some(other) = lm.observation_in(keyframe) {
            return Err(MapError::AlreadyObserved {
                landmark,
                keyframe,
                index: other,
            });
        }
        self.check_free(keyframe, index)?;
        self.link(landmark, keyframe, index);
        self.refresh(landmark);
        Ok(())
    }

    /// Erases the observation of `landmark` by `keyframe`. A landmark left without
    /// observations is removed (returns `true`); otherwise its reference keyframe moves to its
    /// first remaining observer when needed, and its descriptor and geometry are updated.
    ///
    /// # Errors
    /// [`MapError::UnknownLandmark`]; [`MapError::UnknownKeyframe`] when the keyframe does not
    /// observe it.
    pub fn erase_observation(
        &mut self,
        landmark: LandmarkId,
        keyframe: KeyframeId,
    ) -> Result<bool> {
        if self.lm(landmark)?.observation_in(keyframe).is_none() {
            return Err(MapError::UnknownKeyframe(keyframe));
        }
        let removed = self.unlink(landmark, keyframe);
        if !removed {
            self.refresh(landmark);
        }
        Ok(removed)
    }

    /// Removes a landmark and all its observations.
    ///
    /// # Errors
    /// [`MapError::UnknownLandmark`].
    pub fn remove_landmark(&mut self, landmark: LandmarkId) -> Result<()> {
        let observers: Vec<KeyframeId> = self
            .lm(landmark)?
            .observations
            .iter()
            .map(|o| o.0)
            .collect();
        for k in observers {
            self.unlink(landmark, k);
        }
        Ok(())
    }

    /// Fuses `old` into `new` (ORB-SLAM's `Replace`): every keyframe that observed `old` now
    /// observes `new` at the same keypoint, unless it already observed `new`, in which case its
    /// observation of `old` is dropped. The visible/found counters add up; `old` is removed.
    ///
    /// # Errors
    /// [`MapError::UnknownLandmark`]; [`MapError::InvalidValue`] for `old == new`.
    pub fn replace_landmark(&mut self, old: LandmarkId, new: LandmarkId) -> Result<ReplaceOutcome> {
        if old == new {
            return Err(MapError::InvalidValue {
                field: "replace_landmark",
                reason: format!("cannot fuse {old} into itself"),
            });
        }
        let observations = self.lm(old)?.observations.clone();
        let (visible, found) = {
            let o = self.lm(old)?;
            (o.visible, o.found)
        };
        self.lm(new)?;
        let mut outcome = ReplaceOutcome {
            moved: 0,
            dropped: 0,
        };
        for (k, kp) in observations {
            self.unlink(old, k);
            let already = self.lm(new)?.observation_in(k).is_some();
            if already {
                outcome.dropped += 1;
            } else {
                self.link(new, k, kp);
                outcome.moved += 1;
            }
        }
        // `old` was removed by the last unlink.
        if let Some(n) = self.landmarks.get_mut(&new) {
            n.visible = n.visible.saturating_add(visible);
            n.found = n.found.saturating_add(found);
        }
        self.refresh(new);
        Ok(outcome)
    }

    /// Moves a landmark; its viewing direction and distance range are updated.
    ///
    /// # Errors
    /// [`MapError::UnknownLandmark`]; [`MapError::InvalidValue`] for a non-finite point.
    pub fn set_landmark_position(
        &mut self,
        id: LandmarkId,
        point_in_world: Vector3<f64>,
    ) -> Result<()> {
        if !point_in_world.iter().all(|v| v.is_finite()) {
            return Err(MapError::InvalidValue {
                field: "point_in_world",
                reason: "is not finite".into(),
            });
        }
        self.landmark_entry(id)?.point_in_world = point_in_world;
        self.refresh_geometry(id);
        Ok(())
    }

    /// Adds to a landmark's visible counter (tracking: predicted in view of a frame).
    ///
    /// # Errors
    /// [`MapError::UnknownLandmark`].
    pub fn increase_visible(&mut self, id: LandmarkId, n: u32) -> Result<()> {
        let l = self.landmark_entry(id)?;
        l.visible = l.visible.saturating_add(n);
        Ok(())
    }

    /// Adds to a landmark's found counter (tracking: matched in a frame).
    ///
    /// # Errors
    /// [`MapError::UnknownLandmark`].
    pub fn increase_found(&mut self, id: LandmarkId, n: u32) -> Result<()> {
        let l = self.landmark_entry(id)?;
        l.found = l.found.saturating_add(n);
        Ok(())
    }

    /// The stored landmark, for the edits that keep every invariant by themselves.
    fn landmark_entry(&mut self, id: LandmarkId) -> Result<&mut Landmark> {
        match self.landmarks.get_mut(&id) {
            Some(l) => Ok(l),
            None => Err(MapError::UnknownLandmark(id)),
        }
    }

    /// Links without checks (callers checked): keypoint slot, observation list, covisibility.
    pub(super) fn link(&mut self, landmark: LandmarkId, keyframe: KeyframeId, index: u32) {
        let Some(lm) = self.landmarks.get_mut(&landmark) else {
            return;
        };
        for &(other, _) in &lm.observations {
            match self.covisibility.edge_weight_mut(keyframe, other) {
                Some(w) => *w += 1,
                None => {
                    self.covisibility.add_edge(keyframe, other, 1);
                }
            }
        }
        let pos = lm.observations.partition_point(|o| o.0 < keyframe);
        lm.observations.insert(pos, (keyframe, index));
        if let Some(kf) = self.keyframes.get_mut(&keyframe) {
            kf.landmarks[index as usize] = Some(landmark);
        }
    }

    /// Unlinks; removes the landmark when it has no observation left (returns `true`).
    pub(super) fn unlink(&mut self, landmark: LandmarkId, keyframe: KeyframeId) -> bool {
        let Some(lm) = self.landmarks.get_mut(&landmark) else {
            return false;
        };
        let Ok(pos) = lm.observations.binary_search_by_key(&keyframe, |o| o.0) else {
            return false;
        };
        let (_, index) = lm.observations.remove(pos);
        for &(other, _) in &lm.observations {
            if let Some(w) = self.covisibility.edge_weight_mut(keyframe, other) {
                *w -= 1;
                if *w == 0 {
                    self.covisibility.remove_edge(keyframe, other);
                }
            }
        }
        if let Some(kf) = self.keyframes.get_mut(&keyframe) {
            kf.landmarks[index as usize] = None;
        }
        if lm.observations.is_empty() {
            self.landmarks.remove(&landmark);
            return true;
        }
        if lm.reference == keyframe {
            lm.reference = lm.observations[0].0;
        }
        false
    }

    /// Recomputes descriptor and geometry.
    pub(super) fn refresh(&mut self, id: LandmarkId) {
        self.refresh_descriptor(id);
        self.refresh_geometry(id);
    }

    /// The representative descriptor from the observing keypoints.
    pub(crate) fn refresh_descriptor(&mut self, id: LandmarkId) {
        let Some(lm) = self.landmarks.get(&id) else {
            return;
        };
        let descriptors: Vec<Descriptor256> = lm
            .observations
            .iter()
            .filter_map(|&(k, i)| {
                self.keyframes
                    .get(&k)
                    .and_then(|kf| kf.data.binary.get(i as usize))
                    .copied()
            })
            .collect();
        if let (Some(d), Some(lm)) = (
            representative_descriptor(&descriptors),
            self.landmarks.get_mut(&id),
        ) {
            lm.descriptor = d;
        }
    }

    /// Viewing direction and distance range from the observers' centres (ORB-SLAM's
    /// `UpdateNormalAndDepth`).
    pub(crate) fn refresh_geometry(&mut self, id: LandmarkId) {
        let Some(lm) = self.landmarks.get(&id) else {
            return;
        };
        let p = lm.point_in_world;
        let mut normal = Vector3::zeros();
        let mut n = 0usize;
        for &(k, _) in &lm.observations {
            if let Some(kf) = self.keyframes.get(&k) {
                let d = p - kf.center_in_world();
                let norm = d.norm();
                if norm > 0.0 {
                    normal += d / norm;
                    n += 1;
                }
            }
        }
        let (min_distance, max_distance) = match self.keyframes.get(&lm.reference) {
            Some(kf) => {
                let dist = (p - kf.center_in_world()).norm();
                let level = lm
                    .observation_in(lm.reference)
                    .and_then(|i| kf.data.keypoints.get(i as usize))
                    .map_or(0, |k| k.level);
                let pyramid = kf.data.pyramid;
                let max = dist * pyramid.scale(level);
                (max / pyramid.scale(pyramid.levels - 1), max)
            }
            None => (0.0, 0.0),
        };
        if let Some(lm) = self.landmarks.get_mut(&id) {
            lm.normal = if n > 0 && normal.norm() > 0.0 {
                normal.normalize()
            } else {
                Vector3::zeros()
            };
            lm.min_distance = min_distance;
            lm.max_distance = max_distance;
        }
    }
}
