//! Matchers: brute-force Hamming (cross-check, ratio test), radius search around predicted
//! positions through a grid index, and GMS (grid-based motion statistics) filtering.

use rayon::prelude::*;

use crate::descriptor::{Descriptor256, DescriptorBits};

/// A match from query `i` to train `j`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Match {
    /// Index in the query set.
    pub query: usize,
    /// Index in the train set.
    pub train: usize,
    /// Hamming distance.
    pub distance: u32,
}

/// Options of the descriptor matchers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MatchOptions {
    /// Accept only distances up to this (of 256 bits).
    pub max_distance: u32,
    /// Lowe's ratio test: best < ratio * second best; `None` disables it.
    pub ratio: Option<f32>,
    /// Keep only mutual nearest neighbours.
    pub cross_check: bool,
}

impl Default for MatchOptions {
    /// Distance up to 64 bits, ratio 0.9, cross-check on.
    fn default() -> Self {
        Self {
            max_distance: 64,
            ratio: Some(0.9),
            cross_check: true,
        }
    }
}

/// Best and second-best candidate index and distance among `(index, distance)` pairs
/// (`usize::MAX` / `u32::MAX` when there is none; the first of equal best ones wins).
fn best_of(distances: impl IntoIterator<Item = (usize, u32)>) -> (usize, u32, u32) {
    let (mut bi, mut bd, mut sd) = (usize::MAX, u32::MAX, u32::MAX);
    for (j, d) in distances {
        if d < bd {
            sd = bd;
            bd = d;
            bi = j;
        } else if d < sd {
            sd = d;
        }
    }
    (bi, bd, sd)
}

/// Best and second-best candidate for one query ([`best_of`] of its distances).
fn best_two<'a>(
    q: &Descriptor256,
    candidates: impl IntoIterator<Item = (usize, &'a Descriptor256)>,
) -> (usize, u32, u32) {
    best_of(candidates.into_iter().map(|(j, t)| (j, q.hamming(t))))
}

/// [`best_two`] of `q` against all of `many`: the distances in one batch
/// ([`dkslam_base::hamming_many::distances`], AVX-512 `VPOPCNTQ` where the CPU has it), then the
/// scan.
fn best_two_all(
    q: &Descriptor256,
    many: &[Descriptor256],
    buf: &mut Vec<u32>,
) -> (usize, u32, u32) {
    dkslam_base::hamming_many::distances(q, many, buf);
    best_of(buf.iter().copied().enumerate())
}

fn passes_ratio(best: u32, second: u32, ratio: Option<f32>) -> bool {
    match ratio {
        Some(r) if second != u32::MAX => (best as f32) < r * second as f32,
        _ => true,
    }
}

/// Brute-force matching of every query against every train descriptor (parallel over queries;
/// the result is sorted by query and deterministic).
pub fn match_brute_force(
    query: &[Descriptor256],
    train: &[Descriptor256],
    opts: &MatchOptions,
) -> Vec<Match> {
    if query.is_empty() || train.is_empty() {
        return Vec::new();
    }
    let forward: Vec<(usize, u32, u32)> = query
        .par_iter()
        .map_init(Vec::new, |buf, q| best_two_all(q, train, buf))
        .collect();
    let backward: Option<Vec<usize>> = opts.cross_check.then(|| {
        train
            .par_iter()
            .map_init(Vec::new, |buf, t| best_two_all(t, query, buf).0)
            .collect()
    });
    forward
        .iter()
        .enumerate()
        .filter_map(|(i, &(j, d, second))| {
            if j == usize::MAX || d > opts.max_distance || !passes_ratio(d, second, opts.ratio) {
                return None;
            }
            if let Some(b) = &backward {
                if b[j] != i {
                    return None;
                }
            }
            Some(Match {
                query: i,
                train: j,
                distance: d,
            })
        })
        .collect()
}

/// A uniform grid over keypoint positions for radius queries.
#[derive(Clone, Debug)]
pub struct GridIndex {
    cell: f32,
    cols: usize,
    rows: usize,
    /// Cell `k` holds `members[start[k]..start[k + 1]]` (flat, so a query reads contiguous
    /// memory), each `(x, y, index)`, indices increasing within a cell.
    start: Vec<u32>,
    members: Vec<(f32, f32, u32)>,
    /// Bounding box of the finite points, `(min x, min y, max x, max y)` (points outside the
    /// image, as undistorted keypoints can be, sit in the border cells).
    bounds: (f32, f32, f32, f32),
}

