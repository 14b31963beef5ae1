//! OpenVDB interchange against OpenVDB itself: fixtures are made at test time by Debian's
//! python3-openvdb and vdb_tool, and our files are checked with vdb_print and pyopenvdb.
//! Those tests skip, saying why, where the tools are not installed.

mod common;

use std::path::Path;
use std::process::Command;

use common::*;
use pvr_nodes::field::vdb::nodes::read_vdb;
use pvr_nodes::field::vdb::{ReadOptions, Structure};
use pvr_nodes::field::VoxelBuffer;
use serde_json::{json, Value as J};

const PY: &str = "/usr/bin/python3";

/// Whether pyopenvdb, vdb_print and vdb_tool are installed (else prints why a test skips).
fn openvdb_tools(test: &str) -> bool {
    let py = Command::new(PY).args(["-c", "import pyopenvdb, numpy"]).output().is_ok_and(|o| o.status.success());
    let tools = ["vdb_print", "vdb_tool"].iter().all(|t| Command::new(t).arg("-version").output().is_ok());
    if !(py && tools) {
        eprintln!(
            "skipping {test}: needs Debian's python3-openvdb, python3-numpy and libopenvdb-tools \
             (apt-get install -y python3-openvdb python3-numpy libopenvdb-tools)"
        );
    }
    py && tools
}

fn fixtures(args: &[&str]) {
    let script = repo().join("tests/vdb_fixtures.py");
    let o = Command::new(PY).arg(script).args(args).output().unwrap();
    assert!(o.status.success(), "vdb_fixtures.py {args:?}: {}", String::from_utf8_lossy(&o.stderr));
}

fn dump(vdb: &Path) -> J {
    let out = vdb.with_extension("json");
    fixtures(&["dump", vdb.to_str().unwrap(), out.to_str().unwrap()]);
    serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap()
}

fn opts() -> ReadOptions {
    ReadOptions { structure: Structure::Auto, block_size: 8, scale: 1.0, memory_limit: 4 << 30 }
}

fn vec3(v: &J) -> glam::DVec3 {
    glam::DVec3::new(v[0].as_f64().unwrap(), v[1].as_f64().unwrap(), v[2].as_f64().unwrap())
}

/// Our voxel holding the VDB voxel whose centre OpenVDB puts at `ws`, and how far our
/// centre of it is from `ws`.
fn our_voxel(buf: &VoxelBuffer, ws: glam::DVec3) -> ([usize; 3], f64) {
    let vs = buf.mapping.world_to_voxel(ws);
    let ijk = [vs.x, vs.y, vs.z].map(|v| v.floor() as usize);
    let centre = buf.mapping.voxel_to_world(glam::DVec3::new(ijk[0] as f64, ijk[1] as f64, ijk[2] as f64) + 0.5);
    (ijk, (centre - ws).length())
}

