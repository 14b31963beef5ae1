//! `Point` (PVR 7.4): spheres of constant density, one per input point. Points larger
//! than a voxel are rasterized with an antialiased edge; smaller ones are splatted,
//! depositing density · sphere volume / voxel volume (trilinear weights when
//! antialiased, one voxel otherwise); moving points are smeared along v·dt.
//!
//! Per-point attributes (same name and type) override the params: `v` (vector),
//! `radius` (float), `density` (vector), `antialiased` (int).
//!
//! | param | type | default | meaning |
//! |---|---|---|---|
//! | `radius` | float | 0.1 | sphere radius |
//! | `density` | color | 1 | density |
//! | `v` | vec3 | 0 | velocity |
//! | `antialiased` | bool | true | antialiased edges and splats |

use std::sync::Arc;

use glam::DVec3;
use pvr_engine::{ComputeCtx, Data, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, Params, PortSpec, Value};
use rayon::prelude::*;
use serde_json::json;

use super::primitive::{Primitive, Rasterizer};
use super::raster::{rasterize, Sample};
use super::splat::{write_splats, Splat};
use crate::field::{Mapping, VoxelBuffer};
use crate::geo::attr::{AttrTable, AttrType, Lookup};
use crate::geo::Geometry;
use crate::util::bbox::BBox;
use crate::util::math::{fit64, max3};

/// Primitive-level values (the fallback for per-point attributes).
#[derive(Clone, Debug)]
pub struct Point {
    pub radius: f32,
    pub density: [f32; 3],
    pub v: [f32; 3],
    pub antialiased: i32,
}

impl Default for Point {
    /// PVR's defaults: what instancers rasterize with.
    fn default() -> Self {
        Point { radius: 0.1, density: [1.0; 3], v: [0.0; 3], antialiased: 1 }
    }
}

struct PointState {
    center: DVec3,
    velocity: DVec3,
    radius: f64,
    density: [f32; 3],
    antialiased: bool,
}

fn to_d(v: [f32; 3]) -> DVec3 {
    DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)
}

/// 4/3·π·r³.
fn sphere_volume(r: f64) -> f64 {
    4.0 / 3.0 * std::f64::consts::PI * r * r * r
}

impl Point {
    /// PVR's log line for `n` input points.
    pub fn describe_count(n: usize) -> String {
        format!("Point primitive processing {n} input points")
    }

    pub fn from_params(p: &Params) -> Point {
        let f3 = |v: [f64; 3]| [v[0] as f32, v[1] as f32, v[2] as f32];
        Point {
            radius: p.f32("radius"),
            density: f3(p.vec3("density")),
            v: f3(p.vec3("v")),
            antialiased: p.bool("antialiased") as i32,
        }
    }

    pub fn type_warnings(t: &AttrTable) -> Vec<String> {
        let mut w: Vec<String> =
            ["P", "v", "density"].iter().filter_map(|n| t.mismatch_warning(n, AttrType::Vector, "Point")).collect();
        w.extend(t.mismatch_warning("radius", AttrType::Float, "Point"));
        w.extend(t.mismatch_warning("antialiased", AttrType::Int, "Point"));
        w
    }

    /// The points' attributes, each found by name once (not once a point).
    fn attrs<'a>(&self, t: &'a AttrTable) -> PointAttrs<'a> {
        PointAttrs {
            p: t.lookup_vector("P", [0.0; 3]),
            v: t.lookup_vector("v", self.v),
            radius: t.lookup_float("radius", self.radius),
            density: t.lookup_vector("density", self.density),
            antialiased: t.lookup_int("antialiased", self.antialiased),
        }
    }
}

/// A point table's attributes, or the params standing in for them.
struct PointAttrs<'a> {
    p: Lookup<'a, [f32; 3]>,
    v: Lookup<'a, [f32; 3]>,
    radius: Lookup<'a, f32>,
    density: Lookup<'a, [f32; 3]>,
    antialiased: Lookup<'a, i32>,
}

impl PointAttrs<'_> {
    fn point(&self, i: usize) -> PointState {
        PointState {
            center: to_d(self.p.at(i)),
            velocity: to_d(self.v.at(i)),
            radius: self.radius.at(i) as f64,
            density: self.density.at(i),
            antialiased: self.antialiased.at(i) != 0,
        }
    }
}

/// Points handled per batch (their writes are held until the batch is written).
const BATCH: usize = 1 << 16;

