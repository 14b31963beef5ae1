//! `SphereInstancer` (PVR 8.3, `Inst::Sphere`): points scattered inside (fill) or on a
//! sphere around each input point, with Imath's Rand48 stream seeded per point.
//!
//! Every param is also read per input point from a same-named, same-typed attribute:
//! `P`, `v`, `density` (vector), `radius`, `instance_radius` and the noise floats (float),
//! `num_points`, `fill`, `seed`, `density_noise`, `displacement_noise` (int).
//! Displacement is divided by the radius, as in PVR.

use std::sync::Arc;

use glam::DVec3;
use pvr_engine::{ComputeCtx, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, Params, PortSpec, Value};
use serde_json::json;

use super::columns::{Columns, ColumnsMut};
use super::{f3, noise_params, to_d};
use crate::geo::attr::AttrTable;
use crate::geo::Geometry;
use crate::model::primitive::{Chunks, Instancer};
use crate::noise::{Fbm, NoiseKind};
use crate::util::bbox::BBox;
use crate::util::rand::Rand48;
use rayon::prelude::*;

/// One try of Imath's `solidSphereRand<V3f>` (`fill`) or `hollowSphereRand<V3f>`: three
/// draws in [-1, 1], kept if inside the unit ball (hollow: and not at its centre, then
/// pushed to the sphere). Every try takes three draws, kept or not.
fn sphere_try(rng: &mut Rand48, fill: bool) -> Option<[f32; 3]> {
    let v = [rng.nextf_range(-1.0, 1.0) as f32, rng.nextf_range(-1.0, 1.0) as f32, rng.nextf_range(-1.0, 1.0) as f32];
    let l2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    if fill {
        return (l2 <= 1.0).then_some(v);
    }
    let l = l2.sqrt();
    (l <= 1.0 && l != 0.0).then(|| [v[0] / l, v[1] / l, v[2] / l])
}

/// Imath `solidSphereRand<V3f>`: components in [-1, 1] until inside the unit ball.
pub fn solid_sphere_rand(rng: &mut Rand48) -> [f32; 3] {
    loop {
        if let Some(v) = sphere_try(rng, true) {
            return v;
        }
    }
}

/// Imath `hollowSphereRand<V3f>`: a point in the ball, pushed to the unit sphere.
pub fn hollow_sphere_rand(rng: &mut Rand48) -> [f32; 3] {
    loop {
        if let Some(v) = sphere_try(rng, false) {
            return v;
        }
    }
}

/// Tries per parallel block of `sphere_draws`.
const TRY_BLOCK: usize = 4096;

/// The first `n` points `solid_sphere_rand` (`fill`) or `hollow_sphere_rand` gives on
/// `seed`'s stream after its first `skip` draws. Try t takes draws skip + 3t..+3 however
/// the tries before it went, so blocks of tries run in parallel, each block's stream
/// skipped to its start, and their kept points are joined in order.
fn sphere_draws(seed: u64, skip: u64, n: usize, fill: bool) -> Vec<[f32; 3]> {
    let mut out = Vec::with_capacity(n);
    let mut first_try = 0;
    while out.len() < n {
        // More than half the tries are kept (π/6 of them); ask for twice the rest.
        let blocks = (2 * (n - out.len())).div_ceil(TRY_BLOCK);
        let kept: Vec<Vec<[f32; 3]>> = (0..blocks)
            .into_par_iter()
            .map(|b| {
                let mut rng = Rand48::new(seed);
                rng.skip(skip + 3 * (first_try + b * TRY_BLOCK) as u64);
                (0..TRY_BLOCK).filter_map(|_| sphere_try(&mut rng, fill)).collect()
            })
            .collect();
        first_try += blocks * TRY_BLOCK;
        for v in kept.into_iter().flatten() {
            if out.len() == n {
                break;
            }
            out.push(v);
        }
    }
    out
}

#[derive(Clone, Debug)]
pub struct Sphere {
    p: Params,
}

/// Instances per chunk handed to the Modeler (`instantiate_chunks`): at least this many.
const CHUNK_INSTANCES: usize = 1 << 16;

