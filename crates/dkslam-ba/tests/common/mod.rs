//! Helpers shared by the integration tests.

use std::path::{Path, PathBuf};

/// `../shared/data`, or `None` (said on stderr) when this checkout has no shared folder.
pub fn shared_data() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    if p.is_dir() {
        Some(p)
    } else {
        eprintln!("../shared/data is absent: this test checks nothing without it");
        None
    }
}
