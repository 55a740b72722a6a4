//! Memory per keyframe and per landmark, and save/load times of a large synthetic map (the
//! table of `cargo xtask bench map`).
//!
//! ```text
//! cargo run --release -p dkslam-map --example bench_map -- [--keyframes 1000] [--landmarks 200000]
//!     [--keypoints 1000] [--descriptor-dim 0] [--repeat 5] [--dir DIR] [--save-seed FILE]
//! ```
//! Memory is measured twice: by a counting global allocator (live heap bytes before and after
//! building the map) and by [`dkslam_map::Map::memory_usage`]. Save and load are timed to a
//! file in `--dir` (default: the system temporary directory), best and median of `--repeat`;
//! save includes the `fsync` of the file and the directory.
#![allow(unsafe_code)] // the counting allocator below

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use dkslam_map::synthetic::{synthetic_map, SyntheticMapSpec};
use dkslam_map::Map;

struct Counting;

static LIVE: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator and only counts bytes.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        LIVE.fetch_add(layout.size(), Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LIVE.fetch_add(new_size, Ordering::Relaxed);
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn stats(mut v: Vec<Duration>) -> (f64, f64) {
    v.sort();
    (ms(v[0]), ms(v[v.len() / 2]))
}

fn main() {
    let mut spec = SyntheticMapSpec {
        keyframes: 1000,
        landmarks: 200_000,
        keypoints_per_keyframe: 1000,
        ..Default::default()
    };
    let mut repeat = 5usize;
    let mut dir = std::env::temp_dir();
    let mut seed_out: Option<PathBuf> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let v = args.next();
        let num = v.as_deref().and_then(|v| v.parse::<usize>().ok());
        match (a.as_str(), num, v) {
            ("--keyframes", Some(n), _) => spec.keyframes = n,
            ("--landmarks", Some(n), _) => spec.landmarks = n,
            ("--keypoints", Some(n), _) => spec.keypoints_per_keyframe = n,
            ("--descriptor-dim", Some(n), _) => {
                spec.descriptor_dim = n.min(u16::MAX as usize) as u16
            }
            ("--repeat", Some(n), _) => repeat = n.max(1),
            ("--dir", _, Some(d)) => dir = PathBuf::from(d),
            ("--save-seed", _, Some(f)) => seed_out = Some(PathBuf::from(f)),
            _ => {
                eprintln!("usage: bench_map [--keyframes N] [--landmarks N] [--keypoints N] [--descriptor-dim D] [--repeat R] [--dir DIR] [--save-seed FILE]");
                std::process::exit(2);
            }
        }
    }
    let before = LIVE.load(Ordering::Relaxed);
    let t = Instant::now();
    let map = match synthetic_map(&spec) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(1);
        }
    };
    let build = t.elapsed();
    let heap = LIVE.load(Ordering::Relaxed) - before;
    if let Some(path) = seed_out {
        if let Err(e) = map.save(&path) {
            eprintln!("{e}");
            std::process::exit(1);
        }
        println!("saved {} ({} bytes)", path.display(), map.to_bytes().len());
        return;
    }
    let usage = map.memory_usage();
    let kp: usize = map.keyframes().map(|k| k.len()).sum();
    println!(
        "map: {} keyframes ({} keypoints each, float descriptors of {}), {} landmarks, {} observations, {} covisibility edges, {} frames; built in {:.0} ms\n",
        map.num_keyframes(),
        spec.keypoints_per_keyframe,
        spec.descriptor_dim,
        map.num_landmarks(),
        map.num_observations(),
        map.all_covisibility_edges().len(),
        map.frames().len(),
        ms(build)
    );
    let mb = |b: usize| b as f64 / (1 << 20) as f64;
    println!("| memory | bytes | MiB |");
    println!("|---|---|---|");
    println!(
        "| live heap after building (counting allocator) | {heap} | {:.1} |",
        mb(heap)
    );
    println!(
        "| `memory_usage().total()` | {} | {:.1} |",
        usage.total(),
        mb(usage.total())
    );
    println!(
        "| keyframes | {} | {:.1} |",
        usage.keyframes,
        mb(usage.keyframes)
    );
    println!(
        "| landmarks | {} | {:.1} |",
        usage.landmarks,
        mb(usage.landmarks)
    );
    println!("| graphs | {} | {:.1} |", usage.graphs, mb(usage.graphs));
    println!("| frames | {} | {:.1} |", usage.frames, mb(usage.frames));
    println!(
        "| per keyframe (with its {} keypoints) | {:.0} | |",
        kp / map.num_keyframes().max(1),
        usage.keyframes as f64 / map.num_keyframes().max(1) as f64
    );
    println!(
        "| per keypoint | {:.1} | |",
        usage.keyframes as f64 / kp.max(1) as f64
    );
    println!(
        "| per landmark (with its {:.2} observations on average) | {:.0} | |",
        map.num_observations() as f64 / map.num_landmarks().max(1) as f64,
        usage.landmarks as f64 / map.num_landmarks().max(1) as f64
    );
    let path = dir.join(format!("dkslam-bench-map-{}.dkmap", std::process::id()));
    let mut saves = Vec::new();
    let mut loads = Vec::new();
    let mut checks = Vec::new();
    let mut serialise = Vec::new();
    let mut parse = Vec::new();
    let mut size = 0;
    for _ in 0..repeat {
        let t = Instant::now();
        let bytes = map.to_bytes();
        serialise.push(t.elapsed());
        let t = Instant::now();
        let parsed = Map::from_bytes(&bytes, path.as_ref());
        parse.push(t.elapsed());
        drop((bytes, parsed));
        let t = Instant::now();
        if let Err(e) = map.save(&path) {
            eprintln!("{e}");
            std::process::exit(1);
        }
        saves.push(t.elapsed());
        size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        let t = Instant::now();
        let loaded = match Map::load(&path) {
            Ok(m) => m,
            Err(e) => {
                eprintln!("{e}");
                std::process::exit(1);
            }
        };
        loads.push(t.elapsed());
        let t = Instant::now();
        let ok = loaded.check().is_ok();
        checks.push(t.elapsed());
        if !ok || loaded != map {
            eprintln!("round trip differs");
            std::process::exit(1);
        }
    }
    let _ = std::fs::remove_file(&path);
    let (sb, sm) = stats(saves);
    let (lb, lm) = stats(loads);
    let (cb, cm) = stats(checks);
    let (tb, tm) = stats(serialise);
    let (pb, pm) = stats(parse);
    println!(
        "\nfile: {size} bytes ({:.1} MiB) in {}\n",
        mb(size as usize),
        dir.display()
    );
    println!("| operation | best ms | median ms (of {repeat}) |");
    println!("|---|---|---|");
    println!("| save (serialise + write + fsync + rename) | {sb:.0} | {sm:.0} |");
    println!("| load (read + checksum + parse + check) | {lb:.0} | {lm:.0} |");
    println!("| `to_bytes` alone (in memory) | {tb:.0} | {tm:.0} |");
    println!("| `from_bytes` alone (in memory, with check) | {pb:.0} | {pm:.0} |");
    println!("| `check()` alone | {cb:.0} | {cm:.0} |");
}
