//! `LineInstancer` (PVR 8.4, `Inst::Line`): points scattered in a tube (fill) or on its
//! surface around each polyline, with Imath's Rand48 stream seeded per polygon.
//!
//! Per-polygon attributes or params: `seed`, `num_points`, `fill`, `instance_radius` and
//! the noise settings (vector `*_scale`). Per-point attributes or params: `P`, `N`, `T`,
//! `v`, `density` (vector), `radius` (float). N and T are normalised after
//! interpolation; the noise point is (disk.x, disk.y, z) / scale with no seed offset.

use std::sync::Arc;

use glam::{DVec3, Vec3};
use pvr_engine::{ComputeCtx, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, Params, PortSpec, Value};
use serde_json::json;

use super::columns::{Columns, ColumnsMut};
use super::{f3, noise_params};
use crate::geo::attr::AttrTable;
use crate::geo::Geometry;
use crate::model::primitive::Instancer;
use crate::noise::{Fbm, NoiseKind};
use crate::util::bbox::BBox;
use crate::util::rand::Rand48;

/// Imath `solidSphereRand<V2f>`.
fn solid_disk(rng: &mut Rand48) -> [f32; 2] {
    loop {
        let v = [rng.nextf_range(-1.0, 1.0) as f32, rng.nextf_range(-1.0, 1.0) as f32];
        if v[0] * v[0] + v[1] * v[1] <= 1.0 {
            return v;
        }
    }
}

/// Imath `hollowSphereRand<V2f>`.
fn hollow_disk(rng: &mut Rand48) -> [f32; 2] {
    loop {
        let v = [rng.nextf_range(-1.0, 1.0) as f32, rng.nextf_range(-1.0, 1.0) as f32];
        let l = (v[0] * v[0] + v[1] * v[1]).sqrt();
        if l <= 1.0 && l != 0.0 {
            return [v[0] / l, v[1] / l];
        }
    }
}

#[derive(Clone, Debug)]
pub struct LineInst {
    p: Params,
}

struct PolyState {
    seed: i32,
    num_points: usize,
    fill: bool,
    instance_radius: f32,
    dens: Option<(Fbm, [f32; 3])>,
    disp: Option<(Fbm, [f32; 3], f32)>,
}

struct Pts {
    p: Vec<Vec3>,
    n: Vec<Vec3>,
    t: Vec<Vec3>,
    v: Vec<Vec3>,
    radius: Vec<f32>,
    density: Vec<Vec3>,
}

fn v3(a: [f32; 3]) -> Vec3 {
    Vec3::from_array(a)
}

fn normalized(v: Vec3) -> Vec3 {
    let l = v.length();
    if l == 0.0 {
        v
    } else {
        v / l
    }
}

impl LineInst {
    fn poly_state(&self, t: &AttrTable, i: usize) -> PolyState {
        let p = &self.p;
        let float = |n: &str| t.lookup_float(n, p.f32(n)).at(i);
        let int = |n: &str, d: i64| t.lookup_int(n, d as i32).at(i);
        let vec = |n: &str| t.lookup_vector(n, f3(p.vec3(n))).at(i);
        let fbm = |prefix: &str| Fbm {
            noise: NoiseKind::Perlin,
            scale: 1.0,
            octaves: float(&format!("{prefix}_octaves")),
            gain: float(&format!("{prefix}_octave_gain")),
            lacunarity: float(&format!("{prefix}_lacunarity")),
        };
        PolyState {
            seed: int("seed", p.i64("seed")),
            num_points: int("num_points", p.i64("num_points")).max(0) as usize,
            fill: int("fill", p.bool("fill") as i64) != 0,
            instance_radius: float("instance_radius"),
            dens: (int("density_noise", p.bool("density_noise") as i64) != 0)
                .then(|| (fbm("density_noise"), vec("density_noise_scale"))),
            disp: (int("displacement_noise", p.bool("displacement_noise") as i64) != 0).then(|| {
                (fbm("displacement_noise"), vec("displacement_noise_scale"), float("displacement_noise_amplitude"))
            }),
        }
    }

