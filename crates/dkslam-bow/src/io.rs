//! Saving and loading a whole database (vocabulary, trees, images, detection state).
//!
//! Layout (little-endian): the magic `DKBOWIDX`, the format version (u32), the descriptor
//! width in 64-bit words (u32), the payload length (u64), the payload, and the FNV-1a 64-bit hash
//! of the payload. A wrong magic, version or width, a short file or a hash mismatch is an error;
//! nothing is half-loaded. Saving writes a temporary sibling and renames it over the target.
//! A background rebuild in progress is waited for and saved with its swap time (version 2), so
//! a loaded database goes on exactly as the saved one would have. Version 3 keeps each image's
//! document-count flag, because an image's BoW vector loses the words purged since it was added
//! (their ids are reused); reading version 1 or 2 takes the purged words out of the images then.

use std::collections::VecDeque;
use std::path::Path;

use dkslam_base::codec::{fnv1a, Decoder, Encoder as Writer};
use dkslam_base::fs::FormatError;

use crate::database::{BowDatabase, ImageEntry};
use crate::error::{BowError, Result};
use crate::hamming::Rng;
use crate::index::{Background, BinaryIndex, BuildState, Node, Tree, Word};
use crate::params::{BowParams, MergePolicy};

const MAGIC: &[u8; 8] = b"DKBOWIDX";
/// The format version this build writes. Versions 1 (before background rebuilds) and 2 (before
/// word ids were reused) are still read.
pub const FORMAT_VERSION: u32 = 3;

struct Reader<'a> {
    d: Decoder<'a>,
    path: &'a Path,
}

/// One method a scalar type: the codec's read of it, or the truncation error.
macro_rules! scalar_reads {
    ($($t:ident),*) => {$(
        fn $t(&mut self) -> Result<$t> {
            self.read(Decoder::$t)
        }
    )*};
}

