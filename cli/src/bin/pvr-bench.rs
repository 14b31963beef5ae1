//! `pvr-bench`: the scene benchmark. Runs `pvr-graph eval` on every graph under
//! graphs/pvr/ as a separate process, as PVR's own times were measured: cold (a fresh,
//! empty cache each run), warm (nothing changed) and after a light edit (a new light
//! intensity each run), and records the median wall time, user+sys time and peak RSS of
//! each, beside PVR's single-core times. `--peer` also runs the side-by-side benchmark
//! against OpenVDB's vdb_render (../shared/peers), interleaving the two renderers.
//!
//! ```text
//! cargo build --release && target/release/pvr-bench [--runs N] [--peer] [--write BENCHMARKS.md] [SCENE...]
//! ```

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

#[path = "shared/scenes.rs"]
mod scenes;
use scenes::{graphs, repo};

/// PVR's whole-process wall times on one core (s), from the performance issue.
const PVR_SECONDS: &[(&str, f64)] = &[
    ("instancing/line", 3.7),
    ("instancing/sphere", 7.8),
    ("instancing/surface", 12.0),
    ("lights/point_light", 4.2),
    ("precomp_occl/otf_tmap", 10.8),
    ("precomp_occl/otf_voxel", 7.7),
    ("precomp_occl/tmap", 20.2),
    ("precomp_occl/voxel", 22.7),
    ("rasterization/curved_line", 2.1),
    ("rasterization/curved_pyroclastic_line", 14.5),
    ("rasterization/line", 1.6),
    ("rasterization/point", 3.0),
    ("rasterization/pyroclastic_line", 3.8),
    ("rasterization/pyroclastic_point", 10.0),
    ("rasterization/pyroclastic_point_single", 12.9),
    ("rendering/holdout", 3.1),
    ("rendering/holdout_inverse", 1.7),
    ("rendering/holdout_together", 3.1),
    ("rendering/mb_cam_xform", 4.0),
    ("rendering/mb_obj_xform", 15.1),
    ("rendering/phase_dhg", 12.1),
    ("rendering/phase_hg", 11.9),
    ("rendering/phase_isotropic", 12.5),
    ("rendering/phase_multiple", 6.3),
    ("rendering/sparse_eso", 2.3),
    ("rendering/sparse_frustum_eso", 4.5),
    ("rendering/spherical_camera", 4.7),
    ("rendering/trivial", 6.5),
    ("volumes/constant_volume", 1.2),
    ("volumes/fractal_cloud", 7.7),
    ("volumes/multiple_constant_volumes", 7.0),
    ("volumes/uniform_buffer", 8.3),
];

/// Node types whose output is a voxel buffer (for the memory bound).
const BUFFER_NODES: &[&str] = &["Modeler", "ReadVDB", "ReadVoxelBuffer", "VoxelOcclusion"];

fn pvr_graph() -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_default();
    exe.parent().map(|d| d.join("pvr-graph")).unwrap_or_else(|| PathBuf::from("pvr-graph"))
}

struct Measure {
    wall: f64,
    cpu: f64,
    rss_mb: f64,
    stdout: String,
}

/// Runs a command to completion, with its own resource usage (wait4).
fn measure(cmd: &mut Command) -> Result<Measure, String> {
    let start = std::time::Instant::now();
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("could not start {:?}: {e}", cmd.get_program()))?;
    let mut stdout = String::new();
    let mut stderr = String::new();
    use std::io::Read;
    let (mut out, mut err) = (child.stdout.take(), child.stderr.take());
    let reader = std::thread::spawn(move || {
        let mut e = String::new();
        if let Some(s) = err.as_mut() {
            let _ = s.read_to_string(&mut e);
        }
        e
    });
    if let Some(s) = out.as_mut() {
        let _ = s.read_to_string(&mut stdout);
    }
    let (mut status, mut usage) = (0i32, unsafe { std::mem::zeroed::<libc::rusage>() });
    // SAFETY: waits for our own child, which std has not reaped; usage is a valid rusage.
    let r = unsafe { libc::wait4(child.id() as libc::pid_t, &mut status, 0, &mut usage) };
    let wall = start.elapsed().as_secs_f64();
    stderr.push_str(&reader.join().unwrap_or_default());
    if r < 0 || !libc::WIFEXITED(status) || libc::WEXITSTATUS(status) != 0 {
        return Err(format!("{cmd:?} failed: {}", stderr.lines().last().unwrap_or_default()));
    }
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    let cpu = secs(usage.ru_utime) + secs(usage.ru_stime);
    Ok(Measure { wall, cpu, rss_mb: usage.ru_maxrss as f64 / 1024.0, stdout })
}

