//! FAST-9 corners on 8-bit images.
//!
//! A row pass tests the four compass pixels of the radius-3 circle for every pixel at once (an
//! arc of 9 of the 16 circle pixels covers at least two of them); only the pixels that pass get
//! the full test of the circle, as bit masks of the brighter and the darker pixels.

use super::gray::Gray;
use crate::detect::Candidate;

/// The 16 offsets of the Bresenham circle of radius 3, in order around the circle.
pub(crate) const CIRCLE: [(i32, i32); 16] = [
    (0, -3),
    (1, -3),
    (2, -2),
    (3, -1),
    (3, 0),
    (3, 1),
    (2, 2),
    (1, 3),
    (0, 3),
    (-1, 3),
    (-2, 2),
    (-3, 1),
    (-3, 0),
    (-3, -1),
    (-2, -2),
    (-1, -3),
];

/// Whether the 16-bit circular mask holds a run of at least 9 set bits.
#[inline]
fn has_arc9(mask: u32) -> bool {
    let m = mask | (mask << 16);
    let a = m & (m >> 1); // runs of 2 start here
    let b = a & (a >> 2); // of 4
    let c = b & (b >> 4); // of 8
    c & (m >> 8) != 0 // of 9
}

/// FAST-9 score of the pixel at `index` (the centre value `p`): the sum of `|I(c) - p| - t` over
/// the circle pixels beyond the threshold when at least 9 contiguous ones are all brighter than
/// `p + t` or all darker than `p - t`; `None` otherwise.
#[inline]
fn score(data: &[u8], index: usize, offsets: &[isize; 16], t: u8) -> Option<u32> {
    let p = i32::from(data[index]);
    let t = i32::from(t);
    let mut vals = [0i32; 16];
    let (mut bright, mut dark) = (0u32, 0u32);
    for (k, (v, &o)) in vals.iter_mut().zip(offsets).enumerate() {
        *v = i32::from(data[index.wrapping_add_signed(o)]);
        bright |= u32::from(*v > p + t) << k;
        dark |= u32::from(*v < p - t) << k;
    }
    let sign = if has_arc9(bright) {
        1
    } else if has_arc9(dark) {
        -1
    } else {
        return None;
    };
    Some(
        vals.iter()
            .map(|&v| (sign * (v - p) - t).max(0) as u32)
            .sum(),
    )
}

/// Appends the FAST-9 corners at least `border` pixels (at least 3) from the edges of `img`, at
/// threshold `t`, with their scores.
///
/// On x86-64, pixels are tested a vector at a time (32 with AVX2 where the CPU has it, found at
/// run time, else 16 with SSE2, which every x86-64 CPU has), as OpenCV's FAST does: first the
/// four compass pixels (an arc of 9 holds two neighbouring ones, both brighter or both darker),
/// and only where a lane passes, the longest runs of brighter and of darker pixels around the
/// circle, counted in byte lanes. The score of each corner is computed on its own ([`score`]);
/// the pixels a vector does not cover, and every pixel elsewhere, take that scalar path.
pub(crate) fn detect(img: &Gray, border: usize, t: u8, out: &mut Vec<Candidate>) {
    detect_with(Isa::best(), img, border, t, out);
}

/// The instruction set of the row test.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Isa {
    /// Every pixel on its own (other architectures; the tests on x86-64).
    #[cfg_attr(target_arch = "x86_64", allow(dead_code))]
    Scalar,
    /// 16 lanes (x86-64 only).
    #[cfg(target_arch = "x86_64")]
    Sse2,
    /// 32 lanes (x86-64 CPUs that have it).
    #[cfg(target_arch = "x86_64")]
    Avx2,
}

impl Isa {
    /// The widest this CPU has.
    fn best() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                Isa::Avx2
            } else {
                Isa::Sse2
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        Isa::Scalar
    }

    /// Every one this CPU has (the tests compare them).
    #[cfg(test)]
    fn available() -> Vec<Self> {
        let mut all = vec![Isa::Scalar];
        #[cfg(target_arch = "x86_64")]
        {
            all.push(Isa::Sse2);
            if std::arch::is_x86_feature_detected!("avx2") {
                all.push(Isa::Avx2);
            }
        }
        all
    }
}

/// [`detect`] with the row test of `isa`, which the CPU must have.
fn detect_with(isa: Isa, img: &Gray, border: usize, t: u8, out: &mut Vec<Candidate>) {
    let (w, h) = (img.width, img.height);
    let border = border.max(3);
    if w <= 2 * border || h <= 2 * border {
        return;
    }
    let offsets: [isize; 16] = CIRCLE.map(|(dx, dy)| dy as isize * w as isize + dx as isize);
    let (x0, x1) = (border, w - border);
    for y in border..h - border {
        let x = match isa {
            Isa::Scalar => x0,
            // SAFETY: SSE2 is part of every x86-64 CPU.
            #[cfg(target_arch = "x86_64")]
            #[allow(unsafe_code)]
            Isa::Sse2 => unsafe { sse2::row(&img.data, w, y, (x0, x1), &offsets, t, out) },
            // SAFETY: `Isa::Avx2` is only chosen where the CPU was found to have AVX2.
            #[cfg(target_arch = "x86_64")]
            #[allow(unsafe_code)]
            Isa::Avx2 => unsafe { avx2::row(&img.data, w, y, (x0, x1), &offsets, t, out) },
        };
        for x in x..x1 {
            push_scored(&img.data, y * w + x, x, y, &offsets, t, out);
        }
    }
}

