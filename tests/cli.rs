//! End-to-end tests of the `pvr-graph` binary on the smoke graph: fidelity against the
//! original PVR, caching across processes, plan after an edit, determinism, robustness.

mod common;

use common::*;
use std::path::{Path, PathBuf};
use std::process::Command;

fn status_of<'a>(log: &'a str, id: &str) -> &'a str {
    log.lines()
        .find(|l| l.split_whitespace().next() == Some(id))
        .unwrap_or_else(|| panic!("no log line for {id} in\n{log}"))
}

#[test]
fn smoke_render_matches_pvrs_trivial_scene() {
    let dir = smoke_dir();
    let o = run(dir.path(), &["eval", "smoke.json", "-v"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let log = stderr(&o);
    assert!(
        log.contains("[pvr] Updated bounds to: ((-2.99219 -2.99219 -2.99219), (2.99219 2.99219 2.99219))"),
        "{log}"
    );
    assert!(log.contains("[pvr] Setting voxel buffer resolution to: (200 200 200)"));
    assert!(log.contains("[pvr] Voxel buffer memory use: 91MB"));
    assert!(log.contains("[pvr] Rendering image (320 240) (1 x 1)"));
    let png = std::fs::read(dir.path().join("out/smoke.png")).unwrap();
    let exr = std::fs::read(dir.path().join("out/smoke.exr")).unwrap();
    let Some(refdir) = reference_dir() else {
        eprintln!("SKIP comparison with PVR: ../shared/reference not found");
        return;
    };
    let (w, h, ours) = pvr_imageio::decode_png(&png).unwrap();
    let (rw, rh, theirs) =
        pvr_imageio::decode_png(&std::fs::read(refdir.join("rendering/trivial/reference.png")).unwrap()).unwrap();
    assert_eq!((w, h), (rw, rh));
    let d = pvr_imageio::compare::compare_rgb8(&ours, &theirs).unwrap();
    eprintln!("trivial PNG: level {}, mean {:.5}, max {}, over 2: {:.5}", d.level.name(), d.mean, d.max, d.frac_over_2);
    assert_ne!(d.level, pvr_imageio::compare::Level::Miss);
    let (_, _, ours_f) = pvr_imageio::decode_exr(&exr).unwrap();
    let (_, _, theirs_f) =
        pvr_imageio::decode_exr(&std::fs::read(refdir.join("rendering/trivial/pvr-output.exr")).unwrap()).unwrap();
    let f = pvr_imageio::compare::compare_float(&ours_f, &theirs_f).unwrap();
    eprintln!("trivial EXR: mean {:.2e}, max {:.2e}", f.mean, f.max);
    assert!(f.matches, "float mean {} max {}", f.mean, f.max);
}

#[test]
fn unchanged_graph_recomputes_nothing_in_a_fresh_process() {
    let dir = smoke_dir();
    let a = args(&["eval", "smoke.json"], SMALL);
    assert!(run(dir.path(), &a).status.success());
    let o = run(dir.path(), &a);
    assert!(o.status.success());
    let log = stderr(&o);
    assert!(!log.contains("computed in"), "{log}");
    for id in ["points", "puff", "density", "smoke", "key", "key_shadow", "camera", "beauty", "exr", "png"] {
        assert!(status_of(&log, id).contains("cached"), "{id}: {log}");
    }
    assert!(status_of(&log, "exr").contains("cached (disk)"));
}

#[test]
fn deleted_output_is_rewritten_from_the_cached_image() {
    let dir = smoke_dir();
    let a = args(&["eval", "smoke.json"], SMALL);
    assert!(run(dir.path(), &a).status.success());
    let before = std::fs::read(dir.path().join("out/smoke.png")).unwrap();
    std::fs::remove_file(dir.path().join("out/smoke.png")).unwrap();
    let log = stderr(&run(dir.path(), &a));
    assert!(status_of(&log, "png").contains("computed"), "{log}");
    assert!(status_of(&log, "beauty").contains("cached (disk)"), "{log}");
    assert_eq!(std::fs::read(dir.path().join("out/smoke.png")).unwrap(), before);
}

#[test]
fn editing_the_light_recomputes_only_light_occluder_render_and_writes() {
    let dir = smoke_dir();
    assert!(run(dir.path(), &args(&["eval", "smoke.json"], SMALL)).status.success());
    let edited = args(&["plan", "smoke.json"], &args(SMALL, &["--set", "key.intensity=2.0"]));
    let o = run(dir.path(), &edited);
    assert!(o.status.success(), "{}", stderr(&o));
    let plan = stdout(&o);
    let mut computed: Vec<&str> =
        plan.lines().filter(|l| l.contains(" compute ")).map(|l| l.split_whitespace().next().unwrap()).collect();
    computed.sort();
    assert_eq!(computed, vec!["beauty", "exr", "key", "key_shadow", "png"], "{plan}");
    assert!(status_of(&plan, "key").contains("changed: param intensity"), "{plan}");
    assert!(status_of(&plan, "density").contains("cached (disk)"), "{plan}");
    assert!(status_of(&plan, "smoke").contains("cached (disk)"), "{plan}");
    let o = run(dir.path(), &args(&["eval", "smoke.json"], &args(SMALL, &["--set", "key.intensity=2.0"])));
    let log = stderr(&o);
    assert!(status_of(&log, "smoke").contains("cached (disk)"), "{log}");
    assert!(status_of(&log, "density").contains("cached (disk)"), "{log}");
}

/// A lazily traced map's memory budget changes how it is traced, never the image: a new
/// budget leaves every node cached, and a budget too small to hold a tile (every lookup
/// retraces) renders the same bytes.
#[test]
fn an_otf_memory_budget_is_in_no_key_and_changes_no_pixel() {
    let dir = smoke_dir();
    assert!(run(dir.path(), &args(&["eval", "smoke.json"], SMALL)).status.success());
    let before = std::fs::read(dir.path().join("out/smoke.exr")).unwrap();
    let starved = args(SMALL, &["--set", "key_shadow.memory_mb=0"]);
    let o = run(dir.path(), &args(&["plan", "smoke.json"], &starved));
    assert!(o.status.success(), "{}", stderr(&o));
    let plan = stdout(&o);
    assert!(!plan.lines().any(|l| l.contains(" compute ")), "{plan}");
    let o = run(dir.path(), &args(&["eval", "smoke.json", "--no-cache"], &starved));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read(dir.path().join("out/smoke.exr")).unwrap(), before);
}

#[test]
fn images_are_identical_for_any_thread_count() {
    let (d1, d2) = (smoke_dir(), smoke_dir());
    for (d, t) in [(&d1, "1"), (&d2, "2")] {
        let o = run(d.path(), &args(&["eval", "smoke.json", "--no-cache", "--threads", t], SMALL));
        assert!(o.status.success(), "{}", stderr(&o));
    }
    for f in ["out/smoke.png", "out/smoke.exr"] {
        assert_eq!(std::fs::read(d1.path().join(f)).unwrap(), std::fs::read(d2.path().join(f)).unwrap(), "{f}");
    }
}

#[test]
fn two_processes_sharing_a_cache_both_succeed_with_identical_bytes() {
    let dir = smoke_dir();
    std::fs::create_dir_all(dir.path().join("b")).unwrap();
    std::fs::copy(dir.path().join("smoke.json"), dir.path().join("b/smoke.json")).unwrap();
    let spawn = |sub: &str| {
        Command::new(bin())
            .args(args(&["eval", "smoke.json", "-q"], SMALL))
            .current_dir(dir.path().join(sub))
            .env("PVR_CACHE_DIR", dir.path().join("cache"))
            .spawn()
            .unwrap()
    };
    let (mut a, mut b) = (spawn("."), spawn("b"));
    assert!(a.wait().unwrap().success());
    assert!(b.wait().unwrap().success());
    for f in ["out/smoke.png", "out/smoke.exr"] {
        assert_eq!(std::fs::read(dir.path().join(f)).unwrap(), std::fs::read(dir.path().join("b").join(f)).unwrap());
    }
    let o = run(dir.path(), &["cache", "stats"]);
    assert!(stdout(&o).contains("Modeler"), "{}", stdout(&o));
}

fn assert_every_entry_is_valid(cache: &std::path::Path) {
    let store = pvr_engine::cache::DiskCache::open(cache, u64::MAX).unwrap();
    let objects = cache.join("v1/objects");
    for d in std::fs::read_dir(&objects).into_iter().flatten().flatten() {
        for f in std::fs::read_dir(d.path()).unwrap().flatten() {
            let key = pvr_engine::Key::from_hex(&f.file_name().to_string_lossy()).expect("entry named by key");
            assert!(store.read(&key).is_ok(), "{} is not a valid entry", f.path().display());
        }
    }
}

#[test]
fn killed_process_leaves_no_entry_that_reads_as_valid() {
    let dir = smoke_dir();
    for delay_ms in [300u64, 900, 1500] {
        let mut child = Command::new(bin())
            .args(["eval", "smoke.json", "-q"])
            .current_dir(dir.path())
            .env("PVR_CACHE_DIR", dir.path().join("cache"))
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(delay_ms));
        let _ = child.kill();
        child.wait().unwrap();
        assert_every_entry_is_valid(&dir.path().join("cache"));
    }
    let o = run(dir.path(), &args(&["eval", "smoke.json"], SMALL));
    assert!(o.status.success(), "{}", stderr(&o));
}

