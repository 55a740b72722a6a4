//! The two architectures that share the model contract, as ONNX graphs with weights drawn from
//! a seed (He-normal convolutions, identity BatchNorm statistics). The trainer (`dkslam-maml`)
//! exports trained weights into the same graphs.
//!
//! - `superpoint-bn`: the paper's network. VGG encoder 64-64 | 64-64 | 128-128 | 128-128 (3x3
//!   convolutions, BatchNorm + ReLU after each, 2x2 max-pool between the blocks), detector head
//!   3x3 conv 256 + 1x1 conv 65, descriptor head 3x3 conv 256 + 1x1 conv 256, BatchNorm after
//!   every convolution.
//! - `lite`: designed for real time on a CPU. Three stride-2 3x3 convolutions 1->16->32->64 reach
//!   1/8 resolution (no max-pools), one more 3x3 conv 64->64, then the heads 3x3 conv 48 + 1x1
//!   conv 65 and 3x3 conv 64 + 1x1 conv 256, BatchNorm after every convolution: about 1.1 G
//!   multiply-adds for a 1226x370 image against 32 G for `superpoint-bn`. Measured before the
//!   choice: a first design with full-width blocks at 1/2 and 1/4 resolution (5.5 G) was far
//!   over the 40 ms target per KITTI pyramid on 2 threads (docs/benchmarks.md, section
//!   "Keypoints: how `lite` was chosen").
//!
//! Both take `image` `[1, 1, H, W]` (H, W multiples of 8) and return `semi` `[1, 65, H/8, W/8]`
//! (logits) and `desc` `[1, 256, H/8, W/8]` (raw, normalised downstream).

use super::onnx::{Attr, Dim, Graph};

/// The architectures of the model contract.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Architecture {
    /// The paper's SuperPoint with BatchNorm.
    SuperPointBn,
    /// The CPU real-time network.
    Lite,
}

/// Version of the architecture definitions (bump when a layer changes).
pub const ARCH_VERSION: u32 = 1;

impl Architecture {
    /// The name in manifests and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Architecture::SuperPointBn => "superpoint-bn",
            Architecture::Lite => "lite",
        }
    }

    /// Parses a name.
    pub fn from_name(s: &str) -> Option<Self> {
        match s {
            "superpoint-bn" => Some(Self::SuperPointBn),
            "lite" => Some(Self::Lite),
            _ => None,
        }
    }

    /// The encoder's 3x3 convolutions: `(name, in, out, stride, max-pool after)`; each is
    /// followed by BatchNorm and ReLU.
    pub fn encoder(self) -> &'static [(&'static str, usize, usize, usize, bool)] {
        match self {
            Architecture::SuperPointBn => &[
                ("conv1a", 1, 64, 1, false),
                ("conv1b", 64, 64, 1, true),
                ("conv2a", 64, 64, 1, false),
                ("conv2b", 64, 64, 1, true),
                ("conv3a", 64, 128, 1, false),
                ("conv3b", 128, 128, 1, true),
                ("conv4a", 128, 128, 1, false),
                ("conv4b", 128, 128, 1, false),
            ],
            Architecture::Lite => &[
                ("stem", 1, 16, 2, false),
                ("conv1", 16, 32, 2, false),
                ("conv2", 32, 64, 2, false),
                ("conv3", 64, 64, 1, false),
            ],
        }
    }

    /// Widths of the detector and descriptor heads' 3x3 convolutions.
    pub fn head_widths(self) -> (usize, usize) {
        match self {
            Architecture::SuperPointBn => (256, 256),
            Architecture::Lite => (48, 64),
        }
    }
}

