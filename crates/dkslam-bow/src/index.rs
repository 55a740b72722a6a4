//! The online vocabulary: binary words in several randomised hierarchical trees.
//!
//! Each tree node splits its words around `k` centres drawn at random among them (copies of
//! their descriptors at that time); leaves hold at most `s` words. A search descends every tree
//! to its nearest leaf and then continues best-bin-first from a shared priority queue of the
//! unexplored branches until `max_checks` words have been compared. New words go into the nearest
//! leaf of every tree (splitting it when it overflows); after the vocabulary has grown by
//! `rebuild_factor` the trees are rebuilt from scratch. Matched descriptors are merged into their
//! word ([`crate::MergePolicy`]); words seen in too few images are purged once old.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use crate::hamming::{hamming, Rng};
use crate::params::{BowParams, MergePolicy};

/// The id of a word (its index in the vocabulary; ids are never reused).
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

/// The result of a nearest-neighbour search.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Neighbours {
    /// The nearest word and its distance.
    pub best: (WordId, u32),
    /// The distance of the second nearest distinct word, if any was compared.
    pub second: Option<u32>,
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
    /// trees still to rebuild in the current rebuild cycle (one per image)
    pub(crate) rebuild_queue: Vec<u32>,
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
            rng: Rng(params.seed),
            rebuilds: 0,
            pending: std::collections::VecDeque::new(),
            rebuild_queue: Vec::new(),
        }
    }

    /// Number of live (not purged) words.
    pub fn len(&self) -> usize {
        self.live
    }

    /// True when there is no live word.
    pub fn is_empty(&self) -> bool {
        self.live == 0
    }

    /// Number of word ids ever issued (live and purged).
    pub fn ids_issued(&self) -> usize {
        self.words.len()
    }

    /// How many times the trees were rebuilt from scratch.
    pub fn rebuilds(&self) -> u32 {
        self.rebuilds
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
        let mut paths: Vec<(u32, Vec<(u32, usize)>)> = Vec::with_capacity(self.trees.len());
        for t in 0..self.trees.len() {
            let mut path = Vec::new();
            let mut node = 0u32;
            let tree = &self.trees[t];
            while let Node::Internal { centers, children } = &tree.nodes[node as usize] {
                let k = nearest(centers, q);
                path.push((node, k));
                node = children[k];
            }
            self.scan_leaf(t as u32, node, q, &mut best, &mut second, &mut checks);
            paths.push((t as u32, path));
        }
        // ... then, while the budget lasts, best-bin-first over the branches not taken.
        if checks < self.params.max_checks {
            for (t, path) in &paths {
                let tree = &self.trees[*t as usize];
                for &(node, taken) in path {
                    if let Node::Internal { centers, children } = &tree.nodes[node as usize] {
                        for (i, (c, &child)) in centers.iter().zip(children).enumerate() {
                            if i != taken {
                                heap.push(Reverse((hamming(q, c), *t, child)));
                            }
                        }
                    }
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
        let id = self.words.len() as WordId;
        self.words.push(Word {
            desc,
            counts: None,
            members: 1,
            images: 0,
            last_image: image,
            alive: true,
        });
        self.word_leaf
            .extend(std::iter::repeat_n(NO_LEAF, self.trees.len()));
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

    /// Rebuilds when the vocabulary has outgrown the last build: one tree now and one more
    /// per later call (per image), so that no image pays for all trees at once; words added in
    /// between go into the old trees incrementally.
    pub(crate) fn maybe_rebuild(&mut self) {
        if let Some(t) = self.rebuild_queue.pop() {
            self.rebuild_tree(t as usize);
            return;
        }
        let threshold =
            (self.built_at.max(self.params.leaf_size) as f64) * self.params.rebuild_factor;
        if self.live as f64 > threshold {
            self.built_at = self.live;
            self.rebuilds += 1;
            self.rebuild_queue = (1..self.trees.len() as u32).rev().collect();
            self.rebuild_tree(0);
        }
    }

    fn rebuild_tree(&mut self, t: usize) {
        let live: Vec<WordId> = (0..self.words.len() as WordId)
            .filter(|&w| self.words[w as usize].alive)
            .collect();
        let mut tree = Tree { nodes: Vec::new() };
        self.build_node(&mut tree, t, live);
        self.trees[t] = tree;
    }

    /// Rebuilds every tree from the live words now.
    pub fn rebuild(&mut self) {
        for t in 0..self.trees.len() {
            self.rebuild_tree(t);
        }
        self.rebuild_queue.clear();
        self.built_at = self.live;
        self.rebuilds += 1;
    }

    fn build_node(&mut self, tree: &mut Tree<W>, t: usize, words: Vec<WordId>) -> u32 {
        let me = tree.nodes.len() as u32;
        tree.nodes.push(Node::Leaf {
            words: Vec::new(),
            descs: Vec::new(),
        });
        match self.partition(&words) {
            Some((centers, groups)) => {
                let mut children = Vec::with_capacity(groups.len());
                for g in groups {
                    children.push(self.build_node(tree, t, g));
                }
                tree.nodes[me as usize] = Node::Internal { centers, children };
            }
            None => {
                for &w in &words {
                    self.word_leaf[w as usize * self.trees.len() + t] = me;
                }
                let descs = words.iter().map(|&w| self.words[w as usize].desc).collect();
                tree.nodes[me as usize] = Node::Leaf { words, descs };
            }
        }
        me
    }

    /// `k` random centres and the words nearest to each, or `None` when the words fit in a
    /// leaf or cannot be separated (all in one group).
    #[allow(clippy::type_complexity)]
    fn partition(&mut self, words: &[WordId]) -> Option<(Vec<[u64; W]>, Vec<Vec<WordId>>)> {
        if words.len() <= self.params.leaf_size {
            return None;
        }
        let k = self.params.branching.min(words.len());
        // k distinct members by a partial Fisher-Yates shuffle of positions
        let mut pos: Vec<usize> = (0..words.len()).collect();
        for i in 0..k {
            let j = i + self.rng.below(words.len() - i);
            pos.swap(i, j);
        }
        let centers: Vec<[u64; W]> = pos[..k]
            .iter()
            .map(|&p| self.words[words[p] as usize].desc)
            .collect();
        let mut groups = vec![Vec::new(); k];
        for &w in words {
            groups[nearest(&centers, &self.words[w as usize].desc)].push(w);
        }
        let (centers, groups): (Vec<[u64; W]>, Vec<Vec<WordId>>) = centers
            .into_iter()
            .zip(groups)
            .filter(|(_, g)| !g.is_empty())
            .unzip();
        if groups.len() < 2 {
            return None;
        }
        Some((centers, groups))
    }

    fn insert_into_tree(&mut self, t: usize, w: WordId) {
        let desc = self.words[w as usize].desc;
        let mut node = 0u32;
        while let Node::Internal { centers, children } = &self.trees[t].nodes[node as usize] {
            node = children[nearest(centers, &desc)];
        }
        let n_trees = self.trees.len();
        self.word_leaf[w as usize * n_trees + t] = node;
        let overflow = match &mut self.trees[t].nodes[node as usize] {
            Node::Leaf { words, descs } => {
                words.push(w);
                descs.push(desc);
                words.len() > self.params.leaf_size
            }
            Node::Internal { .. } => false,
        };
        if overflow {
            self.split_leaf(t, node);
        }
    }

    fn split_leaf(&mut self, t: usize, node: u32) {
        let words = match &self.trees[t].nodes[node as usize] {
            Node::Leaf { words, .. } => words.clone(),
            Node::Internal { .. } => return,
        };
        let Some((centers, groups)) = self.partition(&words) else {
            return;
        };
        let n_trees = self.trees.len();
        let mut children = Vec::with_capacity(groups.len());
        for g in groups {
            let id = self.trees[t].nodes.len() as u32;
            for &w in &g {
                self.word_leaf[w as usize * n_trees + t] = id;
            }
            let descs = g.iter().map(|&w| self.words[w as usize].desc).collect();
            self.trees[t].nodes.push(Node::Leaf { words: g, descs });
            children.push(id);
        }
        self.trees[t].nodes[node as usize] = Node::Internal { centers, children };
    }

    /// Merges a matched descriptor into word `w` by the merge policy.
    pub(crate) fn merge(&mut self, w: WordId, desc: &[u64; W]) {
        let before = self.words[w as usize].desc;
        self.merge_word(w, desc);
        let after = self.words[w as usize].desc;
        if after != before {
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
                for (b, c) in counts.iter_mut().enumerate() {
                    let bit = (desc[b / 64] >> (b % 64)) & 1;
                    *c += bit as u8;
                    let twice = 2 * u32::from(*c);
                    let mask = 1u64 << (b % 64);
                    if twice > n {
                        word.desc[b / 64] |= mask;
                    } else if twice < n {
                        word.desc[b / 64] &= !mask;
                    }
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
    /// images; returns how many. Each word is checked when it comes due (not the whole
    /// vocabulary per image), so the cost per image does not grow with the vocabulary.
    pub(crate) fn purge(&mut self, current_image: u32) -> usize {
        let mut purged = 0;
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
            let word = &mut self.words[w as usize];
            word.alive = false;
            word.counts = None;
            self.live -= 1;
            purged += 1;
        }
        purged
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
