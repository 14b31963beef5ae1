//! Raymarching kernels: density samples per second along primary rays (physical sampler,
//! one unshadowed light) and shadow rays (transmittance only) through a dense 256³ buffer,
//! on one and two threads; and transmittance-map lookups per second.
//!
//! `cargo bench -p pvr-nodes --bench raymarch`

use std::cell::Cell;
use std::sync::Arc;

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use glam::DVec3;
use pvr_nodes::render::light::{Light, LightValue};
use pvr_nodes::render::phase::Phase;
use pvr_nodes::render::raymarcher::{Raymarcher, Scratch, UniformRaymarcher};
use pvr_nodes::render::volume::{Attr, Interval, RayState, Volume};
use pvr_nodes::render::voxel_volume::as_volume;
use pvr_nodes::testing::eval_graph;
use pvr_nodes::util::bbox::BBox;
use pvr_nodes::util::rand::Rand48;
use rayon::prelude::*;
use serde_json::json;

const RAYS: usize = 96;

/// A 256³ dense ball (a Point primitive) as a VoxelVolume, a point light, and a spot
/// light shadowed by a transmittance map of it.
fn scene() -> (Arc<dyn Volume>, Arc<Light>, Arc<Light>) {
    let g = json!({"format": "pvr-graph/1", "nodes": {
        "points": {"type": "Particles", "params": {"points": {"P": [[0, 0, 0]]}}},
        "ball": {"type": "Point", "inputs": {"geometry": "points"}, "params": {"radius": 1.0, "density": 4.0}},
        "density": {"type": "Modeler", "inputs": {"primitives": ["ball"]}, "params": {"resolution": 256}},
        "volume": {"type": "VoxelVolume", "inputs": {"buffer": "density"}, "params": {"attributes": {"scattering": 2}}},
        "key": {"type": "PointLight", "params": {"position": [5, 5, 5]}},
        "spot": {"type": "SpotLight", "params": {"position": [0, 0, 6], "fov": 30.0, "resolution": [256, 256]}},
        "map": {"type": "TransmittanceMap", "inputs": {"light": "spot", "volume": "volume"}, "params": {"samples": 32}},
        "shadow": {"type": "TransmittanceMapOccluder", "inputs": {"light": "spot", "map": "map"}}}});
    let v = eval_graph(g, &["volume", "key", "shadow"]);
    let light = |i: usize| pvr_engine::downcast::<LightValue>(&v[i]).unwrap().0.clone();
    (as_volume(&v[0]).unwrap(), light(1), light(2))
}

thread_local!(static SAMPLES: Cell<u64> = const { Cell::new(0) });

/// Counts the samples a raymarch takes (used once, untimed, to size the throughput).
struct Counting(Arc<dyn Volume>);

impl Volume for Counting {
    fn type_name(&self) -> &'static str {
        "Counting"
    }
    fn sample(&self, attr: Attr, ws_p: DVec3, time: f64) -> [f32; 3] {
        self.0.sample(attr, ws_p, time)
    }
    fn sample_physical(&self, ws_p: DVec3, time: f64, a: bool, e: bool) -> [[f32; 3]; 3] {
        SAMPLES.with(|s| s.set(s.get() + 1));
        self.0.sample_physical(ws_p, time, a, e)
    }
    fn has(&self, attr: Attr) -> bool {
        self.0.has(attr)
    }
    fn intersect(&self, ray: &RayState, out: &mut Vec<Interval>) {
        self.0.intersect(ray, out)
    }
    /// Forwarded, so that the count is of samples really taken (empty space stepped over
    /// is not counted).
    fn empty_ranges(&self, ray: &RayState, intervals: &[Interval], out: &mut Vec<(f64, f64)>) {
        self.0.empty_ranges(ray, intervals, out)
    }
    fn ws_bounds(&self) -> BBox {
        self.0.ws_bounds()
    }
    fn phase(&self) -> &Phase {
        self.0.phase()
    }
    fn info(&self) -> Vec<String> {
        vec![]
    }
}

/// A RAYS² bundle from z = 4 through the ball, primary or shadow.
fn rays(shadow: bool) -> Vec<RayState> {
    let mut out = Vec::with_capacity(RAYS * RAYS);
    for y in 0..RAYS {
        for x in 0..RAYS {
            let target = DVec3::new(x as f64 / RAYS as f64 * 1.6 - 0.8, y as f64 / RAYS as f64 * 1.6 - 0.8, 0.0);
            let origin = DVec3::new(0.0, 0.0, 4.0);
            let mut r = RayState::primary(origin, (target - origin).normalize(), 0.0);
            if shadow {
                r.depth = 1;
                r.transmittance_only = true;
            }
            out.push(r);
        }
    }
    out
}

fn march_all(rm: &Raymarcher, volume: &dyn Volume, rays: &[RayState], lights: &[Arc<Light>]) -> f32 {
    rays.par_chunks(RAYS)
        .map_init(Scratch::default, |s, chunk| {
            chunk.iter().map(|r| rm.integrate(r, volume, lights, s).transmittance[0]).sum::<f32>()
        })
        .sum()
}

fn raymarch(c: &mut Criterion) {
    let (volume, key, _) = scene();
    // No early termination: every ray takes every step, so the count is exact.
    let rm: Raymarcher = UniformRaymarcher { early_termination: false, ..Default::default() }.into();
    let mut g = c.benchmark_group("raymarch_dense256");
    g.sample_size(10);
    for (name, shadow) in [("primary_samples", false), ("shadow_samples", true)] {
        let rays = rays(shadow);
        let lights = if shadow { vec![] } else { vec![key.clone()] };
        let counting = Counting(volume.clone());
        SAMPLES.with(|s| s.set(0));
        let mut scratch = Scratch::default();
        for r in &rays {
            rm.integrate(r, &counting, &lights, &mut scratch);
        }
        g.throughput(Throughput::Elements(SAMPLES.with(Cell::get)));
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            g.bench_function(format!("{name}/{threads}_threads"), |b| {
                b.iter(|| pool.install(|| black_box(march_all(&rm, volume.as_ref(), &rays, &lights))))
            });
        }
    }
    g.finish();
}

fn transmittance_map(c: &mut Criterion) {
    let (_, _, shadow) = scene();
    let mut rng = Rand48::new(4);
    let pts: Vec<DVec3> = (0..100_000)
        .map(|_| DVec3::new(rng.nextf_range(-0.9, 0.9), rng.nextf_range(-0.9, 0.9), rng.nextf_range(-0.9, 0.9)))
        .collect();
    let ray = RayState::primary(DVec3::ZERO, DVec3::Z, 0.0);
    let mut g = c.benchmark_group("transmittance_map");
    g.throughput(Throughput::Elements(pts.len() as u64));
    g.bench_function("lookups_1_thread", |b| {
        b.iter(|| pts.iter().map(|p| shadow.occluder.sample(*p, shadow.position, &ray)[0]).sum::<f32>())
    });
    g.finish();
}

criterion_group!(benches, raymarch, transmittance_map);
criterion_main!(benches);