/// Starts the smoke graph (made slow enough that it is still computing) with JSON
/// events, sends SIGINT once `node` has started, and returns the exit status and how
/// long the process took to stop after the signal. Waiting for the event, not for a
/// fixed time, keeps the test independent of how fast the machine is.
fn interrupt_once_started(dir: &Path, node: &str) -> (std::process::ExitStatus, std::time::Duration) {
    use std::io::BufRead;
    let heavy = ["--set", "density.resolution=300", "--set", "camera.resolution=[1280,960]"];
    let mut child = Command::new(bin())
        .args(["eval", "smoke.json", "--no-cache", "--json-events"])
        .args(heavy)
        .current_dir(dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let (started_tx, started_rx) = std::sync::mpsc::channel();
    let stdout = child.stdout.take().unwrap();
    let needle = format!(r#""event":"started","node":"{node}""#);
    // Drains stdout to the end so that the child never blocks on a full pipe.
    let reader = std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout).lines().map_while(Result::ok) {
            if line.contains(&needle) {
                let _ = started_tx.send(());
            }
        }
    });
    started_rx.recv_timeout(std::time::Duration::from_secs(60)).expect("the node starts");
    let sent = std::time::Instant::now();
    Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap();
    let status = child.wait().unwrap();
    let took = sent.elapsed();
    reader.join().unwrap();
    (status, took)
}

