//! Locates the project's `../shared/data` folder for tests and benchmarks; returns `None`, with
//! the path it looked at said on stderr, when the folder is absent.
//!
//! The folder lies next to the checkout (`<workspace root>/../shared/data`) and holds the real
//! dataset snippets, calibration files and reference outputs that are too large for the
//! repository. A checkout may lack it: tests that need it then pass without checking anything and
//! say so. On CI (the environment variable `CI` set) the data must be there, and its absence
//! fails the test.
//!
//! ```no_run
//! use dkslam_data::testdata;
//!
//! // In a test: skip (and say so) when the snippet is absent, fail on CI.
//! let Some(seq_dir) = testdata::shared_data_at("kitti/06-first51") else { return };
//! # let _ = seq_dir;
//! // In a benchmark with a fallback: no message, no panic.
//! match testdata::locate("kitti/06-first51/image_0/000000.png") {
//!     Ok(image) => println!("real frame {}", image.display()),
//!     Err(looked_at) => println!("{} is absent, rendering one", looked_at.display()),
//! }
//! ```

use std::path::{Path, PathBuf};

/// The environment variable that makes absent shared data an error (set on CI).
pub const CI_VAR: &str = "CI";

/// Where the shared folder is expected, whether or not it exists: `shared/data` in the folder
/// that holds the workspace root.
pub fn shared_data_path() -> PathBuf {
    // This crate is `<root>/crates/dkslam-data`, so `<root>/..` is three levels up.
    let manifest_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    match manifest_dir.ancestors().nth(3) {
        Some(beside_root) => beside_root.join("shared/data"),
        None => manifest_dir.join("../../../shared/data"),
    }
}

/// `relative` inside the shared folder (`""` for the folder itself): `Ok(path)` when it exists,
/// otherwise `Err` with the path it looked at. It neither prints nor panics, for callers that
/// have a fallback (benchmarks, examples).
///
/// # Errors
/// The path looked at, when nothing exists there.
pub fn locate(relative: impl AsRef<Path>) -> Result<PathBuf, PathBuf> {
    let path = shared_data_path().join(relative);
    if path.exists() {
        Ok(path)
    } else {
        Err(path)
    }
}

/// The shared folder, or `None` when it is absent (see [`shared_data_at`]).
///
/// # Panics
/// When the folder is absent and [`CI_VAR`] is set.
pub fn shared_data() -> Option<PathBuf> {
    shared_data_at("")
}

/// `relative` inside the shared folder, for a test that needs it: `Some(path)` when it exists;
/// otherwise `None`, after saying on stderr which path was looked at, so that the test can
/// return early and pass.
///
/// # Panics
/// When the path is absent and [`CI_VAR`] is set: on CI the shared data must be there.
pub fn shared_data_at(relative: impl AsRef<Path>) -> Option<PathBuf> {
    match locate(relative) {
        Ok(path) => Some(path),
        Err(looked_at) => {
            if std::env::var_os(CI_VAR).is_some() {
                panic!(
                    "shared test data not found at {} (required when {CI_VAR} is set)",
                    looked_at.display()
                );
            }
            eprintln!(
                "skipping: shared test data not found at {} (set {CI_VAR}=1 to make this an error)",
                looked_at.display()
            );
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_path_lies_beside_the_workspace_root() {
        let path = shared_data_path();
        assert!(path.ends_with("shared/data"), "{}", path.display());
        // `<root>/../shared/data`: two levels up is the folder that holds the workspace root.
        let root = Path::new(env!("CARGO_MANIFEST_DIR"))
            .ancestors()
            .nth(2)
            .unwrap();
        let beside_root = path.parent().and_then(Path::parent).unwrap();
        let root_name = root.file_name().unwrap();
        assert!(beside_root.join(root_name).join("Cargo.toml").is_file());
    }

    #[test]
    fn an_absent_path_is_reported_with_where_it_was_looked_for() {
        let missing = "no-such-folder/for-dkslam-testdata";
        let looked_at = locate(missing).unwrap_err();
        assert!(looked_at.ends_with(missing), "{}", looked_at.display());
        if std::env::var_os(CI_VAR).is_none() {
            assert_eq!(shared_data_at(missing), None);
        }
    }
}
