//! The temporal shortcut: consecutive images of a sequence share most of their features, so a
//! descriptor is first looked up among the previous image's descriptors, exactly, through a
//! multi-index hash of its 16-bit chunks (two 256-bit descriptors less than 16 bits apart share
//! at least one chunk, by the pigeonhole principle). An unambiguous hit within
//! `temporal_max_distance` takes that descriptor's word without searching the trees.
//!
//! The set also holds the words of the previous image's loop candidate (the best island's top
//! image, consistent or not yet) and of the candidate's two neighbours: during a revisit the
//! next image sees the same old place, and its descriptors match that place's words rather
//! than the previous image's.

use crate::hamming::hamming;
use crate::index::WordId;

/// Bits per chunk.
const CHUNK_BITS: usize = 16;
const EMPTY: u32 = u32::MAX;

#[derive(Clone, Debug, PartialEq, Default)]
pub(crate) struct Recent<const W: usize> {
    pub(crate) descs: Vec<[u64; W]>,
    pub(crate) words: Vec<WordId>,
    /// open addressing: (key, descriptor index); EMPTY index = free slot
    table: Vec<(u32, u32)>,
    mask: usize,
}

fn chunk<const W: usize>(d: &[u64; W], c: usize) -> u32 {
    let bit = c * CHUNK_BITS;
    ((d[bit / 64] >> (bit % 64)) & 0xFFFF) as u32
}

fn slot(key: u32, mask: usize) -> usize {
    (key.wrapping_mul(0x9E37_79B1) as usize >> 7) & mask
}

impl<const W: usize> Recent<W> {
    const CHUNKS: usize = W * 64 / CHUNK_BITS;

    /// Replaces the contents by one image's descriptors and their words.
    pub(crate) fn set(&mut self, descs: &[[u64; W]], words: &[WordId]) {
        self.descs.clear();
        self.descs.extend_from_slice(descs);
        self.words.clear();
        self.words.extend_from_slice(words);
        let entries = descs.len() * Self::CHUNKS;
        let size = (2 * entries).next_power_of_two().max(64);
        if self.table.len() != size {
            self.table = vec![(0, EMPTY); size];
        } else {
            self.table.iter_mut().for_each(|e| *e = (0, EMPTY));
        }
        self.mask = size - 1;
        for (i, d) in descs.iter().enumerate() {
            for c in 0..Self::CHUNKS {
                let key = ((c as u32) << 16) | chunk(d, c);
                let mut s = slot(key, self.mask);
                while self.table[s].1 != EMPTY {
                    s = (s + 1) & self.mask;
                }
                self.table[s] = (key, i as u32);
            }
        }
    }

    /// The word of the previous image's nearest descriptor when it is within `max_distance`
    /// and unambiguous (`best < ratio * second` over distinct words).
    pub(crate) fn find(&self, q: &[u64; W], max_distance: u32, ratio: f64) -> Option<WordId> {
        if self.descs.is_empty() || max_distance == 0 {
            return None;
        }
        let mut best: Option<(u32, WordId)> = None;
        let mut second: Option<u32> = None;
        for c in 0..Self::CHUNKS {
            let key = ((c as u32) << 16) | chunk(q, c);
            let mut s = slot(key, self.mask);
            while self.table[s].1 != EMPTY {
                let (k, i) = self.table[s];
                if k == key {
                    let d = hamming(q, &self.descs[i as usize]);
                    let w = self.words[i as usize];
                    match best {
                        Some((bd, bw)) if bw == w => {
                            if d < bd {
                                best = Some((d, w));
                            }
                        }
                        Some((bd, _)) if d < bd => {
                            second = Some(second.map_or(bd, |s| s.min(bd)));
                            best = Some((d, w));
                        }
                        Some(_) => second = Some(second.map_or(d, |s| s.min(d))),
                        None => best = Some((d, w)),
                    }
                }
                s = (s + 1) & self.mask;
            }
        }
        let (d, w) = best?;
        if d > max_distance {
            return None;
        }
        match second {
            Some(s) if f64::from(d) >= ratio * f64::from(s) => None,
            _ => Some(w),
        }
    }
}
