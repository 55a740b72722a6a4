//! Provisioning ONNX Runtime: the shared library comes from the PyPI `onnxruntime` wheel,
//! installed with pip into `target/onnxruntime` on first use.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};
use dkslam_features::runtime::{find_onnxruntime, ORT_VERSION, PROVISIONED_DIR};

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
    let status = Command::new("python3")
        .args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--upgrade",
            "--target",
        ])
        .arg(&dest)
        .arg(format!("onnxruntime=={ORT_VERSION}"))
        .status()
        .context(
            "running python3 -m pip (python3 with pip is needed to fetch ONNX Runtime from PyPI)",
        )?;
    if !status.success() {
        bail!(
            "pip could not install onnxruntime=={ORT_VERSION} into {} ({status})",
            dest.display()
        );
    }
    let capi = dest.join("onnxruntime/capi");
    let lib = std::fs::read_dir(&capi)
        .with_context(|| format!("pip finished but {} is missing", capi.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("libonnxruntime.so"))
        })
        .max_by_key(|p| p.as_os_str().len())
        .with_context(|| format!("no libonnxruntime.so* in {}", capi.display()))?;
    Ok(lib)
}
