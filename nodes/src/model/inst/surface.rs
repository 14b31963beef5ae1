//! `SurfaceInstancer` (PVR 8.5, `Inst::Surface`): points scattered through a shell of
//! `thickness` around each mesh, with fBm density modulation faded toward the edges and
//! displacement along the surface frame.
//!
//! Per-mesh attributes or params: `seed`, `num_points`, `instance_radius`, the density and
//! displacement noise settings (vector `*_scale`), `density_noise_fade` (vector).
//! Per-point attributes: `P`, `N`, `dPds`, `dPdt`, `v` (vector), `thickness` (float),
//! `density` (vector). Without `dPds`/`dPdt` (Meshes `compute_derivatives`) those
//! displacement directions are zero, as in PVR.

use std::sync::Arc;

use pvr_engine::{ComputeCtx, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, Params, PortSpec, Value};
use serde_json::json;

use super::columns::Columns;
use super::{f3, noise_params, to_d};
use crate::geo::attr::{AttrTable, Lookup};
use crate::geo::geometry::{Mesh, Meshes};
use crate::geo::Geometry;
use crate::model::primitive::{Chunks, Instancer};
use crate::noise::{Fbm, NoiseKind};
use crate::util::bbox::BBox;
use crate::util::math::{fit32, lerp32};
use crate::util::rand::Rand48;

#[derive(Clone, Debug)]
pub struct Surface {
    p: Params,
}

/// Per-mesh settings, resolved from mesh attributes or params.
struct MeshState {
    seed: i32,
    num_points: usize,
    instance_radius: f32,
    dens: Option<(Fbm, [f32; 3])>,
    fade: [f32; 3],
    disp: Option<(Fbm, [f32; 3], f32)>,
}

fn lerp3(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [lerp32(a[0], b[0], t), lerp32(a[1], b[1], t), lerp32(a[2], b[2], t)]
}

fn normalized(v: [f32; 3]) -> [f32; 3] {
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if l == 0.0 {
        v
    } else {
        [v[0] / l, v[1] / l, v[2] / l]
    }
}

impl Surface {
    fn mesh_state(&self, t: &AttrTable, m: usize) -> MeshState {
        let p = &self.p;
        let float = |n: &str| t.lookup_float(n, p.f32(n)).at(m);
        let int = |n: &str, d: i32| t.lookup_int(n, d).at(m);
        let vec = |n: &str| t.lookup_vector(n, f3(p.vec3(n))).at(m);
        let fbm = |prefix: &str| Fbm {
            noise: NoiseKind::Perlin,
            scale: 1.0,
            octaves: float(&format!("{prefix}_octaves")),
            gain: float(&format!("{prefix}_octave_gain")),
            lacunarity: float(&format!("{prefix}_lacunarity")),
        };
        MeshState {
            seed: int("seed", p.i64("seed") as i32),
            num_points: int("num_points", p.i64("num_points") as i32).max(0) as usize,
            instance_radius: float("instance_radius"),
            dens: (int("density_noise", p.bool("density_noise") as i32) != 0)
                .then(|| (fbm("density_noise"), vec("density_noise_scale"))),
            fade: vec("density_noise_fade"),
            disp: (int("displacement_noise", p.bool("displacement_noise") as i32) != 0).then(|| {
                (fbm("displacement_noise"), vec("displacement_noise_scale"), float("displacement_noise_amplitude"))
            }),
        }
    }

    /// PVR `Surface::edgeFade`: mirror at 0.5, fit [0, fade] → [-1, 1], clamp, min.
    fn edge_fade(fade: [f32; 3], l: [f32; 3]) -> f32 {
        let mut out = [0.0f32; 3];
        for a in 0..3 {
            let x = l[a].min(1.0 - l[a]);
            out[a] = if fade[a] > 0.0 { fit32(x, 0.0, fade[a], -1.0, 1.0) } else { 0.0 };
            out[a] = out[a].clamp(-1.0, 1.0);
        }
        out[0].min(out[1]).min(out[2])
    }
}

