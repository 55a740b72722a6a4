//! The online BoW: search against brute force, merging, purging, the recent window, loop
//! detection on a stream with revisits, determinism and save/load.

use dkslam_bow::synthetic::{Stream, StreamSpec};
use dkslam_bow::{
    hamming, BinaryIndex, BowDatabase, BowParams, LoopResult, MergePolicy, NoLoopReason,
};

/// A 64-bit linear congruential generator (Knuth's MMIX constants) with an xorshift output.
struct Lcg(u64);
impl Lcg {
    const MUL: u64 = 6364136223846793005;
    const INC: u64 = 1442695040888963407;

    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_mul(Self::MUL).wrapping_add(Self::INC);
        self.0 ^ (self.0 >> 29)
    }
    fn desc(&mut self) -> [u64; 4] {
        [self.next(), self.next(), self.next(), self.next()]
    }
    fn flip(&mut self, d: &[u64; 4], n: u32) -> [u64; 4] {
        let mut o = *d;
        for _ in 0..n {
            let b = (self.next() % 256) as usize;
            o[b / 64] ^= 1 << (b % 64);
        }
        o
    }
}

fn brute_force(words: &[[u64; 4]], q: &[u64; 4]) -> (u32, u32) {
    let mut best = (u32::MAX, 0);
    for (i, w) in words.iter().enumerate() {
        let d = hamming(q, w);
        if d < best.0 {
            best = (d, i as u32);
        }
    }
    (best.1, best.0)
}

/// The default parameters with a recent window of `recent_window` images.
fn with_window(recent_window: usize) -> BowParams {
    BowParams {
        recent_window,
        ..Default::default()
    }
}

/// A stream of `descriptors` per image with `revisits` (see [`StreamSpec`]), and the default
/// parameters with a recent window of `recent_window` images.
fn revisiting(
    descriptors: usize,
    revisits: (usize, usize),
    recent_window: usize,
) -> (StreamSpec, BowParams) {
    let spec = StreamSpec {
        descriptors,
        revisits: Some(revisits),
        ..Default::default()
    };
    (spec, with_window(recent_window))
}

#[test]
fn exhaustive_search_equals_brute_force_and_default_search_finds_near_copies() {
    let mut rng = Lcg(3);
    let words: Vec<[u64; 4]> = (0..3000).map(|_| rng.desc()).collect();
    let exhaustive = BowParams {
        max_checks: usize::MAX,
        ..Default::default()
    };
    let mut full = BinaryIndex::<4>::new(exhaustive);
    let mut fast = BinaryIndex::<4>::new(BowParams::default());
    for w in &words {
        full.add_word(*w, 0);
        fast.add_word(*w, 0);
    }
    assert_eq!(full.len(), 3000);
    let mut found = 0;
    for k in 0..500 {
        let q = if k % 2 == 0 {
            rng.flip(&words[k * 5], 10)
        } else {
            rng.desc()
        };
        let n = full.search(&q).expect("non-empty");
        let (bw, bd) = brute_force(&words, &q);
        assert_eq!(n.best.1, bd, "query {k}");
        if bd < hamming(&q, &words[n.best.0 as usize]) || n.best.0 != bw {
            // ties: another word at the same distance is as good
            assert_eq!(hamming(&q, &words[n.best.0 as usize]), bd);
        }
        if k % 2 == 0 {
            let f = fast.search(&q).expect("non-empty");
            found += usize::from(f.best.0 as usize == k * 5);
        }
    }
    // near copies (10 of 256 bits flipped) among 3000 random words: nearly always found
    assert!(found >= 220, "found {found} of 250");
}

#[test]
fn majority_merge_takes_the_bitwise_majority() {
    let params = with_window(0);
    let mut db = BowDatabase::<4>::new(params).expect("valid");
    let base = [0u64; 4];
    db.add_image(&[base]);
    // Two more members: one sets bits 0-9, one sets bits 5-14; majority of 3 sets 5-9 only.
    let a = [0x3FFu64, 0, 0, 0];
    let b = [0x7FE0u64, 0, 0, 0];
    let o1 = db.add_image(&[a]);
    let o2 = db.add_image(&[b]);
    assert_eq!((o1.matched, o2.matched), (1, 1));
    assert_eq!(db.index().word(0), Some(&[0x3E0u64, 0, 0, 0]));

    let and = BowParams {
        merge_policy: MergePolicy::And,
        ..params
    };
    let mut db = BowDatabase::<4>::new(and).expect("valid");
    db.add_image(&[[0xFFu64, 1, 0, 0]]);
    db.add_image(&[[0x0Fu64, 1, 0, 0]]);
    assert_eq!(db.index().word(0), Some(&[0x0Fu64, 1, 0, 0]));
}