    fn points(&self, t: &AttrTable, start: usize, count: usize) -> Pts {
        let p = &self.p;
        let r = start..start + count;
        let vec = |n: &str, d: [f32; 3]| -> Vec<Vec3> { r.clone().map(|i| v3(t.lookup_vector(n, d).at(i))).collect() };
        Pts {
            p: vec("P", [0.0; 3]),
            n: vec("N", f3(p.vec3("N"))),
            t: vec("T", f3(p.vec3("T"))),
            v: vec("v", f3(p.vec3("v"))),
            radius: r.clone().map(|i| t.lookup_float("radius", p.f32("radius")).at(i)).collect(),
            density: vec("density", f3(p.vec3("density"))),
        }
    }

    /// One polyline's instances. The random stream is sequential (a disk draw is rejected
    /// at random); the rest of each instance, noise included, is made in parallel.
    fn instance(st: &PolyState, pts: &Pts, out: ColumnsMut) {
        let n = pts.p.len();
        let mut rng = Rand48::new(st.seed as u32 as u64);
        let draws: Vec<([f32; 2], f32)> = (0..st.num_points)
            .map(|_| {
                let disk = if st.fill { solid_disk(&mut rng) } else { hollow_disk(&mut rng) };
                (disk, rng.nextf() as f32)
            })
            .collect();
        out.par_fill(|i| {
            let (disk, z) = draws[i];
            let t = z * (n - 1) as f32;
            let (i0, i1) = ((t.floor() as usize).min(n - 1), (t.ceil() as usize).min(n - 1));
            let f = t - t.floor();
            let lerp = |a: &[Vec3]| a[i0].lerp(a[i1], f);
            let (nrm, tan) = (normalized(lerp(&pts.n)), normalized(lerp(&pts.t)));
            let r = pts.radius[i0] * (1.0 - f) + pts.radius[i1] * f;
            let side = nrm.cross(tan);
            let mut p = lerp(&pts.p) + side * disk[0] * r + nrm * disk[1] * r;
            let ns = [disk[0], disk[1], z];
            let mut density = lerp(&pts.density);
            if let Some((fbm, scale)) = &st.dens {
                density *= fbm.eval([ns[0] / scale[0], ns[1] / scale[1], ns[2] / scale[2]]);
            }
            if let Some((fbm, scale, amp)) = &st.disp {
                let d = fbm.eval_vec([ns[0] / scale[0], ns[1] / scale[1], ns[2] / scale[2]]);
                p += (side * d[0] + nrm * d[1] + tan * d[2]) * r * *amp;
            }
            (p.to_array(), lerp(&pts.v).to_array(), st.instance_radius, density.to_array())
        });
    }
}

