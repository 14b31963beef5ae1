//! Renders every graph under graphs/pvr/ and asserts each matches the original PVR's image
//! ("match" or "exact" by ../shared/reference/README.md). Skips, with a printed reason,
//! when the reference folder is absent.

use std::process::Command;

#[test]
fn every_conformance_scene_matches_pvr() {
    let o = Command::new(env!("CARGO_BIN_EXE_pvr-conformance")).output().expect("pvr-conformance runs");
    let out = String::from_utf8_lossy(&o.stdout);
    let err = String::from_utf8_lossy(&o.stderr);
    eprintln!("{err}{out}");
    assert!(o.status.success(), "some scene misses:\n{out}");
}
