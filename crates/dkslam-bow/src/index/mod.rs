//! The online vocabulary: binary words in several randomised hierarchical trees.
//!
//! Each tree node splits its words around `k` centres drawn at random among them (copies of
//! their descriptors at that time); leaves hold at most `s` words. A search descends every tree
//! to its nearest leaf and then continues best-bin-first from a shared priority queue of the
//! unexplored branches until `max_checks` words have been compared. New words go into the nearest
//! leaf of every tree (splitting it when it overflows); after the vocabulary has grown by
//! `rebuild_factor` the trees are rebuilt from scratch, one tree at a time, each on a worker
//! thread from a snapshot of the live words (see [`BinaryIndex::rebuilds`]): the old tree keeps
//! answering, and the new one is swapped in a fixed number of images later, with the words
//! added, changed or purged in between brought up to date, so the result does not depend on
//! the thread's timing. Matched descriptors are merged into their word
//! ([`crate::MergePolicy`]); words seen in too few images are purged once old.

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::sync::{Arc, Mutex, PoisonError};

use crate::hamming::{hamming, Rng};
use crate::params::{BowParams, MergePolicy};

#[cfg(test)]
mod tests;

mod rebuild;

/// The id of a word (its slot in the vocabulary). The id of a purged word is given to a later
/// new word (the smallest free id first, never while a tree is being rebuilt in the
/// background), so the vocabulary's storage follows its live words, not every word ever made.
pub type WordId = u32;

pub(crate) const NO_LEAF: u32 = u32::MAX;

/// One visual word.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Word<const W: usize> {
    pub(crate) desc: [u64; W],
    /// Per-bit member counts (majority policy, words with two or more members).
    pub(crate) counts: Option<Vec<u8>>,
    pub(crate) members: u32,
    /// Images in which the word was seen.
    pub(crate) images: u32,
    pub(crate) last_image: u32,
    pub(crate) alive: bool,
}

#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Node<const W: usize> {
    Internal {
        centers: Vec<[u64; W]>,
        children: Vec<u32>,
    },
    /// `descs[i]` is always the current descriptor of `words[i]` (a contiguous copy, so that a
    /// leaf scan streams through memory).
    Leaf {
        words: Vec<WordId>,
        descs: Vec<[u64; W]>,
    },
}

#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Tree<const W: usize> {
    pub(crate) nodes: Vec<Node<W>>,
}

/// The swap of a background rebuild comes `1 + live words / WORDS_PER_IMAGE_OF_DELAY` images
/// after its snapshot (127 images at 500k words). At the measured build time per word and add +
/// query time per image (docs/benchmarks.md, section "Online bag of words: background rebuilds
/// and late insertion") the worker is done before the swap; when it is not, the swap waits for
/// it (slower, never different).
pub(crate) const WORDS_PER_IMAGE_OF_DELAY: usize = 4000;

/// Words created during a background build are inserted into the new tree this many per image
/// after the swap, because inserting all of them at once stalled the swap image (measured in
/// docs/benchmarks.md, section "Online bag of words: background rebuilds and late insertion");
/// until then the other trees find them.
pub(crate) const LATE_INSERTS_PER_IMAGE: usize = 500;

pub(crate) enum BuildState<const W: usize> {
    Running(std::thread::JoinHandle<Tree<W>>),
    Done(Tree<W>),
    /// The worker panicked; the old tree stays.
    Failed,
}

/// A tree being rebuilt on a worker thread.
#[derive(Clone)]
pub(crate) struct Background<const W: usize> {
    /// The tree it replaces.
    pub(crate) tree: u32,
    /// Words with ids from here on were created after the snapshot.
    pub(crate) snapshot_ids: u32,
    /// Images (calls of `maybe_rebuild`) left before the swap.
    pub(crate) due_in: u32,
    pub(crate) state: Arc<Mutex<BuildState<W>>>,
    /// The worker's build time in nanoseconds, once it is done (0 before, and for a build
    /// read back from a file).
    pub(crate) build_ns: Arc<std::sync::atomic::AtomicU64>,
}