impl GridIndex {
    /// Indexes `points` (level-0 pixels) of an image of `width x height` with cells of `cell_px`.
    pub fn new(points: &[(f32, f32)], width: u32, height: u32, cell_px: f32) -> Self {
        let cell = cell_px.max(1.0);
        let cols = ((width as f32 / cell).ceil() as usize).max(1);
        let rows = ((height as f32 / cell).ceil() as usize).max(1);
        let mut bounds = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
        let mut cell_of: Vec<(usize, u32)> = Vec::with_capacity(points.len());
        for (i, &(x, y)) in points.iter().enumerate() {
            if !(x.is_finite() && y.is_finite()) {
                continue;
            }
            bounds = (
                bounds.0.min(x),
                bounds.1.min(y),
                bounds.2.max(x),
                bounds.3.max(y),
            );
            let cx = ((x / cell).floor().max(0.0) as usize).min(cols - 1);
            let cy = ((y / cell).floor().max(0.0) as usize).min(rows - 1);
            cell_of.push((cy * cols + cx, i as u32));
        }
        // counting sort by cell, stable: indices stay increasing within a cell
        let mut start = vec![0u32; cols * rows + 1];
        for &(c, _) in &cell_of {
            start[c + 1] += 1;
        }
        for k in 0..cols * rows {
            start[k + 1] += start[k];
        }
        let mut fill: Vec<u32> = start[..cols * rows].to_vec();
        let mut members = vec![(0.0f32, 0.0f32, 0u32); cell_of.len()];
        for &(c, i) in &cell_of {
            let (x, y) = points[i as usize];
            members[fill[c] as usize] = (x, y, i);
            fill[c] += 1;
        }
        Self {
            cell,
            cols,
            rows,
            start,
            members,
            bounds,
        }
    }

    fn cell_members(&self, k: usize) -> &[(f32, f32, u32)] {
        &self.members[self.start[k] as usize..self.start[k + 1] as usize]
    }

    /// Indices of the points within `radius` (Euclidean) of `(x, y)`, in increasing order.
    pub fn within(&self, x: f32, y: f32, radius: f32) -> Vec<usize> {
        let mut out = Vec::new();
        if !(x.is_finite() && y.is_finite()) {
            return out;
        }
        let c0 = (((x - radius) / self.cell).floor().max(0.0) as usize).min(self.cols - 1);
        let c1 = (((x + radius) / self.cell).floor().max(0.0) as usize).min(self.cols - 1);
        let r0 = (((y - radius) / self.cell).floor().max(0.0) as usize).min(self.rows - 1);
        let r1 = (((y + radius) / self.cell).floor().max(0.0) as usize).min(self.rows - 1);
        let r2 = radius * radius;
        for r in r0..=r1 {
            for c in c0..=c1 {
                for &(px, py, i) in self.cell_members(r * self.cols + c) {
                    if (px - x).powi(2) + (py - y).powi(2) <= r2 {
                        out.push(i as usize);
                    }
                }
            }
        }
        out.sort_unstable();
        out
    }

