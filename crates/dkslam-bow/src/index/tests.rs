//! Tests of the binary index: consistency of the trees after rebuilds, search, merges and purges.

use super::*;
use crate::synthetic::{Stream, StreamSpec};

/// Every tree holds exactly the live words, with their current descriptors, where
/// `word_leaf` says.
fn assert_consistent(ix: &BinaryIndex<4>) {
    let n_trees = ix.trees.len();
    let live: Vec<WordId> = (0..ix.words.len() as WordId)
        .filter(|&w| ix.words[w as usize].alive)
        .collect();
    for (t, tree) in ix.trees.iter().enumerate() {
        let mut seen = Vec::new();
        for (idx, node) in tree.nodes.iter().enumerate() {
            if let Node::Leaf { words, descs } = node {
                assert_eq!(words.len(), descs.len());
                for (&w, d) in words.iter().zip(descs) {
                    assert_eq!(*d, ix.words[w as usize].desc, "tree {t} word {w}");
                    assert_eq!(ix.word_leaf[w as usize * n_trees + t], idx as u32);
                    seen.push(w);
                }
            }
        }
        seen.sort_unstable();
        assert_eq!(seen, live, "tree {t}");
    }
}

#[test]
fn background_rebuilds_swap_in_consistent_trees() {
    let params = BowParams {
        leaf_size: 8,
        branching: 4,
        rebuild_factor: 1.3,
        ..Default::default()
    };
    let mut db = crate::BowDatabase::<4>::new(params).expect("valid");
    let spec = StreamSpec {
        descriptors: 150,
        revisits: Some((60, 10)),
        ..Default::default()
    };
    let mut swaps = 0;
    for img in Stream::new(spec).take(160) {
        let before = db.index.background.as_ref().map(|b| b.tree);
        db.add_image(&img);
        let after = db.index.background.as_ref().map(|b| b.tree);
        if before.is_some() && before != after {
            swaps += 1;
            // words created during the build come in later; the other trees have them
            let late: Vec<WordId> = db.index.late.iter().map(|x| x.1).collect();
            for &w in &late {
                assert!(
                    (0..params.trees)
                        .any(|t| { db.index.word_leaf[w as usize * params.trees + t] != NO_LEAF })
                        || !db.index.words[w as usize].alive
                );
            }
            let mut flushed = db.index.clone();
            flushed.insert_late(usize::MAX);
            assert_consistent(&flushed);
        }
    }
    assert!(
        db.index.rebuilds() >= 2,
        "rebuild cycles {}",
        db.index.rebuilds()
    );
    assert!(swaps >= 2 * params.trees, "{swaps} swaps");
    // every swap is counted with its worker's build time and the caller's share
    let upkeep = db.index.upkeep_times();
    assert_eq!(upkeep.trees_built as usize, swaps);
    assert!(upkeep.background > std::time::Duration::ZERO);
    assert!(upkeep.foreground >= upkeep.longest_foreground);
    assert!(upkeep.longest_foreground > std::time::Duration::ZERO);
    let bytes = db.to_bytes();
    let back = crate::BowDatabase::<4>::from_bytes(&bytes, std::path::Path::new("test.bow"))
        .expect("read back");
    assert_eq!(back.index.upkeep_times().trees_built, 0, "not saved");
    assert!(back == db, "upkeep times are not state");
    db.index.insert_late(usize::MAX);
    assert_consistent(&db.index);
    db.index.rebuild();
    assert!(!db.index.rebuild_in_progress());
    assert_consistent(&db.index);
}

/// Purged words give their ids to new words: the slots follow the live words, not every word
/// ever made, and no image, inverted list or shortcut refers to a free id.
#[test]
fn purged_ids_are_reused_and_nothing_refers_to_a_free_one() {
    let params = BowParams {
        leaf_size: 16,
        rebuild_factor: 1.5,
        ..Default::default()
    };
    let mut db = crate::BowDatabase::<4>::new(params).expect("valid");
    // 30 % new descriptors per image: most are seen once and purged 10 images later
    let spec = StreamSpec {
        descriptors: 200,
        carried: 0.7,
        revisits: Some((120, 20)),
        ..Default::default()
    };
    let (mut created, mut reused, mut peak_live) = (0usize, 0usize, 0usize);
    for img in Stream::new(spec).take(400) {
        let slots = db.index.words.len();
        let free_before = db.index.free.clone();
        let out = db.add_image(&img);
        let new: Vec<WordId> = {
            let mut n: Vec<WordId> = out.words.clone();
            n.sort_unstable();
            n.dedup();
            n.into_iter()
                .filter(|&w| free_before.contains(&w) || w as usize >= slots)
                .collect()
        };
        created += new.len();
        reused += new.iter().filter(|&&w| (w as usize) < slots).count();
        peak_live = peak_live.max(db.index.len());
        let dead: Vec<WordId> = (0..db.index.words.len() as WordId)
            .filter(|&w| !db.index.words[w as usize].alive)
            .collect();
        assert_eq!(
            dead,
            db.index.free.iter().copied().collect::<Vec<_>>(),
            "free ids are exactly the dead slots"
        );
        for &w in &dead {
            assert!(db.inverted[w as usize].is_empty(), "word {w} purged");
        }
        for (i, e) in db.images.iter().enumerate() {
            for &(w, _) in &e.bow {
                assert!(db.index.words[w as usize].alive, "image {i} word {w}");
                assert!(db.inverted[w as usize].iter().any(|x| x.0 == i as u32));
            }
        }
        assert!(db
            .recent
            .words
            .iter()
            .all(|&w| db.index.words[w as usize].alive));
    }
    let slots = db.index.ids_issued();
    // (about 11 500 of 26 300 new words took a purged word's id; 14 800 slots for at most
    // 14 700 live words)
    assert!(
        created > slots + slots / 2 && reused == created - slots,
        "{reused} of {created} new words reused an id, {slots} slots"
    );
    assert!(
        slots <= peak_live + peak_live / 20,
        "{slots} slots for at most {peak_live} live words"
    );
    let mut flushed = db.index.clone();
    flushed.insert_late(usize::MAX);
    assert_consistent(&flushed);
    // the revisits are still found
    assert!(db.index.rebuilds() >= 1);
}
