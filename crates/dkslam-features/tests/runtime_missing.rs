//! Without the ONNX Runtime library the extractor says what to run (own test binary, because
//! the library is loaded once per process).

use dkslam_features::model::{random_model, Architecture};
use dkslam_features::{ExtractorConfig, ModelSource, NetworkExtractor};

#[test]
fn a_missing_runtime_library_gives_a_clear_error() {
    // This test binary has a single test, so no other thread reads the environment meanwhile.
    std::env::set_var("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so.1.32.0");
    let (bytes, _) = random_model(Architecture::Lite, 1);
    let err = NetworkExtractor::new(
        &ModelSource::Bytes("lite".into(), bytes),
        ExtractorConfig::default(),
    )
    .err()
    .map(|e| e.to_string())
    .unwrap_or_default();
    assert!(
        err.contains("ORT_DYLIB_PATH=/nonexistent/libonnxruntime.so.1.32.0 does not name a file"),
        "{err}"
    );
    assert!(err.contains("cargo xtask setup-ort"), "{err}");
}