impl<const W: usize> Background<W> {
    /// Waits for the worker (the result stays for other clones and comparisons).
    fn wait(&self) -> std::sync::MutexGuard<'_, BuildState<W>> {
        let mut state = self.state.lock().unwrap_or_else(PoisonError::into_inner);
        if matches!(&*state, BuildState::Running(_)) {
            if let BuildState::Running(handle) = std::mem::replace(&mut *state, BuildState::Failed)
            {
                if let Ok(tree) = handle.join() {
                    *state = BuildState::Done(tree);
                }
            }
        }
        state
    }

    /// Waits for the worker; a copy of its tree, or `None` when it failed.
    pub(crate) fn result(&self) -> Option<Tree<W>> {
        match &*self.wait() {
            BuildState::Done(tree) => Some(tree.clone()),
            _ => None,
        }
    }

    /// Waits for the worker and takes its tree (without a copy unless a clone of this index
    /// still shares it).
    pub(crate) fn into_result(self) -> Option<Tree<W>> {
        drop(self.wait());
        match Arc::try_unwrap(self.state) {
            Ok(state) => match state.into_inner().unwrap_or_else(PoisonError::into_inner) {
                BuildState::Done(tree) => Some(tree),
                _ => None,
            },
            Err(shared) => match &*shared.lock().unwrap_or_else(PoisonError::into_inner) {
                BuildState::Done(tree) => Some(tree.clone()),
                _ => None,
            },
        }
    }
}

impl<const W: usize> std::fmt::Debug for Background<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Background")
            .field("tree", &self.tree)
            .field("snapshot_ids", &self.snapshot_ids)
            .field("due_in", &self.due_in)
            .finish_non_exhaustive()
    }
}

impl<const W: usize> PartialEq for Background<W> {
    /// Equal when they replace the same tree at the same time with the same result (the
    /// worker's output depends only on its snapshot and seed).
    fn eq(&self, other: &Self) -> bool {
        self.tree == other.tree
            && self.snapshot_ids == other.snapshot_ids
            && self.due_in == other.due_in
            && (Arc::ptr_eq(&self.state, &other.state)
                || match (self.result(), other.result()) {
                    (Some(a), Some(b)) => same_shape(&a, &b),
                    (None, None) => true,
                    _ => false,
                })
    }
}

/// Same nodes, centres and leaf members (leaf descriptors may differ where words changed
/// after the snapshot: the swap refreshes them).
fn same_shape<const W: usize>(a: &Tree<W>, b: &Tree<W>) -> bool {
    a.nodes.len() == b.nodes.len()
        && a.nodes.iter().zip(&b.nodes).all(|(x, y)| match (x, y) {
            (Node::Leaf { words: p, .. }, Node::Leaf { words: q, .. }) => p == q,
            (x, y) => x == y,
        })
}

/// Builds a tree over `ids` (with their descriptors) from scratch.
pub(crate) fn build_tree<const W: usize>(
    ids: &[WordId],
    descs: &[[u64; W]],
    params: &BowParams,
    rng: &mut Rng,
) -> Tree<W> {
    let mut tree = Tree { nodes: Vec::new() };
    let all: Vec<u32> = (0..ids.len() as u32).collect();
    build_node(&mut tree, ids, descs, all, params, rng);
    tree
}

fn build_node<const W: usize>(
    tree: &mut Tree<W>,
    ids: &[WordId],
    descs: &[[u64; W]],
    members: Vec<u32>,
    params: &BowParams,
    rng: &mut Rng,
) -> u32 {
    let me = tree.nodes.len() as u32;
    tree.nodes.push(Node::Leaf {
        words: Vec::new(),
        descs: Vec::new(),
    });
    match partition(descs, &members, params, rng) {
        Some((centers, groups)) => {
            let children = groups
                .into_iter()
                .map(|g| build_node(tree, ids, descs, g, params, rng))
                .collect();
            tree.nodes[me as usize] = Node::Internal { centers, children };
        }
        None => {
            tree.nodes[me as usize] = Node::Leaf {
                words: members.iter().map(|&m| ids[m as usize]).collect(),
                descs: members.iter().map(|&m| descs[m as usize]).collect(),
            };
        }
    }
    me
}

