use std::path::PathBuf;

/// Errors of the data crate. Every variant that comes from a file names it.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// A file or directory could not be read or written.
    #[error(transparent)]
    Io(#[from] dkslam_base::fs::FileError),
    /// A calibration file could not be read (the readers of [`calib`](crate::calib)).
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A line of a text file is malformed.
    #[error("{path}:{line}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number (0 when the problem is not tied to a line).
        line: usize,
        /// What was wrong and what was expected.
        message: String,
    },
    /// A required file of a dataset layout is missing.
    #[error("{path}: missing ({what})")]
    Missing {
        /// The path that was expected.
        path: PathBuf,
        /// What it should have held.
        what: String,
    },
    /// An image could not be decoded.
    #[error("{path}: cannot decode image: {message}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// The decoder's message.
        message: String,
    },
    /// Two inputs that must agree do not (lengths, frames, timestamps).
    #[error("{0}")]
    Mismatch(String),
    /// The input is valid but cannot be evaluated (too short, no association, ...).
    #[error("{0}")]
    Invalid(String),
    /// A geometric computation failed.
    #[error(transparent)]
    Geom(#[from] dkslam_geom::GeomError),
}

/// Result type of the data crate.
pub type Result<T> = std::result::Result<T, DataError>;

impl DataError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io(dkslam_base::fs::FileError::new(path, source))
    }

    pub(crate) fn parse(path: impl Into<PathBuf>, line: usize, message: impl Into<String>) -> Self {
        Self::Parse {
            path: path.into(),
            line,
            message: message.into(),
        }
    }
}