/// SplitMix64 for reproducible weights, with the normal draw the weights were made with.
struct Rng(dkslam_base::rng::SplitMix64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0.next_u64()
    }

    fn normal(&mut self) -> f32 {
        let u1 = ((self.next() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
        let u2 = (self.next() >> 11) as f64 / (1u64 << 53) as f64;
        ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
    }
}

/// BatchNorm epsilon.
const BN_EPSILON: f32 = 1e-5;

/// The weights of one convolution + BatchNorm layer, as the ONNX graph stores them.
#[derive(Clone, Debug, PartialEq)]
pub struct LayerWeights {
    /// Convolution kernel, `[cout, cin, k, k]` row-major.
    pub conv_weight: Vec<f32>,
    /// Convolution bias, `cout` values.
    pub conv_bias: Vec<f32>,
    /// BatchNorm scale (gamma).
    pub bn_scale: Vec<f32>,
    /// BatchNorm shift (beta).
    pub bn_bias: Vec<f32>,
    /// BatchNorm running mean.
    pub bn_mean: Vec<f32>,
    /// BatchNorm running variance.
    pub bn_var: Vec<f32>,
}

/// The shape of one layer: name, input and output channels, kernel side.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LayerShape<'a> {
    /// The layer's name in the graph (`conv1a`, ..., `convPa`, `convPb`, `convDa`, `convDb`).
    pub name: &'a str,
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Kernel side.
    pub kernel: usize,
}

/// Where the builder takes weights from.
enum Weights<'a> {
    Random(Rng),
    Given(&'a mut dyn FnMut(LayerShape<'_>) -> Option<LayerWeights>),
}

struct Builder<'a> {
    g: Graph,
    weights: Weights<'a>,
    error: Option<String>,
}

impl Builder<'_> {
    /// conv (+ BatchNorm) (+ ReLU): returns the output name.
    #[allow(clippy::too_many_arguments)] // one layer's full description, read at the call sites
    fn conv_bn(
        &mut self,
        name: &str,
        x: &str,
        cin: usize,
        cout: usize,
        k: usize,
        stride: usize,
        relu: bool,
    ) -> String {
        let lw = match &mut self.weights {
            Weights::Random(rng) => {
                let std = (2.0 / (cin * k * k) as f32).sqrt();
                LayerWeights {
                    conv_weight: (0..cout * cin * k * k)
                        .map(|_| rng.normal() * std)
                        .collect(),
                    conv_bias: vec![0.0; cout],
                    bn_scale: vec![1.0; cout],
                    bn_bias: vec![0.0; cout],
                    bn_mean: vec![0.0; cout],
                    bn_var: vec![1.0; cout],
                }
            }
            Weights::Given(f) => {
                let shape = LayerShape {
                    name,
                    cin,
                    cout,
                    kernel: k,
                };
                let lw = f(shape);
                let ok = lw.as_ref().is_some_and(|w| {
                    w.conv_weight.len() == cout * cin * k * k
                        && [&w.conv_bias, &w.bn_scale, &w.bn_bias, &w.bn_mean, &w.bn_var]
                            .iter()
                            .all(|v| v.len() == cout)
                });
                if !ok && self.error.is_none() {
                    self.error = Some(format!(
                        "layer {name}: no weights, or weights of the wrong size for \
                         {cout}x{cin}x{k}x{k}"
                    ));
                }
                lw.filter(|_| ok).unwrap_or(LayerWeights {
                    conv_weight: vec![0.0; cout * cin * k * k],
                    conv_bias: vec![0.0; cout],
                    bn_scale: vec![1.0; cout],
                    bn_bias: vec![0.0; cout],
                    bn_mean: vec![0.0; cout],
                    bn_var: vec![1.0; cout],
                })
            }
        };
        let (w, b) = (&lw.conv_weight, &lw.conv_bias);
        let (wn, bn) = (format!("{name}.weight"), format!("{name}.bias"));
        self.g
            .initializer(&wn, &[cout as i64, cin as i64, k as i64, k as i64], w);
        self.g.initializer(&bn, &[cout as i64], b);
        let pad = (k / 2) as i64;
        let conv_out = format!("{name}.conv");
        self.g.node(
            "Conv",
            &format!("{name}/Conv"),
            &[x, &wn, &bn],
            &[&conv_out],
            &[
                Attr::Ints("kernel_shape", vec![k as i64, k as i64]),
                Attr::Ints("pads", vec![pad, pad, pad, pad]),
                Attr::Ints("strides", vec![stride as i64, stride as i64]),
            ],
        );
        let names = ["scale", "bias", "mean", "var"].map(|p| format!("{name}.bn.{p}"));
        self.g.initializer(&names[0], &[cout as i64], &lw.bn_scale);
        self.g.initializer(&names[1], &[cout as i64], &lw.bn_bias);
        self.g.initializer(&names[2], &[cout as i64], &lw.bn_mean);
        self.g.initializer(&names[3], &[cout as i64], &lw.bn_var);
        let bn_out = format!("{name}.bn");
        self.g.node(
            "BatchNormalization",
            &format!("{name}/BatchNormalization"),
            &[&conv_out, &names[0], &names[1], &names[2], &names[3]],
            &[&bn_out],
            &[Attr::Float("epsilon", BN_EPSILON)],
        );
        if relu {
            let r = format!("{name}.relu");
            self.g
                .node("Relu", &format!("{name}/Relu"), &[&bn_out], &[&r], &[]);
            r
        } else {
            bn_out
        }
    }
}

