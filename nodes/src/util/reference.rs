//! Locating `../shared/reference` (or `$PVR_REFERENCE_DIR`) for tests that compare with
//! the original PVR. Tests skip, with a printed reason, when it is absent.

use std::path::PathBuf;

pub fn reference_dir() -> Option<PathBuf> {
    if let Some(d) = std::env::var_os("PVR_REFERENCE_DIR") {
        let p = PathBuf::from(d);
        return p.is_dir().then_some(p);
    }
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/reference");
    p.is_dir().then_some(p)
}

/// The reference folder, or `None` after printing why the calling test skips.
pub fn reference_or_skip(test: &str) -> Option<PathBuf> {
    let d = reference_dir();
    if d.is_none() {
        eprintln!("SKIP {test}: ../shared/reference not found (set PVR_REFERENCE_DIR)");
    }
    d
}
