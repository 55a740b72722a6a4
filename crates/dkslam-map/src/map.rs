//! The store: keyframes, landmarks and the graphs over them, changed only through operations
//! that keep every invariant (see [`Map::check`]).

use std::collections::{BTreeMap, BTreeSet};

use dkslam_bow::BowDatabase;
use dkslam_geom::Se3;
use nalgebra::Vector3;
use petgraph::graphmap::{DiGraphMap, UnGraphMap};
use petgraph::Direction;

use crate::error::{MapError, Result};
use crate::ids::{KeyframeId, LandmarkId};
use crate::keyframe::{BinaryDescriptor, Keyframe, NewKeyframe};
use crate::landmark::{representative_descriptor, Landmark};
use crate::trajectory::{check_finite_pose, FrameRecord};

/// The BoW database a map carries (256-bit descriptors).
pub type MapBow = BowDatabase<4>;

/// Everything the SLAM knows: keyframes, landmarks, the covisibility graph, the spanning tree,
/// loop edges, the per-frame trajectory and, when set, the BoW database.
///
/// Ids are typed and handed out in creation order; all maps are ordered (`BTreeMap`), and every
/// query that returns several items returns them in a documented order, so results never depend
/// on hashing.
///
/// Invariants, kept by every operation and verified by [`Map::check`]:
/// - observations are symmetric: keypoint `i` of keyframe `k` observes landmark `l` exactly when
///   `l`'s observations hold `(k, i)`; a landmark has at least one observation and at most one
///   per keyframe;
/// - the covisibility graph has a node per keyframe and an edge `(a, b)` of weight `w > 0`
///   exactly when `a` and `b` share `w` landmarks;
/// - the spanning tree has a node per keyframe, every keyframe but the root has one parent, and
///   every keyframe is reachable from the root;
/// - loop edges and trajectory records refer to keyframes in the map.
pub struct Map {
    pub(crate) keyframes: BTreeMap<KeyframeId, Keyframe>,
    /// Boxed: a `BTreeMap` node then holds 16-byte entries, so half-full nodes waste little.
    pub(crate) landmarks: BTreeMap<LandmarkId, Box<Landmark>>,
    pub(crate) covisibility: UnGraphMap<KeyframeId, u32>,
    /// Edges parent -> child.
    pub(crate) tree: DiGraphMap<KeyframeId, ()>,
    pub(crate) loops: UnGraphMap<KeyframeId, ()>,
    pub(crate) root: Option<KeyframeId>,
    pub(crate) next_keyframe: u64,
    pub(crate) next_landmark: u64,
    pub(crate) frames: Vec<FrameRecord>,
    pub(crate) bow: Option<MapBow>,
    /// BoW image id -> keyframe (derived from the keyframes).
    pub(crate) bow_images: BTreeMap<u32, KeyframeId>,
}

impl std::fmt::Debug for Map {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Map")
            .field("keyframes", &self.keyframes.len())
            .field("landmarks", &self.landmarks.len())
            .field("covisibility_edges", &self.covisibility.edge_count())
            .field("loop_edges", &self.loops.edge_count())
            .field("root", &self.root)
            .field("frames", &self.frames.len())
            .field("bow_images", &self.bow.as_ref().map(|b| b.len()))
            .finish()
    }
}

/// Two maps are equal when they hold the same keyframes, landmarks, graphs (as edge sets),
/// root, id counters, frames and BoW database (compared in its saved form). Floats compare
/// with `==`; [`Map::to_bytes`] gives a bit-for-bit comparison.
impl PartialEq for Map {
    fn eq(&self, other: &Self) -> bool {
        self.next_keyframe == other.next_keyframe
            && self.next_landmark == other.next_landmark
            && self.root == other.root
            && self.keyframes == other.keyframes
            && self.landmarks == other.landmarks
            && self.all_covisibility_edges() == other.all_covisibility_edges()
            && self.spanning_tree_edges() == other.spanning_tree_edges()
            && self.all_loop_edges() == other.all_loop_edges()
            && self.frames == other.frames
            && self.bow_images == other.bow_images
            && self.bow.as_ref().map(MapBow::to_bytes) == other.bow.as_ref().map(MapBow::to_bytes)
    }
}

