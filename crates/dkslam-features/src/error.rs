use std::path::PathBuf;

/// Errors of the features crate.
#[derive(Debug, thiserror::Error)]
pub enum FeatureError {
    /// The ONNX Runtime library could not be found or loaded.
    #[error("ONNX Runtime library: {0}")]
    Runtime(String),
    /// A model file or its manifest is missing or corrupt.
    #[error("model {path}: {message}")]
    Model {
        /// The model (or manifest) file, or `<embedded>`.
        path: PathBuf,
        /// What was wrong and what was expected.
        message: String,
    },
    /// Running the network failed or it returned unexpected outputs.
    #[error("inference: {0}")]
    Inference(String),
    /// A configuration value is out of range.
    #[error("invalid feature configuration: {field}: {message}")]
    Config {
        /// The field.
        field: &'static str,
        /// What was wrong.
        message: String,
    },
    /// An input image cannot be processed.
    #[error("image: {0}")]
    Image(String),
}

/// Result type of the features crate.
pub type Result<T> = std::result::Result<T, FeatureError>;
