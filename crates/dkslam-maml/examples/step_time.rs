//! Training step time of both architectures on burn's flex CPU backend: batch 8, forward +
//! backward + Adam, at 1x120x160 and 1x240x320 (the sizes issue 5 asks to measure before
//! choosing). Run: `cargo run --release -p dkslam-maml --example step_time`.

use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::activation::log_softmax;
use burn::tensor::{Device, Distribution, Tensor};
use dkslam_features::model::Architecture;
use dkslam_maml::model::KeypointNet;

/// Timed steps after one warm-up step.
const STEPS: usize = 3;

fn main() {
    let device = Device::flex().autodiff();
    for arch in [Architecture::Lite, Architecture::SuperPointBn] {
        for (h, w) in [(120usize, 160usize), (240, 320)] {
            let mut model = KeypointNet::new(arch, &device);
            let mut optim = AdamConfig::new().init();
            let mut total = 0.0;
            for step in 0..=STEPS {
                let x = Tensor::<4>::random([8, 1, h, w], Distribution::Uniform(0.0, 1.0), &device);
                let start = Instant::now();
                let (semi, desc) = model.forward(x);
                // A stand-in with the loss's shape of work: a log-softmax over the 65 channels
                // and a term on every descriptor value.
                let loss = -log_softmax(semi, 1).mean() + desc.powf_scalar(2.0).mean();
                let grads = GradientsParams::from_grads(loss.backward(), &model);
                model = optim.step(1e-3, model, grads);
                // Touch the updated module before stopping the clock.
                let _ = model.num_params();
                if step > 0 {
                    total += start.elapsed().as_secs_f64();
                }
            }
            println!(
                "{} batch 8 x 1x{h}x{w}: {:.3} s per step (mean of {STEPS})",
                arch.name(),
                total / STEPS as f64
            );
        }
    }
}
