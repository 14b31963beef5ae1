//! Shared helpers for the CLI tests: run the binary on graph files in temporary folders.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_pvr-graph")
}

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

pub fn reference_dir() -> Option<PathBuf> {
    if let Some(d) = std::env::var_os("PVR_REFERENCE_DIR") {
        return Some(PathBuf::from(d)).filter(|p| p.is_dir());
    }
    Some(repo().join("../shared/reference")).filter(|p| p.is_dir())
}

/// Runs `pvr-graph ARGS` in `dir`, with the disk cache in `dir/cache` unless given.
pub fn run(dir: &Path, args: &[&str]) -> Output {
    Command::new(bin())
        .args(args)
        .current_dir(dir)
        .env("PVR_CACHE_DIR", dir.join("cache"))
        .env_remove("XDG_CACHE_HOME")
        .output()
        .expect("pvr-graph runs")
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// A temporary folder holding a copy of graphs/smoke.json as `smoke.json`.
pub fn smoke_dir() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(repo().join("graphs/smoke.json"), dir.path().join("smoke.json")).unwrap();
    dir
}

/// Overrides that make the smoke graph cheap for behaviour tests.
pub const SMALL: &[&str] =
    &["--set", "density.resolution=48", "--set", "camera.resolution=[64,48]", "--set", "key_shadow.resolution=[64,48]"];
/// The same, leaving the buffer alone.
pub const SMALL_RENDER: &[&str] = &["--set", "camera.resolution=[64,48]", "--set", "key_shadow.resolution=[64,48]"];

pub fn args<'a>(base: &[&'a str], extra: &[&'a str]) -> Vec<&'a str> {
    base.iter().chain(extra).copied().collect()
}

/// Writes a graph given as JSON text into `dir/name`.
pub fn write_graph(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}