    /// Indices of the points within `half_width` pixels (perpendicular distance) of the line
    /// `a x + b y + c = 0`, in increasing order: the candidates on an epipolar line. Only the
    /// cells the band crosses are visited.
    pub fn near_line(&self, a: f64, b: f64, c: f64, half_width: f64) -> Vec<usize> {
        let mut out = Vec::new();
        let norm = a.hypot(b);
        if !(norm > 0.0 && norm.is_finite() && c.is_finite() && half_width >= 0.0) {
            return out;
        }
        let (a, b, c) = (a / norm, b / norm, c / norm);
        let cell = f64::from(self.cell);
        // Walk the cells along the axis the line is closer to; on each strip the band covers
        // the range between the line's ends, widened by the band's extent along the other axis.
        let along_x = b.abs() >= a.abs();
        let (strips, others, u, v) = if along_x {
            (self.cols, self.rows, a, b)
        } else {
            (self.rows, self.cols, b, a)
        };
        let pad = half_width / v.abs();
        let (t_min, t_max) = if along_x {
            (self.bounds.0, self.bounds.2)
        } else {
            (self.bounds.1, self.bounds.3)
        };
        // Only the strips where the band is within the points' range across: the line
        // `w(t) = -(u t + c) / v` leaves it where `w` passes the bounds (plus the band).
        let (w_min, w_max) = if along_x {
            (self.bounds.1, self.bounds.3)
        } else {
            (self.bounds.0, self.bounds.2)
        };
        let (mut s_first, mut s_last) = (0, strips - 1);
        if u != 0.0 {
            let ta = -(v * (f64::from(w_min) - pad) + c) / u;
            let tb = -(v * (f64::from(w_max) + pad) + c) / u;
            let (t_lo, t_hi) = (ta.min(tb), ta.max(tb));
            if t_hi < f64::from(t_min).min(0.0) || t_lo > f64::from(t_max).max(strips as f64 * cell)
            {
                return out;
            }
            s_first = ((t_lo / cell).floor().max(0.0) as usize).min(strips - 1);
            s_last = ((t_hi / cell).floor().max(0.0) as usize).min(strips - 1);
        }
        for s in s_first..=s_last {
            // The border strips reach out to the points beyond the image.
            let mut t0 = s as f64 * cell;
            let mut t1 = t0 + cell;
            if s == 0 {
                t0 = t0.min(f64::from(t_min));
            }
            if s + 1 == strips {
                t1 = t1.max(f64::from(t_max));
            }
            // The coordinate across the strip where the line is, at both edges of the strip.
            let w0 = -(u * t0 + c) / v;
            let w1 = -(u * t1 + c) / v;
            let lo = w0.min(w1) - pad;
            let hi = w0.max(w1) + pad;
            let o0 = ((lo / cell).floor().max(0.0) as usize).min(others - 1);
            let o1 = ((hi / cell).floor().max(0.0) as usize).min(others - 1);
            for o in o0..=o1 {
                let idx = if along_x {
                    o * self.cols + s
                } else {
                    s * self.cols + o
                };
                for &(px, py, i) in self.cell_members(idx) {
                    if (a * f64::from(px) + b * f64::from(py) + c).abs() <= half_width {
                        out.push(i as usize);
                    }
                }
            }
        }
        out.sort_unstable();
        out
    }
}

/// Matches each query (a predicted position and a descriptor) to the best train keypoint within
/// `radius` pixels, with the distance threshold and ratio test of `opts` (cross-check is ignored:
/// each train keypoint keeps only its best query afterwards).
pub fn match_in_radius(
    predicted: &[(f32, f32)],
    query: &[Descriptor256],
    index: &GridIndex,
    train: &[Descriptor256],
    radius: f32,
    opts: &MatchOptions,
) -> Vec<Match> {
    let mut best_for_train: Vec<Option<Match>> = vec![None; train.len()];
    for (i, (&(x, y), q)) in predicted.iter().zip(query).enumerate() {
        let near = index.within(x, y, radius);
        let (bj, bd, sd) = best_two(
            q,
            near.into_iter()
                .filter_map(|j| train.get(j).map(|t| (j, t))),
        );
        if bj == usize::MAX || bd > opts.max_distance || !passes_ratio(bd, sd, opts.ratio) {
            continue;
        }
        let m = Match {
            query: i,
            train: bj,
            distance: bd,
        };
        match best_for_train[bj] {
            Some(prev) if prev.distance <= bd => {}
            _ => best_for_train[bj] = Some(m),
        }
    }
    let mut out: Vec<Match> = best_for_train.into_iter().flatten().collect();
    out.sort();
    out
}

/// Parameters of GMS (Bian et al., CVPR 2017).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GmsOptions {
    /// Grid cells per image side (the paper uses 20).
    pub grid: usize,
    /// Threshold factor: a match is kept when its neighbourhood support exceeds
    /// `alpha * sqrt(mean matches per neighbouring cell)` (the paper uses 6).
    pub alpha: f32,
}

impl Default for GmsOptions {
    fn default() -> Self {
        Self {
            grid: 20,
            alpha: 6.0,
        }
    }
}

