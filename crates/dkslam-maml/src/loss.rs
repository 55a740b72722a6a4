//! The training losses of paper section III.A.
//!
//! * Detector (eq. 9's `L_p` and `L_wp`): cross-entropy of the 65-class cell formulation. Every
//!   8x8 cell of the image is one sample whose class is the position (`row * 8 + col`) of its
//!   labelled keypoint, or 64 (the dustbin) when it has none.
//! * Descriptor (eqs. 6-8, the sparse loss of DeepKC): for the `N` pseudo-labelled keypoints
//!   `u_i` of the image and their homography-mapped positions `û_i` in the warped image,
//!   `L_dm = |d_I(u_i) - d_wI(û_i)|²`, `L_dn = 1/M Σ_j |d_I(u_i) - d_wI(u'_j)|²` over `M`
//!   non-matched positions `u'_j` near `û_i`, and `L_d = 1/N Σ_i max(0, z + L_dm - L_dn)`.
//!   Descriptors are read from the coarse `desc` map by bilinear interpolation at the keypoint
//!   (cell `c` is centred on pixel `8c + 3.5`) and L2-normalised, as at inference.
//! * `L_all = (L_p + L_wp) + λ L_d` (eq. 9).

use burn::tensor::activation::log_softmax;
use burn::tensor::{Tensor, TensorData};
use dkslam_features::detect::CELL;
use dkslam_geom::Vector2;

use crate::rng::Rng;

/// Classes of the detector head: 64 cell positions and the dustbin.
pub const CLASSES: usize = CELL * CELL + 1;
/// The dustbin class ("no keypoint in this cell").
pub const DUSTBIN: u32 = (CELL * CELL) as u32;

/// Per-cell target classes for keypoints in a `width x height` image (multiples of 8), cell
/// rows first. A keypoint is rounded to its pixel; where several fall in one cell, one of them
/// is drawn with `rng` (SuperPoint draws one at random too). Keypoints outside the image are
/// ignored.
pub fn cell_labels(
    points: &[Vector2<f64>],
    width: usize,
    height: usize,
    rng: &mut Rng,
) -> Vec<u32> {
    let (wc, hc) = (width / CELL, height / CELL);
    let mut labels = vec![DUSTBIN; wc * hc];
    // How many keypoints each cell has seen so far: the k-th replaces the current one with
    // probability 1/k (reservoir sampling), so each is kept with equal probability.
    let mut seen = vec![0u32; wc * hc];
    for p in points {
        let (x, y) = (p.x.round(), p.y.round());
        if !(x >= 0.0 && y >= 0.0 && x < (wc * CELL) as f64 && y < (hc * CELL) as f64) {
            continue;
        }
        let (x, y) = (x as usize, y as usize);
        let cell = (y / CELL) * wc + x / CELL;
        seen[cell] += 1;
        if seen[cell] == 1 || rng.below(seen[cell] as usize) == 0 {
            labels[cell] = ((y % CELL) * CELL + x % CELL) as u32;
        }
    }
    labels
}

/// The detector cross-entropy of `semi` (`[B, 65, Hc, Wc]` logits) against per-image cell
/// labels (each `Hc * Wc` long, from [`cell_labels`]): the mean over all cells of
/// `-log softmax(semi)[label]`.
///
/// # Panics
/// When the labels do not match `semi`'s shape (a programming error of the caller).
pub fn detector_loss(semi: Tensor<4>, labels: &[Vec<u32>]) -> Tensor<1> {
    let [b, c, hc, wc] = semi.dims();
    assert_eq!(c, CLASSES, "semi must have 65 channels");
    assert_eq!(labels.len(), b, "one label vector per image");
    let plane = hc * wc;
    let mut onehot = vec![0.0f32; b * c * plane];
    for (i, l) in labels.iter().enumerate() {
        assert_eq!(l.len(), plane, "labels of image {i} do not match semi");
        for (cell, &class) in l.iter().enumerate() {
            onehot[(i * c + class as usize) * plane + cell] = 1.0;
        }
    }
    let device = semi.device();
    let onehot = Tensor::<4>::from_data(TensorData::new(onehot, [b, c, hc, wc]), &device);
    (log_softmax(semi, 1) * onehot)
        .sum()
        .mul_scalar(-1.0 / (b * plane) as f64)
}