/// `k` random centres among `members` (positions into `descs`) and the members nearest to
/// each, or `None` when they fit in a leaf or cannot be separated (all in one group).
#[allow(clippy::type_complexity)]
fn partition<const W: usize>(
    descs: &[[u64; W]],
    members: &[u32],
    params: &BowParams,
    rng: &mut Rng,
) -> Option<(Vec<[u64; W]>, Vec<Vec<u32>>)> {
    if members.len() <= params.leaf_size {
        return None;
    }
    let k = params.branching.min(members.len());
    // k distinct members by a partial Fisher-Yates shuffle of positions
    let mut pos: Vec<usize> = (0..members.len()).collect();
    for i in 0..k {
        let j = i + rng.below(members.len() - i);
        pos.swap(i, j);
    }
    let centers: Vec<[u64; W]> = pos[..k]
        .iter()
        .map(|&p| descs[members[p] as usize])
        .collect();
    let mut groups = vec![Vec::new(); k];
    for &m in members {
        groups[nearest(&centers, &descs[m as usize])].push(m);
    }
    let (centers, groups): (Vec<[u64; W]>, Vec<Vec<u32>>) = centers
        .into_iter()
        .zip(groups)
        .filter(|(_, g)| !g.is_empty())
        .unzip();
    if groups.len() < 2 {
        return None;
    }
    Some((centers, groups))
}

/// The result of a nearest-neighbour search.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Neighbours {
    /// The nearest word and its distance.
    pub best: (WordId, u32),
    /// The distance of the second nearest distinct word, if any was compared.
    pub second: Option<u32>,
}

/// What the trees' upkeep (the rebuilds of [`BinaryIndex::rebuilds`], their swaps and the late
/// insertions after them) has cost so far, for benchmarks and long-run reports. Not part of
/// the index's state: it is not saved, starts at zero when an index is read back, and two
/// indexes compare equal whatever their upkeep times.
#[derive(Clone, Copy, Debug, Default)]
pub struct UpkeepTimes {
    /// Trees rebuilt and swapped in (each rebuild cycle rebuilds every tree).
    pub trees_built: u32,
    /// Time on the caller's thread, inside [`crate::BowDatabase::add_image`] and
    /// [`BinaryIndex::rebuild`]: the snapshots of the live words, the swaps (waiting for a
    /// worker that is not done yet included), the late insertions, and rebuilds in place when
    /// no worker thread could be started.
    pub foreground: std::time::Duration,
    /// The longest of those per image: the largest stall one image saw.
    pub longest_foreground: std::time::Duration,
    /// Time the worker threads spent building trees, beside the caller.
    pub background: std::time::Duration,
}

impl PartialEq for UpkeepTimes {
    /// Always true: timings are not state (see the type's docs).
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

/// The online binary vocabulary (see the module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct BinaryIndex<const W: usize> {
    pub(crate) params: BowParams,
    pub(crate) words: Vec<Word<W>>,
    pub(crate) trees: Vec<Tree<W>>,
    /// leaf of word w in tree t: `word_leaf[w * trees + t]`
    pub(crate) word_leaf: Vec<u32>,
    pub(crate) live: usize,
    pub(crate) built_at: usize,
    pub(crate) rng: Rng,
    pub(crate) rebuilds: u32,
    /// (image at which to check, word): words that may become purgeable, in creation order
    pub(crate) pending: std::collections::VecDeque<(u32, WordId)>,
    /// trees still to rebuild in the current rebuild cycle (one after the other)
    pub(crate) rebuild_queue: Vec<u32>,
    /// the tree being rebuilt in the background
    pub(crate) background: Option<Background<W>>,
    /// words merged (with a changed descriptor) or purged since the background snapshot
    pub(crate) changed: Vec<WordId>,
    /// (tree, word): words created during a background build, still to insert into the
    /// swapped-in tree, `LATE_INSERTS_PER_IMAGE` per image (the other trees hold them)
    pub(crate) late: std::collections::VecDeque<(u32, WordId)>,
    /// What the upkeep has cost so far.
    pub(crate) upkeep: UpkeepTimes,
    /// Ids of purged words, for new words to reuse: always exactly the dead slots (so a
    /// database read back derives it).
    pub(crate) free: std::collections::BTreeSet<WordId>,
}