#[test]
fn ctrl_c_cancels_quickly_and_writes_nothing() {
    for node in ["density", "beauty"] {
        let dir = smoke_dir();
        let (status, took) = interrupt_once_started(dir.path(), node);
        assert!(!status.success(), "interrupted in {node}, the run still succeeded");
        assert!(took.as_secs_f64() < 1.0, "cancelling in {node} took {took:?}");
        assert!(!dir.path().join("out/smoke.png").exists(), "interrupted in {node}");
        assert!(!dir.path().join("out/smoke.exr").exists(), "interrupted in {node}");
    }
}

#[test]
fn corrupt_cache_entry_is_reported_deleted_and_recomputed() {
    let dir = smoke_dir();
    let a = args(&["eval", "smoke.json", "--node", "density"], SMALL);
    assert!(run(dir.path(), &a).status.success());
    let objects = dir.path().join("cache/v1/objects");
    let mut entries: Vec<std::path::PathBuf> = std::fs::read_dir(&objects)
        .unwrap()
        .flatten()
        .flat_map(|d| std::fs::read_dir(d.path()).unwrap().flatten().map(|f| f.path()))
        .collect();
    entries.sort_by_key(|p| std::fs::metadata(p).unwrap().len());
    let big = entries.last().unwrap().clone();
    let mut bytes = std::fs::read(&big).unwrap();
    bytes.truncate(bytes.len() / 2);
    std::fs::write(&big, &bytes).unwrap();
    let o = run(dir.path(), &a);
    assert!(o.status.success());
    let log = stderr(&o);
    assert!(log.contains("corrupt cache entry") && log.contains("deleted, will recompute"), "{log}");
    assert!(status_of(&log, "density").contains("computed"), "{log}");
    assert_every_entry_is_valid(&dir.path().join("cache"));
}

