//! ONNX export of a trained network into the model contract of `dkslam-features` (input
//! `image`, outputs `semi` as logits and `desc`, the dkslam manifest in the metadata).
//!
//! The graph is written by `dkslam-features`' own builder from the same layer tables the burn
//! network is built from, with the trained weights and BatchNorm statistics, so the exported
//! file is exactly the contract that the extractor checks on load.

use dkslam_features::model::{build_model_with_weights, Manifest, ARCH_VERSION};

use crate::model::KeypointNet;

/// The ONNX bytes of `net` (`arch` must be the one it was built with), its manifest naming
/// `training_run`. Call it on the inference copy (`net.valid()`), so BatchNorm statistics are
/// up to date.
///
/// # Errors
/// When the network's layers do not match the architecture's graph.
pub fn export_onnx(
    net: &KeypointNet,
    arch: dkslam_features::model::Architecture,
    training_run: &str,
) -> Result<(Vec<u8>, Manifest), String> {
    let manifest = Manifest {
        architecture: arch,
        architecture_version: ARCH_VERSION,
        semi_is_logits: true,
        training_run: training_run.to_string(),
    };
    let layers = net.layers();
    let mut next = 0usize;
    let mut source = |shape: dkslam_features::model::LayerShape<'_>| {
        let layer = layers.get(next)?;
        next += 1;
        let w = layer.weights();
        (w.conv_weight.len() == shape.cout * shape.cin * shape.kernel * shape.kernel).then_some(w)
    };
    let (bytes, _) = build_model_with_weights(arch, &mut source, &manifest.entries())?;
    if next != layers.len() {
        return Err(format!(
            "the network has {} layers, the {} graph {next}",
            layers.len(),
            arch.name()
        ));
    }
    Ok((bytes, manifest))
}