struct PointState {
    center: [f32; 3],
    v: [f32; 3],
    radius: f32,
    instance_radius: f32,
    density: [f32; 3],
    num_points: usize,
    fill: bool,
    seed: i32,
    dens: Option<Fbm>,
    disp: Option<(Fbm, f32)>,
}

impl Sphere {
    fn state(&self, t: &AttrTable, i: usize) -> PointState {
        let p = &self.p;
        let float = |n: &str| t.lookup_float(n, p.f32(n)).at(i);
        let int = |n: &str, d: i64| t.lookup_int(n, d as i32).at(i);
        let vec = |n: &str| t.lookup_vector(n, f3(p.vec3(n))).at(i);
        let fbm = |prefix: &str| Fbm {
            noise: NoiseKind::Perlin,
            scale: float(&format!("{prefix}_scale")),
            octaves: float(&format!("{prefix}_octaves")),
            gain: float(&format!("{prefix}_octave_gain")),
            lacunarity: float(&format!("{prefix}_lacunarity")),
        };
        PointState {
            center: t.lookup_vector("P", [0.0; 3]).at(i),
            v: vec("v"),
            radius: float("radius"),
            instance_radius: float("instance_radius"),
            density: vec("density"),
            num_points: int("num_points", p.i64("num_points")).max(0) as usize,
            fill: int("fill", p.bool("fill") as i64) != 0,
            seed: int("seed", p.i64("seed")),
            dens: (int("density_noise", p.bool("density_noise") as i64) != 0).then(|| fbm("density_noise")),
            disp: (int("displacement_noise", p.bool("displacement_noise") as i64) != 0)
                .then(|| (fbm("displacement_noise"), float("displacement_noise_amplitude"))),
        }
    }

    /// The instances of `states`, in order: each input point's are independent, so they
    /// are made in parallel, straight into their part of the columns.
    fn instances(states: &[PointState], ctx: &ComputeCtx) -> Result<Columns, NodeError> {
        let mut out = Columns::zeroed(states.iter().map(|st| st.num_points).sum());
        let runs = out.runs_mut(states.iter().map(|st| st.num_points));
        runs.into_par_iter().zip(states).for_each(|(run, st)| {
            if !ctx.cancelled() {
                Self::instance(st, run);
            }
        });
        ctx.check_cancel()?;
        Ok(out)
    }

    /// One input point's instances.
    fn instance(st: &PointState, out: ColumnsMut) {
        let seed = st.seed as u32 as u64;
        let mut rng = Rand48::new(seed);
        let offset = [
            rng.nextf_range(-100.0, 100.0) as f32,
            rng.nextf_range(-100.0, 100.0) as f32,
            rng.nextf_range(-100.0, 100.0) as f32,
        ];
        // The stream goes on past the offset's three draws, its tries found in parallel.
        let ls = sphere_draws(seed, 3, st.num_points, st.fill);
        out.par_fill(|i| {
            let ls = ls[i];
            let ns = [ls[0] + offset[0], ls[1] + offset[1], ls[2] + offset[2]];
            let mut p =
                [st.center[0] + ls[0] * st.radius, st.center[1] + ls[1] * st.radius, st.center[2] + ls[2] * st.radius];
            if let Some((f, amp)) = &st.disp {
                let d = f.eval_vec(ns);
                let k = amp / st.radius;
                for a in 0..3 {
                    p[a] += d[a] * k;
                }
            }
            let mut density = st.density;
            if let Some(f) = &st.dens {
                let n = f.eval(ns);
                density = density.map(|x| x * n);
            }
            (p, st.v, st.instance_radius, density)
        });
    }
}

