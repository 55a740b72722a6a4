//! From the network's detector output to keypoints: softmax over the 65 channels, dustbin
//! removal, depth-to-space, threshold, non-maximum suppression, border removal and the even
//! spread over a grid.

/// The network's cell size: `semi` and `desc` are at 1/8 resolution.
pub const CELL: usize = 8;
/// Channels of the detector head: 64 positions of an 8x8 cell and the "no keypoint" dustbin.
pub const DETECTOR_CHANNELS: usize = CELL * CELL + 1;

/// How `semi` is to be read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SemiKind {
    /// Raw logits: softmax over the 65 channels first.
    Logits,
    /// Probabilities already.
    Probabilities,
}

/// A full-resolution keypoint probability map.
#[derive(Clone, Debug, PartialEq)]
pub struct Heatmap {
    /// Width, pixels (`8 * coarse width`).
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Probabilities, row-major.
    pub data: Vec<f32>,
}

/// Decodes `semi` (`[65, hc, wc]`, channel-major as the network writes it) into a heatmap of
/// `8 hc x 8 wc` pixels.
///
/// Returns `None` when `semi` does not hold `65 * hc * wc` values.
pub fn decode_semi(semi: &[f32], hc: usize, wc: usize, kind: SemiKind) -> Option<Heatmap> {
    decode_semi_above(semi, hc, wc, kind, 0.0)
}

/// [`decode_semi`] for a caller that reads only probabilities above `floor` (the detector
/// threshold): a cell of logits whose 64 positions all trail the dustbin by more than
/// `ln(floor)` cannot hold a probability above `floor` (each is at most `exp(l - l_dustbin)`),
/// so its softmax is skipped and its pixels stay 0. Every value above `floor` is the one
/// [`decode_semi`] gives; with `floor <= 0` the two are the same.
pub fn decode_semi_above(
    semi: &[f32],
    hc: usize,
    wc: usize,
    kind: SemiKind,
    floor: f32,
) -> Option<Heatmap> {
    let plane = hc * wc;
    if semi.len() != DETECTOR_CHANNELS * plane {
        return None;
    }
    let (w, h) = (wc * CELL, hc * CELL);
    let mut data = vec![0.0f32; w * h];
    let skip = skipped_cells(semi, plane, kind, floor);
    let mut probs = [0.0f32; DETECTOR_CHANNELS];
    for cy in 0..hc {
        for cx in 0..wc {
            let idx = cy * wc + cx;
            if skip.as_ref().is_some_and(|s| s[idx]) {
                continue;
            }
            cell_probabilities(semi, plane, idx, kind, &mut probs);
            for dy in 0..CELL {
                for dx in 0..CELL {
                    data[(cy * CELL + dy) * w + cx * CELL + dx] = probs[dy * CELL + dx];
                }
            }
        }
    }
    Some(Heatmap {
        width: w,
        height: h,
        data,
    })
}

/// The cells of logits none of whose probabilities can exceed `floor` (see
/// [`decode_semi_above`]): the best of the 64 positions, a plane at a time (contiguous reads),
/// against the dustbin. `None` (nothing skipped) for probabilities or `floor <= 0`.
fn skipped_cells(semi: &[f32], plane: usize, kind: SemiKind, floor: f32) -> Option<Vec<bool>> {
    if kind != SemiKind::Logits || floor <= 0.0 {
        return None;
    }
    let mut best = vec![f32::NEG_INFINITY; plane];
    for p in semi.chunks_exact(plane).take(DETECTOR_CHANNELS - 1) {
        for (b, &v) in best.iter_mut().zip(p) {
            *b = b.max(v);
        }
    }
    let dustbin = &semi[(DETECTOR_CHANNELS - 1) * plane..];
    // A margin of 1e-3 in the log against rounding in the softmax.
    let limit = floor.ln() - 1e-3;
    Some(
        best.iter()
            .zip(dustbin)
            .map(|(&b, &d)| b - d < limit)
            .collect(),
    )
}

/// The 65 probabilities of cell `idx` into `probs` (see [`decode_semi_above`]).
#[inline]
fn cell_probabilities(
    semi: &[f32],
    plane: usize,
    idx: usize,
    kind: SemiKind,
    probs: &mut [f32; DETECTOR_CHANNELS],
) {
    for (c, p) in probs.iter_mut().enumerate() {
        *p = semi[c * plane + idx];
    }
    if kind == SemiKind::Logits {
        let m = probs.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let mut sum = 0.0;
        for p in probs.iter_mut() {
            *p = (*p - m).exp();
            sum += *p;
        }
        for p in probs.iter_mut() {
            *p /= sum;
        }
    }
}