impl<const W: usize> BinaryIndex<W> {
    /// An empty index. `params` must be valid ([`BowParams::validate`]).
    pub fn new(params: BowParams) -> Self {
        let trees = (0..params.trees)
            .map(|_| Tree {
                nodes: vec![Node::Leaf {
                    words: Vec::new(),
                    descs: Vec::new(),
                }],
            })
            .collect();
        Self {
            params,
            words: Vec::new(),
            trees,
            word_leaf: Vec::new(),
            live: 0,
            built_at: 0,
            rng: Rng::new(params.seed),
            rebuilds: 0,
            pending: std::collections::VecDeque::new(),
            rebuild_queue: Vec::new(),
            background: None,
            changed: Vec::new(),
            late: std::collections::VecDeque::new(),
            upkeep: UpkeepTimes::default(),
            free: std::collections::BTreeSet::new(),
        }
    }

    /// What the trees' upkeep has cost so far ([`UpkeepTimes`]).
    pub fn upkeep_times(&self) -> UpkeepTimes {
        self.upkeep
    }

    /// Number of live (not purged) words.
    pub fn len(&self) -> usize {
        self.live
    }

    /// True when there is no live word.
    pub fn is_empty(&self) -> bool {
        self.live == 0
    }

    /// Number of word slots: live words plus purged ones whose id no new word has taken yet
    /// (every id is below it).
    pub fn ids_issued(&self) -> usize {
        self.words.len()
    }

    /// An estimate of the bytes held: every word slot (a purged word's slot waits for reuse), the
    /// bit counts of merged words, the leaf slots and the trees' nodes.
    pub fn memory_bytes(&self) -> usize {
        let words = self.words.capacity() * std::mem::size_of::<Word<W>>()
            + self
                .words
                .iter()
                .filter_map(|w| w.counts.as_ref())
                .map(Vec::capacity)
                .sum::<usize>();
        let leaves = self.word_leaf.capacity() * std::mem::size_of::<u32>();
        let trees: usize = self
            .trees
            .iter()
            .flat_map(|t| &t.nodes)
            .map(|n| {
                std::mem::size_of::<Node<W>>()
                    + match n {
                        Node::Internal { centers, children } => {
                            centers.capacity() * std::mem::size_of::<[u64; W]>()
                                + children.capacity() * 4
                        }
                        Node::Leaf { words, descs } => {
                            words.capacity() * 4
                                + descs.capacity() * std::mem::size_of::<[u64; W]>()
                        }
                    }
            })
            .sum();
        words + leaves + trees
    }

    /// How many rebuild cycles started (each rebuilds every tree, one after the other, in the
    /// background; [`BinaryIndex::rebuild`] counts one too).
    pub fn rebuilds(&self) -> u32 {
        self.rebuilds
    }

    /// True while a tree is being rebuilt in the background (its swap is still to come).
    pub fn rebuild_in_progress(&self) -> bool {
        self.background.is_some()
    }

    /// The current descriptor of a live word.
    pub fn word(&self, id: WordId) -> Option<&[u64; W]> {
        self.words
            .get(id as usize)
            .filter(|w| w.alive)
            .map(|w| &w.desc)
    }

    /// Number of images a word was seen in (0 for unknown ids).
    pub fn word_images(&self, id: WordId) -> u32 {
        self.words.get(id as usize).map_or(0, |w| w.images)
    }

    /// Approximate nearest live word and the second-nearest distance.
    pub fn search(&self, q: &[u64; W]) -> Option<Neighbours> {
        if self.live == 0 {
            return None;
        }
        let mut heap: BinaryHeap<Reverse<(u32, u32, u32)>> = BinaryHeap::new();
        let mut best: Option<(WordId, u32)> = None;
        let mut second: Option<(WordId, u32)> = None;
        let mut checks = 0usize;
        // Greedy descent of every tree first (at least one leaf per tree is examined) ...
        for (t, tree) in self.trees.iter().enumerate() {
            let mut node = 0u32;
            while let Node::Internal { centers, children } = &tree.nodes[node as usize] {
                node = children[nearest(centers, q)];
            }
            self.scan_leaf(t as u32, node, q, &mut best, &mut second, &mut checks);
        }
        // ... then, while the budget lasts, best-bin-first over the branches not taken (the
        // descent is walked again for them: with the default budget the leaves alone use it
        // up, and the common case allocates nothing).
        if checks < self.params.max_checks {
            for (t, tree) in self.trees.iter().enumerate() {
                let mut node = 0u32;
                while let Node::Internal { centers, children } = &tree.nodes[node as usize] {
                    let taken = nearest(centers, q);
                    for (i, (c, &child)) in centers.iter().zip(children).enumerate() {
                        if i != taken {
                            heap.push(Reverse((hamming(q, c), t as u32, child)));
                        }
                    }
                    node = children[taken];
                }
            }
        }
        while checks < self.params.max_checks {
            let Some(Reverse((_, t, node))) = heap.pop() else {
                break;
            };
            self.descend(t, node, q, &mut heap, &mut best, &mut second, &mut checks);
        }
        best.map(|b| Neighbours {
            best: b,
            second: second.map(|s| s.1),
        })
    }

