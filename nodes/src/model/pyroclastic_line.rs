//! `PyroclasticLine` (PVR 7.8): a line whose surface is displaced by fBm in a local frame
//! (N×T, N, T) that follows the curve, with the curve parameter `u` as the third noise
//! coordinate. N and T are interpolated and not normalised, as in PVR; there is no seed.
//!
//! Per-polygon attributes or params: `scale` (vector), `octaves`, `octave_gain`,
//! `lacunarity` (float), `absolute_noise`, `pyroclastic`, `pyroclastic_2d`, `antialiased`
//! (int). Per-point: `N`, `T` (vector), `u`, `amplitude`, `gamma` (float), and Line's
//! `P`, `v`, `density`, `radius`.

use std::sync::Arc;

use glam::DVec3;
use pvr_engine::{ComputeCtx, Data, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, Params, PortSpec, Value};
use serde_json::json;

use super::line::{line_type_warnings, LinePoints};
use super::primitive::{Primitive, Rasterizer};
use super::pyroclastic_point::Displaced;
use super::raster::{rasterize, Sample};
use crate::field::VoxelBuffer;
use crate::geo::attr::AttrTable;
use crate::geo::Geometry;
use crate::noise::fbm::BoundedFbm;
use crate::noise::{Fbm, NoiseKind};
use crate::util::bbox::BBox;

#[derive(Clone, Debug)]
pub struct PyroclasticLine {
    p: Params,
}

struct PolyState {
    fbm: BoundedFbm,
    scale: [f32; 3],
    pyro: bool,
    pyro_2d: bool,
}

/// The per-point frame attributes of one polyline.
struct Frame {
    n: Vec<[f32; 3]>,
    t: Vec<[f32; 3]>,
    u: Vec<f32>,
    amplitude: Vec<f32>,
    gamma: Vec<f32>,
}

fn lerp3(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [a[0] * (1.0 - t) + b[0] * t, a[1] * (1.0 - t) + b[1] * t, a[2] * (1.0 - t) + b[2] * t]
}

fn to_d(v: [f32; 3]) -> DVec3 {
    DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)
}

impl PyroclasticLine {
    fn f3(&self, n: &str) -> [f32; 3] {
        let v = self.p.vec3(n);
        [v[0] as f32, v[1] as f32, v[2] as f32]
    }

    fn poly_state(&self, t: &AttrTable, i: usize) -> PolyState {
        let p = &self.p;
        let float = |n: &str| t.lookup_float(n, p.f32(n)).at(i);
        let int = |n: &str| t.lookup_int(n, p.bool(n) as i32).at(i) != 0;
        PolyState {
            fbm: BoundedFbm::new(Fbm {
                noise: if int("absolute_noise") { NoiseKind::AbsPerlin } else { NoiseKind::Perlin },
                scale: 1.0,
                octaves: float("octaves"),
                gain: float("octave_gain"),
                lacunarity: float("lacunarity"),
            }),
            scale: t.lookup_vector("scale", self.f3("scale")).at(i),
            pyro: int("pyroclastic"),
            pyro_2d: int("pyroclastic_2d"),
        }
    }

    fn lines<'a>(&'a self, geo: &'a Geometry) -> impl Iterator<Item = (LinePoints, Frame, PolyState)> + 'a {
        geo.polygons.iter().flat_map(move |polys| {
            polys.polys.iter().enumerate().filter(|(_, p)| p.count >= 2).map(move |(pi, poly)| {
                let pts = &polys.points;
                let st = self.poly_state(&polys.poly_attrs, pi);
                let range = poly.start..poly.start + poly.count;
                let frame = Frame {
                    n: range.clone().map(|i| pts.lookup_vector("N", self.f3("N")).at(i)).collect(),
                    t: range.clone().map(|i| pts.lookup_vector("T", self.f3("T")).at(i)).collect(),
                    u: range.clone().map(|i| pts.lookup_float("u", self.p.f32("u")).at(i)).collect(),
                    amplitude: range
                        .clone()
                        .map(|i| pts.lookup_float("amplitude", self.p.f32("amplitude")).at(i))
                        .collect(),
                    gamma: range.clone().map(|i| pts.lookup_float("gamma", self.p.f32("gamma")).at(i)).collect(),
                };
                // Displacement padding: range.max of the fBm times the point's amplitude.
                let reach = st.fbm.fbm.range().1;
                let (d, v) = (self.f3("density"), self.f3("v"));
                let lp = LinePoints::new(pts, poly, (&d, &v, self.p.f32("radius")), |k| reach * frame.amplitude[k]);
                (lp, frame, st)
            })
        })
    }
}