impl Default for Map {
    fn default() -> Self {
        Self::new()
    }
}

/// How a landmark fusion ended ([`Map::replace_landmark`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ReplaceOutcome {
    /// Observations moved over to the surviving landmark.
    pub moved: usize,
    /// Observations dropped because their keyframe already observed the survivor.
    pub dropped: usize,
}

/// Typical fill of a `BTreeMap` node filled in key order (6 of 11 entries after each split).
const BTREE_FILL: f64 = 0.55;

/// Memory held by a map, in bytes: struct sizes, heap capacity and an estimate of the tree and
/// graph overheads (the allocator's own bookkeeping is not counted).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct MemoryUsage {
    /// Keyframes with their keypoints, descriptors, BoW vectors and associations.
    pub keyframes: usize,
    /// Landmarks with their observation lists.
    pub landmarks: usize,
    /// Covisibility graph, spanning tree and loop edges (an estimate from node and edge counts).
    pub graphs: usize,
    /// The per-frame trajectory.
    pub frames: usize,
}

impl MemoryUsage {
    /// The sum.
    pub fn total(&self) -> usize {
        self.keyframes + self.landmarks + self.graphs + self.frames
    }
}

impl Map {
    /// An empty map.
    pub fn new() -> Self {
        Self {
            keyframes: BTreeMap::new(),
            landmarks: BTreeMap::new(),
            covisibility: UnGraphMap::new(),
            tree: DiGraphMap::new(),
            loops: UnGraphMap::new(),
            root: None,
            next_keyframe: 0,
            next_landmark: 0,
            frames: Vec::new(),
            bow: None,
            bow_images: BTreeMap::new(),
        }
    }

    // ----------------------------------------------------------------------------------------
    // Reading.

    /// A copy of the map without its BoW database: keyframes, landmarks, the covisibility,
    /// spanning-tree and loop graphs, the frame trajectory and the BoW image ids of the
    /// keyframes. For reading on another thread while the map goes on changing (the loop
    /// verification of the async mode); [`Map::bow`] of the copy is `None`.
    pub fn snapshot(&self) -> Map {
        Map {
            keyframes: self.keyframes.clone(),
            landmarks: self.landmarks.clone(),
            covisibility: self.covisibility.clone(),
            tree: self.tree.clone(),
            loops: self.loops.clone(),
            root: self.root,
            next_keyframe: self.next_keyframe,
            next_landmark: self.next_landmark,
            frames: self.frames.clone(),
            bow: None,
            bow_images: self.bow_images.clone(),
        }
    }