    #[allow(clippy::too_many_arguments)]
    fn descend(
        &self,
        t: u32,
        mut node: u32,
        q: &[u64; W],
        heap: &mut BinaryHeap<Reverse<(u32, u32, u32)>>,
        best: &mut Option<(WordId, u32)>,
        second: &mut Option<(WordId, u32)>,
        checks: &mut usize,
    ) {
        let tree = &self.trees[t as usize];
        loop {
            match &tree.nodes[node as usize] {
                Node::Internal { centers, children } => {
                    let mut nearest = (u32::MAX, 0usize);
                    let mut dists = [0u32; 64];
                    for (i, c) in centers.iter().enumerate() {
                        let d = hamming(q, c);
                        if i < dists.len() {
                            dists[i] = d;
                        }
                        if d < nearest.0 {
                            nearest = (d, i);
                        }
                    }
                    for (i, &child) in children.iter().enumerate() {
                        if i != nearest.1 {
                            let d = if i < dists.len() {
                                dists[i]
                            } else {
                                hamming(q, &centers[i])
                            };
                            heap.push(Reverse((d, t, child)));
                        }
                    }
                    node = children[nearest.1];
                }
                Node::Leaf { .. } => {
                    self.scan_leaf(t, node, q, best, second, checks);
                    return;
                }
            }
        }
    }

    fn scan_leaf(
        &self,
        t: u32,
        node: u32,
        q: &[u64; W],
        best: &mut Option<(WordId, u32)>,
        second: &mut Option<(WordId, u32)>,
        checks: &mut usize,
    ) {
        if let Node::Leaf { words, descs } = &self.trees[t as usize].nodes[node as usize] {
            *checks += words.len();
            for (&w, d) in words.iter().zip(descs) {
                consider(best, second, w, hamming(q, d));
            }
        }
    }

    /// Adds a new word with the given descriptor, first seen in `image`; returns its id. (The
    /// database calls this for unmatched descriptors; it is public for users who want the
    /// vocabulary alone.)
    pub fn add_word(&mut self, desc: [u64; W], image: u32) -> WordId {
        let word = Word {
            desc,
            counts: None,
            members: 1,
            images: 0,
            last_image: image,
            alive: true,
        };
        // A background build snapshots the ids below `words.len()` and takes every id from
        // there on as created after it, so no id is reused while one runs.
        let reused = if self.background.is_none() {
            self.free.pop_first()
        } else {
            None
        };
        let id = match reused {
            Some(id) => {
                // a purged word's leaf slots are all NO_LEAF already
                self.words[id as usize] = word;
                id
            }
            None => {
                let id = self.words.len() as WordId;
                self.words.push(word);
                self.word_leaf
                    .extend(std::iter::repeat_n(NO_LEAF, self.trees.len()));
                id
            }
        };
        self.live += 1;
        for t in 0..self.trees.len() {
            self.insert_into_tree(t, id);
        }
        if self.params.min_word_images > 1 {
            self.pending
                .push_back((image.saturating_add(self.params.purge_age), id));
        }
        id
    }

    /// Merges a matched descriptor into word `w` by the merge policy.
    pub(crate) fn merge(&mut self, w: WordId, desc: &[u64; W]) {
        let before = self.words[w as usize].desc;
        self.merge_word(w, desc);
        let after = self.words[w as usize].desc;
        if after != before {
            if self.background.is_some() {
                self.changed.push(w);
            }
            let n_trees = self.trees.len();
            for t in 0..n_trees {
                let leaf = self.word_leaf[w as usize * n_trees + t];
                if let Some(Node::Leaf { words, descs }) =
                    self.trees[t].nodes.get_mut(leaf as usize)
                {
                    if let Some(p) = words.iter().position(|&x| x == w) {
                        descs[p] = after;
                    }
                }
            }
        }
    }

