//! File errors that name their file, reads that give them, and atomic writes.

use std::io::Write as _;
use std::path::{Path, PathBuf};

/// An I/O error on a named file: the file (for [`write_atomic`], the temporary file or the
/// target, whichever failed) and why. Displayed as `PATH: REASON`. The crates' error types
/// carry it as their `Io` variant.
#[derive(Debug)]
pub struct FileError {
    /// The file.
    pub path: PathBuf,
    /// The I/O error.
    pub source: std::io::Error,
}

impl FileError {
    /// The error `source` on `path`.
    pub fn new(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self {
            path: path.into(),
            source,
        }
    }
}

/// A file that was read but whose content is not valid (wrong magic or version, truncated,
/// corrupt): the file and what was wrong. Displayed as `PATH: MESSAGE`. The crates with file
/// formats carry it as their `Format` variant.
#[derive(Debug)]
pub struct FormatError {
    /// The file.
    pub path: PathBuf,
    /// What was wrong (where the format has offsets, with the byte offset).
    pub message: String,
}

impl FormatError {
    /// The error `message` about `path`.
    pub fn new(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Self {
            path: path.into(),
            message: message.into(),
        }
    }
}

impl std::fmt::Display for FormatError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.path.display(), self.message)
    }
}

impl std::error::Error for FormatError {}

/// Reads the whole file.
///
/// # Errors
/// [`FileError`] naming `path`.
pub fn read(path: &Path) -> Result<Vec<u8>, FileError> {
    std::fs::read(path).map_err(|e| FileError::new(path, e))
}

/// Reads the whole file as UTF-8 text.
///
/// # Errors
/// [`FileError`] naming `path` (also when the file is not UTF-8).
pub fn read_to_string(path: &Path) -> Result<String, FileError> {
    std::fs::read_to_string(path).map_err(|e| FileError::new(path, e))
}

impl std::fmt::Display for FileError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.path.display(), self.source)
    }
}

impl std::error::Error for FileError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        Some(&self.source)
    }
}

/// Writes `bytes` to `path` atomically: into the hidden sibling `.NAME.tmp`, synced to disk,
/// then renamed over `path` (and the folder synced where the platform allows), so that a
/// crash leaves either the old file or the new one. The temporary file is removed when a step
/// fails. The folder must exist.
///
/// # Errors
/// [`FileError`] naming the temporary file or the target.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), FileError> {
    let err = |p: &Path, source| FileError::new(p, source);
    let name = path
        .file_name()
        .ok_or_else(|| err(path, std::io::Error::other("not a file path")))?;
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(".tmp");
    let tmp = path.with_file_name(tmp_name);
    let written = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(err(&tmp, e));
    }
    if let Err(e) = std::fs::rename(&tmp, path) {
        let _ = std::fs::remove_file(&tmp);
        return Err(err(path, e));
    }
    // Make the rename itself durable; not every platform can open a directory.
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_write_replaces_the_file_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.bin");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("out.bin")]);
    }

    #[test]
    fn a_failed_write_names_the_file_and_keeps_the_old_one() {
        let dir = tempfile::tempdir().unwrap();
        let e = write_atomic(&dir.path().join("missing/out.bin"), b"x").unwrap_err();
        assert!(e.to_string().contains(".out.bin.tmp"), "{e}");
        // A folder in the target's place: the rename fails, the folder stays, no temporary.
        let p = dir.path().join("taken");
        std::fs::create_dir(&p).unwrap();
        std::fs::write(p.join("keep"), b"k").unwrap();
        let e = write_atomic(&p, b"x").unwrap_err();
        assert!(e.to_string().contains("taken"), "{e}");
        assert!(p.join("keep").is_file());
        assert!(!dir.path().join(".taken.tmp").exists());
    }
}
