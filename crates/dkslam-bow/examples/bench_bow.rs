//! Add + query time per image as the database grows (the table of `cargo xtask bench bow`).
//!
//! ```text
//! cargo run --release -p dkslam-bow --example bench_bow -- [--images 5000] [--descriptors 1000]
//! ```
//! The stream is `dkslam_bow::synthetic` with its defaults: 70 % of an image's descriptors
//! carried from the previous one with 8 flipped bits, 30 % new, a 50-image revisit every 300.

use std::time::Instant;

use dkslam_bow::synthetic::{Stream, StreamSpec};
use dkslam_bow::{BowDatabase, BowParams, LoopResult};

fn main() {
    let mut images = 5000usize;
    let mut descriptors = 1000usize;
    let mut params = BowParams::default();
    let mut descriptor_file: Option<String> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        if a == "--descriptor-file" {
            descriptor_file = args.next();
            continue;
        }
        if a == "--rebuild-factor" {
            match args.next().and_then(|v| v.parse().ok()) {
                Some(f) => params.rebuild_factor = f,
                None => {
                    eprintln!("--rebuild-factor needs a number (e.g. 2.0; 1e9 never rebuilds)");
                    std::process::exit(2);
                }
            }
            continue;
        }
        let v = args.next().and_then(|v| v.parse().ok());
        match (a.as_str(), v) {
            ("--images", Some(v)) => images = v,
            ("--descriptors", Some(v)) => descriptors = v,
            ("--trees", Some(v)) => params.trees = v,
            ("--leaf-size", Some(v)) => params.leaf_size = v,
            ("--branching", Some(v)) => params.branching = v,
            ("--max-checks", Some(v)) => params.max_checks = v,
            _ => {
                eprintln!("usage: bench_bow [--images N] [--descriptors N] [--trees T] [--leaf-size S] [--branching K] [--max-checks C] [--rebuild-factor F] [--descriptor-file FILE]");
                std::process::exit(2);
            }
        }
    }
    if let Some(path) = descriptor_file {
        real_images(&path, params);
        return;
    }
    let spec = StreamSpec {
        descriptors,
        ..Default::default()
    };
    let mut db = match BowDatabase::<4>::new(params) {
        Ok(db) => db,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(1);
        }
    };
    println!(
        "{images} images of {descriptors} descriptors; trees {}, leaf size {}, branching {}, max checks {} (other parameters default)\n",
        params.trees, params.leaf_size, params.branching, params.max_checks
    );
    println!("| images | ms per image (add + query), mean of the last 100 | max of the last 100 | live words | words ever | rebuilds so far | loops in the last 100 | true revisits in the last 100 |");
    println!("|---|---|---|---|---|---|---|---|");
    let mut window = Vec::new();
    let mut loops = 0;
    let mut truth = 0;
    let mut total = 0.0;
    for (i, img) in Stream::new(spec).take(images).enumerate() {
        let t = Instant::now();
        let out = db.add_image(&img);
        let ms = t.elapsed().as_secs_f64() * 1e3;
        total += ms;
        window.push(ms);
        loops += usize::from(matches!(out.result, LoopResult::Loop(_)));
        truth += usize::from(Stream::revisit_of(&spec, i).is_some());
        let n = i + 1;
        if n % 100 == 0 && (n <= 1000 || n % 500 == 0) {
            let mean = window.iter().sum::<f64>() / window.len() as f64;
            let max = window.iter().copied().fold(0.0, f64::max);
            println!(
                "| {n} | {mean:.3} | {max:.1} | {} | {} | {} | {loops} | {truth} |",
                db.index().len(),
                db.index().ids_issued(),
                db.index().rebuilds()
            );
            window.clear();
            loops = 0;
            truth = 0;
        }
    }
    println!(
        "\nmean over all {images} images: {:.3} ms; serialized size {:.1} MB",
        total / images as f64,
        db.to_bytes().len() as f64 / 1e6
    );
}

/// Times add + query on images of descriptors from a file (`cargo xtask eval loops` writes the
/// ORB descriptors of the rtabmap loop images), with a 10-image recent window.
fn real_images(path: &str, params: BowParams) {
    let images = std::fs::read(path)
        .ok()
        .and_then(|b| dkslam_bow::synthetic::decode_descriptor_file(&b));
    let Some(images) = images else {
        eprintln!(
            "{path}: not a descriptor file (see dkslam_bow::synthetic::encode_descriptor_file)"
        );
        std::process::exit(1);
    };
    let params = BowParams {
        recent_window: 10,
        ..params
    };
    let mut best = f64::MAX;
    let mut loops = 0;
    for _ in 0..5 {
        let Ok(mut db) = BowDatabase::<4>::new(params) else {
            std::process::exit(1);
        };
        let t = Instant::now();
        loops = 0;
        for img in &images {
            loops += usize::from(matches!(db.add_image(img).result, LoopResult::Loop(_)));
        }
        best = best.min(t.elapsed().as_secs_f64() * 1e3 / images.len().max(1) as f64);
    }
    let n: usize = images.iter().map(|i| i.len()).sum();
    println!(
        "{path}: {} images, {:.0} descriptors per image: add + query {best:.3} ms per image (best of 5), {loops} loops",
        images.len(),
        n as f64 / images.len().max(1) as f64
    );
}