/// Checks every active value OpenVDB lists (voxels and tiles) against the buffer: same
/// value at the voxel whose centre is OpenVDB's world position, and nothing else nonzero.
/// Returns the largest world-position difference.
fn assert_matches_dump(buf: &VoxelBuffer, grid: &J, what: &str) -> f64 {
    let mut max_err = 0.0f64;
    let mut voxels = 0u64;
    for item in grid["items"].as_array().unwrap() {
        let (lo, hi) = (vec3(&item["min"]), vec3(&item["max"]));
        let (o, e0) = our_voxel(buf, vec3(&item["ws_min"]));
        let (o_hi, e1) = our_voxel(buf, vec3(&item["ws_max"]));
        max_err = max_err.max(e0).max(e1);
        assert_eq!(
            [o_hi[0] - o[0], o_hi[1] - o[1], o_hi[2] - o[2]],
            [(hi.x - lo.x) as usize, (hi.y - lo.y) as usize, (hi.z - lo.z) as usize],
            "{what}: item {item}"
        );
        let v: Vec<f32> = item["value"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect();
        let want = if v.len() == 1 { [v[0]; 3] } else { [v[0], v[1], v[2]] };
        for k in o[2]..=o_hi[2] {
            for j in o[1]..=o_hi[1] {
                for i in o[0]..=o_hi[0] {
                    assert_eq!(buf.value(i, j, k), want, "{what}: voxel {:?} of item {item}", [i, j, k]);
                    voxels += 1;
                }
            }
        }
    }
    assert_eq!(voxels, grid["active_voxels"].as_u64().unwrap(), "{what}");
    let mut nonzero = 0u64;
    buf.for_each(|_, _, _, v| nonzero += (v != [0.0; 3]) as u64);
    assert_eq!(nonzero, voxels, "{what}: the buffer holds values OpenVDB does not list");
    max_err
}

#[test]
fn pyopenvdb_sphere_reads_back_exactly_in_every_compression() {
    if !openvdb_tools("pyopenvdb_sphere_reads_back_exactly_in_every_compression") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    fixtures(&["sphere", d.to_str().unwrap()]);
    let src = d.join("sphere.vdb");
    for (name, args) in [
        ("zip", vec!["codec=zip"]),
        ("none", vec!["codec=none"]),
        ("active", vec!["codec=active"]),
        ("half", vec!["bits=16"]),
    ] {
        let out = d.join(format!("sphere_{name}.vdb"));
        let mut cmd = Command::new("vdb_tool");
        cmd.args(["-read", src.to_str().unwrap(), "-write"]).args(&args).arg(&out);
        assert!(cmd.output().unwrap().status.success(), "vdb_tool {name}");
    }
    let print = Command::new("vdb_print").arg("-l").arg(&src).output().unwrap();
    let text = String::from_utf8_lossy(&print.stdout);
    assert!(text.contains("blosc") && text.contains("Number of active tiles:        9"), "{text}");
    for file in ["sphere", "sphere_zip", "sphere_none", "sphere_active", "sphere_half"] {
        let path = d.join(format!("{file}.vdb"));
        let want = dump(&path);
        let bytes = std::fs::read(&path).unwrap();
        for grid in ["density", "velocity"] {
            let (buf, report) = read_vdb(&bytes, &path, grid, &opts()).unwrap();
            let err = assert_matches_dump(&buf, &want[grid], &format!("{file}/{grid}"));
            assert!(err < 1e-12, "{file}/{grid}: world positions differ by {err}");
            eprintln!("{file}/{grid}: {report}; max world-position difference {err:.1e}");
        }
    }
    // And a graph renders it; a second grid of the file (velocity) adds emission through a
    // CompositeVolume, one ReadVDB per grid.
    let path = src.to_str().unwrap();
    let graph = json!({"format": "pvr-graph/1", "nodes": {
        "density": {"type": "ReadVDB", "params": {"path": path}},
        "velocity": {"type": "ReadVDB", "params": {"path": path, "grid": "velocity"}},
        "vol": {"type": "VoxelVolume", "inputs": {"buffer": "density"}, "params": {"attributes": {"scattering": 20}}},
        "glow": {"type": "VoxelVolume", "inputs": {"buffer": "velocity"}, "params": {"attributes": {"emission": 4}}},
        "both": {"type": "CompositeVolume", "inputs": {"volumes": ["vol", "glow"]}},
        "key": {"type": "PointLight", "params": {"position": [0, 10, 10]}},
        "camera": {"type": "PerspectiveCamera", "params": {"position": [-0.55, 1.05, 12], "resolution": [64, 48]}},
        "img": {"type": "Render", "inputs": {"camera": "camera", "volume": "vol", "lights": ["key"]}},
        "img2": {"type": "Render", "inputs": {"camera": "camera", "volume": "both", "lights": ["key"]}},
        "exr": {"type": "WriteImage", "inputs": {"image": "img"}, "params": {"path": "sphere.exr"}},
        "exr2": {"type": "WriteImage", "inputs": {"image": "img2"}, "params": {"path": "both.exr"}}
    }});
    write_graph(d, "sphere.json", &graph.to_string());
    let o = run(d, &["eval", "sphere.json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let read = |f: &str| pvr_imageio::decode_exr(&std::fs::read(d.join(f)).unwrap()).unwrap().2;
    let (pixels, both) = (read("sphere.exr"), read("both.exr"));
    let alpha_max = pixels.iter().map(|p| p[3]).fold(0.0f32, f32::max);
    let sum = |img: &[[f32; 4]]| img.iter().map(|p| (p[0] + p[1] + p[2]) as f64).sum::<f64>();
    assert!(sum(&both) > sum(&pixels) * 1.05, "emission from the velocity grid: {} vs {}", sum(&both), sum(&pixels));
    assert!(alpha_max > 0.5, "the sphere is visible: max alpha {alpha_max}");
}

/// The smoke graph plus a WriteVDB and a WriteVoxelBuffer of its buffer.
fn smoke_with_writers(dir: &Path) -> J {
    let graph = std::fs::read_to_string(dir.join("smoke.json")).unwrap();
    let mut g: J = serde_json::from_str(&graph).unwrap();
    g["nodes"]["vdb"] =
        json!({"type": "WriteVDB", "inputs": {"buffer": "density"}, "params": {"path": "out/smoke.vdb"}});
    g["nodes"]["buf"] =
        json!({"type": "WriteVoxelBuffer", "inputs": {"buffer": "density"}, "params": {"path": "out/density.pvrvox"}});
    g
}

/// The smoke graph with its buffer read back from `out/smoke.vdb`, writing `out/reread.*`.
fn reread_graph(g: &J) -> J {
    let mut g2 = g.clone();
    let nodes = g2["nodes"].as_object_mut().unwrap();
    for id in ["vdb", "buf", "puff", "points"] {
        nodes.remove(id);
    }
    nodes.insert("density".into(), json!({"type": "ReadVDB", "params": {"path": "out/smoke.vdb"}}));
    for (id, ext) in [("exr", "exr"), ("png", "png")] {
        nodes.insert(
            id.into(),
            json!({"type": "WriteImage", "inputs": {"image": "beauty"}, "params": {"path": format!("out/reread.{ext}")}}),
        );
    }
    g2
}

/// Runs the smoke graph with its writers in `d` (with `overrides`), and writes the re-read
/// graph beside it as reread.json; returns the writer graph.
fn save_smoke(d: &Path, overrides: &[&str]) -> J {
    let g = smoke_with_writers(d);
    write_graph(d, "save.json", &g.to_string());
    let o = run(d, &args(&["eval", "save.json"], overrides));
    assert!(o.status.success(), "{}", stderr(&o));
    write_graph(d, "reread.json", &reread_graph(&g).to_string());
    g
}

fn vdb_print_number(text: &str, label: &str) -> String {
    let line = text.lines().find(|l| l.trim_start().starts_with(label)).unwrap_or_else(|| panic!("{label}: {text}"));
    line[line.find(':').unwrap() + 1..].trim().to_string()
}

#[test]
fn smoke_buffer_written_as_vdb_passes_openvdb_and_rereads_to_an_identical_render() {
    let dir = smoke_dir();
    let d = dir.path();
    save_smoke(d, SMALL_RENDER);
    let o = run(d, &args(&["eval", "reread.json", "--no-cache"], SMALL_RENDER));
    assert!(o.status.success(), "{}", stderr(&o));
    for ext in ["exr", "png"] {
        let (a, b) = (d.join(format!("out/smoke.{ext}")), d.join(format!("out/reread.{ext}")));
        assert_eq!(std::fs::read(a).unwrap(), std::fs::read(b).unwrap(), "{ext} differs after the VDB round trip");
    }
    let bytes = std::fs::read(d.join("out/density.pvrvox")).unwrap();
    let buf = pvr_nodes::field::buffer_file::decode_file(&bytes, Path::new("density.pvrvox")).unwrap();
    let (mut count, mut lo, mut hi) = (0u64, [usize::MAX; 3], [0usize; 3]);
    buf.for_each(|i, j, k, v| {
        if v != [0.0; 3] {
            count += 1;
            for (a, x) in [i, j, k].into_iter().enumerate() {
                (lo[a], hi[a]) = (lo[a].min(x), hi[a].max(x));
            }
        }
    });
    assert!(count > 100_000, "the smoke buffer has {count} nonzero voxels");
    if !openvdb_tools("smoke_buffer_written_as_vdb_passes_openvdb (vdb_print and pyopenvdb checks)") {
        return;
    }
    let vdb = d.join("out/smoke.vdb");
    let print = Command::new("vdb_print").arg("-l").arg(&vdb).output().unwrap();
    assert!(print.status.success(), "vdb_print: {}", String::from_utf8_lossy(&print.stderr));
    let text = String::from_utf8_lossy(&print.stdout);
    assert_eq!(vdb_print_number(&text, "Name"), "density", "{text}");
    assert_eq!(vdb_print_number(&text, "Type"), "Tree_float_5_4_3", "{text}");
    assert_eq!(vdb_print_number(&text, "Number of active voxels").replace(',', ""), count.to_string(), "{text}");
    let bbox = format!("[{}, {}, {}] -> [{}, {}, {}]", lo[0], lo[1], lo[2], hi[0], hi[1], hi[2]);
    assert_eq!(vdb_print_number(&text, "Bounding box of active voxels"), bbox, "{text}");
    assert!(text.contains("class: fog volume"), "{text}");
    let want = dump(&vdb);
    let err = assert_matches_dump(&buf, &want["density"], "smoke.vdb in pyopenvdb");
    assert!(err < 1e-12, "world positions differ by {err}");
}

#[test]
fn bad_vdb_files_are_refused_naming_the_node_and_the_file() {
    let dir = smoke_dir();
    let d = dir.path();
    save_smoke(d, SMALL);
    let good = std::fs::read(d.join("out/smoke.vdb")).unwrap();
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("truncated", good[..good.len() * 2 / 3].to_vec(), "truncated"),
        ("not a vdb", b"P6\n64 48\n255\n".repeat(8), "not an OpenVDB file"),
        (
            "corrupted",
            {
                let mut b = good.clone();
                let n = b.len();
                b[n - 200..].iter_mut().for_each(|x| *x = !*x);
                b
            },
            "(at byte ",
        ),
    ];
    for (what, bytes, needle) in cases {
        std::fs::write(d.join("out/smoke.vdb"), bytes).unwrap();
        let o = run(d, &args(&["eval", "reread.json", "--no-cache"], SMALL_RENDER));
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{what}: {err}");
        assert!(err.contains("density") && err.contains("smoke.vdb") && err.contains(needle), "{what}: {err}");
    }
    // A missing grid is named, with the grids the file has.
    std::fs::write(d.join("out/smoke.vdb"), &good).unwrap();
    let o = run(d, &args(&["eval", "reread.json", "--no-cache", "--set", "density.grid=temperature"], SMALL_RENDER));
    let err = stderr(&o);
    assert!(err.contains("no grid named 'temperature'") && err.contains("grids density"), "{err}");
}

#[test]
fn vdb_smoke_graph_renders_a_vdb_made_at_test_time() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::copy(repo().join("graphs/vdb_smoke.json"), d.join("vdb_smoke.json")).unwrap();
    let vdb = d.join("out/smoke.vdb");
    if openvdb_tools("vdb_smoke_graph_renders_a_vdb_made_at_test_time (with OpenVDB's file; using WriteVDB's)") {
        let o = Command::new(PY).arg(repo().join("tools/make_vdb_smoke.py")).arg(&vdb).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    } else {
        std::fs::copy(repo().join("graphs/smoke.json"), d.join("smoke.json")).unwrap();
        save_smoke(d, SMALL);
    }
    let o = run(d, &["eval", "vdb_smoke.json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("ReadVDB") || stderr(&o).contains("ReadVDB"), "{}", stderr(&o));
    let (w, h, rgba) = pvr_imageio::decode_png(&std::fs::read(d.join("out/vdb_smoke.png")).unwrap()).unwrap();
    assert_eq!((w, h), (320, 240));
    let lit = rgba.chunks(4).filter(|p| p[0] > 64).count();
    assert!(lit > 2000, "the smoke is visible: {lit} bright pixels");
}
