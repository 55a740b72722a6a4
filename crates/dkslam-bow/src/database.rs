//! The image database: BoW vectors, inverted index, scoring, islands and loop candidates.
//!
//! [`BowDatabase::add_image`] does what iBoW-LCD does per image: look every descriptor up in the
//! vocabulary (a match merges into its word, an unmatched descriptor becomes a new word), build
//! the image's tf-idf vector, score it against the older images through the inverted index
//! (skipping the `recent_window` newest), group the candidates above `min_score` into temporal
//! islands, check the best island for temporal consistency with the previous images, and then
//! add the image. Scores are `sum_i min(q_i, v_i)` for L1-normalised vectors, which equals
//! `1 - |q - v|_1 / 2` (DBoW's L1 score), in [0, 1].

use crate::error::Result;
use crate::index::{BinaryIndex, WordId};
use crate::params::BowParams;

/// The index of an image in its database (insertion order, from 0).
pub type ImageId = u32;

/// A loop candidate.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct LoopCandidate {
    /// The best-scoring image of the best island.
    pub image: ImageId,
    /// Its score.
    pub score: f64,
    /// First and last image of the island.
    pub island: (ImageId, ImageId),
    /// Sum of the island's scores.
    pub island_score: f64,
}

/// Why an image closed no loop.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum NoLoopReason {
    /// Fewer images than the recent window: nothing to compare with yet.
    NotEnoughImages {
        /// Images before this one.
        images: usize,
        /// Images needed (`recent_window + 1`).
        needed: usize,
    },
    /// No older image shares a word with this one.
    NoCandidate,
    /// The best older image scores below `min_score`.
    ScoreTooLow {
        /// The best score found.
        best: f64,
        /// The threshold.
        min_score: f64,
    },
    /// An island was found but has not been consistent for long enough.
    NotConsistentYet {
        /// The island found now.
        candidate: LoopCandidate,
        /// Consecutive consistent images so far (this one included).
        consecutive: usize,
        /// Needed (`consistent_images`).
        needed: usize,
    },
}

/// The loop outcome of one image.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum LoopResult {
    /// A temporally consistent loop candidate.
    Loop(LoopCandidate),
    /// No loop, and why.
    NoLoop(NoLoopReason),
}

impl LoopResult {
    /// The candidate, if a loop was detected.
    pub fn candidate(&self) -> Option<&LoopCandidate> {
        match self {
            Self::Loop(c) => Some(c),
            Self::NoLoop(_) => None,
        }
    }
}

/// What [`BowDatabase::add_image`] returns.
#[derive(Clone, Debug, PartialEq)]
pub struct AddOutcome {
    /// The new image's id.
    pub image: ImageId,
    /// The word of each input descriptor (matched or new).
    pub words: Vec<WordId>,
    /// How many descriptors matched an existing word.
    pub matched: usize,
    /// Words purged after this image.
    pub purged: usize,
    /// The loop outcome.
    pub result: LoopResult,
}

/// One scored image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scored {
    /// The image.
    pub image: ImageId,
    /// Its L1 similarity to the query, in [0, 1].
    pub score: f64,
}

/// Sizes of a database and an estimate of the memory it holds ([`BowDatabase::stats`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BowStats {
    /// Images added.
    pub images: usize,
    /// Images whose BoW vector is not empty.
    pub images_with_words: usize,
    /// Words alive (not purged).
    pub live_words: usize,
    /// Word slots: the live words plus purged ones whose id no new word has taken yet.
    pub words_issued: usize,
    /// Entries of the inverted index (word, image).
    pub inverted_entries: usize,
    /// Bytes of the vocabulary: word slots (free ones included), their bit counts, the trees.
    pub vocabulary_bytes: usize,
    /// Bytes of the images' BoW vectors and the inverted index.
    pub images_bytes: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub(crate) struct ImageEntry {
    /// (word, weight) sorted by word, L1-normalised when added; the words purged since are
    /// taken out (their ids are reused), the weights stay
    pub(crate) bow: Vec<(WordId, f32)>,
    /// Added with words and not removed: counted in the idf's document count.
    pub(crate) live: bool,
}

