//! `pvr-conformance`: renders every graph under graphs/pvr/ and compares it with the
//! original PVR's images in ../shared/reference by the metric of its README (8-bit RGB
//! against reference.png: exact / match / miss; float RGBA against pvr-output.exr).
//!
//! ```text
//! cargo run --release -p pvr-graph --bin pvr-conformance -- [--write CONFORMANCE.md] [SCENE...]
//! ```
//! Exits 1 if any scene misses without a documented deviation, 0 otherwise; prints the
//! table either way.

use std::path::{Path, PathBuf};

#[path = "shared/scenes.rs"]
mod scenes;
use scenes::{graphs, repo};
use std::sync::Arc;
use std::time::Instant;

use pvr_engine::events::NullSink;
use pvr_engine::validate::apply_set;
use pvr_engine::{Engine, EngineOptions, GraphDoc, ValidateOptions};
use pvr_imageio::compare::{compare_float, compare_rgb8, Level};

/// Scenes where pvr-graph deliberately differs from PVR, with the reason (found by
/// comparing images and buffers, not guessed).
const DEVIATIONS: &[(&str, &str)] = &[(
    "precomp_occl/otf_voxel",
    "PVR bug not copied: PVR's OtfVoxelOccluder computes voxels floor(vsP)..+1 but interpolates floor(vsP-0.5)..+1, \
     reading uninitialised (-1) neighbours; ours computes what it reads, so its image is byte-identical to \
     precomp_occl/voxel (exact). PVR's own otf_voxel and voxel references differ by the same mean 0.105, max 65.",
)];

struct Row {
    scene: String,
    level: Option<Level>,
    mean: f64,
    max: u8,
    over: f64,
    float: Option<(f64, f64)>,
    seconds: f64,
    note: String,
}

fn reference_dir() -> Option<PathBuf> {
    std::env::var_os("PVR_REFERENCE_DIR")
        .map(PathBuf::from)
        .or_else(|| Some(repo().join("../shared/reference")))
        .filter(|p| p.is_dir())
}

/// Renders one graph with its image outputs redirected into `tmp`.
fn render(graph: &Path, tmp: &Path) -> Result<(PathBuf, PathBuf, f64), String> {
    let mut doc = GraphDoc::load(graph).map_err(|e| format!("{e:?}"))?;
    let (png, exr) = (tmp.join("image.png"), tmp.join("image.exr"));
    for (id, p) in [("png", &png), ("exr", &exr)] {
        apply_set(&mut doc, &format!("{id}.path={}", p.display())).map_err(|e| e.to_string())?;
    }
    let vg = pvr_engine::validate(&doc, &pvr_nodes::registry(), &ValidateOptions::default())
        .map_err(|e| format!("{e:?}"))?;
    let engine = Engine::new(pvr_nodes::registry(), EngineOptions::default(), Arc::new(NullSink))?;
    let start = Instant::now();
    engine.evaluate(&vg, &[]).map_err(|e| e.to_string())?;
    Ok((png, exr, start.elapsed().as_secs_f64()))
}

fn compare(scene: &str, refdir: &Path, png: &Path, exr: &Path, seconds: f64) -> Row {
    let mut row = Row {
        scene: scene.to_string(),
        level: None,
        mean: 0.0,
        max: 0,
        over: 0.0,
        float: None,
        seconds,
        note: String::new(),
    };
    let read = |p: &Path| std::fs::read(p).map_err(|e| format!("{}: {e}", p.display()));
    match (read(png), read(&refdir.join(scene).join("reference.png"))) {
        (Ok(a), Ok(b)) => match (pvr_imageio::decode_png(&a), pvr_imageio::decode_png(&b)) {
            (Ok((w, h, a)), Ok((rw, rh, b))) if (w, h) == (rw, rh) => {
                if let Some(d) = compare_rgb8(&a, &b) {
                    (row.level, row.mean, row.max, row.over) = (Some(d.level), d.mean, d.max, d.frac_over_2);
                }
            }
            (Ok((w, h, _)), Ok((rw, rh, _))) => row.note = format!("size {w}x{h} vs reference {rw}x{rh}"),
            (a, b) => row.note = format!("{:?} {:?}", a.err(), b.err()),
        },
        (a, b) => row.note = format!("{:?} {:?}", a.err(), b.err()),
    }
    // The holdout scenes' alpha follows the book and their reference.exr, not today's
    // pvr-output.exr (reference/README.md), so those compare against reference.exr.
    let book = refdir.join(scene).join("reference.exr");
    let float_ref = if book.is_file() { book } else { refdir.join(scene).join("pvr-output.exr") };
    if let (Ok(a), Ok(b)) = (read(exr), read(&float_ref)) {
        if let (Ok((_, _, a)), Ok((_, _, b))) = (pvr_imageio::decode_exr(&a), pvr_imageio::decode_exr(&b)) {
            row.float = compare_float(&a, &b).map(|f| (f.mean, f.max));
            if float_ref.ends_with("reference.exr") {
                row.note = "float columns against reference.exr (the book's holdout alpha; made by an earlier PVR, which differs \
                            from today's by up to 0.06 even where no holdout is involved: holdout_together matches today's \
                            pvr-output.exr to 4e-6). The three passes add up to 1.6e-3 in RGB and 5e-3 in alpha."
                    .into();
            }
        }
    }
    row
}

