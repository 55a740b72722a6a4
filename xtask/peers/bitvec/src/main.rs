//! 256-bit Hamming distances per second: `[u64; 4]` with `count_ones` (dkslam's
//! `BinaryDescriptor`) against bitvec 1's `BitArray<[u64; 4]>` (`^` then `count_ones`), and the
//! descriptor bit test each way (BRIEF sets one bit per test).

use std::hint::black_box;
use std::time::Instant;

use bitvec::prelude::*;

fn lcg(state: &mut u64) -> u64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    *state
}

fn best_of<F: FnMut() -> u64>(mut f: F) -> (f64, u64) {
    let mut best = f64::INFINITY;
    let mut out = 0;
    for _ in 0..5 {
        let t = Instant::now();
        out = f();
        best = best.min(t.elapsed().as_secs_f64());
    }
    (best, out)
}

fn main() {
    let n = 1000;
    let mut s = 7u64;
    let raw: Vec<[u64; 4]> = (0..n).map(|_| [0; 4].map(|_: u64| lcg(&mut s))).collect();
    let bits: Vec<BitArray<[u64; 4], Lsb0>> = raw.iter().map(|w| BitArray::new(*w)).collect();
    let pairs = (n * n) as f64;
    let (t_raw, a) = best_of(|| {
        let mut sum = 0u64;
        for x in &raw {
            for y in &raw {
                let d: u32 = x.iter().zip(y).map(|(p, q)| (p ^ q).count_ones()).sum();
                sum += u64::from(d);
            }
        }
        black_box(sum)
    });
    let (t_bits, b) = best_of(|| {
        let mut sum = 0u64;
        for x in &bits {
            for y in &bits {
                sum += (*x ^ *y).count_ones() as u64;
            }
        }
        black_box(sum)
    });
    assert_eq!(a, b, "the two distances disagree");
    println!(
        "[u64; 4] count_ones: {:.2} G distances/s",
        pairs / t_raw / 1e9
    );
    println!(
        "bitvec BitArray<[u64; 4]> ^ count_ones: {:.2} G distances/s",
        pairs / t_bits / 1e9
    );
    // Setting the 256 bits of a descriptor from comparisons, 1e5 descriptors.
    let tests: Vec<bool> = (0..256 * 100_000).map(|_| lcg(&mut s) >> 63 == 1).collect();
    let (t_set_raw, c) = best_of(|| {
        let mut acc = 0u64;
        for chunk in tests.chunks_exact(256) {
            let mut d = [0u64; 4];
            for (i, &t) in chunk.iter().enumerate() {
                d[i / 64] |= u64::from(t) << (i % 64);
            }
            acc ^= black_box(d)[0];
        }
        acc
    });
    let (t_set_bits, e) = best_of(|| {
        let mut acc = 0u64;
        for chunk in tests.chunks_exact(256) {
            let mut d: BitArray<[u64; 4], Lsb0> = BitArray::ZERO;
            for (i, &t) in chunk.iter().enumerate() {
                d.set(i, t);
            }
            acc ^= black_box(d).into_inner()[0];
        }
        acc
    });
    assert_eq!(c, e, "the two descriptors disagree");
    println!(
        "[u64; 4] bit set: {:.1} ms per 1e5 descriptors",
        t_set_raw * 1e3
    );
    println!("bitvec set: {:.1} ms per 1e5 descriptors", t_set_bits * 1e3);
}