impl Instancer for Surface {
    fn type_name(&self) -> &'static str {
        "SurfaceInstancer"
    }

    fn ws_bounds(&self, geo: &Geometry, dt: f64) -> BBox {
        let mut b = BBox::EMPTY;
        let Some(ms) = &geo.meshes else { return b };
        let pts = &ms.points;
        for (mi, mesh) in ms.meshes.iter().enumerate() {
            let st = self.mesh_state(&ms.mesh_attrs, mi);
            let displacement = st.disp.map_or(0.0, |(f, _, amp)| {
                let (lo, hi) = f.range();
                (amp * lo.abs().max(hi.abs())) as f64
            });
            for i in mesh.start..mesh.start + mesh.rows * mesh.cols {
                let pad = glam::DVec3::splat(
                    pts.lookup_float("thickness", self.p.f32("thickness")).at(i) as f64 * (1.0 + displacement),
                );
                let p = to_d(pts.lookup_vector("P", [0.0; 3]).at(i));
                let v = to_d(pts.lookup_vector("v", f3(self.p.vec3("v"))).at(i));
                for c in [p, p + v * dt] {
                    b.extend(c + pad);
                    b.extend(c - pad);
                }
            }
        }
        b
    }

    fn instantiate(&self, geo: &Geometry, ctx: &ComputeCtx) -> Result<Geometry, NodeError> {
        let Some(ms) = &geo.meshes else {
            ctx.warn("SurfaceInstancer input has no meshes; nothing to instance");
            return Ok(Geometry::default());
        };
        let mut out = Columns::default();
        for (m, mesh) in ms.meshes.iter().enumerate() {
            ctx.check_cancel()?;
            out.append(self.mesh_instances(ms, mesh, &self.mesh_state(&ms.mesh_attrs, m)));
        }
        Ok(out.into_geometry())
    }

    /// One chunk per mesh, so the Modeler never holds every instance at once.
    fn instantiate_chunks<'a>(
        &'a self,
        geo: &'a Geometry,
        ctx: &'a ComputeCtx,
    ) -> Result<(usize, Chunks<'a>), NodeError> {
        let Some(ms) = &geo.meshes else {
            ctx.warn("SurfaceInstancer input has no meshes; nothing to instance");
            return Ok((0, Box::new(std::iter::empty())));
        };
        let states: Vec<MeshState> = (0..ms.meshes.len()).map(|m| self.mesh_state(&ms.mesh_attrs, m)).collect();
        let total: usize = states.iter().map(|s| s.num_points).sum();
        let chunks = ms.meshes.iter().zip(states).map(move |(mesh, st)| {
            ctx.check_cancel()?;
            Ok(self.mesh_instances(ms, mesh, &st).into_geometry())
        });
        Ok((total, Box::new(chunks)))
    }

    fn describe(&self, geo: &Geometry) -> String {
        format!("Surface processing {} input meshes", geo.meshes.as_ref().map_or(0, |m| m.meshes.len()))
    }
}

impl Surface {
    /// The instances of one mesh, in its random stream's order.
    fn mesh_instances(&self, ms: &Meshes, mesh: &Mesh, st: &MeshState) -> Columns {
        let pts = &ms.points;
        let p = &self.p;
        let (pos, nrm) = (pts.lookup_vector("P", [0.0; 3]), pts.lookup_vector("N", f3(p.vec3("N"))));
        let (dpds, dpdt) = (pts.lookup_vector("dPds", [0.0; 3]), pts.lookup_vector("dPdt", [0.0; 3]));
        let (vel, dens) =
            (pts.lookup_vector("v", f3(p.vec3("v"))), pts.lookup_vector("density", f3(p.vec3("density"))));
        let thick = pts.lookup_float("thickness", p.f32("thickness"));
        let (cols, rows) = (mesh.cols, mesh.rows);
        let idx = |s: f32, t: f32, dx: usize, dy: usize| {
            let x = (s.floor() as usize + dx).min(cols - 1);
            let y = (t.floor() as usize + dy).min(rows - 1);
            mesh.start + x + y * cols
        };
        let instance = |l: [f32; 3]| {
            let (s, t) = (l[0] * (cols - 1) as f32, l[1] * (rows - 1) as f32);
            let (fs, ft) = (s - s.floor(), t - t.floor());
            let c = [idx(s, t, 0, 0), idx(s, t, 1, 0), idx(s, t, 0, 1), idx(s, t, 1, 1)];
            let bil3 =
                |a: &Lookup<[f32; 3]>| lerp3(lerp3(a.at(c[0]), a.at(c[1]), fs), lerp3(a.at(c[2]), a.at(c[3]), fs), ft);
            let density0 = bil3(&dens);
            let mut wp = bil3(&pos);
            let v = bil3(&vel);
            let n = normalized(bil3(&nrm));
            let th = lerp32(lerp32(thick.at(c[0]), thick.at(c[1]), fs), lerp32(thick.at(c[2]), thick.at(c[3]), fs), ft);
            let off = lerp32(-1.0, 1.0, l[2]) * th;
            for a in 0..3 {
                wp[a] += off * n[a];
            }
            let mut d = density0;
            if let Some((f, scale)) = &st.dens {
                let ns = [l[0] / scale[0], l[1] / scale[1], l[2] / scale[2]];
                let k = f.eval(ns) + Self::edge_fade(st.fade, l);
                d = d.map(|x| x * k);
            }
            if let Some((f, scale, amp)) = &st.disp {
                let disp = f.eval_vec([l[0] / scale[0], l[1] / scale[1], l[2] / scale[2]]);
                let (ds, dt_) = (normalized(bil3(&dpds)), normalized(bil3(&dpdt)));
                for a in 0..3 {
                    wp[a] += (disp[0] * ds[a] + disp[1] * dt_[a] + disp[2] * n[a]) * th * amp;
                }
            }
            (wp, v, st.instance_radius, d)
        };
        // Instance i takes draws 3i..3i + 3 of the mesh's stream. Runs of `STREAM_RUN`
        // instances are made in parallel, each run's stream skipped to its first draw,
        // straight into the columns.
        let mut out = Columns::zeroed(st.num_points);
        out.as_mut().par_runs(STREAM_RUN, |r, mut run| {
            let mut rng = Rand48::new(st.seed as u32 as u64);
            rng.skip((3 * r * STREAM_RUN) as u64);
            for k in 0..run.len() {
                let l = [rng.nextf() as f32, rng.nextf() as f32, rng.nextf() as f32];
                run.set(k, instance(l));
            }
        });
        out
    }
}