impl Instancer for Sphere {
    fn type_name(&self) -> &'static str {
        "SphereInstancer"
    }

    fn ws_bounds(&self, geo: &Geometry, dt: f64) -> BBox {
        let mut b = BBox::EMPTY;
        let Some(t) = &geo.particles else { return b };
        for i in 0..t.len {
            let st = self.state(t, i);
            let displ = st.disp.map_or(0.0, |(f, amp)| {
                let (lo, hi) = f.range();
                amp * lo.abs().max(hi.abs())
            });
            let pad = DVec3::splat((st.radius + displ) as f64);
            let c = to_d(st.center);
            for c in [c, c + to_d(st.v) * dt] {
                b.extend(c + pad);
                b.extend(c - pad);
            }
        }
        b
    }

    fn instantiate(&self, geo: &Geometry, ctx: &ComputeCtx) -> Result<Geometry, NodeError> {
        let Some(t) = &geo.particles else {
            ctx.warn("SphereInstancer input has no particles; nothing to instance");
            return Ok(Geometry::default());
        };
        let states: Vec<PointState> = (0..t.len).map(|i| self.state(t, i)).collect();
        Ok(Self::instances(&states, ctx)?.into_geometry())
    }

    /// Chunks of consecutive input points, each of `CHUNK_INSTANCES` instances or more
    /// (the last may hold fewer), so the Modeler never holds every instance at once.
    fn instantiate_chunks<'a>(
        &'a self,
        geo: &'a Geometry,
        ctx: &'a ComputeCtx,
    ) -> Result<(usize, Chunks<'a>), NodeError> {
        let Some(t) = &geo.particles else {
            ctx.warn("SphereInstancer input has no particles; nothing to instance");
            return Ok((0, Box::new(std::iter::empty())));
        };
        let mut groups: Vec<Vec<PointState>> = vec![];
        let (mut total, mut in_last) = (0, 0);
        for i in 0..t.len {
            let st = self.state(t, i);
            let n = st.num_points;
            match groups.last_mut() {
                Some(last) if in_last < CHUNK_INSTANCES => last.push(st),
                _ => {
                    groups.push(vec![st]);
                    in_last = 0;
                }
            }
            (total, in_last) = (total + n, in_last + n);
        }
        let chunks = groups.into_iter().map(move |g| Ok(Self::instances(&g, ctx)?.into_geometry()));
        Ok((total, Box::new(chunks)))
    }

    fn describe(&self, geo: &Geometry) -> String {
        format!("Sphere processing {} input points", geo.num_points())
    }
}

pub struct SphereInstancerNode;