#[test]
fn voxel_buffer_file_round_trips_to_an_identical_render() {
    let dir = smoke_dir();
    let graph = std::fs::read_to_string(dir.path().join("smoke.json")).unwrap();
    let mut g: serde_json::Value = serde_json::from_str(&graph).unwrap();
    g["nodes"]["save"] = serde_json::json!({"type": "WriteVoxelBuffer", "inputs": {"buffer": "density"}, "params": {"path": "out/density.pvrvox"}});
    write_graph(dir.path(), "save.json", &g.to_string());
    assert!(run(dir.path(), &args(&["eval", "save.json", "--set", "density.resolution=48"], SMALL_RENDER))
        .status
        .success());
    let mut g2 = g.clone();
    let nodes = g2["nodes"].as_object_mut().unwrap();
    nodes.remove("save");
    nodes.insert(
        "density".into(),
        serde_json::json!({"type": "ReadVoxelBuffer", "params": {"path": "out/density.pvrvox"}}),
    );
    nodes.remove("puff");
    nodes.remove("points");
    nodes.insert(
        "exr".into(),
        serde_json::json!({"type": "WriteImage", "inputs": {"image": "beauty"}, "params": {"path": "out/reread.exr"}}),
    );
    nodes.insert(
        "png".into(),
        serde_json::json!({"type": "WriteImage", "inputs": {"image": "beauty"}, "params": {"path": "out/reread.png"}}),
    );
    write_graph(dir.path(), "reread.json", &g2.to_string());
    let o = run(dir.path(), &args(&["eval", "reread.json", "--no-cache"], SMALL_RENDER));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(dir.path().join("out/smoke.exr")).unwrap(),
        std::fs::read(dir.path().join("out/reread.exr")).unwrap()
    );
}

#[test]
fn json_events_are_one_object_per_line() {
    let dir = smoke_dir();
    let o = run(dir.path(), &args(&["eval", "smoke.json", "--json-events", "--no-cache"], SMALL));
    assert!(o.status.success());
    let out = stdout(&o);
    let events: Vec<serde_json::Value> = out.lines().map(|l| serde_json::from_str(l).expect("JSON line")).collect();
    assert!(events.iter().any(|e| e["event"] == "finished" && e["node"] == "density" && e["status"] == "computed"));
    assert!(events.iter().any(|e| e["event"] == "progress"));
}