/// Instances made per parallel run of a mesh's random stream.
const STREAM_RUN: usize = 4096;

pub struct SurfaceInstancerNode;

impl NodeType for SurfaceInstancerNode {
    fn decl(&self) -> NodeDecl {
        let mut params = noise_params(true);
        params.extend([
            ParamSpec::new(
                "density_noise_fade",
                ParamKind::Vec3,
                json!([0.0, 0.0, 0.0]),
                "fade width toward the mesh edges, per local axis",
            ),
            ParamSpec::new("fill", ParamKind::Bool, json!(true), "read but unused, as in PVR"),
            ParamSpec::new(
                "thickness",
                ParamKind::Float { min: 0.0, max: f64::INFINITY },
                json!(1.0),
                "shell thickness around the surface",
            ),
            ParamSpec::new("density", ParamKind::Color, json!([1.0, 1.0, 1.0]), "density"),
            ParamSpec::new("N", ParamKind::Vec3, json!([0.0, 0.0, 0.0]), "normal (when the points have none)"),
            ParamSpec::new("v", ParamKind::Vec3, json!([0.0, 0.0, 0.0]), "velocity"),
        ]);
        NodeDecl {
            type_name: "SurfaceInstancer",
            doc: "Scatters instance points through a shell around each mesh (PVR 8.5).",
            version: 1,
            inputs: vec![PortSpec::one("geometry", "Geometry", "meshes")],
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
            |g| g.meshes.as_ref().map(|m| &m.points),
            Arc::new(Surface { p: ctx.params.clone() }),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::inline::meshes_from;

    /// Instance i is placed by draws 3i..3i + 3 of the mesh's one stream, across the
    /// parallel runs: on a flat unit square with no thickness, at (draw 3i, draw 3i + 1).
    #[test]
    fn instances_follow_the_sequential_stream_across_runs() {
        let ms = meshes_from(
            &json!({"points": {"P": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]}, "meshes": [{"rows": 2, "cols": 2}]}),
        )
        .unwrap();
        let n = 2 * STREAM_RUN + 5;
        let p = crate::testing::params(
            &SurfaceInstancerNode.decl(),
            json!({"num_points": n, "thickness": 0.0, "seed": 7, "instance_radius": 0.5}),
        );
        let surface = Surface { p };
        let st = surface.mesh_state(&ms.mesh_attrs, 0);
        let out = surface.mesh_instances(&ms, &ms.meshes[0], &st);
        assert_eq!((out.p.len(), out.v.len(), out.density.len()), (n, n, n));
        assert!(out.radius.iter().all(|&r| r == 0.5));
        let mut rng = Rand48::new(7);
        for (i, p) in out.p.iter().enumerate() {
            let l = [rng.nextf() as f32, rng.nextf() as f32, rng.nextf() as f32];
            assert!((p[0] - l[0]).abs() < 1e-6 && (p[1] - l[1]).abs() < 1e-6 && p[2] == 0.0, "{i}: {p:?} vs {l:?}");
        }
    }

    #[test]
    fn edge_fade_mirrors_fits_and_clamps() {
        assert_eq!(Surface::edge_fade([0.0; 3], [0.1, 0.2, 0.3]), 0.0);
        // x = 0.1 with fade 0.5: fit(0.1, 0, 0.5, -1, 1) = -0.6.
        assert!((Surface::edge_fade([0.5, 0.0, 0.0], [0.9, 0.5, 0.5]) + 0.6).abs() < 1e-6);
        assert_eq!(Surface::edge_fade([0.1, 0.0, 0.0], [0.5, 0.5, 0.5]), 0.0);
    }
}