impl<'a> Reader<'a> {
    fn new(bytes: &'a [u8], path: &'a Path) -> Self {
        Self {
            d: Decoder::new(bytes),
            path,
        }
    }
    fn err(&self, message: impl Into<String>) -> BowError {
        FormatError::new(self.path, message).into()
    }
    /// A read of the codec, or the truncation error.
    fn read<T>(&mut self, v: impl FnOnce(&mut Decoder<'a>) -> Option<T>) -> Result<T> {
        v(&mut self.d).ok_or_else(|| self.err(format!("truncated at byte {}", self.d.pos())))
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        self.read(|d| d.take(n))
    }
    scalar_reads!(u8, u32, u64, f32, f64);
    /// A length, checked against the bytes left (each element takes at least `min_size`).
    fn len(&mut self, min_size: usize) -> Result<usize> {
        let n = self.u64()?;
        let left = self.d.left() as u64;
        if n > left / (min_size.max(1) as u64) {
            return Err(self.err(format!(
                "length {n} at byte {} exceeds the file",
                self.d.pos()
            )));
        }
        Ok(n as usize)
    }
}

fn write_params(w: &mut Writer, p: &BowParams) {
    for v in [p.branching, p.leaf_size, p.trees, p.max_checks] {
        w.len(v);
    }
    w.f64(p.ratio);
    w.u32(p.max_match_distance);
    w.u32(p.temporal_max_distance);
    w.u8(match p.merge_policy {
        MergePolicy::Majority => 0,
        MergePolicy::And => 1,
        MergePolicy::Keep => 2,
    });
    w.f64(p.rebuild_factor);
    w.u32(p.min_word_images);
    w.u32(p.purge_age);
    for v in [p.recent_window, p.island_gap] {
        w.len(v);
    }
    w.f64(p.min_score);
    w.len(p.consistent_images);
    w.len(p.consistency_tolerance);
    w.u64(p.seed);
}

fn read_params(r: &mut Reader<'_>) -> Result<BowParams> {
    let branching = r.u64()? as usize;
    let leaf_size = r.u64()? as usize;
    let trees = r.u64()? as usize;
    let max_checks = r.u64()? as usize;
    let ratio = r.f64()?;
    let max_match_distance = r.u32()?;
    let temporal_max_distance = r.u32()?;
    let merge_policy = match r.u8()? {
        0 => MergePolicy::Majority,
        1 => MergePolicy::And,
        2 => MergePolicy::Keep,
        other => return Err(r.err(format!("unknown merge policy {other}"))),
    };
    let p = BowParams {
        branching,
        leaf_size,
        trees,
        max_checks,
        ratio,
        max_match_distance,
        temporal_max_distance,
        merge_policy,
        rebuild_factor: r.f64()?,
        min_word_images: r.u32()?,
        purge_age: r.u32()?,
        recent_window: r.u64()? as usize,
        island_gap: r.u64()? as usize,
        min_score: r.f64()?,
        consistent_images: r.u64()? as usize,
        consistency_tolerance: r.u64()? as usize,
        seed: r.u64()?,
    };
    p.validate()
        .map_err(|e| r.err(format!("stored parameters: {e}")))?;
    Ok(p)
}

fn write_tree<const W: usize>(w: &mut Writer, t: &Tree<W>) {
    w.len(t.nodes.len());
    for n in &t.nodes {
        match n {
            Node::Internal { centers, children } => {
                w.u8(0);
                w.len(centers.len());
                for (c, &ch) in centers.iter().zip(children) {
                    for v in c {
                        w.u64(*v);
                    }
                    w.u32(ch);
                }
            }
            Node::Leaf { words, .. } => {
                w.u8(1);
                w.len(words.len());
                for &x in words {
                    w.u32(x);
                }
            }
        }
    }
}

/// A tree as [`write_tree`] wrote it; leaf descriptors are taken from `words`.
fn read_tree<const W: usize>(r: &mut Reader<'_>, words: &[Word<W>]) -> Result<Tree<W>> {
    let n_words = words.len();
    let n_nodes = r.len(9)?;
    let mut nodes = Vec::with_capacity(n_nodes);
    for idx in 0..n_nodes {
        match r.u8()? {
            0 => {
                let k = r.len(8 * W + 4)?;
                if k == 0 {
                    return Err(r.err(format!("node {idx}: an internal node without children")));
                }
                let mut centers = Vec::with_capacity(k);
                let mut children = Vec::with_capacity(k);
                for _ in 0..k {
                    let mut c = [0u64; W];
                    for v in c.iter_mut() {
                        *v = r.u64()?;
                    }
                    centers.push(c);
                    let ch = r.u32()?;
                    // children are always stored after their parent: no cycles
                    if ch as usize >= n_nodes || ch as usize <= idx {
                        return Err(r.err(format!("node {idx}: child node {ch} out of range")));
                    }
                    children.push(ch);
                }
                nodes.push(Node::Internal { centers, children });
            }
            1 => {
                let k = r.len(4)?;
                let mut ws = Vec::with_capacity(k);
                for _ in 0..k {
                    let x = r.u32()?;
                    if x as usize >= n_words {
                        return Err(r.err(format!("word {x} out of range")));
                    }
                    ws.push(x);
                }
                let descs = ws.iter().map(|&x| words[x as usize].desc).collect();
                nodes.push(Node::Leaf { words: ws, descs });
            }
            other => return Err(r.err(format!("bad node tag {other}"))),
        }
    }
    if nodes.is_empty() {
        return Err(r.err("a tree without nodes"));
    }
    Ok(Tree { nodes })
}

impl<const W: usize> BowDatabase<W> {
    /// The database as bytes (see the module docs).
    pub fn to_bytes(&self) -> Vec<u8> {
        self.to_bytes_as(FORMAT_VERSION)
    }