/// The keypoint pairs of one image for the descriptor loss.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DescriptorPairs {
    /// `u_i`: pseudo-labelled keypoints in the image, pixels.
    pub anchors: Vec<Vector2<f64>>,
    /// `û_i`: their positions in the warped image.
    pub positives: Vec<Vector2<f64>>,
    /// `u'_j`: for each anchor, `M` non-matched positions in the warped image.
    pub negatives: Vec<Vec<Vector2<f64>>>,
}

impl DescriptorPairs {
    /// Pairs for `anchors` whose warped positions are `positives`, with `m` negatives per
    /// anchor drawn at a distance in `[min_dist, max_dist]` pixels from the positive (in a
    /// uniformly random direction, kept inside the `width x height` warped image).
    pub fn with_neighbour_negatives(
        anchors: Vec<Vector2<f64>>,
        positives: Vec<Vector2<f64>>,
        m: usize,
        (min_dist, max_dist): (f64, f64),
        (width, height): (usize, usize),
        rng: &mut Rng,
    ) -> Self {
        let negatives = positives
            .iter()
            .map(|p| {
                (0..m)
                    .map(|_| {
                        let r = rng.range(min_dist, max_dist);
                        let a = rng.range(0.0, std::f64::consts::TAU);
                        let q = p + Vector2::new(r * a.cos(), r * a.sin());
                        // Reflect into the image so the distance is kept where possible.
                        Vector2::new(
                            reflect(q.x, 2.0 * p.x, (width - 1) as f64),
                            reflect(q.y, 2.0 * p.y, (height - 1) as f64),
                        )
                    })
                    .collect()
            })
            .collect();
        Self {
            anchors,
            positives,
            negatives,
        }
    }

    /// Number of pairs.
    pub fn len(&self) -> usize {
        self.anchors.len()
    }

    /// Whether there are no pairs.
    pub fn is_empty(&self) -> bool {
        self.anchors.is_empty()
    }
}

/// `v` reflected about `centre2 / 2` when it leaves `[0, max]`, then clamped.
fn reflect(v: f64, centre2: f64, max: f64) -> f64 {
    let v = if v < 0.0 || v > max { centre2 - v } else { v };
    v.clamp(0.0, max)
}

/// Bilinear weights of pixel position `p` on a `hc x wc` grid of cells (cell `c` centred on
/// pixel `8c + 3.5`), clamped to the grid: `(cell index, weight)` pairs.
pub fn cell_weights(p: &Vector2<f64>, hc: usize, wc: usize) -> [(usize, f32); 4] {
    let s = CELL as f64;
    let gx = ((p.x + 0.5) / s - 0.5).clamp(0.0, (wc - 1) as f64);
    let gy = ((p.y + 0.5) / s - 0.5).clamp(0.0, (hc - 1) as f64);
    let (x0, y0) = (gx.floor() as usize, gy.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(wc - 1), (y0 + 1).min(hc - 1));
    let (fx, fy) = ((gx - x0 as f64) as f32, (gy - y0 as f64) as f32);
    [
        (y0 * wc + x0, (1.0 - fx) * (1.0 - fy)),
        (y0 * wc + x1, fx * (1.0 - fy)),
        (y1 * wc + x0, (1.0 - fx) * fy),
        (y1 * wc + x1, fx * fy),
    ]
}