impl Instancer for LineInst {
    fn type_name(&self) -> &'static str {
        "LineInstancer"
    }

    fn ws_bounds(&self, geo: &Geometry, dt: f64) -> BBox {
        let mut b = BBox::EMPTY;
        let Some(polys) = &geo.polygons else { return b };
        for (pi, poly) in polys.polys.iter().enumerate() {
            let st = self.poly_state(&polys.poly_attrs, pi);
            let displ = st.disp.map_or(0.0, |(f, _, amp)| {
                let (lo, hi) = f.range();
                amp * lo.abs().max(hi.abs())
            });
            let pts = self.points(&polys.points, poly.start, poly.count);
            for i in 0..pts.p.len() {
                let pad = DVec3::splat((pts.radius[i] * (1.0 + displ)) as f64);
                let c = pts.p[i].as_dvec3();
                for c in [c, c + pts.v[i].as_dvec3() * dt] {
                    b.extend(c + pad);
                    b.extend(c - pad);
                }
            }
        }
        b
    }

    fn instantiate(&self, geo: &Geometry, ctx: &ComputeCtx) -> Result<Geometry, NodeError> {
        let Some(polys) = &geo.polygons else {
            ctx.warn("LineInstancer input has no polygons; nothing to instance");
            return Ok(Geometry::default());
        };
        use rayon::prelude::*;
        // Each polyline's instances straight into its part of the columns, in parallel.
        let states: Vec<(PolyState, Pts)> = (polys.polys.iter().enumerate())
            .filter(|(_, poly)| poly.count >= 1)
            .map(|(pi, poly)| {
                (self.poly_state(&polys.poly_attrs, pi), self.points(&polys.points, poly.start, poly.count))
            })
            .collect();
        let mut out = Columns::zeroed(states.iter().map(|(st, _)| st.num_points).sum());
        let runs = out.runs_mut(states.iter().map(|(st, _)| st.num_points));
        runs.into_par_iter().zip(&states).for_each(|(run, (st, pts))| {
            if !ctx.cancelled() {
                Self::instance(st, pts, run);
            }
        });
        ctx.check_cancel()?;
        Ok(out.into_geometry())
    }

    fn describe(&self, geo: &Geometry) -> String {
        format!("Line processing {} input polygons", geo.polygons.as_ref().map_or(0, |p| p.polys.len()))
    }
}

pub struct LineInstancerNode;

impl NodeType for LineInstancerNode {
    fn decl(&self) -> NodeDecl {
        let mut params = noise_params(true);
        params.extend([
            ParamSpec::new("fill", ParamKind::Bool, json!(false), "fill the tube (else its surface only)"),
            ParamSpec::new("radius", ParamKind::Float { min: 0.0, max: f64::INFINITY }, json!(1.0), "tube radius"),
            ParamSpec::new("density", ParamKind::Color, json!([1.0, 1.0, 1.0]), "instance density"),
            ParamSpec::new("N", ParamKind::Vec3, json!([0.0, 0.0, 0.0]), "frame normal (when points have none)"),
            ParamSpec::new("T", ParamKind::Vec3, json!([0.0, 0.0, 0.0]), "frame tangent (when points have none)"),
            ParamSpec::new("v", ParamKind::Vec3, json!([0.0, 0.0, 0.0]), "velocity"),
        ]);
        NodeDecl {
            type_name: "LineInstancer",
            doc: "Scatters instance points in or on a tube around each polyline (PVR 8.4).",
            version: 1,
            inputs: vec![PortSpec::one("geometry", "Geometry", "polygons (polylines)")],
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
            |g| g.polygons.as_ref().map(|p| &p.points),
            Arc::new(LineInst { p: ctx.params.clone() }),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::inline::polygons_from;
    use pvr_engine::events::NullSink;
    use pvr_engine::{Globals, NodeType};

    #[test]
    fn hollow_instances_lie_on_the_tube_surface() {
        let polys = polygons_from(&json!({"points": {"P": [[0, 0, 0], [2, 0, 0]], "N": [[0, 1, 0], [0, 1, 0]], "T": [[1, 0, 0], [1, 0, 0]], "radius": [0.5, 0.5]}, "polygons": [[0, 1]]})).unwrap();
        let geo = Geometry { polygons: Some(polys), ..Default::default() };
        let p = crate::testing::params(&LineInstancerNode.decl(), json!({"num_points": 50}));
        let params = pvr_engine::Params::new(Default::default(), ".".into());
        let g = Globals::default();
        let ctx = ComputeCtx::for_test(&params, vec![], &g, &NullSink);
        let out = LineInst { p }.instantiate(&geo, &ctx).unwrap();
        let pos = out.particles.unwrap().vector("P").unwrap().to_vec();
        assert_eq!(pos.len(), 50);
        for q in pos {
            assert!(((q[1] * q[1] + q[2] * q[2]).sqrt() - 0.5).abs() < 1e-5 && (0.0..=2.0).contains(&q[0]), "{q:?}");
        }
    }
}
