//! The keypoint networks in burn, built from the same layer tables as the ONNX graphs of
//! `dkslam_features::model::arch`, so that the trained weights export into the model contract.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};
use dkslam_features::model::Architecture;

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