impl Rasterizer for PyroclasticLine {
    fn type_name(&self) -> &'static str {
        "PyroclasticLine"
    }

    fn ws_bounds(&self, geo: &Geometry, dt: f64) -> BBox {
        let mut b = BBox::EMPTY;
        for (lp, _, _) in self.lines(geo) {
            for i in 0..lp.p.len() {
                let r = DVec3::splat((lp.radius[i] * (1.0 + lp.displ[i])) as f64);
                for c in [lp.p[i], lp.p[i] + lp.v[i] * dt] {
                    b.extend(c + r);
                    b.extend(c - r);
                }
            }
        }
        b
    }

    fn rasterize(&self, geo: &Geometry, buf: &mut VoxelBuffer, dt: f64, ctx: &ComputeCtx) -> Result<(), NodeError> {
        for (lp, frame, st) in self.lines(geo) {
            ctx.check_cancel()?;
            let lp = lp.with_candidates(buf);
            let bounds = lp.vs_bounds(buf);
            rasterize(buf, &bounds, dt, ctx, |ws_p, vsize| {
                let Some(s) = lp.closest(ws_p, vsize) else { return Sample::default() };
                let (i, t) = (s.index, s.t as f32);
                let lerp1 = |v: &[f32]| v[i] * (1.0 - t) + v[i + 1] * t;
                let center = lp.p[i].lerp(lp.p[i + 1], s.t).as_vec3().as_dvec3();
                let density = lp.lerp_density(&s);
                let (gamma, amp) = (lerp1(&frame.gamma), lerp1(&frame.amplitude));
                // The noise position, found only where the noise is evaluated (most voxels
                // of the bounds are decided without it).
                let ns = || {
                    let (n, tan) = (lerp3(frame.n[i], frame.n[i + 1], t), lerp3(frame.t[i], frame.t[i + 1], t));
                    let (n, tan) = (to_d(n), to_d(tan));
                    // PVR Math::coordinateSystem: rows e1 = N×T, e2 = N, e3 = T, origin (row
                    // vectors); the local point solves [e1 e2 e3]·ls = ws_p − origin.
                    let ls = solve3([n.cross(tan), n, tan], ws_p - center);
                    let mut ls_p = DVec3::new(ls.x / s.radius, ls.y / s.radius, lerp1(&frame.u) as f64);
                    if st.pyro && st.pyro_2d {
                        let l = (ls_p.x * ls_p.x + ls_p.y * ls_p.y).sqrt();
                        if l != 0.0 {
                            ls_p.x /= l;
                            ls_p.y /= l;
                        }
                    }
                    [
                        (ls_p.x / st.scale[0] as f64) as f32,
                        (ls_p.y / st.scale[1] as f64) as f32,
                        (ls_p.z / st.scale[2] as f64) as f32,
                    ]
                };
                let displaced = if st.pyro {
                    let filter_width = (vsize / s.radius) as f32;
                    Displaced::Pyroclastic { sphere: (s.distance / s.radius - 1.0) as f32, filter_width }
                } else {
                    Displaced::Eroded { sphere: 1.0 - s.distance / s.radius }
                };
                let k = displaced.density(&st.fbm, ns, gamma as f64, amp as f64);
                Sample { value: density.map(|d| d * k), ws_velocity: lp.lerp_velocity(&s) }
            })?;
        }
        Ok(())
    }

    fn describe(&self, geo: &Geometry) -> String {
        let (np, npts) = geo.polygons.as_ref().map_or((0, 0), |p| (p.polys.len(), p.points.len));
        format!("Line primitive processing {np} input polys, {npts} points")
    }
}

/// x with [a b c]·x = d (a, b, c the columns), by Cramer's rule: the rows of the inverse
/// are b×c, c×a and a×b over the determinant a·(b×c). The 4×4 inverse of the affine
/// frame it replaces cost a twentieth of a pyroclastic line's render.
#[inline]
fn solve3([a, b, c]: [DVec3; 3], d: DVec3) -> DVec3 {
    let (bc, ca, ab) = (b.cross(c), c.cross(a), a.cross(b));
    DVec3::new(d.dot(bc), d.dot(ca), d.dot(ab)) / a.dot(bc)
}

pub struct PyroclasticLineNode;