fn eval(graph: &Path, cache: &Path, sets: &[String]) -> Result<Measure, String> {
    let mut cmd = Command::new(pvr_graph());
    cmd.arg("eval").arg(graph).arg("--json-events").arg("--cache-dir").arg(cache).arg("-q");
    for s in sets {
        cmd.arg("--set").arg(s);
    }
    measure(&mut cmd)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// MB of voxel buffers a run computed, from the summaries in its JSON events.
fn voxel_mb(events: &str) -> f64 {
    let mut mb = 0.0;
    for line in events.lines() {
        let Ok(e) = serde_json::from_str::<serde_json::Value>(line) else { continue };
        if e["event"] != "finished" || !BUFFER_NODES.contains(&e["type"].as_str().unwrap_or("")) {
            continue;
        }
        let s = e["summary"].as_str().unwrap_or("");
        if let Some(v) = s.rsplit(", ").next().and_then(|t| t.strip_suffix(" MB")).and_then(|t| t.parse::<f64>().ok()) {
            mb += v;
        }
    }
    mb
}

/// The first light of a graph and its intensity, for the light-edit runs.
fn light_of(graph: &Path) -> Option<(String, [f64; 3])> {
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(graph).ok()?).ok()?;
    let nodes = doc["nodes"].as_object()?;
    let (id, n) = nodes.iter().find(|(_, n)| n["type"].as_str().is_some_and(|t| t.ends_with("Light")))?;
    let c = match &n["params"]["intensity"] {
        serde_json::Value::Number(x) => [x.as_f64()?; 3],
        serde_json::Value::Array(a) if a.len() == 3 => [a[0].as_f64()?, a[1].as_f64()?, a[2].as_f64()?],
        _ => [1.0; 3],
    };
    Some((id.clone(), c))
}

fn models_a_buffer(graph: &Path) -> bool {
    std::fs::read_to_string(graph).is_ok_and(|t| t.contains("\"Modeler\""))
}

struct Row {
    scene: String,
    pvr: Option<f64>,
    cold: f64,
    cold_cpu: f64,
    rss: f64,
    voxel_mb: f64,
    warm: f64,
    light: Option<f64>,
    models: bool,
}

fn bench_scene(scene: &str, graph: &Path, runs: usize) -> Result<Row, String> {
    let (mut cold, mut cpu, mut rss, mut vox) = (vec![], vec![], vec![], 0.0);
    let mut last_cache = None;
    for _ in 0..runs {
        let cache = tempfile::tempdir().map_err(|e| e.to_string())?;
        let m = eval(graph, cache.path(), &[])?;
        (vox, last_cache) = (voxel_mb(&m.stdout), Some(cache));
        cold.push(m.wall);
        cpu.push(m.cpu);
        rss.push(m.rss_mb);
    }
    let cache = last_cache.ok_or("no runs")?;
    let warm: Vec<f64> = (0..runs).map(|_| eval(graph, cache.path(), &[]).map(|m| m.wall)).collect::<Result<_, _>>()?;
    let light = match light_of(graph) {
        Some((id, c)) => {
            let mut t = Vec::new();
            for r in 0..runs {
                let f = 1.0 + 0.01 * (r + 1) as f64;
                let set = format!("{id}.intensity=[{},{},{}]", c[0] * f, c[1] * f, c[2] * f);
                t.push(eval(graph, cache.path(), &[set])?.wall);
            }
            Some(median(t))
        }
        None => None,
    };
    let pvr = PVR_SECONDS.iter().find(|(s, _)| *s == scene).map(|(_, t)| *t);
    Ok(Row {
        scene: scene.to_string(),
        pvr,
        cold: median(cold),
        cold_cpu: median(cpu),
        rss: median(rss),
        voxel_mb: vox,
        warm: median(warm),
        light,
        models: models_a_buffer(graph),
    })
}

fn scene_table(rows: &[Row]) -> String {
    let mut t = String::from(
        "| scene | PVR (s) | cold (s) | PVR / cold | user+sys (s) | peak RSS (MB) | voxel data (MB) | RSS bound (MB) | warm (s) | light edit (s) | edit / cold |\n\
         |---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in rows {
        let pvr = r.pvr.map_or("–".into(), |p| format!("{p:.1}"));
        let ratio = r.pvr.map_or("–".into(), |p| format!("{:.1}×", p / r.cold));
        let bound = 1.2 * r.voxel_mb + 100.0;
        let (edit, frac) = match r.light {
            Some(l) => (format!("{l:.3}"), if r.models { format!("{:.0}%", 100.0 * l / r.cold) } else { "–".into() }),
            None => ("–".into(), "–".into()),
        };
        t += &format!(
            "| {} | {pvr} | {:.3} | {ratio} | {:.3} | {:.0} | {:.1} | {:.0}{} | {:.3} | {edit} | {frac} |\n",
            r.scene,
            r.cold,
            r.cold_cpu,
            r.rss,
            r.voxel_mb,
            bound,
            if r.rss > bound { " ✗" } else { "" },
            r.warm
        );
    }
    let (pvr_total, cold_total): (f64, f64) =
        rows.iter().map(|r| (r.pvr.unwrap_or(0.0), r.cold)).fold((0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1));
    t += &format!(
        "| **total** | {pvr_total:.1} | {cold_total:.2} | {:.1}× | | | | | {:.2} | | |\n",
        pvr_total / cold_total,
        rows.iter().map(|r| r.warm).sum::<f64>()
    );
    t
}