#[test]
fn catalogue_schema_and_dot_come_from_the_declarations() {
    let dir = smoke_dir();
    let o = run(dir.path(), &["nodes"]);
    assert!(stdout(&o).contains("PyroclasticPoint"));
    let o = run(dir.path(), &["nodes", "Modeler"]);
    let s = stdout(&o);
    assert!(s.contains("resolution") && s.contains("reads globals: dt") && s.contains("memory + disk"), "{s}");
    let o = run(dir.path(), &["nodes", "Modeller"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("did you mean 'Modeler'?"));
    let schema: serde_json::Value = serde_json::from_str(&stdout(&run(dir.path(), &["schema"]))).unwrap();
    let variants = schema["properties"]["nodes"]["additionalProperties"]["oneOf"].as_array().unwrap();
    assert!(variants.iter().any(|v| v["properties"]["type"]["const"] == "Render"));
    let dot = stdout(&run(dir.path(), &["dot", "smoke.json"]));
    assert!(dot.starts_with("digraph") && dot.contains("\"density\" -> \"smoke\""), "{dot}");
}

/// Our Modeler's `-v` lines against the original's log: bounds, structure, block size,
/// mapping, resolution, primitive and instance counts exactly, and memory within 10%.
fn assert_modeler_log_matches(graph: &str, scene: &str) {
    let Some(refdir) = reference_dir() else {
        eprintln!("SKIP {scene}: ../shared/reference not found");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let path = if Path::new(graph).is_absolute() { PathBuf::from(graph) } else { repo().join(graph) };
    let o = run(dir.path(), &["eval", path.to_str().unwrap(), "--node", "density", "-v", "--no-cache"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let ours: Vec<String> = stderr(&o).lines().filter(|l| l.starts_with("[pvr] ")).map(String::from).collect();
    let theirs = std::fs::read_to_string(refdir.join(scene).join("pvr-log.txt")).unwrap();
    let mem = |l: &str| {
        l.strip_prefix("[pvr] Voxel buffer memory use: ").and_then(|m| m.trim_end_matches("MB").parse::<f64>().ok())
    };
    for line in theirs.lines().take_while(|l| !l.contains("Scene info")) {
        if ["Updated bounds", "Creating", "Setting block size", "mapping", "Setting voxel buffer resolution"]
            .iter()
            .any(|k| line.contains(k))
        {
            assert!(ours.iter().any(|l| l == line), "missing '{line}' in\n{}", ours.join("\n"));
        }
        if let Some(m) = mem(line) {
            let got = ours.iter().find_map(|l| mem(l)).expect("memory line");
            assert!((got - m).abs() <= 0.1 * m, "memory {got} MB vs PVR {m} MB");
        }
    }
}

#[test]
fn phase_isotropic_buffer_matches_pvr_log() {
    assert_modeler_log_matches("tests/graphs/phase_isotropic_buffer.json", "rendering/phase_isotropic");
}

#[test]
fn uniform_buffer_matches_pvr_log() {
    assert_modeler_log_matches("tests/graphs/uniform_buffer_buffer.json", "volumes/uniform_buffer");
}

/// Buffer statistics (bounds, structure, mapping, resolution, instance counts, memory) of
/// every rasterization and instancing scene graph against PVR's log.
#[test]
fn scene_buffers_match_pvr_logs() {
    if reference_dir().is_none() {
        eprintln!("SKIP scene_buffers_match_pvr_logs: ../shared/reference not found");
        return;
    }
    for cat in ["rasterization", "instancing"] {
        for g in std::fs::read_dir(repo().join("graphs/pvr").join(cat)).unwrap().flatten() {
            let p = g.path();
            if p.extension().is_none_or(|e| e != "json") {
                continue;
            }
            let scene = format!("{cat}/{}", p.file_stem().unwrap().to_string_lossy());
            assert_modeler_log_matches(p.to_str().unwrap(), &scene);
        }
    }
}

/// PVR 10.8: rendering A with B held out plus B with A held out adds up to rendering
/// both, in luminance and alpha (the tolerances of ../shared/reference/README.md).
#[test]
fn holdout_passes_add_up_to_the_full_render() {
    let dir = tempfile::tempdir().unwrap();
    let mut images = Vec::new();
    for scene in ["holdout", "holdout_inverse", "holdout_together"] {
        let out = dir.path().join(format!("{scene}.exr"));
        let graph = repo().join(format!("graphs/pvr/rendering/{scene}.json"));
        let set = format!("exr.path={}", out.display());
        let png = format!("png.path={}", dir.path().join(format!("{scene}.png")).display());
        let o = run(dir.path(), &["eval", graph.to_str().unwrap(), "--no-cache", "-q", "--set", &set, "--set", &png]);
        assert!(o.status.success(), "{}", stderr(&o));
        images.push(pvr_imageio::decode_exr(&std::fs::read(&out).unwrap()).unwrap().2);
    }
    let (mut rgb, mut alpha) = (0f32, 0f32);
    for ((a, b), ab) in images[0].iter().zip(&images[1]).zip(&images[2]) {
        for c in 0..3 {
            rgb = rgb.max((a[c] + b[c] - ab[c]).abs());
        }
        alpha = alpha.max((a[3] + b[3] - ab[3]).abs());
    }
    eprintln!("holdout sums: max |ΔRGB| {rgb:.2e}, max |Δalpha| {alpha:.2e}");
    assert!(rgb <= 0.002 && alpha <= 0.01, "rgb {rgb}, alpha {alpha}");
    // And the alpha follows the book's reference.exr, not today's pvr-output.exr.
    if let Some(refdir) = reference_dir() {
        let r =
            pvr_imageio::decode_exr(&std::fs::read(refdir.join("rendering/holdout/reference.exr")).unwrap()).unwrap().2;
        let worst = images[0].iter().zip(&r).map(|(a, b)| (a[3] - b[3]).abs()).fold(0f32, f32::max);
        eprintln!("holdout alpha vs reference.exr: max {worst:.2e}");
        assert!(worst < 0.02, "{worst}");
    }
}

#[test]
fn ply_and_geo_files_render_like_the_inline_particles_they_hold() {
    let dir = smoke_dir();
    assert!(run(dir.path(), &args(&["eval", "smoke.json", "--no-cache"], SMALL)).status.success());
    let inline = std::fs::read(dir.path().join("out/smoke.exr")).unwrap();
    let ply = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n";
    std::fs::write(dir.path().join("points.ply"), ply).unwrap();
    let mut g: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("smoke.json")).unwrap()).unwrap();
    g["nodes"]["points"] = serde_json::json!({"type": "ReadGeometry", "params": {"path": "points.ply"}});
    write_graph(dir.path(), "ply.json", &g.to_string());
    let o = run(dir.path(), &args(&["eval", "ply.json", "--no-cache"], SMALL));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read(dir.path().join("out/smoke.exr")).unwrap(), inline);
    let geo = "PGEOMETRY V5\nNPoints 1 NPrims 1\nNPointGroups 0 NPrimGroups 0\n\
               NPointAttrib 0 NVertexAttrib 0 NPrimAttrib 0 NAttrib 0\n0 0 0 1\nPart 1 0\nbeginExtra\nendExtra\n";
    std::fs::write(dir.path().join("points.geo"), geo).unwrap();
    g["nodes"]["points"]["params"]["path"] = "points.geo".into();
    write_graph(dir.path(), "geo.json", &g.to_string());
    let o = run(dir.path(), &args(&["eval", "geo.json", "--no-cache"], SMALL));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read(dir.path().join("out/smoke.exr")).unwrap(), inline);
    // A truncated binary file is refused, naming the node and the byte.
    let bin = "ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n";
    std::fs::write(dir.path().join("points.ply"), [bin.as_bytes(), &[0u8; 14]].concat()).unwrap();
    let o = run(dir.path(), &args(&["eval", "ply.json", "--no-cache"], SMALL));
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("points") && err.contains("byte"), "{err}");
}