/// [`decode_semi_above`] then [`candidates`] with `threshold = floor`, without the heatmap:
/// the same candidates (the same probabilities, compared the same way), in cell order rather
/// than row order ([`nms`] sorts them). Skipping the full-resolution map saves its writes and
/// the scan of every pixel. `None` when `semi` has the wrong size.
#[allow(clippy::too_many_arguments)]
pub fn decode_candidates(
    semi: &[f32],
    hc: usize,
    wc: usize,
    kind: SemiKind,
    floor: f32,
    border: usize,
    valid_width: usize,
    valid_height: usize,
) -> Option<Vec<Candidate>> {
    let plane = hc * wc;
    if semi.len() != DETECTOR_CHANNELS * plane {
        return None;
    }
    let (w, h) = (valid_width.min(wc * CELL), valid_height.min(hc * CELL));
    let mut out = Vec::new();
    if w <= 2 * border || h <= 2 * border {
        return Some(out);
    }
    let (x_end, y_end) = (w - border, h - border);
    let skip = skipped_cells(semi, plane, kind, floor);
    let mut probs = [0.0f32; DETECTOR_CHANNELS];
    for cy in 0..hc {
        let y0 = cy * CELL;
        if y0 + CELL <= border || y0 >= y_end {
            continue;
        }
        for cx in 0..wc {
            let x0 = cx * CELL;
            if x0 + CELL <= border || x0 >= x_end {
                continue;
            }
            let idx = cy * wc + cx;
            if skip.as_ref().is_some_and(|s| s[idx]) {
                continue;
            }
            cell_probabilities(semi, plane, idx, kind, &mut probs);
            for dy in 0..CELL {
                let y = y0 + dy;
                if y < border || y >= y_end {
                    continue;
                }
                for dx in 0..CELL {
                    let x = x0 + dx;
                    let s = probs[dy * CELL + dx];
                    if x >= border && x < x_end && s > floor {
                        out.push(Candidate {
                            x: x as u32,
                            y: y as u32,
                            score: s,
                        });
                    }
                }
            }
        }
    }
    Some(out)
}

/// A candidate keypoint at one level, in that level's pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    /// Column.
    pub x: u32,
    /// Row.
    pub y: u32,
    /// Response.
    pub score: f32,
}

/// Candidates of a heatmap: pixels above `threshold`, inside the `valid_width x valid_height`
/// region and at least `border` pixels from its edges.
pub fn candidates(
    map: &Heatmap,
    threshold: f32,
    border: usize,
    valid_width: usize,
    valid_height: usize,
) -> Vec<Candidate> {
    let (w, h) = (valid_width.min(map.width), valid_height.min(map.height));
    let mut out = Vec::new();
    if w <= 2 * border || h <= 2 * border {
        return out;
    }
    for y in border..h - border {
        for x in border..w - border {
            let s = map.data[y * map.width + x];
            if s > threshold {
                out.push(Candidate {
                    x: x as u32,
                    y: y as u32,
                    score: s,
                });
            }
        }
    }
    out
}

/// The order of [`nms`] as a sort key: decreasing score (in [`f32::total_cmp`]'s order), then
/// increasing row and column.
#[inline]
fn rank_key(c: &Candidate) -> (u32, u64) {
    let bits = c.score.to_bits() as i32;
    // total_cmp's key: flip the magnitude bits of negative values, then the sign bit.
    let ordered = (bits ^ (((bits >> 31) as u32) >> 1) as i32) as u32 ^ 0x8000_0000;
    (!ordered, (u64::from(c.y) << 32) | u64::from(c.x))
}

/// Greedy non-maximum suppression: candidates in order of decreasing score, each suppressing
/// every other within `radius` pixels (Chebyshev distance, as SuperPoint's grid NMS). Ties are
/// broken by position, so the result does not depend on the input order.
pub fn nms(
    mut cands: Vec<Candidate>,
    radius: usize,
    width: usize,
    height: usize,
) -> Vec<Candidate> {
    cands.sort_unstable_by_key(rank_key);
    nms_ranked(cands, radius, width, height)
}

/// [`nms`] of candidates already in its order (decreasing score, then row, then column).
pub(crate) fn nms_ranked(
    ranked: Vec<Candidate>,
    radius: usize,
    width: usize,
    height: usize,
) -> Vec<Candidate> {
    nms_ranked_in(ranked, radius, width, height, &mut Vec::new())
}