/// Samples `desc` (`[B, D, Hc, Wc]`) at `points[b]` (pixels, `k` per image, padded by the
/// caller) by bilinear interpolation and L2-normalises: `[B, D, k]`.
fn sample_descriptors(desc: Tensor<4>, points: &[Vec<Vector2<f64>>], k: usize) -> Tensor<3> {
    let [b, d, hc, wc] = desc.dims();
    let plane = hc * wc;
    let mut s = vec![0.0f32; b * plane * k];
    for (i, pts) in points.iter().enumerate() {
        for (j, p) in pts.iter().enumerate().take(k) {
            for (cell, w) in cell_weights(p, hc, wc) {
                s[(i * plane + cell) * k + j] += w;
            }
        }
    }
    let device = desc.device();
    let s = Tensor::<3>::from_data(TensorData::new(s, [b, plane, k]), &device);
    let sampled = desc.reshape([b, d, plane]).matmul(s);
    let norm = sampled
        .clone()
        .powf_scalar(2.0)
        .sum_dim(1)
        .add_scalar(1e-12)
        .sqrt();
    sampled / norm
}

/// Descriptor-loss parameters (eq. 8).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DescriptorLossParams {
    /// The margin `z`.
    pub margin: f64,
    /// At most this many pairs per image are used (the first ones).
    pub max_pairs: usize,
}

/// The pairs each image contributes to a batched descriptor loss: the most any image has, at
/// most `max_pairs` (images with fewer are padded and masked).
fn pairs_per_image(pairs: &[DescriptorPairs], max_pairs: usize) -> usize {
    pairs
        .iter()
        .map(|p| p.len().min(max_pairs))
        .max()
        .unwrap_or(0)
}

/// The sparse descriptor loss `L_d` (eq. 8) of `desc` (`[B, D, Hc, Wc]`, the image) and
/// `warped_desc` (the warped image) over `pairs[b]`. All images must have the same number of
/// negatives per anchor. Images without pairs contribute nothing; returns 0 when no image has
/// any.
pub fn descriptor_loss(
    desc: Tensor<4>,
    warped_desc: Tensor<4>,
    pairs: &[DescriptorPairs],
    params: &DescriptorLossParams,
) -> Tensor<1> {
    let [b, d, _, _] = desc.dims();
    assert_eq!(pairs.len(), b, "one pair set per image");
    let n = pairs_per_image(pairs, params.max_pairs);
    let m = pairs
        .iter()
        .flat_map(|p| p.negatives.first())
        .map(Vec::len)
        .max()
        .unwrap_or(0);
    let device = desc.device();
    if n == 0 || m == 0 {
        return desc.sum().mul_scalar(0.0);
    }
    let anchors: Vec<_> = pairs.iter().map(|p| p.anchors.clone()).collect();
    let positives: Vec<_> = pairs.iter().map(|p| p.positives.clone()).collect();
    let negatives: Vec<Vec<_>> = pairs
        .iter()
        .map(|p| {
            p.negatives
                .iter()
                .take(n)
                .flat_map(|negs| {
                    assert_eq!(
                        negs.len(),
                        m,
                        "every anchor needs the same number of negatives"
                    );
                    negs.iter().copied()
                })
                .collect()
        })
        .collect();
    let mut mask = vec![0.0f32; b * n];
    for (i, p) in pairs.iter().enumerate() {
        for j in 0..p.len().min(n) {
            mask[i * n + j] = 1.0;
        }
    }
    let count: f32 = mask.iter().sum();
    let a = sample_descriptors(desc, &anchors, n);
    let pos = sample_descriptors(warped_desc.clone(), &positives, n);
    let neg = sample_descriptors(warped_desc, &negatives, n * m).reshape([b, d, n, m]);
    let dm = (a.clone() - pos).powf_scalar(2.0).sum_dim(1); // [B, 1, n]
    let dn = (a.unsqueeze_dim::<4>(3) - neg)
        .powf_scalar(2.0)
        .sum_dim(1)
        .mean_dim(3)
        .reshape([b, 1, n]);
    let mask = Tensor::<3>::from_data(TensorData::new(mask, [b, 1, n]), &device);
    ((dm - dn).add_scalar(params.margin).clamp_min(0.0) * mask)
        .sum()
        .div_scalar(count)
}

