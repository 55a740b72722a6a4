//! Rendering speed of the synthetic sequences: frames per second at 640x480 (the target is at
//! least 50 frames/s on the 2-core development machine), and at the KITTI-like 1226x370.
//! Run with `cargo bench -p dkslam-data --bench synth` or `cargo xtask bench synth`.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use dkslam_data::synth::{Preset, Sequence, SequenceSpec};

fn bench_render(c: &mut Criterion) {
    let mut group = c.benchmark_group("synth");
    group.throughput(Throughput::Elements(1));
    group.sample_size(30);
    for (label, spec) in [
        ("city-loop 640x480", SequenceSpec::new(Preset::CityLoop)),
        ("room-orbit 640x480", SequenceSpec::new(Preset::RoomOrbit)),
        (
            "city-loop 1226x370",
            SequenceSpec::new(Preset::CityLoop).kitti_like(),
        ),
    ] {
        let Ok(seq) = Sequence::new(&spec) else {
            continue;
        };
        let textures = seq.textures();
        let mut renderer = seq.renderer(&textures);
        let mut i = 0;
        group.bench_function(label, |b| {
            b.iter(|| {
                i = (i + 7) % seq.len();
                black_box(seq.render_frame(&mut renderer, i))
            })
        });
    }
    group.finish();
    c.bench_function("synth/textures 512 (all materials)", |b| {
        b.iter(|| black_box(dkslam_data::synth::TextureSet::new(1, 512)))
    });
}

criterion_group!(benches, bench_render);
criterion_main!(benches);