/// A model of `arch` with weights from `seed`, with `metadata` added to the manifest keys.
/// Returns the ONNX bytes and the number of weights.
pub fn build_model(
    arch: Architecture,
    seed: u64,
    metadata: &[(String, String)],
) -> (Vec<u8>, usize) {
    let mut b = Builder {
        g: Graph::default(),
        weights: Weights::Random(Rng(dkslam_base::rng::SplitMix64::new(
            seed ^ 0x005E_ED0F_D0C5,
        ))),
        error: None,
    };
    build_inner(&mut b, arch, metadata)
}

/// A model of `arch` whose layers take their weights from `weights` (called once per layer,
/// in graph order, with the layer's name and shape), with `metadata` added to the manifest
/// keys. This is how a trainer exports its weights into the model contract.
///
/// # Errors
/// The first layer for which `weights` gives nothing or weights of the wrong size.
pub fn build_model_with_weights(
    arch: Architecture,
    weights: &mut dyn FnMut(LayerShape<'_>) -> Option<LayerWeights>,
    metadata: &[(String, String)],
) -> Result<(Vec<u8>, usize), String> {
    let mut b = Builder {
        g: Graph::default(),
        weights: Weights::Given(weights),
        error: None,
    };
    let out = build_inner(&mut b, arch, metadata);
    match b.error {
        Some(e) => Err(e),
        None => Ok(out),
    }
}

fn build_inner(
    b: &mut Builder<'_>,
    arch: Architecture,
    metadata: &[(String, String)],
) -> (Vec<u8>, usize) {
    let h = Dim::Dynamic("height");
    let w = Dim::Dynamic("width");
    let hc = Dim::Dynamic("height_div_8");
    let wc = Dim::Dynamic("width_div_8");
    b.g.input("image", &[Dim::Fixed(1), Dim::Fixed(1), h, w]);
    let mut x = "image".to_string();
    for &(name, cin, cout, stride, pool) in arch.encoder() {
        x = b.conv_bn(name, &x, cin, cout, 3, stride, true);
        if pool {
            let p = format!("{name}.pool");
            b.g.node(
                "MaxPool",
                &format!("{name}/MaxPool"),
                &[&x],
                &[&p],
                &[
                    Attr::Ints("kernel_shape", vec![2, 2]),
                    Attr::Ints("strides", vec![2, 2]),
                ],
            );
            x = p;
        }
    }
    let cenc = arch.encoder().last().map_or(128, |l| l.2);
    let (det_w, desc_w) = arch.head_widths();
    let pa = b.conv_bn("convPa", &x, cenc, det_w, 3, 1, true);
    let semi = b.conv_bn("convPb", &pa, det_w, 65, 1, 1, false);
    let da = b.conv_bn("convDa", &x, cenc, desc_w, 3, 1, true);
    let desc = b.conv_bn("convDb", &da, desc_w, 256, 1, 1, false);
    b.g.node("Identity", "semi/Identity", &[&semi], &["semi"], &[]);
    b.g.node("Identity", "desc/Identity", &[&desc], &["desc"], &[]);
    b.g.output(
        "semi",
        &[Dim::Fixed(1), Dim::Fixed(65), hc.clone(), wc.clone()],
    );
    b.g.output("desc", &[Dim::Fixed(1), Dim::Fixed(256), hc, wc]);
    let params = b.g.parameters();
    (b.g.to_model(arch.name(), metadata), params)
}