#[test]
fn rarely_seen_words_are_purged_once_old() {
    let params = BowParams {
        min_word_images: 2,
        purge_age: 3,
        ..with_window(1)
    };
    let mut db = BowDatabase::<4>::new(params).expect("valid");
    let mut rng = Lcg(9);
    let stable: Vec<[u64; 4]> = (0..50).map(|_| rng.desc()).collect();
    let mut purged = 0;
    for _ in 0..10 {
        let mut img = stable.clone();
        img.extend((0..50).map(|_| rng.desc()));
        purged += db.add_image(&img).purged;
    }
    // Each image adds 50 one-off words; after purge_age images they go; the stable 50 stay.
    assert!(purged >= 50 * 6, "purged {purged}");
    for w in 0..50 {
        assert!(db.index().word(w).is_some(), "stable word {w} purged");
        assert_eq!(db.index().word_images(w), 10);
    }
    assert!(db.index().len() < 50 + 50 * 5);
}

#[test]
fn loops_are_found_on_revisits_and_never_inside_the_recent_window() {
    let (spec, params) = revisiting(300, (120, 30), 30);
    let mut db = BowDatabase::<4>::new(params).expect("valid");
    let mut true_loops = 0;
    let mut detected = 0;
    let mut stream = Stream::new(spec);
    for i in 0..400 {
        let img = stream.next().expect("endless");
        let out = db.add_image(&img);
        if i <= params.recent_window {
            assert!(matches!(
                out.result,
                LoopResult::NoLoop(NoLoopReason::NotEnoughImages { .. })
            ));
        }
        let truth = Stream::revisit_of(&spec, i);
        if let LoopResult::Loop(c) = out.result {
            assert!(
                (c.image as usize) + params.recent_window < i,
                "image {i}: candidate {} inside the recent window",
                c.image
            );
            // correct when the two images really share content (the stream's ground truth)
            let shared = stream.shared_fraction(i, c.image as usize);
            assert!(
                shared >= 0.05,
                "image {i}: false loop with {} (shares {shared})",
                c.image
            );
            detected += usize::from(truth.is_some());
        }
        true_loops += usize::from(truth.is_some());
    }
    assert!(true_loops > 0);
    // the first image of each revisit only starts the consistency count
    assert!(
        detected as f64 >= 0.8 * true_loops as f64,
        "{detected} of {true_loops}"
    );
}

#[test]
fn the_same_input_gives_the_same_output() {
    let (spec, params) = revisiting(200, (80, 20), 20);
    let run = || {
        let mut db = BowDatabase::<4>::new(params).expect("valid");
        let outs: Vec<_> = Stream::new(spec)
            .take(200)
            .map(|img| db.add_image(&img))
            .collect();
        (outs, db.to_bytes())
    };
    let (a, ab) = run();
    let (b, bb) = run();
    assert_eq!(a, b);
    assert_eq!(ab, bb);
}