/// Settings of [`hardest_negative_loss`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HardNegativeParams {
    /// The hinge margin on squared distances of unit descriptors.
    pub margin: f64,
    /// At most this many pairs per image (the first ones, as in [`descriptor_loss`]).
    pub max_pairs: usize,
    /// Another keypoint's match closer than this (pixels, same warped image) to the anchor's
    /// match is not a negative.
    pub min_distance: f64,
    /// Negatives also come from the other warped images of the batch.
    pub across_images: bool,
}

/// The hardest-negative term (HardNet's, on the paper's sampled descriptors): for anchor `i`
/// with match `û_i`, the negative is the nearest (in descriptor space) match `û_j` of another
/// pair, in the same warped image at least `min_distance` px from `û_i`, or, with
/// `across_images`, in any other warped image of the batch:
/// `1/N Σ_i max(0, z + |d_i - d+_i|² - min_j |d_i - d+_j|²)`. Returns 0 when no anchor has a
/// negative.
pub fn hardest_negative_loss(
    desc: Tensor<4>,
    warped_desc: Tensor<4>,
    pairs: &[DescriptorPairs],
    params: &HardNegativeParams,
) -> Tensor<1> {
    let [b, d, _, _] = desc.dims();
    assert_eq!(pairs.len(), b, "one pair set per image");
    let n = pairs_per_image(pairs, params.max_pairs);
    if n == 0 {
        return desc.sum().mul_scalar(0.0);
    }
    let device = desc.device();
    let anchors: Vec<_> = pairs.iter().map(|p| p.anchors.clone()).collect();
    let positives: Vec<_> = pairs.iter().map(|p| p.positives.clone()).collect();
    // [B, D, n] -> [D, B n]: column i * n + k is pair k of image i.
    let flat = |t: Tensor<3>| t.swap_dims(0, 1).reshape([d, b * n]);
    let a = flat(sample_descriptors(desc, &anchors, n));
    let p = flat(sample_descriptors(warped_desc, &positives, n));
    let total = b * n;
    // Which (anchor, candidate) entries are negatives; rows without any do not count.
    const EXCLUDED: f32 = 1e4;
    let mut exclude = vec![EXCLUDED; total * total];
    let mut row_mask = vec![0.0f32; total];
    let valid = |i: usize, k: usize| k < pairs[i].len().min(n);
    let min2 = params.min_distance * params.min_distance;
    for (i, pos_i) in positives.iter().enumerate() {
        for k in 0..n {
            if !valid(i, k) {
                continue;
            }
            let row = i * n + k;
            let mut any = false;
            for j in 0..b {
                if j != i && !params.across_images {
                    continue;
                }
                for l in 0..n {
                    if !valid(j, l) || (j == i && l == k) {
                        continue;
                    }
                    if j == i && (pos_i[k] - pos_i[l]).norm_squared() < min2 {
                        continue;
                    }
                    exclude[row * total + j * n + l] = 0.0;
                    any = true;
                }
            }
            if any {
                row_mask[row] = 1.0;
            }
        }
    }
    let count: f32 = row_mask.iter().sum();
    if count == 0.0 {
        return a.sum().mul_scalar(0.0);
    }
    // Squared distances of unit vectors: |a|² + |p|² - 2 a·p.
    let a2 = a.clone().powf_scalar(2.0).sum_dim(0); // [1, Bn]
    let p2 = p.clone().powf_scalar(2.0).sum_dim(0); // [1, Bn]
    let dist =
        a2.clone().transpose() + p2 - a.clone().transpose().matmul(p.clone()).mul_scalar(2.0);
    let exclude = Tensor::<2>::from_data(TensorData::new(exclude, [total, total]), &device);
    let hardest = (dist + exclude).min_dim(1).reshape([total]); // [Bn]
    let dm = (a - p).powf_scalar(2.0).sum_dim(0).reshape([total]);
    let row_mask = Tensor::<1>::from_data(TensorData::new(row_mask, [total]), &device);
    ((dm - hardest).add_scalar(params.margin).clamp_min(0.0) * row_mask)
        .sum()
        .div_scalar(count)
}