/// [`nms_ranked`] with the suppression mask in `taken`, a buffer kept by the caller (cleared
/// here): an extractor that reuses it does not allocate, and fault in, a mask the size of each
/// level for every level of every frame.
pub(crate) fn nms_ranked_in(
    ranked: Vec<Candidate>,
    radius: usize,
    width: usize,
    height: usize,
    taken: &mut Vec<bool>,
) -> Vec<Candidate> {
    taken.clear();
    taken.resize(width * height, false);
    let r = radius as i64;
    let mut out = Vec::new();
    for c in ranked {
        let (x, y) = (c.x as usize, c.y as usize);
        if x >= width || y >= height || taken[y * width + x] {
            continue;
        }
        out.push(c);
        let (x0, x1) = (
            (c.x as i64 - r).max(0) as usize,
            (c.x as i64 + r).min(width as i64 - 1) as usize,
        );
        for yy in (c.y as i64 - r).max(0)..=(c.y as i64 + r).min(height as i64 - 1) {
            taken[yy as usize * width + x0..=yy as usize * width + x1].fill(true);
        }
    }
    out
}

/// Keeps at most `quota` candidates spread evenly: the image is divided into cells of
/// `cell_px`, and candidates are taken round-robin, the best remaining one of every non-empty
/// cell per round (in decreasing score order within a round), until the quota is met.
pub fn distribute(
    cands: &[Candidate],
    quota: usize,
    cell_px: usize,
    width: usize,
    height: usize,
) -> Vec<Candidate> {
    if cands.len() <= quota {
        return cands.to_vec();
    }
    let cell = cell_px.max(1);
    let (gw, gh) = (width.div_ceil(cell).max(1), height.div_ceil(cell).max(1));
    let mut cells: Vec<Vec<Candidate>> = vec![Vec::new(); gw * gh];
    for c in cands {
        let gx = (c.x as usize / cell).min(gw - 1);
        let gy = (c.y as usize / cell).min(gh - 1);
        cells[gy * gw + gx].push(*c);
    }
    for v in &mut cells {
        // Best last, so that pop() takes it.
        v.sort_by(|a, b| {
            a.score
                .total_cmp(&b.score)
                .then(b.y.cmp(&a.y))
                .then(b.x.cmp(&a.x))
        });
    }
    let mut out = Vec::with_capacity(quota);
    while out.len() < quota {
        let mut round: Vec<Candidate> = cells.iter_mut().filter_map(|v| v.pop()).collect();
        if round.is_empty() {
            break;
        }
        round.sort_by(|a, b| {
            b.score
                .total_cmp(&a.score)
                .then(a.y.cmp(&b.y))
                .then(a.x.cmp(&b.x))
        });
        let room = quota - out.len();
        out.extend(round.into_iter().take(room));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decode_places_each_channel_at_its_pixel() {
        // One cell; logits favour channel 9 = (dy 1, dx 1).
        let mut semi = vec![0.0f32; 65];
        semi[9] = 10.0;
        let h = decode_semi(&semi, 1, 1, SemiKind::Logits).unwrap();
        assert_eq!((h.width, h.height), (8, 8));
        let best = (0..64)
            .max_by(|&a, &b| h.data[a].total_cmp(&h.data[b]))
            .unwrap();
        assert_eq!(best, 8 + 1);
        // The 64 kept probabilities are the softmax without the dustbin's share.
        let z = 64.0 + 10.0f32.exp();
        let sum: f32 = h.data.iter().sum();
        assert!((sum - (63.0 + 10.0f32.exp()) / z).abs() < 1e-5, "{sum}");
        assert!(decode_semi(&semi[..64], 1, 1, SemiKind::Logits).is_none());
    }

    #[test]
    fn the_rank_key_orders_as_the_comparison() {
        let scores = [
            0.5f32,
            -0.0,
            0.0,
            -1.0,
            3.0,
            0.5,
            f32::MIN_POSITIVE,
            -2.5,
            7e-3,
        ];
        let mut cands: Vec<Candidate> = scores
            .iter()
            .enumerate()
            .map(|(i, &score)| Candidate {
                x: (i * 7 % 5) as u32,
                y: (i % 3) as u32,
                score,
            })
            .collect();
        let mut by_key = cands.clone();
        by_key.sort_unstable_by_key(rank_key);
        cands.sort_by(|a, b| {
            b.score
                .total_cmp(&a.score)
                .then(a.y.cmp(&b.y))
                .then(a.x.cmp(&b.x))
        });
        assert_eq!(by_key, cands);
    }

    /// Logits of `hc x wc` cells, uniform in [0, 8) from `seed`, with the dustbin raised by
    /// `boost` in every cell but one in `every`.
    fn random_logits(hc: usize, wc: usize, seed: u64, every: usize, boost: f32) -> Vec<f32> {
        let plane = hc * wc;
        let mut state = seed;
        (0..DETECTOR_CHANNELS * plane)
            .map(|i| {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1);
                let dustbin = i / plane == DETECTOR_CHANNELS - 1;
                let raise = if dustbin && !(i % plane).is_multiple_of(every) {
                    boost
                } else {
                    0.0
                };
                (state >> 40) as f32 / (1u64 << 24) as f32 * 8.0 + raise
            })
            .collect()
    }

    #[test]
    fn skipping_dead_cells_keeps_every_probability_above_the_floor() {
        let (hc, wc) = (6, 9);
        // The dustbin dominates three cells in four, as in a trained model.
        let semi = random_logits(hc, wc, 7, 4, 12.0);
        let full = decode_semi(&semi, hc, wc, SemiKind::Logits).unwrap();
        for floor in [0.001f32, 0.005, 0.015] {
            let fast = decode_semi_above(&semi, hc, wc, SemiKind::Logits, floor).unwrap();
            let skipped = fast.data.iter().filter(|&&v| v == 0.0).count();
            assert!(skipped > 0, "no cell skipped at {floor}");
            assert!(
                full.data.iter().any(|&v| v > floor),
                "nothing above {floor} to keep"
            );
            for (a, b) in full.data.iter().zip(&fast.data) {
                if *a > floor {
                    assert_eq!(a.to_bits(), b.to_bits());
                } else {
                    assert!(*b == 0.0 || b.to_bits() == a.to_bits());
                }
            }
        }
    }

    #[test]
    fn candidates_straight_from_the_cells_are_those_of_the_heatmap() {
        let (hc, wc) = (7, 10);
        let semi = random_logits(hc, wc, 11, 3, 9.0);
        let key = |c: &Candidate| (c.y, c.x, c.score.to_bits());
        let mut cases = 0;
        for floor in [0.001f32, 0.015] {
            // borders that fall inside cells, and valid regions smaller than the padded map
            for (border, vw, vh) in [(4, 80, 56), (9, 75, 50), (0, 80, 56), (30, 61, 60)] {
                let heat = decode_semi_above(&semi, hc, wc, SemiKind::Logits, floor).unwrap();
                let mut want = candidates(&heat, floor, border, vw, vh);
                let mut got =
                    decode_candidates(&semi, hc, wc, SemiKind::Logits, floor, border, vw, vh)
                        .unwrap();
                want.sort_by_key(key);
                got.sort_by_key(key);
                assert_eq!(got, want, "floor {floor} border {border} {vw}x{vh}");
                cases += usize::from(!want.is_empty());
            }
        }
        assert!(cases >= 6, "{cases} cases with candidates");
        assert!(decode_candidates(&semi[1..], hc, wc, SemiKind::Logits, 0.01, 4, 80, 56).is_none());
    }

    #[test]
    fn nms_keeps_local_maxima_only() {
        let c = |x, y, s| Candidate { x, y, score: s };
        let cands = vec![
            c(10, 10, 0.9),
            c(11, 10, 0.8),
            c(14, 10, 0.7),
            c(15, 10, 0.95),
            c(30, 30, 0.1),
        ];
        let out = nms(cands, 4, 64, 64);
        let pos: Vec<(u32, u32)> = out.iter().map(|c| (c.x, c.y)).collect();
        // (15,10) suppresses (14,10) and (11,10); (10,10) is 5 px from (15,10), so it stays.
        assert_eq!(pos, vec![(15, 10), (10, 10), (30, 30)]);
        for a in &out {
            for b in &out {
                if a != b {
                    assert!(a.x.abs_diff(b.x).max(a.y.abs_diff(b.y)) > 4);
                }
            }
        }
    }

    #[test]
    fn border_and_threshold_rules() {
        let mut map = Heatmap {
            width: 32,
            height: 24,
            data: vec![0.0; 32 * 24],
        };
        map.data[2 * 32 + 2] = 0.9; // too close to the border
        map.data[10 * 32 + 10] = 0.9;
        map.data[12 * 32 + 20] = 0.01; // below the threshold
        map.data[10 * 32 + 29] = 0.9; // outside the valid width 28
        let c = candidates(&map, 0.015, 4, 28, 24);
        assert_eq!(c.len(), 1);
        assert_eq!((c[0].x, c[0].y), (10, 10));
    }

    #[test]
    fn distribution_spreads_over_cells() {
        // 200 strong candidates crowded in one corner and 20 weak ones spread out.
        let mut cands = Vec::new();
        for i in 0..200u32 {
            cands.push(Candidate {
                x: i % 20,
                y: i / 20,
                score: 0.9,
            });
        }
        for i in 0..20u32 {
            cands.push(Candidate {
                x: 40 + (i % 5) * 40,
                y: 40 + (i / 5) * 40,
                score: 0.1,
            });
        }
        let out = distribute(&cands, 40, 32, 256, 256);
        assert_eq!(out.len(), 40);
        let spread = out.iter().filter(|c| c.score < 0.5).count();
        assert_eq!(
            spread, 20,
            "every weak but isolated candidate gets its cell's slot"
        );
        assert_eq!(distribute(&cands, 1000, 32, 256, 256).len(), cands.len());
    }
}