#[test]
fn a_saved_database_loads_and_answers_identically() {
    let (spec, params) = revisiting(200, (80, 20), 20);
    let images: Vec<Vec<[u64; 4]>> = Stream::new(spec).take(260).collect();
    let mut db = BowDatabase::<4>::new(params).expect("valid");
    for img in &images[..150] {
        db.add_image(img);
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("bow.bin");
    db.save(&path).expect("save");
    let mut loaded = BowDatabase::<4>::load(&path).expect("load");
    assert_eq!(loaded, db);
    assert_eq!(
        loaded.query(&images[170], 5),
        db.query(&images[170], 5),
        "queries"
    );
    for img in &images[150..] {
        assert_eq!(loaded.add_image(img), db.add_image(img));
    }

    // Damaged files are errors, never panics or half-loaded databases.
    let bytes = std::fs::read(&path).expect("read");
    let mut corrupt = bytes.clone();
    let mid = corrupt.len() / 2;
    corrupt[mid] ^= 0x40;
    let e = BowDatabase::<4>::from_bytes(&corrupt, &path)
        .expect_err("corrupt")
        .to_string();
    assert!(e.contains("checksum"), "{e}");
    let e = BowDatabase::<4>::from_bytes(&bytes[..bytes.len() - 100], &path)
        .expect_err("truncated")
        .to_string();
    assert!(e.contains("truncated") || e.contains("payload"), "{e}");
    let e = BowDatabase::<4>::from_bytes(b"not a database", &path)
        .expect_err("magic")
        .to_string();
    assert!(e.contains("magic"), "{e}");
    let e = BowDatabase::<8>::from_bytes(&bytes, &path)
        .expect_err("width")
        .to_string();
    assert!(e.contains("256"), "{e}");
    // A huge width field (found by the map loader's fuzzer: it overflowed the message).
    let mut wide = bytes.clone();
    wide[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
    let e = BowDatabase::<4>::from_bytes(&wide, &path)
        .expect_err("width")
        .to_string();
    assert!(e.contains("274877906880 bits"), "{e}");
    // A header that announces an empty payload with fewer than the 8 checksum bytes after
    // it (found by the `bow_file` fuzz target: it panicked reading the checksum).
    for cut in 0..8 {
        let mut short = bytes[..24].to_vec();
        short[16..24].copy_from_slice(&0u64.to_le_bytes());
        short.extend(std::iter::repeat_n(0xFF, cut));
        let e = BowDatabase::<4>::from_bytes(&short, &path)
            .expect_err("short checksum")
            .to_string();
        assert!(e.contains("truncated"), "{cut}: {e}");
    }
    let e = BowDatabase::<4>::load(&dir.path().join("missing.bin"))
        .expect_err("missing")
        .to_string();
    assert!(e.contains("missing.bin"), "{e}");
}

#[test]
fn a_database_saved_during_a_background_rebuild_goes_on_identically() {
    let (spec, params) = revisiting(150, (60, 10), 20);
    let params = BowParams {
        leaf_size: 8,
        branching: 4,
        rebuild_factor: 1.3,
        ..params
    };
    let images: Vec<Vec<[u64; 4]>> = Stream::new(spec).take(200).collect();
    let mut db = BowDatabase::<4>::new(params).expect("valid");
    let mut split = None;
    for (i, img) in images.iter().enumerate() {
        db.add_image(img);
        if i >= 40 && db.index().rebuild_in_progress() {
            split = Some(i + 1);
            break;
        }
    }
    let split = split.expect("a rebuild in progress after 40 images");
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("bow.bin");
    db.save(&path).expect("save");
    let mut loaded = BowDatabase::<4>::load(&path).expect("load");
    assert!(loaded.index().rebuild_in_progress());
    assert_eq!(loaded, db);
    for img in &images[split..] {
        assert_eq!(loaded.add_image(img), db.add_image(img));
    }
    assert!(db.index().rebuilds() >= 2);
    assert_eq!(loaded.to_bytes(), db.to_bytes());
}

#[test]
fn invalid_parameters_name_the_field() {
    let e = BowDatabase::<4>::new(BowParams {
        ratio: 1.5,
        ..Default::default()
    })
    .expect_err("ratio")
    .to_string();
    assert!(e.contains("ratio"), "{e}");
    assert!(BowDatabase::<4>::new(BowParams {
        leaf_size: 2,
        ..Default::default()
    })
    .is_err());
}

#[test]
fn descriptor_files_round_trip_and_reject_garbage() {
    use dkslam_bow::synthetic::{decode_descriptor_file, encode_descriptor_file};
    let images: Vec<Vec<[u64; 4]>> = Stream::new(StreamSpec {
        descriptors: 20,
        ..Default::default()
    })
    .take(5)
    .collect();
    let bytes = encode_descriptor_file(&images);
    assert_eq!(decode_descriptor_file(&bytes), Some(images));
    assert_eq!(decode_descriptor_file(&bytes[..bytes.len() - 1]), None);
    assert_eq!(decode_descriptor_file(b"DKDESC01\xff\xff\xff\xff"), None);
}

#[test]
fn a_removed_image_is_never_returned_again_and_frees_its_entries() {
    let (spec, params) = revisiting(200, (80, 20), 20);
    let images: Vec<Vec<[u64; 4]>> = Stream::new(spec).take(120).collect();
    let mut db = BowDatabase::<4>::new(params).expect("valid");
    for img in &images[..100] {
        db.add_image(img);
    }
    // Image 100 revisits an image of the first pass: the query finds it, after the recent
    // images.
    let best = db.query(&images[100], 3);
    let old = best
        .iter()
        .find(|s| s.image < 80)
        .expect("the revisited image")
        .image;
    let before = db.stats();
    assert_eq!(before.images_with_words, 100);
    assert!(db.remove_image(old));
    assert!(!db.remove_image(old), "removed once");
    assert!(!db.remove_image(1000), "no such image");
    let after = db.stats();
    assert_eq!(after.images, 100, "ids are kept");
    assert_eq!(after.images_with_words, 99);
    let words = before.inverted_entries - after.inverted_entries;
    assert!(words >= 100, "{words} inverted entries freed");
    assert_eq!(db.bow_vector(old), Some(&[][..]));
    let best = db.query(&images[100], 10);
    assert!(best.iter().all(|s| s.image != old), "{best:?}");
    // The state survives saving, and both go on identically.
    let mut loaded = BowDatabase::<4>::from_bytes(&db.to_bytes(), std::path::Path::new("bow.bin"))
        .expect("load");
    assert_eq!(loaded, db);
    // (the byte estimates follow the capacities, which a load makes tight)
    let counts = |s: dkslam_bow::BowStats| {
        (
            s.images,
            s.images_with_words,
            s.live_words,
            s.words_issued,
            s.inverted_entries,
        )
    };
    assert_eq!(counts(loaded.stats()), counts(db.stats()));
    for img in &images[100..] {
        assert_eq!(loaded.add_image(img), db.add_image(img));
    }
}
