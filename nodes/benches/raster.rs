//! Rasterization throughput: voxels per second for PyroclasticPoint and PyroclasticLine,
//! instances per second for the three instancers, each on 1 and 2 threads.
//!
//! `cargo bench -p pvr-nodes --bench raster`

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use pvr_nodes::testing::eval_graph_threads;
use serde_json::{json, Value};

fn graph(prim: Value, geo: Value, res: i64) -> Value {
    json!({"format": "pvr-graph/1", "nodes": {
        "geo": geo, "prim": prim,
        "density": {"type": "Modeler", "inputs": {"primitives": ["prim"]}, "params": {"resolution": res}}}})
}

fn bench_case(c: &mut Criterion, name: &str, g: Value, elements: u64) {
    let mut group = c.benchmark_group(name);
    group.sample_size(10);
    group.throughput(Throughput::Elements(elements));
    for threads in [1, 2] {
        group.bench_function(format!("{threads}_threads"), |b| {
            b.iter(|| eval_graph_threads(g.clone(), &["density"], threads))
        });
    }
    group.finish();
}

fn rasterization(c: &mut Criterion) {
    let origin = json!({"type": "Particles", "params": {"points": {"P": [[0, 0, 0]]}}});
    let res = 96;
    bench_case(
        c,
        "pyroclastic_point_voxels",
        graph(json!({"type": "PyroclasticPoint", "inputs": {"geometry": "geo"}}), origin.clone(), res),
        (res * res * res) as u64,
    );
    let n = 40;
    let pts: Vec<[f64; 3]> =
        (0..n).map(|i| [-1.0 + 2.0 * i as f64 / (n - 1) as f64, (i as f64 * 0.3).sin() * 0.3, 0.0]).collect();
    let line = json!({"type": "Polygons", "params": {"points": {"P": pts, "T": vec![[1, 0, 0]; n], "N": vec![[0, 1, 0]; n], "u": (0..n).map(|i| i as f64 / (n - 1) as f64).collect::<Vec<_>>()}, "polygons": [(0..n).collect::<Vec<_>>()]}});
    let lres = 128;
    // The line's buffer is about 2.6 × 0.9 × 0.7 of its longest edge.
    let line_voxels = (lres as f64 * lres as f64 * 0.35 * lres as f64 * 0.27) as u64;
    bench_case(
        c,
        "pyroclastic_line_voxels",
        graph(
            json!({"type": "PyroclasticLine", "inputs": {"geometry": "geo"}, "params": {"radius": 0.2, "amplitude": 0.5}}),
            line.clone(),
            lres,
        ),
        line_voxels,
    );
    let pts10: Vec<[f64; 3]> = (0..10).map(|i| [i as f64 * 0.2 - 1.0, 0.0, 0.0]).collect();
    let particles = json!({"type": "Particles", "params": {"points": {"P": pts10}}});
    bench_case(
        c,
        "sphere_instances",
        graph(
            json!({"type": "SphereInstancer", "inputs": {"geometry": "geo"}, "params": {"num_points": 20000, "radius": 0.3, "instance_radius": 0.002, "density_noise": true}}),
            particles,
            128,
        ),
        200_000,
    );
    bench_case(
        c,
        "line_instances",
        graph(
            json!({"type": "LineInstancer", "inputs": {"geometry": "geo"}, "params": {"num_points": 200000, "radius": 0.1, "instance_radius": 0.002, "density_noise": true}}),
            line,
            128,
        ),
        200_000,
    );
    let grid: Vec<[f64; 3]> =
        (0..100).map(|i| [(i % 10) as f64 * 0.2 - 1.0, (i / 10) as f64 * 0.2 - 1.0, 0.0]).collect();
    let mesh = json!({"type": "Meshes", "params": {"points": {"P": grid, "N": vec![[0, 0, 1]; 100]}, "meshes": [{"rows": 10, "cols": 10}]}});
    bench_case(
        c,
        "surface_instances",
        graph(
            json!({"type": "SurfaceInstancer", "inputs": {"geometry": "geo"}, "params": {"num_points": 200000, "thickness": 0.1, "instance_radius": 0.002, "density_noise": true}}),
            mesh,
            128,
        ),
        200_000,
    );
}

criterion_group!(benches, rasterization);
criterion_main!(benches);