/// The vector FAST test of one row, for one instruction set: `simd_row!(module, feature, lanes,
/// vector type, then the intrinsics for loadu, set1, setzero, and, or, xor, sub, max_epu8,
/// adds_epu8, subs_epu8, cmpgt_epi8, movemask_epi8)`.
#[cfg(target_arch = "x86_64")]
macro_rules! simd_row {
    ($module:ident, $feature:literal, $lanes:literal, $vec:ident,
     $loadu:ident, $set1:ident, $zero:ident, $and:ident, $or:ident, $xor:ident, $sub:ident,
     $max:ident, $adds:ident, $subs:ident, $cmpgt:ident, $movemask:ident) => {
        mod $module {
            use std::arch::x86_64::{
                $adds, $and, $cmpgt, $loadu, $max, $movemask, $or, $set1, $sub, $subs, $vec, $xor,
                $zero,
            };

            use super::{push_scored, Candidate};

            /// The vector from `data[i]` on; panics (a bug) when it is not all inside.
            #[inline(always)]
            #[allow(unsafe_code)]
            fn load(data: &[u8], i: usize) -> $vec {
                let bytes: &[u8; $lanes] = data[i..i + $lanes].try_into().expect("a vector");
                // SAFETY: `bytes` is a vector of readable bytes; the load has no alignment
                // requirement.
                unsafe { $loadu(bytes.as_ptr().cast()) }
            }

            /// Tests the pixels of row `y` from `x0` a vector at a time while a whole vector
            /// fits before `x1`, appending the corners; returns the first pixel it did not
            /// test.
            #[target_feature(enable = $feature)]
            pub(super) fn row(
                data: &[u8],
                w: usize,
                y: usize,
                (x0, x1): (usize, usize),
                offsets: &[isize; 16],
                t: u8,
                out: &mut Vec<Candidate>,
            ) -> usize {
                // Unsigned bytes compared as signed ones after flipping the top bit.
                let flip = $set1(i8::MIN);
                let tv = $set1(t as i8);
                let eight = $set1(8);
                let mut x = x0;
                while x + $lanes <= x1 {
                    let i = y * w + x;
                    let p = load(data, i);
                    let hi = $xor($adds(p, tv), flip);
                    let lo = $xor($subs(p, tv), flip);
                    let at = |k: usize| $xor(load(data, i.wrapping_add_signed(offsets[k])), flip);
                    let adjacent = |a: $vec, b: $vec, c: $vec, d: $vec| {
                        $or($or($and(a, b), $and(b, c)), $or($and(c, d), $and(d, a)))
                    };
                    let bright = |v| $cmpgt(v, hi);
                    let dark = |v| $cmpgt(lo, v);
                    let (c0, c4, c8, c12) = (at(0), at(4), at(8), at(12));
                    let candidate = $or(
                        adjacent(bright(c0), bright(c4), bright(c8), bright(c12)),
                        adjacent(dark(c0), dark(c4), dark(c8), dark(c12)),
                    );
                    if $movemask(candidate) != 0 {
                        // Runs around the circle and 8 pixels on, so that wrapping arcs count;
                        // `run - (-1)` is `run + 1` and the mask clears the run where it
                        // breaks.
                        let zero = $zero();
                        let (mut run_b, mut run_d, mut best_b, mut best_d) =
                            (zero, zero, zero, zero);
                        for k in 0..25 {
                            let v = at(k % 16);
                            let (mb, md) = (bright(v), dark(v));
                            run_b = $and($sub(run_b, mb), mb);
                            run_d = $and($sub(run_d, md), md);
                            best_b = $max(best_b, run_b);
                            best_d = $max(best_d, run_d);
                        }
                        let best = $max(best_b, best_d);
                        let mut corners = $movemask($cmpgt(best, eight)) as u32;
                        while corners != 0 {
                            let l = corners.trailing_zeros() as usize;
                            corners &= corners - 1;
                            push_scored(data, i + l, x + l, y, offsets, t, out);
                        }
                    }
                    x += $lanes;
                }
                x
            }
        }
    };
}

#[cfg(target_arch = "x86_64")]
simd_row!(
    sse2,
    "sse2",
    16,
    __m128i,
    _mm_loadu_si128,
    _mm_set1_epi8,
    _mm_setzero_si128,
    _mm_and_si128,
    _mm_or_si128,
    _mm_xor_si128,
    _mm_sub_epi8,
    _mm_max_epu8,
    _mm_adds_epu8,
    _mm_subs_epu8,
    _mm_cmpgt_epi8,
    _mm_movemask_epi8
);

