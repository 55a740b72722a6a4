//! The vocabulary trees' upkeep: background rebuilds (started, installed a fixed number of images later), late insertion of the words created meanwhile, and leaf splits.

use super::*;

impl<const W: usize> BinaryIndex<W> {
    /// Called once per image: swaps in a background rebuild that is due, starts the next tree
    /// of the cycle, or starts a cycle when the vocabulary has outgrown the last build by
    /// `rebuild_factor`.
    pub(crate) fn maybe_rebuild(&mut self) {
        let t = std::time::Instant::now();
        self.upkeep_step();
        self.count_foreground(t.elapsed());
    }

    /// Adds one image's (or one whole rebuild's) time on the caller's thread to the upkeep.
    fn count_foreground(&mut self, spent: std::time::Duration) {
        self.upkeep.foreground += spent;
        self.upkeep.longest_foreground = self.upkeep.longest_foreground.max(spent);
    }

    /// [`BinaryIndex::maybe_rebuild`] but for its timing.
    fn upkeep_step(&mut self) {
        self.insert_late(LATE_INSERTS_PER_IMAGE);
        if let Some(b) = self.background.as_mut() {
            if b.due_in > 0 {
                b.due_in -= 1;
                return;
            }
        }
        if let Some(b) = self.background.take() {
            let (t, snapshot_ids) = (b.tree as usize, b.snapshot_ids);
            let build_ns = std::sync::Arc::clone(&b.build_ns);
            if let Some(tree) = b.into_result() {
                self.upkeep.background += std::time::Duration::from_nanos(
                    build_ns.load(std::sync::atomic::Ordering::Relaxed),
                );
                self.install(t, tree, snapshot_ids);
            }
            if let Some(t) = self.rebuild_queue.pop() {
                self.start_build(t as usize);
            }
            return;
        }
        let threshold =
            (self.built_at.max(self.params.leaf_size) as f64) * self.params.rebuild_factor;
        if self.live as f64 > threshold {
            self.built_at = self.live;
            self.rebuilds += 1;
            self.rebuild_queue = (1..self.trees.len() as u32).rev().collect();
            self.start_build(0);
        }
    }

    /// The live words, as ids and descriptors.
    pub(super) fn snapshot(&self) -> (Vec<WordId>, Vec<[u64; W]>) {
        let mut ids = Vec::with_capacity(self.live);
        let mut descs = Vec::with_capacity(self.live);
        for (i, w) in self.words.iter().enumerate() {
            if w.alive {
                ids.push(i as WordId);
                descs.push(w.desc);
            }
        }
        (ids, descs)
    }