    /// The bytes in format `version` (2 or 3; 2 only for the tests of reading old files).
    fn to_bytes_as(&self, version: u32) -> Vec<u8> {
        let mut w = Writer::default();
        write_params(&mut w, &self.params);
        let ix = &self.index;
        w.len(ix.words.len());
        for word in &ix.words {
            for v in word.desc {
                w.u64(v);
            }
            match &word.counts {
                Some(c) => {
                    w.u8(1);
                    w.0.extend_from_slice(c);
                }
                None => w.u8(0),
            }
            w.u32(word.members);
            w.u32(word.images);
            w.u32(word.last_image);
            w.u8(u8::from(word.alive));
        }
        w.len(ix.trees.len());
        for t in &ix.trees {
            write_tree(&mut w, t);
        }
        w.len(ix.word_leaf.len());
        for &l in &ix.word_leaf {
            w.u32(l);
        }
        w.len(ix.live);
        w.len(ix.built_at);
        w.u64(ix.rng.state());
        w.u32(ix.rebuilds);
        w.len(ix.pending.len());
        for &(due, word) in &ix.pending {
            w.u32(due);
            w.u32(word);
        }
        w.len(ix.rebuild_queue.len());
        for &t in &ix.rebuild_queue {
            w.u32(t);
        }
        match ix
            .background
            .as_ref()
            .and_then(|b| b.result().map(|tree| (b, tree)))
        {
            Some((b, tree)) => {
                w.u8(1);
                w.u32(b.tree);
                w.u32(b.snapshot_ids);
                w.u32(b.due_in);
                write_tree(&mut w, &tree);
                w.len(ix.changed.len());
                for &c in &ix.changed {
                    w.u32(c);
                }
            }
            None => w.u8(0),
        }
        w.len(ix.late.len());
        for &(t, word) in &ix.late {
            w.u32(t);
            w.u32(word);
        }
        w.len(self.images.len());
        for img in &self.images {
            if version >= 3 {
                w.u8(u8::from(img.live));
            }
            w.len(img.bow.len());
            for &(word, x) in &img.bow {
                w.u32(word);
                w.f32(x);
            }
        }
        w.len(self.last_islands.len());
        for &(a, b) in &self.last_islands {
            w.u32(a);
            w.u32(b);
        }
        w.len(self.consecutive);
        w.len(self.recent.descs.len());
        for (d, &word) in self.recent.descs.iter().zip(&self.recent.words) {
            for v in d {
                w.u64(*v);
            }
            w.u32(word);
        }

        let payload = w.0;
        let mut out = Vec::with_capacity(payload.len() + 32);
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&version.to_le_bytes());
        out.extend_from_slice(&(W as u32).to_le_bytes());
        out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        out.extend_from_slice(&payload);
        out.extend_from_slice(&fnv1a(&payload).to_le_bytes());
        out
    }