fn table(rows: &[Row]) -> String {
    let mut s = String::from("| scene | level | mean | max | over 2 | float mean | float max | our time (s) | note |\n|---|---|---|---|---|---|---|---|---|\n");
    for r in rows {
        let level = r.level.map_or("error", Level::name);
        let (fm, fx) = r.float.map_or(("-".into(), "-".into()), |(m, x)| (format!("{m:.2e}"), format!("{x:.2e}")));
        s.push_str(&format!(
            "| {} | {level} | {:.4} | {} | {:.5} | {fm} | {fx} | {:.2} | {} |\n",
            r.scene, r.mean, r.max, r.over, r.seconds, r.note
        ));
    }
    s
}

const USAGE: &str = "usage: pvr-conformance [--write CONFORMANCE.md] [SCENE...]";

/// The file to write and the scenes to run (all where none is named); Err(message) for
/// `--help` (the usage) and for unknown flags.
fn parse_args(args: &[String]) -> Result<(Option<String>, Vec<String>), String> {
    let (mut write, mut filter) = (None, Vec::new());
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--write" => write = Some(it.next().ok_or("--write needs a file")?.clone()),
            "--help" | "-h" => return Err(USAGE.to_string()),
            f if f.starts_with('-') => return Err(format!("unknown option {f}\n{USAGE}")),
            scene => filter.push(scene.to_string()),
        }
    }
    Ok((write, filter))
}

fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (write, filter) = match parse_args(&args) {
        Ok(parsed) => parsed,
        Err(e) => {
            eprintln!("{e}");
            let help = args.iter().any(|a| a == "--help" || a == "-h");
            return std::process::ExitCode::from(if help { 0 } else { 2 });
        }
    };
    if !filter.is_empty() && graphs(&filter).is_empty() {
        eprintln!("no scene under graphs/pvr matches {filter:?}\n{USAGE}");
        return std::process::ExitCode::from(2);
    }
    let Some(refdir) = reference_dir() else {
        eprintln!("SKIP conformance: ../shared/reference not found (set PVR_REFERENCE_DIR)");
        return std::process::ExitCode::SUCCESS;
    };
    let mut rows = Vec::new();
    for (scene, graph) in graphs(&filter) {
        let tmp = match tempfile::tempdir() {
            Ok(t) => t,
            Err(e) => {
                eprintln!("{e}");
                return std::process::ExitCode::from(2);
            }
        };
        let row = match render(&graph, tmp.path()) {
            Ok((png, exr, secs)) => compare(&scene, &refdir, &png, &exr, secs),
            Err(e) => Row {
                scene: scene.clone(),
                level: None,
                mean: 0.0,
                max: 0,
                over: 0.0,
                float: None,
                seconds: 0.0,
                note: e.replace('\n', " "),
            },
        };
        let mut row = row;
        if let Some((_, why)) = DEVIATIONS.iter().find(|(s, _)| *s == scene) {
            row.note = why.to_string();
        }
        eprintln!("{scene}: {} ({:.2} s)", row.level.map_or("error", Level::name), row.seconds);
        rows.push(row);
    }
    let t = table(&rows);
    print!("{t}");
    let (exact, matched) = (
        rows.iter().filter(|r| r.level == Some(Level::Exact)).count(),
        rows.iter().filter(|r| r.level == Some(Level::Match)).count(),
    );
    let total: f64 = rows.iter().map(|r| r.seconds).sum();
    let summary = format!(
        "{} scenes: {exact} exact, {matched} match, {} miss or error; total render time {total:.1} s\n",
        rows.len(),
        rows.len() - exact - matched
    );
    print!("{summary}");
    if let Some(path) = write {
        let doc = format!(
            "# Conformance\n\nEvery graph under `graphs/pvr/` rendered by pvr-graph and compared with the original PVR's \
             images (`../shared/reference/<scene>/reference.png`, and `pvr-output.exr` for the float columns) by the \
             metric in `../shared/reference/README.md`: **exact** is max |Δ| ≤ 2 on every 8-bit channel; **match** is mean \
             ≤ 0.5 with at most 0.5% of pixels over 2. Float columns compare linear RGBA. Regenerate with \
             `cargo run --release -p pvr-graph --bin pvr-conformance -- --write CONFORMANCE.md` \
             ({} cores).\n\n{summary}\n{t}",
            std::thread::available_parallelism().map_or(1, |n| n.get())
        );
        if let Err(e) = std::fs::write(&path, doc) {
            eprintln!("cannot write {path}: {e}");
            return std::process::ExitCode::from(2);
        }
    }
    let ok = |r: &Row| {
        matches!(r.level, Some(Level::Exact | Level::Match))
            || (r.level.is_some() && DEVIATIONS.iter().any(|(s, _)| *s == r.scene))
    };
    if rows.iter().all(ok) {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::from(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arguments_are_parsed_or_refused_with_the_usage() {
        let parse = |a: &[&str]| parse_args(&a.iter().map(|s| s.to_string()).collect::<Vec<_>>());
        assert_eq!(parse(&["--write", "C.md", "holdout"]), Ok((Some("C.md".into()), vec!["holdout".into()])));
        assert_eq!(parse(&[]), Ok((None, vec![])));
        assert_eq!(parse(&["-h"]), Err(USAGE.to_string()));
        assert!(parse(&["--write"]).is_err_and(|e| e.contains("--write needs a file")));
        assert!(parse(&["--all"]).is_err_and(|e| e.contains("unknown option --all")));
    }
}