    /// Number of keyframes.
    pub fn num_keyframes(&self) -> usize {
        self.keyframes.len()
    }
    /// Number of landmarks.
    pub fn num_landmarks(&self) -> usize {
        self.landmarks.len()
    }
    /// Number of observations (keypoint-landmark associations).
    pub fn num_observations(&self) -> usize {
        self.landmarks.values().map(|l| l.observations.len()).sum()
    }
    /// Whether the map has no keyframes.
    pub fn is_empty(&self) -> bool {
        self.keyframes.is_empty()
    }
    /// A keyframe.
    pub fn keyframe(&self, id: KeyframeId) -> Option<&Keyframe> {
        self.keyframes.get(&id)
    }
    /// A landmark.
    pub fn landmark(&self, id: LandmarkId) -> Option<&Landmark> {
        self.landmarks.get(&id).map(|b| &**b)
    }
    /// All keyframes in id order.
    pub fn keyframes(&self) -> impl Iterator<Item = &Keyframe> + '_ {
        self.keyframes.values()
    }
    /// All landmarks in id order.
    pub fn landmarks(&self) -> impl Iterator<Item = &Landmark> + '_ {
        self.landmarks.values().map(|b| &**b)
    }
    /// All keyframe ids in order.
    pub fn keyframe_ids(&self) -> impl Iterator<Item = KeyframeId> + '_ {
        self.keyframes.keys().copied()
    }
    /// All landmark ids in order.
    pub fn landmark_ids(&self) -> impl Iterator<Item = LandmarkId> + '_ {
        self.landmarks.keys().copied()
    }
    /// The root of the spanning tree (the first keyframe still in the map).
    pub fn root(&self) -> Option<KeyframeId> {
        self.root
    }
    /// The most recent keyframe.
    pub fn last_keyframe(&self) -> Option<&Keyframe> {
        self.keyframes.values().next_back()
    }
    /// The id the next keyframe will get.
    pub fn next_keyframe_id(&self) -> KeyframeId {
        KeyframeId(self.next_keyframe)
    }
    /// The id the next landmark will get.
    pub fn next_landmark_id(&self) -> LandmarkId {
        LandmarkId(self.next_landmark)
    }

    fn kf(&self, id: KeyframeId) -> Result<&Keyframe> {
        self.keyframes.get(&id).ok_or(MapError::UnknownKeyframe(id))
    }
    fn lm(&self, id: LandmarkId) -> Result<&Landmark> {
        self.landmarks
            .get(&id)
            .map(|b| &**b)
            .ok_or(MapError::UnknownLandmark(id))
    }

    /// The landmarks a keyframe observes, as `(keypoint, landmark)` in keypoint order.
    ///
    /// # Errors
    /// [`MapError::UnknownKeyframe`].
    pub fn keyframe_observations(&self, id: KeyframeId) -> Result<Vec<(u32, LandmarkId)>> {
        Ok(self
            .kf(id)?
            .landmarks
            .iter()
            .enumerate()
            .filter_map(|(i, l)| l.map(|l| (i as u32, l)))
            .collect())
    }

    /// The pose of a keyframe relative to its parent in the spanning tree
    /// (`parent_from_cam`); `None` for the root.
    ///
    /// # Errors
    /// [`MapError::UnknownKeyframe`].
    pub fn parent_from_cam(&self, id: KeyframeId) -> Result<Option<Se3>> {
        let kf = self.kf(id)?;
        Ok(match self.parent(id)? {
            Some(p) => Some(self.kf(p)?.cam_from_world().compose(kf.world_from_cam())),
            None => None,
        })
    }

    // ----------------------------------------------------------------------------------------
    // Graph queries.

    /// Covisibility weight (shared landmarks) of two keyframes; 0 when they share none.
    pub fn covisibility_weight(&self, a: KeyframeId, b: KeyframeId) -> u32 {
        self.covisibility.edge_weight(a, b).copied().unwrap_or(0)
    }

    /// Every keyframe sharing landmarks with `id`, as `(keyframe, weight)` by decreasing weight,
    /// ties by increasing id.
    ///
    /// # Errors
    /// [`MapError::UnknownKeyframe`].
    pub fn covisible_keyframes(&self, id: KeyframeId) -> Result<Vec<(KeyframeId, u32)>> {
        self.kf(id)?;
        let mut v: Vec<(KeyframeId, u32)> = self
            .covisibility
            .edges(id)
            .map(|(a, b, w)| (if a == id { b } else { a }, *w))
            .collect();
        v.sort_unstable_by(|x, y| y.1.cmp(&x.1).then(x.0.cmp(&y.0)));
        Ok(v)
    }

    /// The `n` best covisible keyframes (order of [`Map::covisible_keyframes`]).
    ///
    /// # Errors
    /// [`MapError::UnknownKeyframe`].
    pub fn best_covisible(&self, id: KeyframeId, n: usize) -> Result<Vec<KeyframeId>> {
        let mut v = self.covisible_keyframes(id)?;
        v.truncate(n);
        Ok(v.into_iter().map(|(k, _)| k).collect())
    }

    /// Covisible keyframes with weight `>= min_weight` (order of [`Map::covisible_keyframes`]).
    ///
    /// # Errors
    /// [`MapError::UnknownKeyframe`].
    pub fn covisible_above(&self, id: KeyframeId, min_weight: u32) -> Result<Vec<KeyframeId>> {
        Ok(self
            .covisible_keyframes(id)?
            .into_iter()
            .take_while(|&(_, w)| w >= min_weight)
            .map(|(k, _)| k)
            .collect())
    }

    /// The local map of a keyframe: itself, then its covisible keyframes by decreasing weight
    /// (at most `max_keyframes` in all), and every landmark they observe (sorted by id).
    ///
    /// # Errors
    /// [`MapError::UnknownKeyframe`].
    pub fn local_map(&self, id: KeyframeId, max_keyframes: usize) -> Result<LocalMap> {
        let mut keyframes = vec![id];
        keyframes.extend(self.best_covisible(id, max_keyframes.saturating_sub(1))?);
        keyframes.truncate(max_keyframes.max(1));
        let landmarks = self.landmarks_seen_by(&keyframes)?;
        Ok(LocalMap {
            keyframes,
            landmarks,
        })
    }

    /// The landmarks observed by any of `keyframes`, sorted by id, without repeats.
    ///
    /// # Errors
    /// [`MapError::UnknownKeyframe`].
    pub fn landmarks_seen_by(&self, keyframes: &[KeyframeId]) -> Result<Vec<LandmarkId>> {
        let mut set = BTreeSet::new();
        for &k in keyframes {
            set.extend(self.kf(k)?.landmarks.iter().flatten().copied());
        }
        Ok(set.into_iter().collect())
    }

    /// The parent of a keyframe in the spanning tree (`None` for the root).
    ///
    /// # Errors
    /// [`MapError::UnknownKeyframe`].
    pub fn parent(&self, id: KeyframeId) -> Result<Option<KeyframeId>> {
        self.kf(id)?;
        Ok(self.tree.neighbors_directed(id, Direction::Incoming).next())
    }

    /// Gives every keyframe of the map that has no value in `values` the value of its
    /// nearest ancestor in the spanning tree that has one (how keyframes made while a
    /// correction was being solved follow it); keyframes without such an ancestor stay
    /// without a value.
    pub fn inherit_from_ancestors<T: Clone>(&self, values: &mut BTreeMap<KeyframeId, T>) {
        let missing: Vec<KeyframeId> = self
            .keyframes
            .keys()
            .copied()
            .filter(|k| !values.contains_key(k))
            .collect();
        for k in missing {
            let mut chain = vec![k];
            let mut at = k;
            let mut found = None;
            while let Ok(Some(p)) = self.parent(at) {
                if let Some(v) = values.get(&p) {
                    found = Some(v.clone());
                    break;
                }
                if chain.contains(&p) {
                    break;
                }
                chain.push(p);
                at = p;
            }
            if let Some(v) = found {
                for c in chain {
                    values.entry(c).or_insert_with(|| v.clone());
                }
            }
        }
    }

    /// The children of a keyframe in the spanning tree, by id.
    ///
    /// # Errors
    /// [`MapError::UnknownKeyframe`].
    pub fn children(&self, id: KeyframeId) -> Result<Vec<KeyframeId>> {
        self.kf(id)?;
        let mut v: Vec<_> = self
            .tree
            .neighbors_directed(id, Direction::Outgoing)
            .collect();
        v.sort_unstable();
        Ok(v)
    }

    /// The keyframes joined to `id` by loop edges, by id.
    ///
    /// # Errors
    /// [`MapError::UnknownKeyframe`].
    pub fn loop_edges(&self, id: KeyframeId) -> Result<Vec<KeyframeId>> {
        self.kf(id)?;
        let mut v: Vec<_> = self.loops.neighbors(id).collect();
        v.sort_unstable();
        Ok(v)
    }

    /// All loop edges `(a, b)` with `a < b`, sorted.
    pub fn all_loop_edges(&self) -> Vec<(KeyframeId, KeyframeId)> {
        let mut v: Vec<_> = self
            .loops
            .all_edges()
            .map(|(a, b, _)| (a.min(b), a.max(b)))
            .collect();
        v.sort_unstable();
        v
    }

    /// All covisibility edges `(a, b, weight)` with `a < b`, sorted by `(a, b)`.
    pub fn all_covisibility_edges(&self) -> Vec<(KeyframeId, KeyframeId, u32)> {
        let mut v: Vec<_> = self
            .covisibility
            .all_edges()
            .map(|(a, b, w)| (a.min(b), a.max(b), *w))
            .collect();
        v.sort_unstable();
        v
    }

    /// The spanning tree as `(child, parent)` for every keyframe but the root, by child id.
    pub fn spanning_tree_edges(&self) -> Vec<(KeyframeId, KeyframeId)> {
        let mut v: Vec<_> = self.tree.all_edges().map(|(p, c, _)| (c, p)).collect();
        v.sort_unstable();
        v
    }

    /// The essential graph: the spanning tree, covisibility edges of weight `>=
    /// min_covisibility` (ORB-SLAM: 100) and loop edges, each edge once, sorted by `(a, b)`.
    pub fn essential_graph(&self, min_covisibility: u32) -> EssentialGraph {
        let mut edges: BTreeMap<(KeyframeId, KeyframeId), EssentialEdge> = BTreeMap::new();
        let key = |a: KeyframeId, b: KeyframeId| (a.min(b), a.max(b));
        for (c, p) in self.spanning_tree_edges() {
            edges.entry(key(c, p)).or_default().spanning_tree = true;
        }
        for (a, b, w) in self.all_covisibility_edges() {
            if w >= min_covisibility {
                edges.entry(key(a, b)).or_default().covisibility = w;
            }
        }
        for (a, b) in self.all_loop_edges() {
            edges.entry(key(a, b)).or_default().loop_closure = true;
        }
        let mut graph = UnGraphMap::new();
        for id in self.keyframes.keys() {
            graph.add_node(*id);
        }
        for (&(a, b), e) in &edges {
            graph.add_edge(a, b, *e);
        }
        EssentialGraph {
            edges: edges.into_iter().map(|((a, b), e)| (a, b, e)).collect(),
            graph,
        }
    }

    /// The keyframe that holds a BoW image id.
    pub fn keyframe_of_bow_image(&self, image: u32) -> Option<KeyframeId> {
        self.bow_images.get(&image).copied()
    }

    /// The BoW database, when set.
    pub fn bow(&self) -> Option<&MapBow> {
        self.bow.as_ref()
    }
    /// The BoW database, mutable.
    pub fn bow_mut(&mut self) -> Option<&mut MapBow> {
        self.bow.as_mut()
    }
    /// Sets (or clears) the BoW database; it is saved with the map.
    pub fn set_bow(&mut self, bow: Option<MapBow>) {
        self.bow = bow;
    }

    /// Memory held by the map, by part.
    pub fn memory_usage(&self) -> MemoryUsage {
        // A BTreeMap keeps its entries inline in nodes of 11; filled in key order (ids only
        // grow), a node splits 6/5 and stays about 55 % full, so an entry costs its size / 0.55.
        let in_btree = |entry: usize| (entry as f64 / BTREE_FILL).ceil() as usize;
        let keyframes = self
            .keyframes
            .values()
            .map(|k| {
                k.memory_bytes() - std::mem::size_of::<Keyframe>()
                    + in_btree(std::mem::size_of::<(KeyframeId, Keyframe)>())
            })
            .sum();
        // Landmarks are boxed: a 16-byte entry in the tree plus the box.
        let landmarks = self
            .landmarks
            .values()
            .map(|l| {
                l.memory_bytes() + in_btree(std::mem::size_of::<(LandmarkId, Box<Landmark>)>())
            })
            .sum();
        // GraphMap: an IndexMap entry per node (key, adjacency Vec, hash) and an IndexMap entry
        // per edge (key pair, weight, hash), plus two adjacency entries per edge.
        let node = 8 + 24 + 8 + 8;
        let adjacency = 16;
        let graph = |nodes: usize, edges: usize, weight: usize| {
            nodes * node + edges * (16 + weight + 8 + 8 + 2 * adjacency)
        };
        let graphs = graph(
            self.covisibility.node_count(),
            self.covisibility.edge_count(),
            4,
        ) + graph(self.tree.node_count(), self.tree.edge_count(), 0)
            + graph(self.loops.node_count(), self.loops.edge_count(), 0);
        let frames = self.frames.capacity() * std::mem::size_of::<FrameRecord>();
        MemoryUsage {
            keyframes,
            landmarks,
            graphs,
            frames,
        }
    }

    // ----------------------------------------------------------------------------------------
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
    fn in_subtree(&self, k: KeyframeId, top: KeyframeId) -> bool {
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
            }
        }
        Ok(removed)
    }

    // ----------------------------------------------------------------------------------------
    // Landmarks and observations.

    fn check_free(&self, keyframe: KeyframeId, index: u32) -> Result<()> {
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
        self.landmarks
            .get_mut(&id)
            .ok_or(MapError::UnknownLandmark(id))?
            .point_in_world = point_in_world;
        self.refresh_geometry(id);
        Ok(())
    }

    /// Adds to a landmark's visible counter (tracking: predicted in view of a frame).
    ///
    /// # Errors
    /// [`MapError::UnknownLandmark`].
    pub fn increase_visible(&mut self, id: LandmarkId, n: u32) -> Result<()> {
        let l = self
            .landmarks
            .get_mut(&id)
            .ok_or(MapError::UnknownLandmark(id))?;
        l.visible = l.visible.saturating_add(n);
        Ok(())
    }

    /// Adds to a landmark's found counter (tracking: matched in a frame).
    ///
    /// # Errors
    /// [`MapError::UnknownLandmark`].
    pub fn increase_found(&mut self, id: LandmarkId, n: u32) -> Result<()> {
        let l = self
            .landmarks
            .get_mut(&id)
            .ok_or(MapError::UnknownLandmark(id))?;
        l.found = l.found.saturating_add(n);
        Ok(())
    }

    /// Links without checks (callers checked): keypoint slot, observation list, covisibility.
    fn link(&mut self, landmark: LandmarkId, keyframe: KeyframeId, index: u32) {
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
    fn unlink(&mut self, landmark: LandmarkId, keyframe: KeyframeId) -> bool {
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
    fn refresh(&mut self, id: LandmarkId) {
        self.refresh_descriptor(id);
        self.refresh_geometry(id);
    }

    /// The representative descriptor from the observing keypoints.
    pub(crate) fn refresh_descriptor(&mut self, id: LandmarkId) {
        let Some(lm) = self.landmarks.get(&id) else {
            return;
        };
        let descriptors: Vec<BinaryDescriptor> = lm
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

/// A keyframe's local map ([`Map::local_map`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LocalMap {
    /// The keyframe, then its best covisible keyframes.
    pub keyframes: Vec<KeyframeId>,
    /// Every landmark they observe, sorted by id.
    pub landmarks: Vec<LandmarkId>,
}

/// What an edge of the essential graph stands for (an edge can be several at once).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EssentialEdge {
    /// A spanning-tree edge.
    pub spanning_tree: bool,
    /// The covisibility weight when at or above the threshold, else 0.
    pub covisibility: u32,
    /// A loop edge.
    pub loop_closure: bool,
}

/// The essential graph ([`Map::essential_graph`]).
#[derive(Clone, Debug)]
pub struct EssentialGraph {
    /// `(a, b, kind)` with `a < b`, sorted.
    pub edges: Vec<(KeyframeId, KeyframeId, EssentialEdge)>,
    /// The same as a petgraph graph with a node per keyframe.
    pub graph: UnGraphMap<KeyframeId, EssentialEdge>,
}