    /// Reads a database written by [`BowDatabase::to_bytes`]; `path` names the source in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let mut r = Reader::new(bytes, path);
        if r.take(8)
            .map_err(|_| r.err("not a dkslam BoW file (too short)"))?
            != MAGIC
        {
            return Err(r.err("not a dkslam BoW file (wrong magic)"));
        }
        let version = r.u32()?;
        if !(1..=FORMAT_VERSION).contains(&version) {
            return Err(r.err(format!(
                "format version {version}, this build reads versions 1 to {FORMAT_VERSION}"
            )));
        }
        let width = r.u32()?;
        if width as usize != W {
            return Err(r.err(format!(
                "descriptors of {} bits, expected {}",
                u64::from(width) * 64,
                W * 64
            )));
        }
        let len = r.u64()?;
        // What follows the header: the payload and its 8-byte checksum.
        let rest = bytes.len() - r.d.pos();
        if rest < 8 {
            return Err(r.err(format!(
                "truncated: {rest} bytes after the header, too few for the checksum"
            )));
        }
        if len != (rest - 8) as u64 {
            return Err(r.err(format!(
                "payload of {len} bytes announced, {} present (truncated or extended file)",
                rest - 8
            )));
        }
        let payload = &bytes[r.d.pos()..r.d.pos() + len as usize];
        let stored = {
            let mut a = [0u8; 8];
            a.copy_from_slice(&bytes[r.d.pos() + len as usize..]);
            u64::from_le_bytes(a)
        };
        if fnv1a(payload) != stored {
            return Err(r.err("checksum mismatch (corrupt file)"));
        }
        let mut r = Reader::new(payload, path);
        let params = read_params(&mut r)?;
        let n_words = r.len(8 * W + 14)?;
        let mut words = Vec::with_capacity(n_words);
        for _ in 0..n_words {
            let mut desc = [0u64; W];
            for v in desc.iter_mut() {
                *v = r.u64()?;
            }
            let counts = match r.u8()? {
                0 => None,
                1 => Some(r.take(W * 64)?.to_vec()),
                other => return Err(r.err(format!("bad counts flag {other}"))),
            };
            words.push(Word {
                desc,
                counts,
                members: r.u32()?,
                images: r.u32()?,
                last_image: r.u32()?,
                alive: r.u8()? != 0,
            });
        }
        let n_trees = r.len(8)?;
        if n_trees != params.trees {
            return Err(r.err(format!(
                "{n_trees} trees stored, parameters say {}",
                params.trees
            )));
        }
        let mut trees = Vec::with_capacity(n_trees);
        for _ in 0..n_trees {
            trees.push(read_tree(&mut r, &words)?);
        }
        let n_leaf = r.len(4)?;
        if n_leaf != n_words * n_trees {
            return Err(r.err("word-to-leaf table has the wrong size"));
        }
        let mut word_leaf = Vec::with_capacity(n_leaf);
        for _ in 0..n_leaf {
            word_leaf.push(r.u32()?);
        }
        let live = r.u64()? as usize;
        let built_at = r.u64()? as usize;
        let rng = Rng::new(r.u64()?);
        let rebuilds = r.u32()?;
        let n_pending = r.len(8)?;
        let mut pending = VecDeque::with_capacity(n_pending);
        for _ in 0..n_pending {
            let due = r.u32()?;
            let w = r.u32()?;
            if w as usize >= n_words {
                return Err(r.err(format!("pending word {w} out of range")));
            }
            pending.push_back((due, w));
        }
        let n_queue = r.len(4)?;
        let mut rebuild_queue = Vec::with_capacity(n_queue);
        for _ in 0..n_queue {
            let t = r.u32()?;
            if t as usize >= n_trees {
                return Err(r.err(format!("queued tree {t} out of range")));
            }
            rebuild_queue.push(t);
        }
        let mut changed = Vec::new();
        let background = match if version >= 2 { r.u8()? } else { 0 } {
            0 => None,
            1 => {
                let tree = r.u32()?;
                let snapshot_ids = r.u32()?;
                let due_in = r.u32()?;
                if tree as usize >= n_trees || snapshot_ids as usize > n_words {
                    return Err(r.err(format!(
                        "background rebuild of tree {tree} from {snapshot_ids} words out of range"
                    )));
                }
                let built = read_tree(&mut r, &words)?;
                let n_changed = r.len(4)?;
                for _ in 0..n_changed {
                    let w = r.u32()?;
                    if w as usize >= n_words {
                        return Err(r.err(format!("changed word {w} out of range")));
                    }
                    changed.push(w);
                }
                Some(Background {
                    tree,
                    snapshot_ids,
                    due_in,
                    state: std::sync::Arc::new(std::sync::Mutex::new(BuildState::Done(built))),
                    build_ns: std::sync::Arc::default(),
                })
            }
            other => return Err(r.err(format!("bad background flag {other}"))),
        };
        let n_late = if version >= 2 { r.len(8)? } else { 0 };
        let mut late = VecDeque::with_capacity(n_late);
        for _ in 0..n_late {
            let t = r.u32()?;
            let w = r.u32()?;
            if t as usize >= n_trees || w as usize >= n_words {
                return Err(r.err(format!(
                    "late insertion of word {w} into tree {t} out of range"
                )));
            }
            late.push_back((t, w));
        }
        let n_images = r.len(8)?;
        let mut images = Vec::with_capacity(n_images);
        let mut inverted: Vec<Vec<(u32, f32)>> = vec![Vec::new(); n_words];
        for i in 0..n_images {
            let flag = if version >= 3 { Some(r.u8()?) } else { None };
            let k = r.len(8)?;
            let mut bow = Vec::with_capacity(k);
            let mut last = None;
            for _ in 0..k {
                let w = r.u32()?;
                let x = r.f32()?;
                if w as usize >= n_words {
                    return Err(r.err(format!("image {i}: word {w} out of range")));
                }
                if last.is_some_and(|l| l >= w) {
                    return Err(r.err(format!("image {i}: words not strictly increasing")));
                }
                last = Some(w);
                if !words[w as usize].alive {
                    if version >= 3 {
                        return Err(r.err(format!("image {i}: word {w} was purged")));
                    }
                    // (before version 3 the purged words stayed in the images)
                    continue;
                }
                bow.push((w, x));
                inverted[w as usize].push((i as u32, x));
            }
            let live = match flag {
                Some(0) => false,
                Some(1) => true,
                Some(other) => return Err(r.err(format!("image {i}: bad flag {other}"))),
                None => k > 0,
            };
            images.push(ImageEntry { bow, live });
        }
        let n_islands = r.len(8)?;
        let mut last_islands = Vec::with_capacity(n_islands);
        for _ in 0..n_islands {
            last_islands.push((r.u32()?, r.u32()?));
        }
        let consecutive = r.u64()? as usize;
        let n_recent = r.len(8 * W + 4)?;
        let mut recent_descs = Vec::with_capacity(n_recent);
        let mut recent_words = Vec::with_capacity(n_recent);
        for _ in 0..n_recent {
            let mut d = [0u64; W];
            for v in d.iter_mut() {
                *v = r.u64()?;
            }
            let w = r.u32()?;
            if w as usize >= n_words {
                return Err(r.err(format!("recent word {w} out of range")));
            }
            // (a purged word's id may go to a new word: the shortcut must not return it)
            if !words[w as usize].alive {
                continue;
            }
            recent_descs.push(d);
            recent_words.push(w);
        }
        let mut recent = crate::temporal::Recent::default();
        recent.set(&recent_descs, &recent_words);
        if r.d.pos() != payload.len() {
            return Err(r.err("unexpected bytes after the database"));
        }
        if live != words.iter().filter(|w| w.alive).count() {
            return Err(r.err("live word count does not match the words"));
        }
        let free = (0..n_words as u32)
            .filter(|&w| !words[w as usize].alive)
            .collect();
        Ok(Self {
            params,
            index: BinaryIndex {
                params,
                words,
                trees,
                word_leaf,
                live,
                built_at,
                rng,
                rebuilds,
                pending,
                rebuild_queue,
                background,
                changed,
                late,
                upkeep: crate::index::UpkeepTimes::default(),
                free,
            },
            live_images: images.iter().filter(|e| e.live).count(),
            images,
            inverted,
            last_islands,
            consecutive,
            recent,
        })
    }

    /// Saves to `path` atomically ([`dkslam_base::fs::write_atomic`]: a failed save leaves the
    /// old file).
    pub fn save(&self, path: &Path) -> Result<()> {
        Ok(dkslam_base::fs::write_atomic(path, &self.to_bytes())?)
    }

    /// Loads a database saved by [`BowDatabase::save`].
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = dkslam_base::fs::read(path)?;
        Self::from_bytes(&bytes, path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::{Stream, StreamSpec};

    /// A version 2 file kept the purged words in the images' vectors: reading it takes them
    /// out, so that the database equals one that ran with this build.
    #[test]
    fn a_version_2_file_loses_its_purged_words_on_reading() {
        let mut db = BowDatabase::<4>::new(BowParams::default()).expect("valid");
        let spec = StreamSpec {
            descriptors: 120,
            revisits: None,
            ..Default::default()
        };
        for img in Stream::new(spec).take(40) {
            db.add_image(&img);
        }
        let dead: Vec<u32> = (0..db.index.words.len() as u32)
            .filter(|&w| !db.index.words[w as usize].alive)
            .collect();
        assert!(dead.len() > 30, "{} purged", dead.len());
        // what version 2 wrote: every image with the words it was added with
        let mut old = db.clone();
        for (k, &w) in dead.iter().enumerate() {
            let bow = &mut old.images[k % 30].bow;
            let p = bow.partition_point(|x| x.0 < w);
            bow.insert(p, (w, 0.01));
        }
        let v2 = old.to_bytes_as(2);
        let back = BowDatabase::<4>::from_bytes(&v2, Path::new("old.dkbow")).expect("version 2");
        assert!(back == db);
        assert_eq!(back.index.free.len(), dead.len());
        // and this build refuses a version 3 file whose image names a purged word
        let v3 = old.to_bytes();
        let err = BowDatabase::<4>::from_bytes(&v3, Path::new("bad.dkbow")).expect_err("purged");
        assert!(
            err.to_string().contains("bad.dkbow") && err.to_string().contains("was purged"),
            "{err}"
        );
    }
}