/// PVR's sparse_eso scene with a precomputed transmittance map per light, written to
/// `dir/tmap.json`, and the `--set`s that make it small.
fn tmap_scene(dir: &std::path::Path) -> Option<[&'static str; 12]> {
    let Some(refdir) = reference_dir() else {
        println!("skipped: ../shared/reference is absent");
        return None;
    };
    let text = std::fs::read_to_string(repo().join("graphs/pvr/rendering/sparse_eso.json")).unwrap();
    let mut g: serde_json::Value = serde_json::from_str(&text).unwrap();
    let bgeo = refdir.join("instancing/surface/surface.bgeo");
    g["nodes"]["geo"]["params"]["path"] = bgeo.to_str().unwrap().into();
    let nodes = g["nodes"].as_object_mut().unwrap();
    for light in ["key", "fill", "rim"] {
        let inputs = serde_json::json!({"light": light, "volume": "volume", "raymarcher": "raymarcher"});
        let map = serde_json::json!({"type": "TransmittanceMap", "inputs": inputs, "params": {"samples": 32}});
        nodes.insert(format!("{light}_map"), map);
        let occluder = serde_json::json!({"type": "TransmittanceMapOccluder", "inputs": {"light": light, "map": format!("{light}_map")}});
        nodes.insert(format!("{light}_shadow"), occluder);
    }
    write_graph(dir, "tmap.json", &g.to_string());
    Some([
        "--set",
        "prim.num_points=2000",
        "--set",
        "density.resolution=64",
        "--set",
        "camera.resolution=[64,48]",
        "--set",
        "key.resolution=[48,48]",
        "--set",
        "fill.resolution=[48,48]",
        "--set",
        "rim.resolution=[48,48]",
    ])
}