    fn merge_word(&mut self, w: WordId, desc: &[u64; W]) {
        let policy = self.params.merge_policy;
        let word = &mut self.words[w as usize];
        match policy {
            MergePolicy::Keep => {}
            MergePolicy::And => {
                for (a, b) in word.desc.iter_mut().zip(desc) {
                    *a &= b;
                }
            }
            MergePolicy::Majority => {
                let counts = word.counts.get_or_insert_with(|| {
                    let mut c = vec![0u8; W * 64];
                    for (b, c) in c.iter_mut().enumerate() {
                        *c = ((word.desc[b / 64] >> (b % 64)) & 1) as u8;
                    }
                    c
                });
                if word.members >= u8::MAX as u32 {
                    for c in counts.iter_mut() {
                        *c /= 2;
                    }
                    word.members /= 2;
                }
                word.members += 1;
                let n = word.members;
                // 64 bits at a time, without branches (vectorisable): a bit is set where more
                // than half the members have it, cleared where fewer, kept on a tie.
                for ((out, &d), counts) in word
                    .desc
                    .iter_mut()
                    .zip(desc)
                    .zip(counts.chunks_exact_mut(64))
                {
                    let (mut set, mut clear) = (0u64, 0u64);
                    for (j, c) in counts.iter_mut().enumerate() {
                        *c += ((d >> j) & 1) as u8;
                        let twice = 2 * u32::from(*c);
                        set |= u64::from(twice > n) << j;
                        clear |= u64::from(twice < n) << j;
                    }
                    *out = (*out | set) & !clear;
                }
                return;
            }
        }
        word.members += 1;
    }

    /// Records that word `w` appears in `image` (once per image).
    pub(crate) fn seen_in(&mut self, w: WordId, image: u32) {
        let word = &mut self.words[w as usize];
        if word.images == 0 || word.last_image != image {
            word.images += 1;
        }
        word.last_image = image;
    }

    /// Purges words seen in fewer than `min_word_images` images and not seen for `purge_age`
    /// images, appending their ids to `purged` (their ids become free for new words, so
    /// whoever keeps word ids must drop these). Each word is checked when it comes due (not the
    /// whole vocabulary per image), so the cost per image does not grow with the vocabulary.
    pub(crate) fn purge(&mut self, current_image: u32, purged: &mut Vec<WordId>) {
        let n_trees = self.trees.len();
        while let Some(&(due, w)) = self.pending.front() {
            if due > current_image {
                break;
            }
            self.pending.pop_front();
            let word = &self.words[w as usize];
            if !word.alive || word.images >= self.params.min_word_images {
                continue;
            }
            let idle_until = word.last_image.saturating_add(self.params.purge_age);
            if idle_until > current_image {
                self.pending.push_back((idle_until, w));
                continue;
            }
            for t in 0..n_trees {
                let leaf = self.word_leaf[w as usize * n_trees + t];
                if let Some(Node::Leaf { words, descs }) =
                    self.trees[t].nodes.get_mut(leaf as usize)
                {
                    if let Some(p) = words.iter().position(|&x| x == w) {
                        words.swap_remove(p);
                        descs.swap_remove(p);
                    }
                }
                self.word_leaf[w as usize * n_trees + t] = NO_LEAF;
            }
            if self.background.is_some() {
                self.changed.push(w);
            }
            let word = &mut self.words[w as usize];
            word.alive = false;
            word.counts = None;
            self.live -= 1;
            self.free.insert(w);
            purged.push(w);
        }
    }
}

#[inline]
fn consider(
    best: &mut Option<(WordId, u32)>,
    second: &mut Option<(WordId, u32)>,
    w: WordId,
    d: u32,
) {
    let Some((bw, bd)) = *best else {
        *best = Some((w, d));
        return;
    };
    if bw == w {
        return;
    }
    if (d, w) < (bd, bw) {
        *second = *best;
        *best = Some((w, d));
        return;
    }
    match *second {
        Some((sw, sd)) if sw == w || (sd, sw) <= (d, w) => {}
        _ => *second = Some((w, d)),
    }
}

#[inline]
fn nearest<const W: usize>(centers: &[[u64; W]], q: &[u64; W]) -> usize {
    let mut best = (u32::MAX, 0);
    for (i, c) in centers.iter().enumerate() {
        let d = hamming(q, c);
        if d < best.0 {
            best = (d, i);
        }
    }
    best.1
}