/// The peer benchmark: vdb_render and pvr-graph on the same .vdb, interleaved.
fn peer(runs: usize) -> Result<String, String> {
    let peers = repo().join("../shared/peers");
    let out = repo().join("graphs/peer/out");
    std::fs::create_dir_all(&out).map_err(|e| e.to_string())?;
    let vdb = out.join("density_256.vdb");
    if !vdb.exists() {
        // Debian's python3 for both: its python3-numpy and python3-openvdb are what the
        // setup installs (a python3 earlier on PATH may have neither).
        let py = |script: &str| Command::new("/usr/bin/python3").arg(peers.join(script)).arg(&out).arg("256").status();
        let (gen, make) = (py("gen_grid.py"), py("make_vdb.py"));
        if !gen.is_ok_and(|s| s.success()) || !make.is_ok_and(|s| s.success()) {
            // No half-written grid for the next run to take as made.
            let _ = std::fs::remove_file(&vdb);
            return Err("could not make the peer grid with /usr/bin/python3: it needs Debian's python3-numpy \
                        and python3-openvdb"
                .into());
        }
    }
    let vdb_png = out.join("vdb_render_256.png");
    let graph = repo().join("graphs/peer/vdb_render.json");
    let (mut theirs, mut ours) = (vec![], vec![]);
    for _ in 0..runs {
        let mut v = Command::new("vdb_render");
        v.arg(&vdb).arg(&vdb_png).args(["-res", "640x480", "-translate", "0,0,2", "-lookat", "0,0,0", "-fov", "44.8"]);
        v.args(["-light", "0.577,0.577,0.577,1,1,1", "-scatter", "10,10,10", "-absorb", "1,1,1"]);
        v.args(["-step", "1", "-shadowstep", "3", "-cpus", "0"]);
        theirs.push(measure(&mut v)?);
        let mut p = Command::new(pvr_graph());
        p.arg("eval").arg(&graph).arg("--no-cache").arg("-q");
        ours.push(measure(&mut p)?);
    }
    side_by_side(&vdb_png, &out.join("pvr_graph_256.png"), &repo().join("docs/peer_side_by_side.png"))?;
    let row = |name: &str, m: &[Measure]| {
        format!(
            "| {name} | {:.3} | {:.3} | {:.0} |\n",
            median(m.iter().map(|x| x.wall).collect()),
            median(m.iter().map(|x| x.cpu).collect()),
            median(m.iter().map(|x| x.rss_mb).collect())
        )
    };
    Ok(format!(
        "| renderer | wall (s) | user+sys (s) | peak RSS (MB) |\n|---|---:|---:|---:|\n{}{}",
        row("vdb_render (OpenVDB 10)", &theirs),
        row("pvr-graph", &ours)
    ))
}

fn side_by_side(a: &Path, b: &Path, out: &Path) -> Result<(), String> {
    let read = |p: &Path| {
        pvr_imageio::decode_png(&std::fs::read(p).map_err(|e| format!("{}: {e}", p.display()))?)
            .map_err(|e| e.to_string())
    };
    let ((wa, ha, pa), (wb, hb, pb)) = (read(a)?, read(b)?);
    if ha != hb {
        return Err("the two renders differ in height".into());
    }
    let mut rgba = Vec::with_capacity((wa + wb) * ha * 4);
    for y in 0..ha {
        rgba.extend_from_slice(&pa[y * wa * 4..(y + 1) * wa * 4]);
        rgba.extend_from_slice(&pb[y * wb * 4..(y + 1) * wb * 4]);
    }
    let png = pvr_imageio::encode_png(wa + wb, ha, rgba).map_err(|e| e.to_string())?;
    std::fs::create_dir_all(out.parent().unwrap_or(Path::new("."))).map_err(|e| e.to_string())?;
    std::fs::write(out, png).map_err(|e| e.to_string())
}

const USAGE: &str = "usage: pvr-bench [--runs N] [--peer] [--write BENCHMARKS.md] [SCENE...]";

