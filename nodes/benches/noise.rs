//! Noise kernels: Perlin, vector Perlin and 8-octave fBm (scalar, vector, and bounded to
//! [-0.2, 0.2] as pyroclastic modelling asks, one point at a time and in batches of a
//! row's 512) evaluations per second.
//!
//! `cargo bench -p pvr-nodes --bench noise`

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use pvr_nodes::noise::fbm::{Bounded, BoundedFbm, Fbm};
use pvr_nodes::noise::fbm_batch::FbmBatch;
use pvr_nodes::noise::perlin::{perlin3, perlin3_vec, NoiseKind};
use pvr_nodes::util::rand::Rand48;

const EVALS: usize = 100_000;

fn points() -> Vec<[f32; 3]> {
    let mut rng = Rand48::new(3);
    (0..EVALS).map(|_| [0, 1, 2].map(|_| (rng.nextf() * 100.0) as f32)).collect()
}

fn noise(c: &mut Criterion) {
    let pts = points();
    let fbm = Fbm { noise: NoiseKind::Perlin, scale: 1.0, octaves: 8.0, gain: 0.5, lacunarity: 1.92 };
    let mut g = c.benchmark_group("noise");
    g.throughput(Throughput::Elements(EVALS as u64));
    g.bench_function("perlin3", |b| b.iter(|| pts.iter().map(|p| perlin3(black_box(*p))).sum::<f32>()));
    g.bench_function("perlin3_vec", |b| b.iter(|| pts.iter().map(|p| perlin3_vec(black_box(*p))[1]).sum::<f32>()));
    g.bench_function("fbm_8_octaves", |b| b.iter(|| pts.iter().map(|p| fbm.eval(black_box(*p))).sum::<f32>()));
    g.bench_function("fbm_vec_8_octaves", |b| {
        b.iter(|| pts.iter().map(|p| fbm.eval_vec(black_box(*p))[1]).sum::<f32>())
    });
    g.bench_function("fbm_bounded_8_octaves", |b| {
        b.iter(|| {
            pts.iter().filter(|p| matches!(fbm.eval_bounded(black_box(**p), -0.2, 0.2), Bounded::Value(_))).count()
        })
    });
    let (bounded, mut batch) = (BoundedFbm::new(fbm), FbmBatch::default());
    g.bench_function("fbm_bounded_8_octaves_batch_512", |b| {
        b.iter(|| {
            let mut valued = 0;
            for row in pts.chunks(512) {
                batch.clear();
                row.iter().for_each(|&p| batch.push(black_box(p), -0.2, 0.2));
                bounded.eval_batch(&mut batch);
                valued += (0..row.len()).filter(|&i| matches!(batch.result(i), Bounded::Value(_))).count();
            }
            valued
        })
    });
    g.finish();
}

criterion_group!(benches, noise);
criterion_main!(benches);