impl NodeType for PyroclasticLineNode {
    fn decl(&self) -> NodeDecl {
        let any = ParamKind::Float { min: f64::NEG_INFINITY, max: f64::INFINITY };
        NodeDecl {
            type_name: "PyroclasticLine",
            doc: "A noise-displaced tube along polylines in the curve's local frame (PVR 7.8).",
            version: 1,
            inputs: vec![PortSpec::one("geometry", "Geometry", "polygons (polylines)")],
            output: "Primitive",
            params: vec![
                ParamSpec::new("radius", ParamKind::Float { min: 0.0, max: f64::INFINITY }, json!(0.1), "tube radius"),
                ParamSpec::new("density", ParamKind::Color, json!([1.0, 1.0, 1.0]), "density"),
                ParamSpec::new("v", ParamKind::Vec3, json!([0.0, 0.0, 0.0]), "velocity"),
                ParamSpec::new("scale", ParamKind::Vec3, json!([1.0, 1.0, 1.0]), "noise feature size per local axis"),
                ParamSpec::new("octaves", ParamKind::Float { min: 0.0, max: 64.0 }, json!(8.0), "fBm octaves"),
                ParamSpec::new("octave_gain", any.clone(), json!(0.5), "fBm gain"),
                ParamSpec::new("lacunarity", any.clone(), json!(1.92), "fBm lacunarity"),
                ParamSpec::new("amplitude", any.clone(), json!(1.0), "displacement, in radii"),
                ParamSpec::new(
                    "gamma",
                    ParamKind::Float { min: 1e-6, max: f64::INFINITY },
                    json!(1.0),
                    "gamma on the noise",
                ),
                ParamSpec::new("N", ParamKind::Vec3, json!([0.0, 1.0, 0.0]), "frame normal (when points have none)"),
                ParamSpec::new("T", ParamKind::Vec3, json!([0.0, 0.0, 1.0]), "frame tangent (when points have none)"),
                ParamSpec::new("u", any, json!(0.0), "curve parameter (third noise coordinate)"),
                ParamSpec::new("pyroclastic", ParamKind::Bool, json!(true), "thresholded density"),
                ParamSpec::new(
                    "pyroclastic_2d",
                    ParamKind::Bool,
                    json!(true),
                    "2D displacement in the frame's XY plane",
                ),
                ParamSpec::new("absolute_noise", ParamKind::Bool, json!(true), "|noise| instead of signed"),
                ParamSpec::new("antialiased", ParamKind::Bool, json!(true), "read but unused, as in PVR"),
            ],
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let geometry: Arc<Geometry> = ctx.input("geometry")?;
        if let Some(p) = &geometry.polygons {
            for w in line_type_warnings(&p.points, "PyroclasticLine") {
                ctx.warn(w);
            }
        }
        Ok(Arc::new(Primitive::raster(geometry, Arc::new(PyroclasticLine { p: ctx.params.clone() }))) as Arc<dyn Data>)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Mapping;
    use crate::geo::inline::polygons_from;
    use pvr_engine::events::NullSink;
    use pvr_engine::{Globals, NodeType};

    /// A frame's local point: by hand for a skewed frame, and as the inverse of the 4×4
    /// frame matrix gives it for lerped (not orthonormal) frames.
    #[test]
    fn a_local_point_solves_the_frame() {
        // Columns (1 0 0), (1 2 0), (0 0 4): ls = (1, 1, 0.5) maps to (2, 2, 2).
        let frame = [DVec3::X, DVec3::new(1.0, 2.0, 0.0), DVec3::new(0.0, 0.0, 4.0)];
        assert_eq!(solve3(frame, DVec3::new(2.0, 2.0, 2.0)), DVec3::new(1.0, 1.0, 0.5));
        for k in 0..50 {
            let f = k as f64 * 0.37;
            let n = DVec3::new(f.cos(), 0.3 + f.sin() * 0.2, 0.1 * f).normalize() * (1.0 + 0.01 * f);
            let tan = DVec3::new(-f.sin(), f.cos(), 0.5);
            let (center, ws_p) = (DVec3::new(0.2, -0.1, f), DVec3::new(f.sin(), 0.7, 1.0 - f));
            let m =
                glam::DMat4::from_cols(n.cross(tan).extend(0.0), n.extend(0.0), tan.extend(0.0), center.extend(1.0));
            let by_inverse = m.inverse().project_point3(ws_p);
            let ls = solve3([n.cross(tan), n, tan], ws_p - center);
            assert!((ls - by_inverse).length() <= 1e-12 * (1.0 + by_inverse.length()), "{ls} {by_inverse}");
        }
    }

    #[test]
    fn zero_amplitude_line_is_a_thresholded_tube() {
        let polys = polygons_from(&json!({"points": {"P": [[-0.8, 0.0, 0.0], [0.8, 0.0, 0.0]], "T": [[1, 0, 0], [1, 0, 0]]}, "polygons": [[0, 1]]})).unwrap();
        let geo = Geometry { polygons: Some(polys), ..Default::default() };
        let p = crate::testing::params(
            &PyroclasticLineNode.decl(),
            json!({"radius": 0.3, "amplitude": 0.0, "density": 3.0}),
        );
        let prim = PyroclasticLine { p };
        let mut buf = VoxelBuffer::dense(Mapping::from_bounds(
            &BBox { min: DVec3::splat(-1.0), max: DVec3::splat(1.0) },
            [40; 3],
        ));
        let params = pvr_engine::Params::new(Default::default(), ".".into());
        let g = Globals::default();
        let ctx = ComputeCtx::for_test(&params, vec![], &g, &NullSink);
        prim.rasterize(&geo, &mut buf, 0.0, &ctx).unwrap();
        // Inside the radius: full density; at distance d: clamp(fit(d/r - 1, -w/2, w/2, 1, 0)).
        assert_eq!(buf.value(20, 20, 20)[0], 3.0);
        let w = (0.05 * 3f64.sqrt() / 0.3) as f32;
        let d = ((0.025f64.powi(2) + 0.275f64.powi(2)).sqrt() / 0.3 - 1.0) as f32;
        let expect = 3.0 * crate::util::math::pyroclastic(d, 0.0, w);
        assert!((buf.value(20, 25, 20)[0] - expect).abs() < 1e-5);
        assert_eq!(buf.value(20, 30, 20)[0], 0.0);
    }
}