/// The online vocabulary plus the images (see the module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct BowDatabase<const W: usize> {
    pub(crate) params: BowParams,
    pub(crate) index: BinaryIndex<W>,
    pub(crate) images: Vec<ImageEntry>,
    /// Images added with words and not removed: the document count of the idf. Not saved:
    /// counted when a database is read back.
    pub(crate) live_images: usize,
    /// per word: (image, weight), images ascending
    pub(crate) inverted: Vec<Vec<(ImageId, f32)>>,
    /// the previous image's islands and the consistency count
    pub(crate) last_islands: Vec<(ImageId, ImageId)>,
    pub(crate) consecutive: usize,
    /// the previous image's descriptors and words (temporal shortcut)
    pub(crate) recent: crate::temporal::Recent<W>,
}

impl<const W: usize> BowDatabase<W> {
    /// An empty database; the parameters are validated.
    pub fn new(params: BowParams) -> Result<Self> {
        params.validate()?;
        Ok(Self {
            params,
            index: BinaryIndex::new(params),
            images: Vec::new(),
            live_images: 0,
            inverted: Vec::new(),
            last_islands: Vec::new(),
            consecutive: 0,
            recent: crate::temporal::Recent::default(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &BowParams {
        &self.params
    }

    /// The vocabulary.
    pub fn index(&self) -> &BinaryIndex<W> {
        &self.index
    }

    /// Sizes and an estimate of the memory held ([`BowStats`]).
    pub fn stats(&self) -> BowStats {
        let entries: usize = self.inverted.iter().map(Vec::len).sum();
        let vec = std::mem::size_of::<Vec<u8>>();
        let images_bytes = self
            .images
            .iter()
            .map(|e| vec + e.bow.capacity() * std::mem::size_of::<(WordId, f32)>())
            .sum::<usize>();
        let inverted_bytes = self
            .inverted
            .iter()
            .map(|l| vec + l.capacity() * std::mem::size_of::<(ImageId, f32)>())
            .sum::<usize>();
        BowStats {
            images: self.images.len(),
            images_with_words: self.live_images,
            live_words: self.index.len(),
            words_issued: self.index.ids_issued(),
            inverted_entries: entries,
            vocabulary_bytes: self.index.memory_bytes(),
            images_bytes: images_bytes + inverted_bytes,
        }
    }

    /// Removes an image from the inverted index (ORB-SLAM's `KeyFrameDatabase::erase`, for a
    /// keyframe that was culled): queries and loop detection never return it again, its BoW
    /// vector is emptied and the document count of the idf drops by one. Its id is not reused
    /// and the words stay (words seen in too few images are purged as usual). Returns whether
    /// the image was there, had words when added and was not removed yet.
    pub fn remove_image(&mut self, image: ImageId) -> bool {
        let Some(entry) = self.images.get_mut(image as usize) else {
            return false;
        };
        if !entry.live {
            return false;
        }
        entry.live = false;
        for (w, _) in std::mem::take(&mut entry.bow) {
            if let Some(list) = self.inverted.get_mut(w as usize) {
                if let Ok(p) = list.binary_search_by_key(&image, |e| e.0) {
                    list.remove(p);
                }
                if list.is_empty() {
                    *list = Vec::new();
                }
            }
        }
        self.live_images -= 1;
        true
    }

    /// Number of images added.
    pub fn len(&self) -> usize {
        self.images.len()
    }

    /// True before the first image.
    pub fn is_empty(&self) -> bool {
        self.images.is_empty()
    }

    /// The BoW vector of an image: `(word, weight)` sorted by word, weights summing to 1 when
    /// it was added. Words purged since are no longer in it (their ids go to new words); the
    /// weights of the others stay as they were. Empty for a removed image.
    pub fn bow_vector(&self, image: ImageId) -> Option<&[(WordId, f32)]> {
        self.images.get(image as usize).map(|e| e.bow.as_slice())
    }

    fn matched_word(&self, d: &[u64; W]) -> Option<WordId> {
        let n = self.index.search(d)?;
        let (w, best) = n.best;
        if best > self.params.max_match_distance {
            return None;
        }
        match n.second {
            Some(second) if f64::from(best) >= self.params.ratio * f64::from(second) => None,
            _ => Some(w),
        }
    }

    /// tf-idf vector of a list of words, L1-normalised, with document frequencies as they are
    /// (plus one for the image itself when `self_included`).
    fn vector(&self, words: &[WordId], self_included: bool) -> Vec<(WordId, f32)> {
        let mut sorted: Vec<WordId> = words.to_vec();
        sorted.sort_unstable();
        let n_images = (self.live_images + usize::from(self_included)) as f64;
        let mut v: Vec<(WordId, f32)> = Vec::new();
        let total = sorted.len().max(1) as f64;
        let mut i = 0;
        while i < sorted.len() {
            let w = sorted[i];
            let mut j = i;
            while j < sorted.len() && sorted[j] == w {
                j += 1;
            }
            let df = self.inverted.get(w as usize).map_or(0, |l| l.len()) as f64
                + f64::from(u8::from(self_included));
            let idf = (n_images / df.max(1.0)).ln().max(0.0) + f64::EPSILON;
            v.push((w, ((j - i) as f64 / total * idf) as f32));
            i = j;
        }
        let sum: f32 = v.iter().map(|x| x.1).sum();
        if sum > 0.0 {
            for x in v.iter_mut() {
                x.1 /= sum;
            }
        }
        v
    }

    /// Scores of the images `0..=last` sharing words with `v`, sorted by image.
    fn score(&self, v: &[(WordId, f32)], last: Option<ImageId>) -> Vec<Scored> {
        let Some(last) = last else {
            return Vec::new();
        };
        let mut acc: Vec<(ImageId, f32)> = Vec::new();
        for &(w, q) in v {
            if let Some(list) = self.inverted.get(w as usize) {
                for &(img, x) in list {
                    if img <= last {
                        acc.push((img, q.min(x)));
                    }
                }
            }
        }
        acc.sort_unstable_by_key(|a| a.0);
        let mut out: Vec<Scored> = Vec::new();
        for (img, s) in acc {
            match out.last_mut() {
                Some(last) if last.image == img => last.score += f64::from(s),
                _ => out.push(Scored {
                    image: img,
                    score: f64::from(s),
                }),
            }
        }
        out
    }

    /// Looks descriptors up without changing anything: the images most similar to them
    /// (all images, best first, at most `max_results`). For relocalisation.
    pub fn query(&self, descriptors: &[[u64; W]], max_results: usize) -> Vec<Scored> {
        let words: Vec<WordId> = descriptors
            .iter()
            .filter_map(|d| self.matched_word(d))
            .collect();
        let v = self.vector(&words, false);
        let last = self.images.len().checked_sub(1).map(|l| l as ImageId);
        let mut s = self.score(&v, last);
        s.sort_by(|a, b| b.score.total_cmp(&a.score).then(a.image.cmp(&b.image)));
        s.truncate(max_results);
        s
    }

    /// Adds an image's descriptors (see the module docs) and reports its loop outcome.
    pub fn add_image(&mut self, descriptors: &[[u64; W]]) -> AddOutcome {
        let image = self.images.len() as ImageId;
        let mut words = Vec::with_capacity(descriptors.len());
        let mut matched = 0;
        for d in descriptors {
            let shortcut = self
                .recent
                .find(d, self.params.temporal_max_distance, self.params.ratio)
                .filter(|&w| self.index.word(w).is_some());
            let w = match shortcut.or_else(|| self.matched_word(d)) {
                Some(w) => {
                    self.index.merge(w, d);
                    matched += 1;
                    w
                }
                None => self.index.add_word(*d, image),
            };
            self.index.seen_in(w, image);
            words.push(w);
        }
        self.index.maybe_rebuild();
        let v = self.vector(&words, true);
        let result = self.detect(image, &v);
        if self.inverted.len() < self.index.ids_issued() {
            self.inverted.resize(self.index.ids_issued(), Vec::new());
        }
        for &(w, x) in &v {
            self.inverted[w as usize].push((image, x));
        }
        self.live_images += usize::from(!v.is_empty());
        self.images.push(ImageEntry {
            live: !v.is_empty(),
            bow: v,
        });
        let mut purged = Vec::new();
        self.index.purge(image, &mut purged);
        self.forget_words(&purged);
        // The shortcut for the next image: this image's descriptors, plus the words of its
        // loop candidate (a revisit's next image sees the same old place, whose descriptors
        // would otherwise all need a tree search).
        let candidate = match &result {
            LoopResult::Loop(c)
            | LoopResult::NoLoop(NoLoopReason::NotConsistentYet { candidate: c, .. }) => {
                Some(c.image)
            }
            LoopResult::NoLoop(_) => None,
        };
        // (only live words: a purged word's id may go to a new word of the next image)
        let (mut shortcut_descs, mut shortcut_words): (Vec<[u64; W]>, Vec<WordId>) = descriptors
            .iter()
            .zip(&words)
            .filter(|(_, &w)| self.index.word(w).is_some())
            .map(|(d, &w)| (*d, w))
            .unzip();
        if let Some(c) = candidate {
            // the candidate and its neighbours: the revisit goes on forwards or backwards
            let mut prior: Vec<WordId> = (c.saturating_sub(1)..=c + 1)
                .filter_map(|i| self.images.get(i as usize))
                .flat_map(|e| e.bow.iter().map(|&(w, _)| w))
                .collect();
            prior.sort_unstable();
            prior.dedup();
            for w in prior {
                if let Some(d) = self.index.word(w) {
                    shortcut_descs.push(*d);
                    shortcut_words.push(w);
                }
            }
        }
        self.recent.set(&shortcut_descs, &shortcut_words);
        AddOutcome {
            image,
            words,
            matched,
            purged: purged.len(),
            result,
        }
    }

    /// Takes purged words out of the inverted index and the images' BoW vectors, so that no
    /// image refers to their ids when new words take them. (No query can contain a purged
    /// word, so the scores do not change.)
    pub(crate) fn forget_words(&mut self, purged: &[WordId]) {
        for &w in purged {
            let Some(list) = self.inverted.get_mut(w as usize) else {
                continue;
            };
            for (img, _) in std::mem::take(list) {
                if let Some(e) = self.images.get_mut(img as usize) {
                    if let Ok(p) = e.bow.binary_search_by_key(&w, |x| x.0) {
                        e.bow.remove(p);
                    }
                }
            }
        }
    }

    fn detect(&mut self, image: ImageId, v: &[(WordId, f32)]) -> LoopResult {
        let p = self.params;
        let n = image as usize;
        if n <= p.recent_window {
            self.last_islands.clear();
            self.consecutive = 0;
            return LoopResult::NoLoop(NoLoopReason::NotEnoughImages {
                images: n,
                needed: p.recent_window + 1,
            });
        }
        let last = (n - p.recent_window - 1) as ImageId;
        let scored = self.score(v, Some(last));
        if scored.is_empty() {
            self.last_islands.clear();
            self.consecutive = 0;
            return LoopResult::NoLoop(NoLoopReason::NoCandidate);
        }
        let good: Vec<&Scored> = scored.iter().filter(|s| s.score >= p.min_score).collect();
        if good.is_empty() {
            self.last_islands.clear();
            self.consecutive = 0;
            let best = scored.iter().map(|s| s.score).fold(0.0, f64::max);
            return LoopResult::NoLoop(NoLoopReason::ScoreTooLow {
                best,
                min_score: p.min_score,
            });
        }
        // Islands: runs of candidates at most island_gap apart (scored is sorted by image).
        let mut best_island: Option<LoopCandidate> = None;
        let mut islands = Vec::new();
        let mut k = 0;
        while k < good.len() {
            let mut e = k;
            while e + 1 < good.len() && (good[e + 1].image - good[e].image) as usize <= p.island_gap
            {
                e += 1;
            }
            let members = &good[k..=e];
            let island_score: f64 = members.iter().map(|s| s.score).sum();
            let top = members
                .iter()
                .max_by(|a, b| a.score.total_cmp(&b.score).then(b.image.cmp(&a.image)))
                .map_or(members[0], |s| *s);
            let cand = LoopCandidate {
                image: top.image,
                score: top.score,
                island: (members[0].image, members[members.len() - 1].image),
                island_score,
            };
            islands.push(cand.island);
            if best_island.is_none_or(|b| cand.island_score > b.island_score) {
                best_island = Some(cand);
            }
            k = e + 1;
        }
        let Some(cand) = best_island else {
            return LoopResult::NoLoop(NoLoopReason::NoCandidate);
        };
        let tol = p.consistency_tolerance as i64;
        // Consistent when the best island overlaps (within the tolerance) any island of the
        // previous image: on a route driven several times every earlier lap is a valid match,
        // and the best one may switch between laps from one image to the next.
        let (a, b) = (i64::from(cand.island.0), i64::from(cand.island.1));
        let consistent = self
            .last_islands
            .iter()
            .any(|&(s, e)| a <= i64::from(e) + tol && b + tol >= i64::from(s));
        self.consecutive = if consistent { self.consecutive + 1 } else { 1 };
        self.last_islands = islands;
        if self.consecutive >= p.consistent_images {
            LoopResult::Loop(cand)
        } else {
            LoopResult::NoLoop(NoLoopReason::NotConsistentYet {
                candidate: cand,
                consecutive: self.consecutive,
                needed: p.consistent_images,
            })
        }
    }
}