    /// The seed of a tree's rebuild: fixed by the cycle and the tree, not by the thread.
    pub(super) fn build_rng(&self, t: usize) -> Rng {
        let mix = (u64::from(self.rebuilds) << 16 | t as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        Rng::new(self.params.seed ^ mix)
    }

    /// Starts rebuilding tree `t` on a worker thread (or here, when no thread can be started).
    pub(super) fn start_build(&mut self, t: usize) {
        let (ids, descs) = self.snapshot();
        self.changed.clear();
        let params = self.params;
        let mut rng = self.build_rng(t);
        let snapshot_ids = self.words.len() as u32;
        let due_in = 1 + (self.live / WORDS_PER_IMAGE_OF_DELAY) as u32;
        let build_ns = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let worker_ns = std::sync::Arc::clone(&build_ns);
        let spawned = dkslam_base::thread::spawn("bow-rebuild", move || {
            let t = std::time::Instant::now();
            let tree = build_tree(&ids, &descs, &params, &mut rng);
            let ns = u64::try_from(t.elapsed().as_nanos()).unwrap_or(u64::MAX);
            worker_ns.store(ns, std::sync::atomic::Ordering::Relaxed);
            tree
        });
        match spawned {
            Ok(handle) => {
                self.background = Some(Background {
                    tree: t as u32,
                    snapshot_ids,
                    due_in,
                    state: Arc::new(Mutex::new(BuildState::Running(handle))),
                    build_ns,
                });
            }
            Err(_) => self.rebuild_tree(t),
        }
    }

    /// Makes `tree` (built from the words with ids below `snapshot_ids` that were live then,
    /// with their descriptors then) tree `t`: the words changed since (`self.changed`) get
    /// their current descriptor or, when purged, leave it, and the words created since are
    /// inserted. The cost grows with the changes, not with the vocabulary.
    pub(crate) fn install(&mut self, t: usize, mut tree: Tree<W>, snapshot_ids: u32) {
        let n_trees = self.trees.len();
        for (idx, node) in tree.nodes.iter().enumerate() {
            if let Node::Leaf { words, .. } = node {
                for &w in words {
                    self.word_leaf[w as usize * n_trees + t] = idx as u32;
                }
            }
        }
        let mut changed = std::mem::take(&mut self.changed);
        changed.sort_unstable();
        changed.dedup();
        for w in changed.into_iter().filter(|&w| w < snapshot_ids) {
            let slot = w as usize * n_trees + t;
            let Some(Node::Leaf { words, descs }) =
                tree.nodes.get_mut(self.word_leaf[slot] as usize)
            else {
                continue;
            };
            let Some(p) = words.iter().position(|&x| x == w) else {
                continue;
            };
            let word = &self.words[w as usize];
            if word.alive {
                descs[p] = word.desc;
            } else {
                // order-preserving, as the snapshot had it
                words.remove(p);
                descs.remove(p);
                self.word_leaf[slot] = NO_LEAF;
            }
        }
        let old = std::mem::replace(&mut self.trees[t], tree);
        self.upkeep.trees_built += 1;
        // Freeing the old tree's many small vectors takes tens of ms at 300k words: not here
        // (when no thread can be started, the closure and the tree are dropped here).
        let _ = dkslam_base::thread::spawn("bow-free", move || drop(old));
        // The words created since the snapshot are not in the new tree yet.
        for w in snapshot_ids..self.words.len() as u32 {
            self.word_leaf[w as usize * n_trees + t] = NO_LEAF;
            if self.words[w as usize].alive {
                self.late.push_back((t as u32, w));
            }
        }
    }

    /// Inserts up to `budget` of the words still missing from a swapped-in tree.
    pub(crate) fn insert_late(&mut self, budget: usize) {
        let n_trees = self.trees.len();
        for _ in 0..budget {
            let Some((t, w)) = self.late.pop_front() else {
                return;
            };
            let missing = self.word_leaf[w as usize * n_trees + t as usize] == NO_LEAF;
            if self.words[w as usize].alive && missing {
                self.insert_into_tree(t as usize, w);
            }
        }
    }

    pub(super) fn rebuild_tree(&mut self, t: usize) {
        let (ids, descs) = self.snapshot();
        let mut rng = self.build_rng(t);
        let tree = build_tree(&ids, &descs, &self.params, &mut rng);
        let snapshot_ids = self.words.len() as u32;
        // nothing changed since this snapshot; a background build's log stays for it
        let pending = std::mem::take(&mut self.changed);
        self.install(t, tree, snapshot_ids);
        self.changed = pending;
        // (nothing was created since this snapshot: `install` queued no late word)
    }

    /// Rebuilds every tree from the live words now, on this thread (a background rebuild in
    /// progress is dropped).
    pub fn rebuild(&mut self) {
        let t = std::time::Instant::now();
        self.background = None;
        self.changed.clear();
        self.late.clear();
        self.rebuilds += 1;
        for t in 0..self.trees.len() {
            self.rebuild_tree(t);
        }
        self.rebuild_queue.clear();
        self.built_at = self.live;
        self.count_foreground(t.elapsed());
    }

    pub(super) fn insert_into_tree(&mut self, t: usize, w: WordId) {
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

    pub(super) fn split_leaf(&mut self, t: usize, node: u32) {
        let (ids, descs) = match &self.trees[t].nodes[node as usize] {
            Node::Leaf { words, descs } => (words.clone(), descs.clone()),
            Node::Internal { .. } => return,
        };
        let members: Vec<u32> = (0..ids.len() as u32).collect();
        let Some((centers, groups)) = partition(&descs, &members, &self.params, &mut self.rng)
        else {
            return;
        };
        let n_trees = self.trees.len();
        let mut children = Vec::with_capacity(groups.len());
        for g in groups {
            let id = self.trees[t].nodes.len() as u32;
            let words: Vec<WordId> = g.iter().map(|&m| ids[m as usize]).collect();
            for &w in &words {
                self.word_leaf[w as usize * n_trees + t] = id;
            }
            let descs = g.iter().map(|&m| descs[m as usize]).collect();
            self.trees[t].nodes.push(Node::Leaf { words, descs });
            children.push(id);
        }
        self.trees[t].nodes[node as usize] = Node::Internal { centers, children };
    }
}