/// Each transmittance map is its own cached node in `plan`, and moving only the camera
/// recomputes neither the buffer nor the maps.
#[test]
fn moving_the_camera_keeps_the_buffer_and_transmittance_maps() {
    let dir = tempfile::tempdir().unwrap();
    let Some(small) = tmap_scene(dir.path()) else { return };
    let o = run(dir.path(), &args(&["eval", "tmap.json"], &small));
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(dir.path(), &args(&["plan", "tmap.json"], &args(&small, &["--set", "camera.position=[0.5,0,10]"])));
    assert!(o.status.success(), "{}", stderr(&o));
    let plan = stdout(&o);
    for id in ["density", "key_map", "fill_map", "rim_map"] {
        assert!(status_of(&plan, id).contains("cached (disk)"), "{id} in\n{plan}");
    }
    for id in ["camera", "render", "exr", "png"] {
        assert!(status_of(&plan, id).contains(" compute "), "{id} in\n{plan}");
    }
}

/// A new intensity for one light: its transmittance map is still cached (maps are the
/// same for any intensity), the render re-mixes its cached light images without
/// marching, and the image is byte for byte the one a fresh render with that intensity
/// gives.
#[test]
fn an_intensity_edit_keeps_the_maps_and_remixes_the_light_images() {
    let dir = tempfile::tempdir().unwrap();
    let Some(small) = tmap_scene(dir.path()) else { return };
    let o = run(dir.path(), &args(&["eval", "tmap.json"], &small));
    assert!(o.status.success(), "{}", stderr(&o));
    let edit = args(&small, &["--set", "key.intensity=[2,0.5,1]"]);
    let o = run(dir.path(), &args(&["plan", "tmap.json"], &edit));
    let plan = stdout(&o);
    for id in ["density", "key_map", "fill_map", "rim_map"] {
        assert!(status_of(&plan, id).contains("cached (disk)"), "{id} in\n{plan}");
    }
    assert!(status_of(&plan, "render").contains(" compute "), "{plan}");
    let o = run(dir.path(), &args(&["eval", "tmap.json", "-v"], &edit));
    assert!(o.status.success(), "{}", stderr(&o));
    let log = stderr(&o);
    assert!(log.contains("Light images: 3 of 3 cached"), "{log}");
    let remixed = std::fs::read(dir.path().join("out/sparse_eso.exr")).unwrap();
    let o = run(dir.path(), &args(&["eval", "tmap.json", "--no-cache"], &edit));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(remixed, std::fs::read(dir.path().join("out/sparse_eso.exr")).unwrap());
}

