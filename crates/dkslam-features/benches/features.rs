//! Extraction time per frame (whole pyramid) for the two network architectures (random
//! weights: the time does not depend on them) and ORB, at KITTI (1226x370) and EuRoC (752x480)
//! sizes with 1 and 2 inference threads, and Hamming matching throughput.
//! Run with `cargo xtask bench features` (it provisions ONNX Runtime).

use std::hint::black_box;
use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use dkslam_data::synth::{Preset, Sequence, SequenceSpec};
use dkslam_features::model::{random_model, Architecture};
use dkslam_features::{
    match_brute_force, Descriptor256, ExtractorConfig, FeatureExtractor, MatchOptions, ModelSource,
    NetworkExtractor, OrbExtractor,
};
use image::GrayImage;

/// A real frame when `../shared/data` is there, otherwise a rendered one of the same size.
fn frame(real: &str, w: u32, h: u32) -> (GrayImage, &'static str) {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data")
        .join(real);
    if let Ok(img) = image::open(&p) {
        return (img.to_luma8(), "real");
    }
    let spec = SequenceSpec {
        frames: Some(1),
        width: w,
        height: h,
        ..SequenceSpec::new(Preset::CityLoop)
    };
    let seq = Sequence::new(&spec).expect("synthetic spec");
    let t = seq.textures();
    let mut r = seq.renderer(&t);
    (seq.render_frame(&mut r, 0), "synthetic")
}

fn bench_extract(c: &mut Criterion) {
    let frames = [
        (
            "kitti 1226x370",
            frame("kitti/06-first51/image_0/000000.png", 1226, 370),
        ),
        (
            "euroc 752x480",
            frame(
                "euroc/V1_01-micro-static/mav0/cam0/data/1403715273262142976.png",
                752,
                480,
            ),
        ),
    ];
    let mut group = c.benchmark_group("extract");
    group.sample_size(10);
    group.throughput(Throughput::Elements(1));
    for (size, (img, kind)) in &frames {
        for threads in [1usize, 2] {
            let cfg = ExtractorConfig {
                threads,
                ..ExtractorConfig::default()
            };
            for arch in [Architecture::Lite, Architecture::SuperPointBn] {
                let (bytes, _) = random_model(arch, 1);
                let Ok(mut ex) =
                    NetworkExtractor::new(&ModelSource::Bytes(arch.name().into(), bytes), cfg)
                else {
                    eprintln!("ONNX Runtime unavailable: run `cargo xtask bench features`");
                    return;
                };
                group.bench_function(
                    format!("{} {size} ({kind}) {threads} thread(s)", arch.name()),
                    |b| b.iter(|| black_box(ex.extract(img).expect("extraction"))),
                );
            }
        }
        // With random weights about half of all pixels pass the default threshold (the softmax is
        // flat); a trained model leaves most mass in the dustbin. Threshold 0.9 keeps inference,
        // decoding and the pyramid but drops the candidate flood, to separate the two costs.
        for arch in [Architecture::Lite, Architecture::SuperPointBn] {
            let (bytes, _) = random_model(arch, 1);
            let cfg = ExtractorConfig {
                threads: 2,
                threshold: 0.9,
                ..ExtractorConfig::default()
            };
            let Ok(mut ex) =
                NetworkExtractor::new(&ModelSource::Bytes(arch.name().into(), bytes), cfg)
            else {
                return;
            };
            group.bench_function(
                format!("{} {size} ({kind}) 2 threads, inference only", arch.name()),
                |b| b.iter(|| black_box(ex.extract(img).expect("extraction"))),
            );
        }
        let mut orb = OrbExtractor::new(ExtractorConfig::default()).expect("config");
        group.bench_function(format!("orb {size} ({kind}) 1 thread"), |b| {
            b.iter(|| black_box(orb.extract(img).expect("extraction")))
        });
    }
    group.finish();
}

fn bench_pyramid(c: &mut Criterion) {
    let (img, kind) = frame("kitti/06-first51/image_0/000000.png", 1226, 370);
    let base = dkslam_features::ImageF32::from_gray(&img);
    c.bench_function(&format!("pyramid 3 levels kitti 1226x370 ({kind})"), |b| {
        b.iter(|| black_box(dkslam_features::Pyramid::new(&base, 3, 1.2)))
    });
}

fn bench_match(c: &mut Criterion) {
    let mut s = 1u64;
    let mut next = move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        s ^ (s >> 29)
    };
    let a: Vec<Descriptor256> = (0..1000)
        .map(|_| [next(), next(), next(), next()])
        .collect();
    let b: Vec<Descriptor256> = (0..1000)
        .map(|_| [next(), next(), next(), next()])
        .collect();
    let mut group = c.benchmark_group("match");
    group.throughput(Throughput::Elements(1_000_000));
    let one_way = MatchOptions {
        cross_check: false,
        ..MatchOptions::default()
    };
    group.bench_function("brute force 1000x1000 (1e6 distances)", |bch| {
        bch.iter(|| black_box(match_brute_force(&a, &b, &one_way)))
    });
    group.bench_function("brute force 1000x1000 cross-check (2e6 distances)", |bch| {
        bch.iter(|| black_box(match_brute_force(&a, &b, &MatchOptions::default())))
    });
    group.finish();
    // The distance kernels alone, one thread: 1000 queries against 1000 descriptors.
    use dkslam_base::hamming_many::{distances_with, Kernel};
    let mut group = c.benchmark_group("hamming");
    group.throughput(Throughput::Elements(1_000_000));
    let mut buf = Vec::new();
    for kernel in [Kernel::Scalar, Kernel::detect()] {
        group.bench_function(format!("1000x1000, {kernel:?} (1 thread)"), |bch| {
            bch.iter(|| {
                for q in &a {
                    distances_with(kernel, q, &b, &mut buf);
                    black_box(&buf);
                }
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_extract, bench_pyramid, bench_match);
criterion_main!(benches);
