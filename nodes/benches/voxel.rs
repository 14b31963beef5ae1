//! Voxel-buffer kernels: trilinear lookups per second (random and coherent, dense and
//! sparse 256³) and disk-cache write/read throughput of a dense 256³ buffer.
//!
//! `cargo bench -p pvr-nodes --bench voxel`

use std::sync::Arc;

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use glam::DVec3;
use pvr_engine::cache::DiskCache;
use pvr_engine::{Decoder, Encoder, Key};
use pvr_nodes::field::interp::linear;
use pvr_nodes::field::{Mapping, VoxelBuffer};
use pvr_nodes::util::bbox::BBox;
use pvr_nodes::util::rand::Rand48;

const N: usize = 256;
const LOOKUPS: usize = 100_000;

fn buffer(sparse: bool) -> VoxelBuffer {
    let m = Mapping::from_bounds(&BBox { min: DVec3::splat(-1.0), max: DVec3::splat(1.0) }, [N; 3]);
    let mut b = if sparse { VoxelBuffer::sparse(m, 16) } else { VoxelBuffer::dense(m) };
    // A ball: the sparse buffer allocates only the blocks it touches (about half).
    for k in 0..N {
        for j in 0..N {
            for i in 0..N {
                let p = DVec3::new(i as f64, j as f64, k as f64) / N as f64 - DVec3::splat(0.5);
                let d = 0.45 - p.length();
                if d > 0.0 {
                    b.set(i, j, k, [d as f32; 3]);
                }
            }
        }
    }
    b
}

fn points(coherent: bool) -> Vec<DVec3> {
    let mut rng = Rand48::new(1);
    if coherent {
        // Points along rays: consecutive lookups a fraction of a voxel apart.
        let mut out = Vec::with_capacity(LOOKUPS);
        while out.len() < LOOKUPS {
            let o = DVec3::new(rng.nextf_range(20.0, 236.0), rng.nextf_range(20.0, 236.0), 0.5);
            for s in 0..1000 {
                out.push(o + DVec3::new(0.1, 0.05, 0.255) * s as f64);
            }
        }
        out
    } else {
        (0..LOOKUPS)
            .map(|_| DVec3::new(rng.nextf_range(0.5, 255.5), rng.nextf_range(0.5, 255.5), rng.nextf_range(0.5, 255.5)))
            .collect()
    }
}

fn lookups(c: &mut Criterion) {
    let mut g = c.benchmark_group("trilinear");
    g.throughput(Throughput::Elements(LOOKUPS as u64));
    for (name, sparse) in [("dense", false), ("sparse16", true)] {
        let b = buffer(sparse);
        for (order, coherent) in [("random", false), ("coherent", true)] {
            let pts = points(coherent);
            g.bench_function(format!("{name}_{order}"), |bench| {
                bench.iter(|| {
                    let mut acc = 0.0f32;
                    for p in &pts {
                        acc += linear(&b, *p)[0];
                    }
                    black_box(acc)
                })
            });
        }
    }
    g.finish();
}

fn cache_io(c: &mut Criterion) {
    let b = Arc::new(buffer(false));
    let dir = tempfile::tempdir().unwrap();
    let cache = DiskCache::open(dir.path(), u64::MAX).unwrap();
    let key = Key([3; 32]);
    let bytes = b.memory_bytes() as u64;
    let mut g = c.benchmark_group("cache_dense256");
    g.sample_size(10);
    g.throughput(Throughput::Bytes(bytes));
    g.bench_function("write", |bench| {
        bench.iter(|| {
            let mut enc = Encoder::standalone();
            b.encode_into(&mut enc);
            cache.write(&key, "Modeler", &[], &enc.into_bytes()).unwrap();
        })
    });
    g.bench_function("read", |bench| {
        bench.iter(|| {
            let entry = cache.read(&key).unwrap().unwrap();
            black_box(VoxelBuffer::decode_from(&mut Decoder::new(entry.payload(), vec![])).unwrap())
        })
    });
    g.finish();
}

criterion_group!(benches, lookups, cache_io);
criterion_main!(benches);