/// The AdaptiveRaymarcher from a graph file: on the smoke scene it lands far closer to a
/// converged render (UniformRaymarcher at 1/16 of the voxel step) than the default
/// UniformRaymarcher does, i.e. it integrates the same light with less error.
#[test]
fn adaptive_raymarcher_converges_on_the_smoke_scene() {
    let dir = smoke_dir();
    let mut g: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("smoke.json")).unwrap()).unwrap();
    let render = |g: &serde_json::Value, extra: &[&str]| {
        write_graph(dir.path(), "g.json", &g.to_string());
        let o = run(dir.path(), &args(&args(&["eval", "g.json", "-v"], SMALL), extra));
        assert!(o.status.success(), "{}", stderr(&o));
        let exr = std::fs::read(dir.path().join("out/smoke.exr")).unwrap();
        (pvr_imageio::decode_exr(&exr).unwrap().2, stderr(&o))
    };
    let (uniform, _) = render(&g, &[]);
    g["nodes"]["rm"] = serde_json::json!({"type": "UniformRaymarcher"});
    g["nodes"]["beauty"]["inputs"]["raymarcher"] = "rm".into();
    let (converged, _) = render(&g, &["--set", "rm.volume_step_length_multiplier=0.0625"]);
    g["nodes"]["rm"] = serde_json::json!({"type": "AdaptiveRaymarcher", "params": {"threshold": 0.01}});
    let (adaptive, log) = render(&g, &["--set", "rm.volume_step_length_multiplier=1"]);
    assert!(log.contains("Threshold: 0.01"), "{log}");
    let diff = |x: &[[f32; 4]]| pvr_imageio::compare::compare_float(&converged, x).unwrap();
    let (du, da) = (diff(&uniform), diff(&adaptive));
    assert!(da.mean < 5e-3 && da.mean * 4.0 < du.mean, "adaptive {da:?}, uniform {du:?}");
    assert!(adaptive.iter().map(|p| p[3]).sum::<f32>() > 100.0, "the smoke is visible");
}

/// Runs `pvr-graph ARGS` in `dir` with stdout a pipe nobody reads (its reader closed).
fn run_into_closed_pipe(dir: &Path, args: &[&str]) -> std::process::Output {
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    Command::new(bin())
        .args(args)
        .current_dir(dir)
        .env("PVR_CACHE_DIR", dir.join("cache"))
        .stdout(writer)
        .stderr(std::process::Stdio::piped())
        .output()
        .unwrap()
}

/// A reader that goes away (`eval --json-events | head -1`) stops the events, not the
/// render: the image is the one a run read to the end writes, and nothing panics.
#[test]
fn a_closed_event_pipe_does_not_stop_the_render() {
    let dir = smoke_dir();
    let a = args(&["eval", "smoke.json", "--json-events", "--no-cache"], SMALL);
    let o = run_into_closed_pipe(dir.path(), &a);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stderr(&o).contains("panicked"), "{}", stderr(&o));
    let unread = std::fs::read(dir.path().join("out/smoke.exr")).unwrap();
    std::fs::remove_dir_all(dir.path().join("out")).unwrap();
    assert!(run(dir.path(), &a).status.success());
    assert_eq!(std::fs::read(dir.path().join("out/smoke.exr")).unwrap(), unread);
}

/// A listing command whose reader went away ends as Unix tools do (SIGPIPE), not in a panic.
#[cfg(unix)]
#[test]
fn a_listing_into_a_closed_pipe_ends_quietly() {
    use std::os::unix::process::ExitStatusExt;
    let dir = smoke_dir();
    for a in [&["nodes"][..], &["schema"], &["dot", "smoke.json"], &["plan", "smoke.json"]] {
        let o = run_into_closed_pipe(dir.path(), a);
        assert_eq!(o.status.signal(), Some(libc::SIGPIPE), "{a:?}: {:?} {}", o.status, stderr(&o));
        assert!(stderr(&o).is_empty(), "{a:?}: {}", stderr(&o));
    }
}

/// Asking about a cache that is not there answers so and makes no folder.
#[test]
fn cache_commands_on_a_missing_cache_leave_no_folder() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("no/such/cache");
    for action in ["stats", "gc", "clear"] {
        let o = run(dir.path(), &["cache", action, "--cache-dir", missing.to_str().unwrap()]);
        assert!(o.status.success(), "{action}: {}", stderr(&o));
        assert!(stdout(&o).starts_with("no cache at "), "{action}: {}", stdout(&o));
        assert!(!dir.path().join("no").exists(), "{action} made a folder");
    }
}