/// The command line: runs per measurement, the file to write, whether to run the peer
/// benchmark, and the scenes to run (all where none is named).
struct Options {
    runs: usize,
    write: Option<String>,
    peer: bool,
    filter: Vec<String>,
}

/// `Options` from the arguments; Err(message) for `--help` (the usage) and for unknown
/// flags or bad values.
fn parse_args(args: &[String]) -> Result<Options, String> {
    let mut o = Options { runs: 3, write: None, peer: false, filter: Vec::new() };
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--runs" => {
                let v = it.next().ok_or("--runs needs a number")?;
                o.runs = v.parse().ok().filter(|&n| n > 0).ok_or(format!("--runs: not a positive number: {v}"))?;
            }
            "--write" => o.write = Some(it.next().ok_or("--write needs a file")?.clone()),
            "--peer" => o.peer = true,
            "--help" | "-h" => return Err(USAGE.to_string()),
            f if f.starts_with('-') => return Err(format!("unknown option {f}\n{USAGE}")),
            scene => o.filter.push(scene.to_string()),
        }
    }
    Ok(o)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Options { runs, write, peer: with_peer, filter } = match parse_args(&args) {
        Ok(o) => o,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(if args.iter().any(|a| a == "--help" || a == "-h") { 0 } else { 2 });
        }
    };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut rows = Vec::new();
    let scenes = graphs(&filter);
    if scenes.is_empty() {
        eprintln!("no scene under graphs/pvr matches {filter:?}\n{USAGE}");
        std::process::exit(2);
    }
    for (scene, graph) in scenes {
        match bench_scene(&scene, &graph, runs) {
            Ok(r) => {
                eprintln!("{scene}: cold {:.3} s, warm {:.3} s, RSS {:.0} MB", r.cold, r.warm, r.rss);
                rows.push(r);
            }
            Err(e) => eprintln!("{scene}: {e}"),
        }
    }
    let mut md = format!(
        "# Benchmarks\n\nMeasured by `target/release/pvr-bench --runs {runs}{}` on a machine with {cores} cores: \
         each number is the median of {runs} whole-process runs of `pvr-graph eval` (cold: a fresh, empty cache; \
         warm: nothing changed; light edit: a new intensity for the scene's first light). PVR's times are the \
         original single-threaded renderer's on a machine of the same kind. RSS bound: 1.2 × voxel data + 100 MB.\n\n",
        if with_peer { " --peer" } else { "" }
    );
    md += &scene_table(&rows);
    if with_peer {
        match peer(runs.max(3)) {
            Ok(t) => {
                md += "\n## Peer: OpenVDB's vdb_render\n\n\
                       The 256³ grid of ../shared/peers as a .vdb; vdb_render at 640×480, step 1 voxel, shadow step 3, \
                       one directional light from (1, 1, 1); pvr-graph renders `graphs/peer/vdb_render.json` (ReadVDB, \
                       DistantLight, RaymarchOccluder at 3 voxels, UniformRaymarcher at 1 voxel, cold, no cache), the two \
                       interleaved in one run. Left vdb_render, right pvr-graph:\n\n\
                       ![side by side](docs/peer_side_by_side.png)\n\n";
                md += &t;
            }
            Err(e) => md += &format!("\nPeer benchmark not run: {e}\n"),
        }
    }
    print!("{md}");
    if let Some(path) = write {
        if let Err(e) = std::fs::write(&path, &md) {
            eprintln!("cannot write {path}: {e}");
            std::process::exit(1);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(args: &[&str]) -> Result<Options, String> {
        parse_args(&args.iter().map(|a| a.to_string()).collect::<Vec<_>>())
    }

    #[test]
    fn arguments_are_parsed_or_refused_with_the_usage() {
        let o = parse(&["--runs", "5", "rendering/trivial", "--peer", "--write", "B.md", "holdout"]).unwrap();
        assert_eq!((o.runs, o.write.as_deref(), o.peer), (5, Some("B.md"), true));
        assert_eq!(o.filter, ["rendering/trivial", "holdout"]);
        let o = parse(&[]).unwrap();
        assert_eq!((o.runs, o.write, o.peer, o.filter.len()), (3, None, false, 0));
        assert_eq!(parse(&["--help"]).err().as_deref(), Some(USAGE));
        for (bad, says) in [
            (&["--runs"][..], "--runs needs a number"),
            (&["--runs", "0"], "not a positive number: 0"),
            (&["--runs", "x"], "not a positive number: x"),
            (&["--write"], "--write needs a file"),
            (&["--fast"], "unknown option --fast"),
        ] {
            let e = parse(bad).err().unwrap_or_default();
            assert!(e.contains(says), "{bad:?}: {e}");
        }
    }
}
