//! Provisioning ONNX Runtime: the shared library comes from the PyPI `onnxruntime` wheel,
//! installed with pip into `target/onnxruntime` on first use (`dkslam_features::runtime::install`).

use std::path::{Path, PathBuf};

use anyhow::Result;
use dkslam_features::runtime::{find_onnxruntime, install, ORT_VERSION, PROVISIONED_DIR};

fn target_dir(root: &Path) -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root.join("target"), PathBuf::from)
}

/// Finds ONNX Runtime, installing it under the target folder if it is nowhere to be found.
pub fn ensure_onnxruntime(root: &Path) -> Result<PathBuf> {
    if let Ok(p) = find_onnxruntime() {
        return Ok(p);
    }
    let dest = target_dir(root).join(PROVISIONED_DIR);
    eprintln!(
        "installing ONNX Runtime {ORT_VERSION} into {} (python3 -m pip, once)",
        dest.display()
    );
    Ok(install(&dest)?)
}
