//! The keypoint networks in burn, built from the same layer tables as the ONNX graphs of
//! `dkslam_features::model::arch`, so that the trained weights export into the model contract.

use burn::module::{Module, ModuleMapper, Param, ParamId};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};
use dkslam_features::model::{Architecture, LayerWeights};

/// `t` marked for gradients where its device records them.
fn trainable<const D: usize>(t: Tensor<D>) -> Tensor<D> {
    if t.device().is_autodiff() {
        t.require_grad()
    } else {
        t
    }
}

/// A 3x3 or 1x1 convolution with BatchNorm, an optional ReLU and an optional 2x2 max-pool.
#[derive(Module, Debug)]
pub struct ConvBn {
    conv: Conv2d,
    bn: BatchNorm,
    #[module(skip)]
    relu: bool,
    #[module(skip)]
    pool: bool,
}

impl ConvBn {
    fn new(
        channels: [usize; 2],
        kernel: usize,
        stride: usize,
        relu: bool,
        pool: bool,
        device: &Device,
    ) -> Self {
        let p = kernel / 2;
        Self {
            conv: Conv2dConfig::new(channels, [kernel, kernel])
                .with_stride([stride, stride])
                .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
                .init(device),
            bn: BatchNormConfig::new(channels[1]).init(device),
            relu,
            pool,
        }
    }

    /// The layer's weights as the ONNX graph stores them (BatchNorm with its running
    /// statistics as of now).
    pub fn weights(&self) -> LayerWeights {
        let v1 = |t: Tensor<1>| t.into_data().try_to_vec::<f32>().unwrap_or_default();
        let cout = self.conv.weight.val().dims()[0];
        LayerWeights {
            conv_weight: self
                .conv
                .weight
                .val()
                .into_data()
                .try_to_vec::<f32>()
                .unwrap_or_default(),
            conv_bias: self
                .conv
                .bias
                .as_ref()
                .map_or(vec![0.0; cout], |b| v1(b.val())),
            bn_scale: v1(self.bn.gamma.val()),
            bn_bias: v1(self.bn.beta.val()),
            bn_mean: v1(self.bn.running_mean.value()),
            bn_var: v1(self.bn.running_var.value()),
        }
    }

    fn forward(&self, x: Tensor<4>, pool: &MaxPool2d) -> Tensor<4> {
        let mut x = self.bn.forward(self.conv.forward(x));
        if self.relu {
            x = relu(x);
        }
        if self.pool {
            x = pool.forward(x);
        }
        x
    }
}

/// A SuperPoint-like network: shared encoder, detector head (`semi`, 65 logits per 8x8 cell)
/// and descriptor head (`desc`, 256 values per cell).
#[derive(Module, Debug)]
pub struct KeypointNet {
    encoder: Vec<ConvBn>,
    det_a: ConvBn,
    det_b: ConvBn,
    desc_a: ConvBn,
    desc_b: ConvBn,
    pool: MaxPool2d,
}

impl KeypointNet {
    /// A network of `arch` with burn's default initialisation on `device`.
    pub fn new(arch: Architecture, device: &Device) -> Self {
        let enc = arch.encoder();
        let c = enc.last().map_or(128, |l| l.2);
        let (det, desc) = arch.head_widths();
        Self {
            encoder: enc
                .iter()
                .map(|&(_, cin, cout, stride, pool)| {
                    ConvBn::new([cin, cout], 3, stride, true, pool, device)
                })
                .collect(),
            det_a: ConvBn::new([c, det], 3, 1, true, false, device),
            det_b: ConvBn::new([det, 65], 1, 1, false, false, device),
            desc_a: ConvBn::new([c, desc], 3, 1, true, false, device),
            desc_b: ConvBn::new([desc, 256], 1, 1, false, false, device),
            pool: MaxPool2dConfig::new([2, 2]).with_strides([2, 2]).init(),
        }
    }

    /// The same network with the detector's dustbin logit biased so that a cell holds no
    /// keypoint with probability `p` at the start of training (the other 64 classes share the
    /// rest). With BatchNorm on the logits the class prior can only be learnt through the
    /// BatchNorm shift, one learning-rate-sized step at a time; starting from the prior saves
    /// the first thousands of steps.
    pub fn with_dustbin_prior(mut self, p: f64) -> Self {
        let beta = &self.det_b.bn.beta;
        let device = beta.val().device();
        let n = beta.val().dims()[0];
        let p = p.clamp(1e-6, 1.0 - 1e-6);
        let mut v = vec![0.0f32; n];
        if let Some(last) = v.last_mut() {
            *last = ((n - 1) as f64 * p / (1.0 - p)).ln() as f32;
        }
        let id = beta.id;
        self.det_b.bn.beta = Param::initialized(
            id,
            trainable(Tensor::<1>::from_data(
                burn::tensor::TensorData::new(v, [n]),
                &device,
            )),
        );
        self
    }

    /// The convolution layers in the order of the ONNX graph (encoder, `convPa`, `convPb`,
    /// `convDa`, `convDb`).
    pub fn layers(&self) -> Vec<&ConvBn> {
        let mut v: Vec<&ConvBn> = self.encoder.iter().collect();
        v.extend([&self.det_a, &self.det_b, &self.desc_a, &self.desc_b]);
        v
    }