/// What one point writes.
enum PointWrite {
    /// No density.
    Nothing,
    /// A splat: the point is no larger than a voxel.
    Splat(Splat),
    /// A rasterized sphere, and the world size of the voxel its centre lies in.
    Sphere(PointState, DVec3),
}

impl PointState {
    /// PVR `Point::execute` for one point: a sphere larger than a voxel is rasterized;
    /// a smaller one is splatted with density · sphere volume / voxel volume, smeared
    /// along v·dt when it moves.
    fn write(self, m: &Mapping, dt: f64) -> PointWrite {
        if max3(self.density) <= 0.0 {
            return PointWrite::Nothing;
        }
        let vs_p = m.world_to_voxel(self.center);
        let vsize = m.ws_voxel_size(vs_p.z.floor().max(0.0) as usize);
        if self.radius / vsize.min_element() > 1.0 {
            return PointWrite::Sphere(self, vsize);
        }
        let voxel_volume = (vsize.x * vsize.y * vsize.z) as f32;
        let vol = sphere_volume(self.radius) as f32;
        let value = self.density.map(|d| d / voxel_volume * vol);
        let antialiased = self.antialiased;
        PointWrite::Splat(if self.velocity.length() == 0.0 {
            Splat::Point { vs_p, value, antialiased }
        } else {
            let end = m.world_to_voxel(self.center + self.velocity * dt);
            Splat::Line { start: vs_p, end, value, antialiased }
        })
    }

    /// A sphere larger than a voxel, rasterized with its antialiased edge (`sample`),
    /// `vsize` the world size of the voxel its centre lies in.
    fn rasterize_sphere(
        &self,
        buf: &mut VoxelBuffer,
        vsize: DVec3,
        dt: f64,
        ctx: &ComputeCtx,
    ) -> Result<(), NodeError> {
        let filter_width = vsize.length() as f32;
        let bounds = buf.mapping.vs_sphere_bounds(self.center, (self.radius as f32 + filter_width * 0.5) as f64);
        rasterize(buf, &bounds, dt, ctx, |ws_p, vsize| self.sample(ws_p, vsize))
    }

    /// PVR `Point::getSample`: a linear cone `fit(d, f·R, R, 1, 0)` (unclamped, so it
    /// exceeds 1 inside and is negative outside R), R = r + h, f = (r - h)/r, scaled by
    /// 1/(1 + (h/r)³) with h half the voxel diagonal.
    fn sample(&self, ws_p: DVec3, ws_voxel_diagonal: f64) -> Sample {
        let h = 0.5 * (ws_voxel_diagonal as f32) as f64;
        let r = self.radius;
        let factor = (1.0 / (1.0 + (h / r).powi(3))) as f32;
        let big_r = r + h;
        let falloff = (r - h) / r;
        let d = (ws_p - self.center).length();
        let w = fit64(d, falloff * big_r, big_r, 1.0, 0.0) as f32;
        Sample { value: self.density.map(|x| x * factor * w), ws_velocity: self.velocity }
    }
}

impl Rasterizer for Point {
    fn type_name(&self) -> &'static str {
        "Point"
    }

    fn ws_bounds(&self, geo: &Geometry, dt: f64) -> BBox {
        let mut b = BBox::EMPTY;
        let Some(t) = &geo.particles else { return b };
        let attrs = self.attrs(t);
        for i in 0..t.len {
            let s = attrs.point(i);
            let r = DVec3::splat(s.radius);
            for c in [s.center, s.center + s.velocity * dt] {
                b.extend(c + r);
                b.extend(c - r);
            }
        }
        b
    }

    /// Points in batches: each batch's writes are found in parallel, then its splats
    /// are written in parallel in point order (`write_splats`), and a point larger than
    /// a voxel is rasterized in its turn.
    fn rasterize(&self, geo: &Geometry, buf: &mut VoxelBuffer, dt: f64, ctx: &ComputeCtx) -> Result<(), NodeError> {
        let Some(t) = &geo.particles else { return Ok(()) };
        let (n, attrs) = (t.len, self.attrs(t));
        // Both reused from batch to batch: no fresh pages to fault in each time.
        let (mut writes, mut splats) = (Vec::with_capacity(BATCH.min(n)), Vec::with_capacity(BATCH.min(n)));
        for start in (0..n).step_by(BATCH) {
            ctx.check_cancel()?;
            ctx.progress(start as u64, n as u64);
            let m = &buf.mapping;
            writes.par_extend((start..(start + BATCH).min(n)).into_par_iter().map(|i| attrs.point(i).write(m, dt)));
            for w in writes.drain(..) {
                match w {
                    PointWrite::Nothing => {}
                    PointWrite::Splat(s) => splats.push(s),
                    PointWrite::Sphere(s, vsize) => {
                        write_splats(buf, &splats);
                        splats.clear();
                        s.rasterize_sphere(buf, vsize, dt, ctx)?;
                    }
                }
            }
            write_splats(buf, &splats);
            splats.clear();
        }
        Ok(())
    }

    fn describe(&self, geo: &Geometry) -> String {
        Point::describe_count(geo.num_points())
    }
}