#[cfg(target_arch = "x86_64")]
simd_row!(
    avx2,
    "avx2",
    32,
    __m256i,
    _mm256_loadu_si256,
    _mm256_set1_epi8,
    _mm256_setzero_si256,
    _mm256_and_si256,
    _mm256_or_si256,
    _mm256_xor_si256,
    _mm256_sub_epi8,
    _mm256_max_epu8,
    _mm256_adds_epu8,
    _mm256_subs_epu8,
    _mm256_cmpgt_epi8,
    _mm256_movemask_epi8
);

/// The largest FAST score: 16 circle pixels, each at most 255 beyond the centre.
pub(crate) const MAX_SCORE: usize = 16 * 255;

/// Corners in the order of [`crate::detect::nms`] (decreasing score, then row, then column)
/// by a counting sort on their integer scores: `cands` must be in row-major order, as
/// [`detect`] gives them, so that each score's bucket keeps it.
pub(crate) fn rank(cands: Vec<Candidate>) -> Vec<Candidate> {
    let mut start = vec![0usize; MAX_SCORE + 2];
    for c in &cands {
        start[MAX_SCORE - c.score as usize + 1] += 1;
    }
    for i in 1..start.len() {
        start[i] += start[i - 1];
    }
    let mut out = vec![
        Candidate {
            x: 0,
            y: 0,
            score: 0.0
        };
        cands.len()
    ];
    for c in cands {
        let slot = &mut start[MAX_SCORE - c.score as usize];
        out[*slot] = c;
        *slot += 1;
    }
    out
}

/// Appends the pixel `(x, y)` at `index` when it is a corner.
#[inline]
fn push_scored(
    data: &[u8],
    index: usize,
    x: usize,
    y: usize,
    offsets: &[isize; 16],
    t: u8,
    out: &mut Vec<Candidate>,
) {
    if let Some(s) = score(data, index, offsets, t) {
        out.push(Candidate {
            x: x as u32,
            y: y as u32,
            score: s as f32,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The direct definition, for comparison.
    fn fast9_reference(img: &Gray, x: usize, y: usize, t: i32) -> Option<u32> {
        let p = i32::from(img.at(x, y));
        let vals: Vec<i32> = CIRCLE
            .iter()
            .map(|&(dx, dy)| i32::from(img.at((x as i32 + dx) as usize, (y as i32 + dy) as usize)))
            .collect();
        for sign in [1, -1] {
            let mut run = 0;
            let mut best = 0;
            for i in 0..32 {
                if sign * (vals[i % 16] - p) > t {
                    run += 1;
                    best = best.max(run);
                } else {
                    run = 0;
                }
            }
            if best >= 9 {
                return Some(
                    vals.iter()
                        .map(|&v| (sign * (v - p) - t).max(0) as u32)
                        .sum(),
                );
            }
        }
        None
    }

    #[test]
    fn the_fast_path_finds_exactly_the_corners_of_the_definition() {
        let (w, h) = (64usize, 48usize);
        let mut state = 12345u64;
        let mut data = Vec::with_capacity(w * h);
        for i in 0..w * h {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            // Blocks of noise and flat patches, so that both outcomes occur often.
            let flat = (i % w / 8 + i / w / 8) % 3 == 0;
            data.push(if flat { 100 } else { (state >> 56) as u8 });
        }
        let img = Gray {
            width: w,
            height: h,
            data,
        };
        for (isa, t) in Isa::available()
            .into_iter()
            .flat_map(|isa| [7u8, 20, 60].map(|t| (isa, t)))
        {
            let mut got = Vec::new();
            detect_with(isa, &img, 3, t, &mut got);
            let mut want = Vec::new();
            for y in 3..h - 3 {
                for x in 3..w - 3 {
                    if let Some(s) = fast9_reference(&img, x, y, i32::from(t)) {
                        want.push((x as u32, y as u32, s as f32));
                    }
                }
            }
            let got: Vec<_> = got.iter().map(|c| (c.x, c.y, c.score)).collect();
            assert!(!want.is_empty());
            assert_eq!(got, want, "{isa:?}, threshold {t}");
        }
    }

    #[test]
    fn the_counting_sort_ranks_as_nms_sorts() {
        let img = Gray {
            width: 80,
            height: 60,
            data: (0..80 * 60)
                .map(|i| ((i * 7919 + i / 80 * 13) % 251) as u8)
                .collect(),
        };
        let mut cands = Vec::new();
        detect(&img, 3, 10, &mut cands);
        assert!(cands.len() > 100);
        let ranked = rank(cands.clone());
        let kept = crate::detect::nms_ranked(ranked, 4, 80, 60);
        assert_eq!(kept, crate::detect::nms(cands, 4, 80, 60));
    }

    #[test]
    fn arcs_of_nine_and_only_those() {
        for start in 0..16 {
            let arc = |n: u32| -> u32 { (0..n).fold(0, |m, i| m | (1 << ((start + i) % 16))) };
            assert!(has_arc9(arc(9)) && has_arc9(arc(12)) && has_arc9(arc(16)));
            assert!(!has_arc9(arc(8)));
            // two runs of 8 with a gap are not an arc of 9
            assert!(!has_arc9(
                arc(8) | (1 << ((start + 9) % 16)) | (1 << ((start + 10) % 16))
            ));
        }
    }
}
