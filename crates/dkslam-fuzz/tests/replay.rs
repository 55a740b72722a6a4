//! Every fuzz target over its seed corpus and over deterministic mutations of it (byte flips,
//! cuts, insertions, splices of two seeds), on stable. A panic fails the test and names the
//! target, the input's origin and the mutation seed; crashes found by libFuzzer go into
//! `seeds/<target>/` and are replayed here from then on.

use std::path::{Path, PathBuf};

use dkslam_base::rng::SplitMix64;

fn seeds_dir(target: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("seeds")
        .join(target)
}

/// The seed files of `target`, sorted by name.
fn seeds(target: &str) -> Vec<(String, Vec<u8>)> {
    let mut out: Vec<(String, Vec<u8>)> = std::fs::read_dir(seeds_dir(target))
        .unwrap_or_else(|e| panic!("seeds/{target}: {e}"))
        .map(|e| e.expect("entry").path())
        .filter(|p| p.is_file())
        .map(|p| {
            let name = p.file_name().expect("name").to_string_lossy().into_owned();
            (name, std::fs::read(&p).expect("seed"))
        })
        .collect();
    out.sort();
    out
}

/// A small BoW database, saved: the seed of `bow_file` besides its files.
fn bow_database() -> Vec<u8> {
    let mut db = dkslam_bow::BowDatabase::<4>::new(dkslam_bow::BowParams::default()).expect("db");
    let mut rng = SplitMix64::new(7);
    let words: Vec<[u64; 4]> = (0..64)
        .map(|_| {
            [
                rng.next_u64(),
                rng.next_u64(),
                rng.next_u64(),
                rng.next_u64(),
            ]
        })
        .collect();
    for i in 0..12 {
        let image: Vec<[u64; 4]> = (0..40).map(|k| words[(i * 7 + k * 3) % 64]).collect();
        db.add_image(&image);
    }
    db.to_bytes()
}

/// `n` mutations of `base` (and of a splice with `other`), drawn from `seed`.
fn mutations(base: &[u8], other: &[u8], n: usize, seed: u64) -> Vec<Vec<u8>> {
    let mut rng = SplitMix64::new(seed);
    let mut pick = |m: usize| (rng.next_u64() % m.max(1) as u64) as usize;
    (0..n)
        .map(|_| {
            let mut d = base.to_vec();
            match pick(5) {
                0 if !d.is_empty() => {
                    for _ in 0..1 + pick(4) {
                        let i = pick(d.len());
                        d[i] ^= 1 << pick(8);
                    }
                }
                1 => d.truncate(pick(d.len() + 1)),
                2 => {
                    let i = pick(d.len() + 1);
                    let junk: Vec<u8> = (0..1 + pick(16)).map(|_| pick(256) as u8).collect();
                    d.splice(i..i, junk);
                }
                3 => {
                    let i = pick(d.len() + 1);
                    let j = pick(other.len() + 1);
                    d.truncate(i);
                    d.extend_from_slice(&other[j..]);
                }
                _ if !d.is_empty() => {
                    // an ASCII digit, sign or separator where text parsers look for numbers
                    let i = pick(d.len());
                    d[i] = b"0123456789-+.,e \n:[]"[pick(20)];
                }
                _ => {}
            }
            d
        })
        .collect()
}

#[test]
fn every_target_survives_its_corpus_and_its_mutations() {
    if std::env::var_os("DKSLAM_WRITE_SEEDS").is_some() {
        std::fs::write(
            seeds_dir("bow_file").join("twelve-images.dkbow"),
            bow_database(),
        )
        .expect("write the BoW seed");
        let manifest = dkslam_fuzz::valid_manifest();
        std::fs::write(
            seeds_dir("model_file").join("small-lite.onnx"),
            dkslam_fuzz::small_model(&manifest),
        )
        .expect("write the model seed");
        let text: String = manifest.iter().map(|(k, v)| format!("{k}={v}\n")).collect();
        std::fs::write(seeds_dir("model_manifest").join("valid.txt"), text)
            .expect("write the manifest seed");
    }
    for (target, run) in dkslam_fuzz::TARGETS {
        let mut inputs = seeds(target);
        assert!(!inputs.is_empty(), "seeds/{target} is empty");
        if target == "bow_file" {
            inputs.push(("built".into(), bow_database()));
        }
        // Whole binary files are slow to load: fewer mutations of them.
        let per_seed = if target.ends_with("_file") || target.starts_with("model_") {
            60
        } else {
            400
        };
        let mut executions = 0usize;
        for (k, (name, base)) in inputs.iter().enumerate() {
            let other = &inputs[(k + 1) % inputs.len()].1;
            let seed = 0xF022 ^ ((k as u64) << 32) ^ target.len() as u64;
            run(base);
            executions += 1;
            for (m, input) in mutations(base, other, per_seed, seed)
                .into_iter()
                .enumerate()
            {
                let caught = std::panic::catch_unwind(|| run(&input));
                assert!(
                    caught.is_ok(),
                    "{target}: mutation {m} of seeds/{target}/{name} (seed {seed:#x}) panicked"
                );
                executions += 1;
            }
        }
        eprintln!("{target}: {executions} inputs");
    }
}

#[test]
fn the_model_seeds_load_and_extract() {
    // Without ONNX Runtime every model is refused and the model targets would test nothing
    // (`cargo xtask test` provides it): the seeds must load and extract.
    let (_, model) = seeds("model_file")
        .into_iter()
        .find(|(n, _)| n == "small-lite.onnx")
        .expect("seeds/model_file/small-lite.onnx");
    let n = dkslam_fuzz::load_and_extract(&model).expect("the model seed loads and extracts");
    assert!(n > 0, "no keypoints from the model seed");
    let manifest = dkslam_fuzz::valid_manifest();
    assert_eq!(
        model,
        dkslam_fuzz::small_model(&manifest),
        "the seed is stale"
    );
    // A manifest with a wrong value is refused, naming the key.
    let mut bad = manifest.clone();
    bad[3].1 = "softmax".into();
    let e = dkslam_fuzz::load_and_extract(&dkslam_fuzz::small_model(&bad)).expect_err("refused");
    assert!(e.contains("dkslam.semi"), "{e}");
}
