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
use crate::keyframe::{Descriptor256, Keyframe, NewKeyframe};
use crate::landmark::{representative_descriptor, Landmark};
use crate::trajectory::{check_finite_pose, FrameRecord};

mod edit;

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