/// GMS: keeps the matches supported by many matches between the neighbouring cells of their two
/// cells. `p1`/`p2` are keypoint positions in the two images (sizes `size1`, `size2`).
/// Evaluated on the grid and on the grid shifted by half a cell in x, y and both; a match is
/// kept if any of the four accepts it. Returns the indices (into `matches`) of the inliers.
pub fn gms_filter(
    matches: &[Match],
    p1: &[(f32, f32)],
    p2: &[(f32, f32)],
    size1: (u32, u32),
    size2: (u32, u32),
    opts: &GmsOptions,
) -> Vec<usize> {
    let g = opts.grid.max(2);
    let mut inlier = vec![false; matches.len()];
    for shift in [(0.0f32, 0.0f32), (0.5, 0.0), (0.0, 0.5), (0.5, 0.5)] {
        let cell_of = |p: (f32, f32), size: (u32, u32)| -> Option<usize> {
            let cw = size.0 as f32 / g as f32;
            let ch = size.1 as f32 / g as f32;
            let cx = ((p.0 / cw) + shift.0).floor();
            let cy = ((p.1 / ch) + shift.1).floor();
            if cx < 0.0 || cy < 0.0 || cx >= g as f32 || cy >= g as f32 {
                return None;
            }
            Some(cy as usize * g + cx as usize)
        };
        let cells: Vec<Option<(usize, usize)>> = matches
            .iter()
            .map(|m| {
                let a = cell_of(*p1.get(m.query)?, size1)?;
                let b = cell_of(*p2.get(m.train)?, size2)?;
                Some((a, b))
            })
            .collect();
        // Counts per (left cell, right cell) pair, and per left cell.
        let mut pair_count = std::collections::BTreeMap::<(usize, usize), u32>::new();
        let mut left_count = vec![0u32; g * g];
        for (a, b) in cells.iter().flatten() {
            *pair_count.entry((*a, *b)).or_default() += 1;
            left_count[*a] += 1;
        }
        // The most frequent right cell of each left cell.
        let mut best_right = vec![(usize::MAX, 0u32); g * g];
        for (&(a, b), &n) in &pair_count {
            if n > best_right[a].1 {
                best_right[a] = (b, n);
            }
        }
        let neighbours = |c: usize| -> Vec<Option<usize>> {
            let (cx, cy) = ((c % g) as i64, (c / g) as i64);
            let mut v = Vec::with_capacity(9);
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (x, y) = (cx + dx, cy + dy);
                    v.push(
                        (x >= 0 && y >= 0 && x < g as i64 && y < g as i64)
                            .then(|| (y * g as i64 + x) as usize),
                    );
                }
            }
            v
        };
        for (k, c) in cells.iter().enumerate() {
            let Some((a, b)) = *c else { continue };
            if best_right[a].0 != b {
                continue;
            }
            let (na, nb) = (neighbours(a), neighbours(b));
            let mut support = 0u32;
            let mut total = 0u32;
            for (ca, cb) in na.iter().zip(&nb) {
                if let Some(ca) = ca {
                    total += left_count[*ca];
                    if let Some(cb) = cb {
                        support += pair_count.get(&(*ca, *cb)).copied().unwrap_or(0);
                    }
                }
            }
            let threshold = opts.alpha * (total as f32 / 9.0).sqrt();
            if support as f32 > threshold {
                inlier[k] = true;
            }
        }
    }
    inlier
        .iter()
        .enumerate()
        .filter_map(|(i, &ok)| ok.then_some(i))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> u64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            self.0 >> 11
        }
        fn desc(&mut self) -> Descriptor256 {
            [
                self.next() ^ (self.next() << 21),
                self.next() ^ (self.next() << 21),
                self.next() ^ (self.next() << 21),
                self.next() ^ (self.next() << 21),
            ]
        }
        fn unit(&mut self) -> f32 {
            (self.next() % 1_000_000) as f32 / 1_000_000.0
        }
    }

    fn flip(d: &Descriptor256, bits: &[usize]) -> Descriptor256 {
        let mut e = *d;
        for &b in bits {
            e.set_bit(b, !e.bit(b));
        }
        e
    }

    #[test]
    fn brute_force_finds_noisy_copies_and_cross_checks() {
        let mut r = Lcg(7);
        let train: Vec<Descriptor256> = (0..300).map(|_| r.desc()).collect();
        let query: Vec<Descriptor256> = train
            .iter()
            .take(100)
            .map(|d| flip(d, &[3, 77, 150, 201, 255]))
            .collect();
        let m = match_brute_force(&query, &train, &MatchOptions::default());
        assert_eq!(m.len(), 100);
        assert!(m.iter().all(|m| m.query == m.train && m.distance == 5));
        // A duplicate query: only one of the two survives the cross-check.
        let mut q2 = query.clone();
        q2.push(query[0]);
        let m = match_brute_force(&q2, &train, &MatchOptions::default());
        assert_eq!(m.iter().filter(|m| m.train == 0).count(), 1);
        // Random queries do not match at 64 bits.
        let rand: Vec<Descriptor256> = (0..50).map(|_| r.desc()).collect();
        assert!(match_brute_force(&rand, &train, &MatchOptions::default()).is_empty());
    }

    #[test]
    fn radius_search_agrees_with_brute_force() {
        let mut r = Lcg(11);
        let pts: Vec<(f32, f32)> = (0..500)
            .map(|_| (r.unit() * 640.0, r.unit() * 480.0))
            .collect();
        let index = GridIndex::new(&pts, 640, 480, 20.0);
        for _ in 0..200 {
            let (x, y) = (r.unit() * 700.0 - 30.0, r.unit() * 540.0 - 30.0);
            let rad = 1.0 + r.unit() * 40.0;
            let brute: Vec<usize> = pts
                .iter()
                .enumerate()
                .filter(|(_, p)| (p.0 - x).powi(2) + (p.1 - y).powi(2) <= rad * rad)
                .map(|(i, _)| i)
                .collect();
            assert_eq!(index.within(x, y, rad), brute);
        }
        // Radius matching: each query predicted near its true keypoint finds it.
        let train: Vec<Descriptor256> = (0..500).map(|_| r.desc()).collect();
        let predicted: Vec<(f32, f32)> = pts
            .iter()
            .take(100)
            .map(|p| (p.0 + 2.0, p.1 - 3.0))
            .collect();
        let query: Vec<Descriptor256> = train
            .iter()
            .take(100)
            .map(|d| flip(d, &[1, 2, 3]))
            .collect();
        let m = match_in_radius(
            &predicted,
            &query,
            &index,
            &train,
            7.0,
            &MatchOptions::default(),
        );
        assert_eq!(m.len(), 100);
        assert!(m.iter().all(|m| m.query == m.train));
    }

    #[test]
    fn line_search_agrees_with_brute_force() {
        let mut rng = Lcg(11);
        // Some points beyond the image, as undistorted keypoints can be.
        let points: Vec<(f32, f32)> = (0..3000)
            .map(|_| (rng.unit() * 700.0 - 30.0, rng.unit() * 520.0 - 20.0))
            .collect();
        let grid = GridIndex::new(&points, 640, 480, 16.0);
        let mut found = 0;
        for k in 0..300 {
            let angle = f64::from(rng.unit()) * std::f64::consts::PI;
            let (a, b) = (angle.cos() * 3.0, angle.sin() * 3.0);
            // axis-parallel lines too
            let (a, b) = match k % 10 {
                0 => (0.0, 2.0),
                1 => (2.0, 0.0),
                _ => (a, b),
            };
            let (px, py) = (f64::from(rng.unit()) * 640.0, f64::from(rng.unit()) * 480.0);
            let c = -(a * px + b * py);
            let hw = 0.5 + f64::from(rng.unit()) * 8.0;
            let norm = a.hypot(b);
            let expected: Vec<usize> = points
                .iter()
                .enumerate()
                .filter(|(_, p)| ((a * f64::from(p.0) + b * f64::from(p.1) + c) / norm).abs() <= hw)
                .map(|(i, _)| i)
                .collect();
            found += expected.len();
            assert_eq!(grid.near_line(a, b, c, hw), expected, "line {k}");
        }
        assert!(found > 1000, "the lines cross points: {found}");
        assert!(grid.near_line(0.0, 0.0, 1.0, 3.0).is_empty());
    }

    #[test]
    fn gms_keeps_consistent_matches_and_drops_random_ones() {
        let mut r = Lcg(5);
        let size = (640u32, 480u32);
        // True matches: a smooth warp (shift + slight scale); outliers: random pairs.
        let n_true = 2000;
        let n_false = 1000;
        let p1: Vec<(f32, f32)> = (0..n_true + n_false)
            .map(|_| (r.unit() * 640.0, r.unit() * 480.0))
            .collect();
        let mut p2 = Vec::new();
        for (i, p) in p1.iter().enumerate() {
            if i < n_true {
                p2.push((p.0 * 0.95 + 20.0, p.1 * 0.95 + 10.0));
            } else {
                p2.push((r.unit() * 640.0, r.unit() * 480.0));
            }
        }
        let matches: Vec<Match> = (0..p1.len())
            .map(|i| Match {
                query: i,
                train: i,
                distance: 10,
            })
            .collect();
        let kept = gms_filter(&matches, &p1, &p2, size, size, &GmsOptions::default());
        let tp = kept.iter().filter(|&&i| i < n_true).count();
        let fp = kept.len() - tp;
        eprintln!("GMS kept {tp}/{n_true} true and {fp}/{n_false} random matches");
        assert!(
            tp as f32 > 0.8 * n_true as f32,
            "kept {tp} of {n_true} true matches ({fp} false)"
        );
        assert!(
            (fp as f32) < 0.05 * n_false as f32,
            "kept {fp} of {n_false} random matches"
        );
    }
}