impl NodeType for SphereInstancerNode {
    fn decl(&self) -> NodeDecl {
        let mut params = noise_params(false);
        params.extend([
            ParamSpec::new("radius", ParamKind::Float { min: 0.0, max: f64::INFINITY }, json!(1.0), "sphere radius"),
            ParamSpec::new("density", ParamKind::Color, json!([1.0, 1.0, 1.0]), "instance density"),
            ParamSpec::new("v", ParamKind::Vec3, json!([0.0, 0.0, 0.0]), "velocity"),
            ParamSpec::new("fill", ParamKind::Bool, json!(false), "fill the sphere (else its surface only)"),
        ]);
        NodeDecl {
            type_name: "SphereInstancer",
            doc: "Scatters instance points in or on a sphere around each input point (PVR 8.3).",
            version: 1,
            inputs: vec![PortSpec::one("geometry", "Geometry", "particles")],
            output: "Primitive",
            params,
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        super::instancer_primitive(
            ctx,
            self.decl(),
            |g| g.particles.as_ref(),
            Arc::new(Sphere { p: ctx.params.clone() }),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::attr::AttrData;
    use pvr_engine::events::NullSink;
    use pvr_engine::{Globals, NodeType};

    /// erand48 by hand: X ← (0x5DEECE66D·X + 0xB) mod 2^48, starting from Imath's seeding.
    fn erand48_stream(seed: u64, n: usize) -> Vec<f64> {
        let s = seed.wrapping_mul(0xa5a5_73a5) ^ 0x5a5a_5a5a;
        let mut x = (s & 0xffff) | (((s >> 16) & 0xffff) << 16) | ((s & 0xffff) << 32);
        (0..n)
            .map(|_| {
                x = (0x5_DEEC_E66Du64.wrapping_mul(x) + 0xB) & ((1 << 48) - 1);
                x as f64 / 2f64.powi(48)
            })
            .collect()
    }

    #[test]
    fn first_instances_with_seed_1_follow_the_rand48_stream() {
        let geo = Geometry::particles_only(AttrTable {
            len: 1,
            attrs: vec![("P".into(), AttrData::Vector(vec![[1.0, 2.0, 3.0]]))],
        });
        let p = crate::testing::params(
            &SphereInstancerNode.decl(),
            json!({"num_points": 3, "fill": true, "radius": 0.5, "seed": 1}),
        );
        let params = pvr_engine::Params::new(Default::default(), ".".into());
        let g = Globals::default();
        let ctx = ComputeCtx::for_test(&params, vec![], &g, &NullSink);
        let out = Sphere { p }.instantiate(&geo, &ctx).unwrap();
        let pos = out.particles.unwrap().vector("P").unwrap().to_vec();
        // Draws 0-2 are the noise offset; then rejection sampling in [-1, 1]³.
        let stream = erand48_stream(1, 200);
        let mut k = 3;
        let mut expect = Vec::new();
        while expect.len() < 3 {
            let v: Vec<f32> = (0..3).map(|a| (-(1.0 - stream[k + a]) + stream[k + a]) as f32).collect();
            k += 3;
            if v.iter().map(|x| x * x).sum::<f32>() <= 1.0 {
                expect.push([1.0 + v[0] * 0.5, 2.0 + v[1] * 0.5, 3.0 + v[2] * 0.5]);
            }
        }
        assert_eq!(pos, expect);
    }

    /// The chunks hold `instantiate`'s instances in order, each chunk but the last
    /// `CHUNK_INSTANCES` or more, with the total count: input points of many sizes, per
    /// point (`num_points` and `seed` attributes), with noise.
    #[test]
    fn chunks_are_the_instances_in_order() {
        let counts: Vec<i32> = (0..40).map(|i| [9000, 30000, 1, 0, 70000][i % 5]).collect();
        let geo = Geometry::particles_only(AttrTable {
            len: counts.len(),
            attrs: vec![
                ("P".into(), AttrData::Vector((0..counts.len()).map(|i| [i as f32, 0.0, 1.0]).collect())),
                ("num_points".into(), AttrData::Int { size: 1, values: counts.clone() }),
                ("seed".into(), AttrData::Int { size: 1, values: (0..counts.len() as i32).collect() }),
            ],
        });
        let p = crate::testing::params(&SphereInstancerNode.decl(), json!({"density_noise": true}));
        let params = pvr_engine::Params::new(Default::default(), ".".into());
        let g = Globals::default();
        let ctx = ComputeCtx::for_test(&params, vec![], &g, &NullSink);
        let sphere = Sphere { p };
        let all = sphere.instantiate(&geo, &ctx).unwrap().particles.unwrap();
        let (total, chunks) = sphere.instantiate_chunks(&geo, &ctx).unwrap();
        let chunks: Vec<AttrTable> = chunks.map(|c| c.unwrap().particles.unwrap()).collect();
        assert_eq!(total, counts.iter().sum::<i32>() as usize);
        assert_eq!(all.len, total);
        assert!(chunks.len() > 5, "{} chunks", chunks.len());
        for c in &chunks[..chunks.len() - 1] {
            assert!(c.len >= CHUNK_INSTANCES, "{}", c.len);
        }
        for name in ["P", "v", "density"] {
            let joined: Vec<[f32; 3]> = chunks.iter().flat_map(|c| c.vector(name).unwrap().to_vec()).collect();
            assert_eq!(joined, all.vector(name).unwrap().to_vec(), "{name}");
        }
    }

    /// The parallel tries give the sequential stream's points, filled and hollow, over
    /// several rounds of blocks.
    #[test]
    fn sphere_draws_are_the_sequential_stream() {
        for fill in [true, false] {
            let n = 5 * TRY_BLOCK + 17;
            let mut rng = Rand48::new(9);
            rng.skip(3);
            let want: Vec<[f32; 3]> =
                (0..n).map(|_| if fill { solid_sphere_rand(&mut rng) } else { hollow_sphere_rand(&mut rng) }).collect();
            assert!(sphere_draws(9, 3, n, fill) == want, "fill {fill}");
            assert!(sphere_draws(9, 3, 0, fill).is_empty());
        }
    }

    #[test]
    fn hollow_instances_lie_on_the_sphere() {
        let mut rng = Rand48::new(4);
        for _ in 0..100 {
            let v = hollow_sphere_rand(&mut rng);
            assert!(((v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt() - 1.0).abs() < 1e-6);
        }
    }
}