/// The loss terms of one evaluation, for logs.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LossTerms {
    /// Detector loss on the image.
    pub lp: f32,
    /// Detector loss on the warped image (0 in detector-only training).
    pub lwp: f32,
    /// Descriptor loss (0 in detector-only training).
    pub ld: f32,
    /// The hardest-negative term before its weight (0 when off).
    pub ldh: f32,
    /// `(lp + lwp) + lambda * (ld + hard_negative_weight * ldh)`.
    pub total: f32,
}

impl LossTerms {
    /// The element-wise mean of `terms` (zeros for none).
    pub fn mean(terms: &[LossTerms]) -> LossTerms {
        let n = terms.len().max(1) as f32;
        let sum = |f: fn(&LossTerms) -> f32| terms.iter().map(f).sum::<f32>() / n;
        LossTerms {
            lp: sum(|t| t.lp),
            lwp: sum(|t| t.lwp),
            ld: sum(|t| t.ld),
            ldh: sum(|t| t.ldh),
            total: sum(|t| t.total),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Device;

    fn scalar(t: Tensor<1>) -> f32 {
        t.into_data().try_to_vec::<f32>().unwrap()[0]
    }

    #[test]
    fn cell_labels_use_row_major_positions_and_the_dustbin() {
        let pts = [
            Vector2::new(3.0, 2.0),
            Vector2::new(8.4, 15.0),
            Vector2::new(-1.0, 3.0),
        ];
        let l = cell_labels(&pts, 16, 16, &mut Rng::new(1));
        // (3, 2) is cell 0, position 2 * 8 + 3; (8, 15) is cell (1, 1), position 7 * 8 + 0;
        // the point outside is ignored.
        assert_eq!(l, vec![19, DUSTBIN, DUSTBIN, 56]);
    }

    #[test]
    fn several_keypoints_in_a_cell_are_drawn_evenly() {
        let pts = [Vector2::new(1.0, 1.0), Vector2::new(5.0, 6.0)];
        let mut rng = Rng::new(3);
        let firsts = (0..2000)
            .filter(|_| cell_labels(&pts, 8, 8, &mut rng)[0] == 9)
            .count();
        assert!((850..1150).contains(&firsts), "{firsts}");
    }

    #[test]
    fn detector_loss_is_the_hand_computed_cross_entropy() {
        let device = Device::flex();
        // Two cells: logits 0 everywhere except channel 5 of cell 0 (logit 2) and the
        // dustbin of cell 1 (logit 1). Labels: cell 0 -> class 5, cell 1 -> class 0.
        let mut v = vec![0.0f32; 65 * 2];
        v[5 * 2] = 2.0;
        v[64 * 2 + 1] = 1.0;
        let semi = Tensor::<4>::from_data(TensorData::new(v, [1, 65, 1, 2]), &device);
        let loss = scalar(detector_loss(semi, &[vec![5, 0]]));
        let e = std::f64::consts::E;
        let cell0 = -(e * e / (64.0 + e * e)).ln();
        let cell1 = -(1.0 / (64.0 + e)).ln();
        let want = (cell0 + cell1) / 2.0;
        assert!((loss as f64 - want).abs() < 1e-5, "{loss} vs {want}");
        // Uniform logits give ln 65 for any label.
        let semi = Tensor::<4>::zeros([2, 65, 2, 3], &device);
        let loss = scalar(detector_loss(semi, &[vec![64; 6], vec![0, 1, 2, 3, 4, 5]]));
        assert!((loss - 65f32.ln()).abs() < 1e-5);
    }

    /// A descriptor map whose cell (y, x) holds basis vector `e[y * wc + x]` (D = cells).
    fn basis_map(hc: usize, wc: usize, device: &Device) -> Tensor<4> {
        let n = hc * wc;
        let mut v = vec![0.0f32; n * n];
        for c in 0..n {
            v[c * n + c] = 1.0;
        }
        Tensor::<4>::from_data(TensorData::new(v, [1, n, hc, wc]), device)
    }

    fn centre(cx: usize, cy: usize) -> Vector2<f64> {
        Vector2::new(8.0 * cx as f64 + 3.5, 8.0 * cy as f64 + 3.5)
    }

    #[test]
    fn descriptor_loss_is_the_hand_computed_hinge() {
        let device = Device::flex();
        let desc = basis_map(2, 2, &device);
        // Anchor at cell (0,0); positive at the same cell of the warped map (distance 0);
        // negatives at cells (1,0) and (0,1): orthonormal, squared distance 2 each.
        let pairs = DescriptorPairs {
            anchors: vec![centre(0, 0)],
            positives: vec![centre(0, 0)],
            negatives: vec![vec![centre(1, 0), centre(0, 1)]],
        };
        let loss = |z: f64, p: &DescriptorPairs| {
            scalar(descriptor_loss(
                desc.clone(),
                desc.clone(),
                std::slice::from_ref(p),
                &DescriptorLossParams {
                    margin: z,
                    max_pairs: 10,
                },
            ))
        };
        // max(0, z + 0 - 2).
        assert!(loss(1.0, &pairs).abs() < 1e-6);
        assert!((loss(3.0, &pairs) - 1.0).abs() < 1e-5);
        // A positive half-way between cells (0,0) and (1,0): the interpolated descriptor is
        // (e0 + e1) / 2, normalised to (e0 + e1) / sqrt 2, so L_dm = (1 - 1/sqrt2)² + 1/2
        // = 2 - sqrt 2. Negative at (1,1) only: L_dn = 2. With z = 2 the hinge is
        // 2 + (2 - sqrt 2) - 2 = 2 - sqrt 2; with z = 1 it is clipped to 0.
        let half = DescriptorPairs {
            anchors: vec![centre(0, 0)],
            positives: vec![Vector2::new(7.5, 3.5)],
            negatives: vec![vec![centre(1, 1)]],
        };
        let want = 2.0 - std::f64::consts::SQRT_2;
        let got = loss(2.0, &half) as f64;
        assert!((got - want).abs() < 1e-5, "{got} vs {want}");
        assert!(loss(1.0, &half).abs() < 1e-6);
    }

    #[test]
    fn images_without_pairs_do_not_count() {
        let device = Device::flex();
        let one = basis_map(2, 2, &device);
        let desc = Tensor::cat(vec![one.clone(), one], 0);
        let with = DescriptorPairs {
            anchors: vec![centre(0, 0)],
            positives: vec![centre(1, 1)],
            negatives: vec![vec![centre(0, 0)]],
        };
        // Anchor e0 vs positive e3 (distance 2) and negative e0 (distance 0): z + 2 - 0.
        let loss = descriptor_loss(
            desc.clone(),
            desc,
            &[with, DescriptorPairs::default()],
            &DescriptorLossParams {
                margin: 0.5,
                max_pairs: 4,
            },
        );
        assert!((scalar(loss) - 2.5).abs() < 1e-5);
    }

    #[test]
    fn the_hardest_negative_is_the_nearest_other_match() {
        let device = Device::flex();
        let desc = basis_map(2, 2, &device);
        // Warped map: cell (1,0) holds e0 too, so the match of the second pair (at cell (1,0))
        // has the first anchor's descriptor: distance 0, the hardest negative of pair 0.
        let mut v = vec![0.0f32; 16];
        for c in 0..4 {
            v[c * 4 + c] = 1.0;
        }
        v[1] = 1.0; // channel 0, cell 1
        v[5] = 0.0; // channel 1, cell 1
        let warped = Tensor::<4>::from_data(TensorData::new(v, [1, 4, 2, 2]), &device);
        let pairs = DescriptorPairs {
            anchors: vec![centre(0, 0), centre(1, 1)],
            positives: vec![centre(0, 0), centre(1, 0)],
            negatives: vec![vec![centre(0, 1)], vec![centre(0, 1)]],
        };
        let params = HardNegativeParams {
            margin: 1.0,
            max_pairs: 8,
            min_distance: 2.0,
            across_images: true,
        };
        let got = scalar(hardest_negative_loss(
            desc.clone(),
            warped.clone(),
            std::slice::from_ref(&pairs),
            &params,
        ));
        // Pair 0: dm 0, hardest 0 (match of pair 1 is e0): 1 + 0 - 0 = 1.
        // Pair 1: anchor e3, match e0: dm 2, the other match e0: distance 2: 1 + 2 - 2 = 1.
        assert!((got - 1.0).abs() < 1e-5, "{got}");
        // Matches closer than min_distance are not negatives: no row has one, the loss is 0.
        let near = HardNegativeParams {
            min_distance: 100.0,
            ..params
        };
        let got = scalar(hardest_negative_loss(
            desc,
            warped,
            std::slice::from_ref(&pairs),
            &near,
        ));
        assert!(got.abs() < 1e-6, "{got}");
    }

    #[test]
    fn hardest_negatives_come_from_other_images_when_asked() {
        let device = Device::flex();
        let one = basis_map(2, 2, &device);
        let desc = Tensor::cat(vec![one.clone(), one], 0);
        // One pair per image, both e0 -> e0: within an image there is no negative; across
        // images the other image's match is e0 (distance 0): 0.5 + 0 - 0 per anchor.
        let p = DescriptorPairs {
            anchors: vec![centre(0, 0)],
            positives: vec![centre(0, 0)],
            negatives: vec![vec![centre(1, 1)]],
        };
        let params = HardNegativeParams {
            margin: 0.5,
            max_pairs: 4,
            min_distance: 8.0,
            across_images: false,
        };
        let pairs = [p.clone(), p];
        let within = scalar(hardest_negative_loss(
            desc.clone(),
            desc.clone(),
            &pairs,
            &params,
        ));
        assert!(within.abs() < 1e-6, "{within}");
        let across = HardNegativeParams {
            across_images: true,
            ..params
        };
        let got = scalar(hardest_negative_loss(desc.clone(), desc, &pairs, &across));
        assert!((got - 0.5).abs() < 1e-5, "{got}");
    }

    #[test]
    fn neighbour_negatives_keep_their_distance_inside_the_image() {
        let mut rng = Rng::new(4);
        let p = DescriptorPairs::with_neighbour_negatives(
            vec![Vector2::new(5.0, 5.0); 50],
            (0..50).map(|i| Vector2::new(2.0 * i as f64, 3.0)).collect(),
            6,
            (8.0, 24.0),
            (100, 60),
            &mut rng,
        );
        for (pos, negs) in p.positives.iter().zip(&p.negatives) {
            assert_eq!(negs.len(), 6);
            for n in negs {
                assert!(n.x >= 0.0 && n.x <= 99.0 && n.y >= 0.0 && n.y <= 59.0);
                let d = (n - pos).norm();
                assert!(d <= 24.0 + 1e-9, "{d}");
                // Reflection keeps the distance unless the image is too small on that side.
                if pos.x >= 24.0 && pos.x <= 75.0 {
                    assert!(d >= 8.0 - 1e-9, "{d}");
                }
            }
        }
    }
}