    /// The same network with its convolution weights drawn from `seed` (He normal:
    /// `N(0, 2 / fan_in)`) and zero convolution biases; BatchNorm starts at scale 1, shift 0.
    /// This makes training runs reproducible without burn's process-wide generator (which
    /// concurrent users would disturb).
    pub fn with_seeded_init(self, seed: u64) -> Self {
        struct Init {
            rng: crate::rng::Rng,
            path: Vec<String>,
        }
        impl ModuleMapper for Init {
            fn enter_module(&mut self, name: &str, _container: &str) {
                self.path.push(name.to_string());
            }
            fn exit_module(&mut self, _name: &str, _container: &str) {
                self.path.pop();
            }
            fn map_float<const D: usize>(&mut self, p: Param<Tensor<D>>) -> Param<Tensor<D>> {
                let n = self.path.len();
                let (parent, field) = match n {
                    0 => ("", ""),
                    1 => ("", self.path[0].as_str()),
                    _ => (self.path[n - 2].as_str(), self.path[n - 1].as_str()),
                };
                if parent != "conv" {
                    return p;
                }
                let value = p.val();
                let dims = value.dims();
                let device = value.device();
                let count: usize = dims.iter().product();
                let data = match field {
                    "weight" if D == 4 => {
                        let fan_in = (dims[1] * dims[2] * dims[3]).max(1) as f64;
                        let std = (2.0 / fan_in).sqrt();
                        (0..count)
                            .map(|_| (self.rng.normal() * std) as f32)
                            .collect()
                    }
                    "bias" => vec![0.0f32; count],
                    _ => return p,
                };
                let t = Tensor::<D>::from_data(
                    burn::tensor::TensorData::new(data, dims.to_vec()),
                    &device,
                );
                Param::initialized(p.id, trainable(t))
            }
        }
        self.map(&mut Init {
            rng: crate::rng::Rng::new(seed ^ 0x1417),
            path: Vec::new(),
        })
    }

    /// The same network with parameter ids numbered in visiting order (1, 2, ...), so that two
    /// networks of one architecture have the same ids: optimiser state saved by one run
    /// applies to the network of a resumed run.
    pub fn with_stable_ids(self) -> Self {
        struct Renumber(u64);
        impl ModuleMapper for Renumber {
            fn map_float<const D: usize>(&mut self, mut p: Param<Tensor<D>>) -> Param<Tensor<D>> {
                self.0 += 1;
                p.id = ParamId::from(self.0);
                p
            }
        }
        self.map(&mut Renumber(0))
    }

    /// `image` `[B, 1, H, W]` in [0, 1] (H, W multiples of 8) to `(semi [B, 65, H/8, W/8],
    /// desc [B, 256, H/8, W/8])`.
    pub fn forward(&self, image: Tensor<4>) -> (Tensor<4>, Tensor<4>) {
        let mut x = image;
        for b in &self.encoder {
            x = b.forward(x, &self.pool);
        }
        let semi = self
            .det_b
            .forward(self.det_a.forward(x.clone(), &self.pool), &self.pool);
        let desc = self
            .desc_b
            .forward(self.desc_a.forward(x, &self.pool), &self.pool);
        (semi, desc)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;
    use dkslam_features::model::build_model;

    #[test]
    fn seeded_initialisation_is_reproducible() {
        let device = Device::flex();
        let a = KeypointNet::new(Architecture::Lite, &device).with_seeded_init(4);
        let b = KeypointNet::new(Architecture::Lite, &device).with_seeded_init(4);
        let c = KeypointNet::new(Architecture::Lite, &device).with_seeded_init(5);
        let w = |n: &KeypointNet| n.layers()[1].weights();
        assert_eq!(w(&a), w(&b));
        assert_ne!(w(&a).conv_weight, w(&c).conv_weight);
        let l = w(&a);
        assert!(l.conv_bias.iter().all(|&v| v == 0.0));
        // He normal: variance 2 / fan_in (16 input channels, 3x3).
        let var = l.conv_weight.iter().map(|v| v * v).sum::<f32>() / l.conv_weight.len() as f32;
        assert!((var / (2.0 / 144.0) - 1.0).abs() < 0.1, "{var}");
    }

    #[test]
    fn burn_and_onnx_networks_have_the_same_layers() {
        let device = Device::flex();
        for arch in [Architecture::Lite, Architecture::SuperPointBn] {
            let net = KeypointNet::new(arch, &device);
            // Both count the convolution weights and biases and BatchNorm's scale, bias, running
            // mean and running variance.
            let (_, onnx_params) = build_model(arch, 1, &[]);
            assert_eq!(net.num_params(), onnx_params, "{}", arch.name());
        }
        let net = KeypointNet::new(Architecture::Lite, &device);
        let (semi, desc) = net.forward(Tensor::<4>::random(
            [2, 1, 48, 64],
            Distribution::Uniform(0.0, 1.0),
            &device,
        ));
        assert_eq!(semi.dims(), [2, 65, 6, 8]);
        assert_eq!(desc.dims(), [2, 256, 6, 8]);
    }
}
