//! What the scene tools (pvr-conformance, pvr-bench) share: the repository root and the
//! list of PVR regression-scene graphs under graphs/pvr/.

use std::path::PathBuf;

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `(category/scene, graph path)` for every graph under graphs/pvr/ whose name contains
/// one of `filter` (all when empty), sorted.
pub fn graphs(filter: &[String]) -> Vec<(String, PathBuf)> {
    let mut out = Vec::new();
    let root = repo().join("graphs/pvr");
    for cat in std::fs::read_dir(&root).into_iter().flatten().flatten() {
        for g in std::fs::read_dir(cat.path()).into_iter().flatten().flatten() {
            let p = g.path();
            if p.extension().is_some_and(|e| e == "json") {
                let scene = format!(
                    "{}/{}",
                    cat.file_name().to_string_lossy(),
                    p.file_stem().unwrap_or_default().to_string_lossy()
                );
                if filter.is_empty() || filter.iter().any(|f| scene.contains(f.as_str())) {
                    out.push((scene, p));
                }
            }
        }
    }
    out.sort();
    out
}
