//! Criterion benchmarks at a database of 1000 images of 1000 descriptors (the synthetic
//! stream): adding an image (add + loop query; the database keeps growing past 1000 during the
//! measurement), a read-only query (relocalisation), and one nearest-word search.
//!
//! `cargo bench -p dkslam-bow` (or `cargo xtask bench bow`, which first prints the growth table
//! of `examples/bench_bow.rs` up to 5000 images).

use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion};
use dkslam_bow::synthetic::{Stream, StreamSpec};
use dkslam_bow::{BowDatabase, BowParams};

fn bench(c: &mut Criterion) {
    let spec = StreamSpec::default();
    let mut stream = Stream::new(spec);
    let mut db = BowDatabase::<4>::new(BowParams::default()).expect("default parameters are valid");
    for _ in 0..1000 {
        let img = stream.next().expect("endless stream");
        db.add_image(&img);
    }
    let probe = stream.next().expect("endless stream");
    let mut group = c.benchmark_group("bow at 1000 images");
    group.sample_size(30);
    group.bench_function("query 1000 descriptors (read-only)", |b| {
        b.iter(|| db.query(&probe, 10).len())
    });
    group.bench_function("search one descriptor", |b| {
        let mut k = 0;
        b.iter(|| {
            k = (k + 1) % probe.len();
            db.index().search(&probe[k]).map(|n| n.best.1)
        })
    });
    group.bench_function("add image (add + loop query)", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                let img = stream.next().expect("endless stream");
                let t = Instant::now();
                let out = db.add_image(&img);
                total += t.elapsed();
                std::hint::black_box(out);
            }
            total
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