pub struct PointNode;

impl NodeType for PointNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "Point",
            doc: "Constant-density spheres, rasterized when larger than a voxel, splatted otherwise (PVR 7.4).",
            version: 1,
            inputs: vec![PortSpec::one("geometry", "Geometry", "particles")],
            output: "Primitive",
            params: vec![
                ParamSpec::new(
                    "radius",
                    ParamKind::Float { min: 0.0, max: f64::INFINITY },
                    json!(0.1),
                    "sphere radius",
                ),
                ParamSpec::new("density", ParamKind::Color, json!([1.0, 1.0, 1.0]), "density"),
                ParamSpec::new("v", ParamKind::Vec3, json!([0.0, 0.0, 0.0]), "velocity; density is smeared along v·dt"),
                ParamSpec::new("antialiased", ParamKind::Bool, json!(true), "antialiased edges and splats"),
            ],
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let geometry: Arc<Geometry> = ctx.input("geometry")?;
        if let Some(t) = &geometry.particles {
            for w in Point::type_warnings(t) {
                ctx.warn(w);
            }
        }
        Ok(Arc::new(Primitive::raster(geometry, Arc::new(Point::from_params(ctx.params)))) as Arc<dyn Data>)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Mapping;
    use crate::geo::AttrData;
    use pvr_engine::events::NullSink;
    use pvr_engine::Globals;

    fn one_point(p: [f32; 3], radius: f32) -> Geometry {
        Geometry::particles_only(AttrTable {
            len: 1,
            attrs: vec![
                ("P".into(), AttrData::Vector(vec![p])),
                ("radius".into(), AttrData::Float { size: 1, values: vec![radius] }),
            ],
        })
    }

    fn run(geo: &Geometry, prim: &Point, res: usize) -> VoxelBuffer {
        let mut buf = VoxelBuffer::dense(Mapping::from_bounds(
            &BBox { min: DVec3::splat(-1.0), max: DVec3::splat(1.0) },
            [res; 3],
        ));
        let params = pvr_engine::Params::new(Default::default(), ".".into());
        let g = Globals::default();
        let ctx = ComputeCtx::for_test(&params, vec![], &g, &NullSink);
        prim.rasterize(geo, &mut buf, 0.0, &ctx).unwrap();
        buf
    }

    #[test]
    fn centre_voxel_of_a_large_point_follows_pvrs_cone() {
        // 20³ voxels of 0.1: a point of radius 0.5 centred on voxel (10, 10, 10).
        let prim = Point { density: [2.0; 3], ..Point::default() };
        let c = -1.0 + 0.05 + 1.0; // centre of voxel 10
        let buf = run(&one_point([c as f32; 3], 0.5), &prim, 20);
        let h = 0.5 * (0.1f64 * 3f64.sqrt());
        let (r, big_r) = (0.5, 0.5 + h);
        let f = (r - h) / r;
        let factor = 1.0 / (1.0 + (h / r).powi(3));
        // dist 0: fit(0, fR, R, 1, 0) = 1 + fR/(R - fR) = R/(R - fR).
        let expect = 2.0 * factor * big_r / (big_r - f * big_r);
        let got = buf.value(10, 10, 10)[0] as f64;
        assert!((got - expect).abs() < 1e-5, "{got} vs {expect}");
        assert!(got > 2.0, "PVR's unclamped profile exceeds the density at the centre");
    }

    #[test]
    fn sub_voxel_splat_deposits_density_times_volume() {
        let prim = Point { density: [3.0; 3], ..Point::default() };
        let r = 0.02f32;
        let buf = run(&one_point([0.013, -0.27, 0.31], r), &prim, 20);
        let mut sum = 0.0f64;
        buf.for_each(|_, _, _, v| sum += v[0] as f64);
        // Over the eight neighbours: density/voxel volume · sphere volume, summed.
        let expect = 3.0 / (0.1f64.powi(3)) * sphere_volume(r as f64);
        assert!((sum - expect).abs() < 1e-4 * expect, "{sum} vs {expect}");
        let mut touched = 0;
        buf.for_each(|_, _, _, v| touched += (v[0] != 0.0) as usize);
        assert_eq!(touched, 8);
    }

    /// Many points, small (splatted, antialiased or not, some moving) and large
    /// (rasterized) in turn, over more than one batch: the same bits on one thread and
    /// on three, and the splats' whole density lands.
    #[test]
    fn many_points_give_the_same_bits_on_any_thread_count() {
        let n = BATCH + 3000;
        let mut rng = crate::util::rand::Rand48::new(5);
        let mut p = || [0, 1, 2].map(|_| rng.nextf_range(-0.9, 0.9) as f32);
        let pts: Vec<[f32; 3]> = (0..n).map(|_| p()).collect();
        let radius: Vec<f32> = (0..n).map(|i| if i % 997 == 0 { 0.25 } else { 0.01 }).collect();
        let v: Vec<[f32; 3]> = (0..n).map(|i| if i % 7 == 0 { [0.3, 0.0, -0.2] } else { [0.0; 3] }).collect();
        let aa: Vec<i32> = (0..n).map(|i| (i % 5 != 0) as i32).collect();
        let attrs = |with_big: bool| {
            let radius = if with_big { radius.clone() } else { vec![0.01; n] };
            Geometry::particles_only(AttrTable {
                len: n,
                attrs: vec![
                    ("P".into(), AttrData::Vector(pts.clone())),
                    ("radius".into(), AttrData::Float { size: 1, values: radius }),
                    ("v".into(), AttrData::Vector(v.clone())),
                    ("antialiased".into(), AttrData::Int { size: 1, values: aa.clone() }),
                ],
            })
        };
        let in_pool = |threads: usize, geo: &Geometry| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let buf = pool.install(|| run(geo, &Point::default(), 24));
            let mut bits = vec![];
            buf.for_each(|_, _, _, v| bits.push(v[0].to_bits()));
            bits
        };
        let mixed = attrs(true);
        assert!(in_pool(1, &mixed) == in_pool(3, &mixed));
        // And the bits of writing each point in turn.
        let mut serial = run(&Geometry::default(), &Point::default(), 24);
        let (params, g) = (pvr_engine::Params::new(Default::default(), ".".into()), Globals::default());
        let ctx = ComputeCtx::for_test(&params, vec![], &g, &NullSink);
        let table = mixed.particles.as_ref().unwrap();
        let point_attrs = Point::default().attrs(table);
        for i in 0..n {
            match point_attrs.point(i).write(&serial.mapping.clone(), 0.0) {
                PointWrite::Nothing => {}
                PointWrite::Splat(s) => s.write(&mut serial),
                PointWrite::Sphere(s, vsize) => s.rasterize_sphere(&mut serial, vsize, 0.0, &ctx).unwrap(),
            }
        }
        let mut bits = vec![];
        serial.for_each(|_, _, _, v| bits.push(v[0].to_bits()));
        assert!(bits == in_pool(3, &mixed), "the serial loop's bits");
        // Splats only, none moving past the buffer: density · sphere volume each.
        let small = attrs(false);
        let sum: f64 = in_pool(3, &small).iter().map(|&b| f32::from_bits(b) as f64).sum();
        let expect = n as f64 * sphere_volume(0.01) / (2.0f64 / 24.0).powi(3);
        assert!((sum - expect).abs() < 1e-3 * expect, "{sum} vs {expect}");
    }

    #[test]
    fn non_antialiased_splat_lands_in_one_voxel() {
        let prim = Point { antialiased: 0, ..Point::default() };
        let buf = run(&one_point([0.013, -0.27, 0.31], 0.02), &prim, 20);
        let mut touched = Vec::new();
        buf.for_each(|i, j, k, v| {
            if v[0] != 0.0 {
                touched.push((i, j, k));
            }
        });
        assert_eq!(touched, vec![(10, 7, 13)]);
    }
}
