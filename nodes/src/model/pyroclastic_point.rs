//! `PyroclasticPoint` (PVR 7.5): a sphere displaced by fBm, one per input point.
//!
//! Every param is also read per point from a same-named, same-typed point attribute
//! (PVR's AttrVisitor): `v`, `orientation` (vector), `radius`, `scale`, `octaves`,
//! `octave_gain`, `lacunarity`, `amplitude`, `gamma` (float), `density` (vector), `seed`,
//! `pyroclastic`, `pyroclastic_2d`, `absolute_noise`, `antialiased` (int).
//!
//! | param | type | default | meaning |
//! |---|---|---|---|
//! | `radius` | float | 1.0 | sphere radius |
//! | `density` | color | 1 | density (all channels) |
//! | `orientation` | vec3 | 0 | Euler XYZ rotation of the noise, **radians** |
//! | `v` | vec3 | 0 | velocity; smears density along v·dt |
//! | `seed` | int | 1 | noise offset seed (Rand32) |
//! | `scale`, `octaves`, `octave_gain`, `lacunarity` | float | 1, 8, 0.5, 1.92 | fBm |
//! | `amplitude`, `gamma` | float | 1, 1 | displacement amount and gamma |
//! | `pyroclastic`, `pyroclastic_2d`, `absolute_noise` | bool | true | modes |
//! | `antialiased` | bool | true | read but unused, as in PVR |

use std::sync::Arc;

use glam::{DQuat, DVec3};
use pvr_engine::{ComputeCtx, Data, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, Params, PortSpec, Value};
use serde_json::json;

use super::primitive::{Primitive, Rasterizer};
use super::raster::{rasterize_rows, Sample};
use crate::field::VoxelBuffer;
use crate::geo::attr::{AttrTable, AttrType};
use crate::geo::Geometry;
use crate::noise::fbm::{Bounded, BoundedFbm};
use crate::noise::fbm_batch::FbmBatch;
use crate::noise::{Fbm, NoiseKind};
use crate::util::bbox::BBox;
use crate::util::math::{div_exact32, div_exact64, gamma64, pyroclastic};
use crate::util::rand::offset_vector;

const ANY: ParamKind = ParamKind::Float { min: f64::NEG_INFINITY, max: f64::INFINITY };

pub struct PyroclasticPointNode;

impl NodeType for PyroclasticPointNode {
    fn decl(&self) -> NodeDecl {
        let pos = ParamKind::Float { min: 0.0, max: f64::INFINITY };
        NodeDecl {
            type_name: "PyroclasticPoint",
            doc: "Pyroclastic (or eroded) noise spheres at each input point (PVR 7.5).",
            version: 1,
            inputs: vec![PortSpec::one("geometry", "Geometry", "particles to instance a sphere at")],
            output: "Primitive",
            params: vec![
                ParamSpec::new("radius", pos.clone(), json!(1.0), "sphere radius"),
                ParamSpec::new("density", ParamKind::Color, json!([1.0, 1.0, 1.0]), "density per channel"),
                ParamSpec::new(
                    "orientation",
                    ParamKind::Vec3,
                    json!([0.0, 0.0, 0.0]),
                    "Euler XYZ rotation of the noise space, radians",
                ),
                ParamSpec::new("v", ParamKind::Vec3, json!([0.0, 0.0, 0.0]), "velocity; density is smeared along v·dt"),
                ParamSpec::new(
                    "seed",
                    ParamKind::Int { min: i32::MIN as i64, max: i32::MAX as i64 },
                    json!(1),
                    "noise offset seed",
                ),
                ParamSpec::new(
                    "scale",
                    ParamKind::Float { min: 1e-9, max: f64::INFINITY },
                    json!(1.0),
                    "noise feature size",
                ),
                ParamSpec::new(
                    "octaves",
                    ParamKind::Float { min: 0.0, max: 64.0 },
                    json!(8.0),
                    "fBm octaves (fractional allowed)",
                ),
                ParamSpec::new("octave_gain", ANY, json!(0.5), "amplitude factor per octave"),
                ParamSpec::new("lacunarity", ANY, json!(1.92), "frequency factor per octave"),
                ParamSpec::new("amplitude", ANY, json!(1.0), "displacement amplitude, in radii"),
                ParamSpec::new(
                    "gamma",
                    ParamKind::Float { min: 1e-6, max: f64::INFINITY },
                    json!(1.0),
                    "gamma applied to the noise value",
                ),
                ParamSpec::new(
                    "pyroclastic",
                    ParamKind::Bool,
                    json!(true),
                    "thresholded (surface-like) density; else eroded puff",
                ),
                ParamSpec::new(
                    "pyroclastic_2d",
                    ParamKind::Bool,
                    json!(true),
                    "2D displacement: noise looked up on the unit sphere",
                ),
                ParamSpec::new(
                    "absolute_noise",
                    ParamKind::Bool,
                    json!(true),
                    "use |noise| (AbsPerlin) instead of signed Perlin",
                ),
                ParamSpec::new("antialiased", ParamKind::Bool, json!(true), "read but unused, as in PVR"),
            ],
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let geometry: Arc<Geometry> = ctx.input("geometry")?;
        let prim = PyroclasticPoint::from_params(ctx.params);
        if let Some(points) = &geometry.particles {
            for w in prim.type_warnings(points) {
                ctx.warn(w);
            }
        }
        Ok(Arc::new(Primitive::raster(geometry, Arc::new(prim))) as Arc<dyn Data>)
    }
}

/// Primitive-level values (the fallback for per-point attributes).
#[derive(Clone, Debug)]
pub struct PyroclasticPoint {
    radius: f32,
    density: [f32; 3],
    orientation: [f32; 3],
    v: [f32; 3],
    seed: i32,
    scale: f32,
    octaves: f32,
    octave_gain: f32,
    lacunarity: f32,
    amplitude: f32,
    gamma: f32,
    pyroclastic: i32,
    pyro_2d: i32,
    abs_noise: i32,
}

fn f3(v: [f64; 3]) -> [f32; 3] {
    [v[0] as f32, v[1] as f32, v[2] as f32]
}

/// One point's attributes, resolved.
struct PointState {
    center: DVec3,
    velocity: DVec3,
    radius: f64,
    density: [f32; 3],
    inv_rotation: DQuat,
    offset: DVec3,
    fbm: BoundedFbm,
    amplitude: f64,
    gamma: f64,
    pyro: bool,
    pyro_2d: bool,
    /// Where the point is certainly empty, when its noise has an early-out (`Far`).
    far: Option<Far>,
}

/// Beyond `radius · (1 + base + per_diagonal · |voxel diagonal|)` from its centre a
/// point's density is 0 before any octave: `Displaced::bounds` decides `Below` there,
/// for either kind of point, with a margin of a thousandth. One
/// compare of squared lengths then stands for the transform, the noise position and the
/// bound's divisions: most voxels of a point's bounds lie beyond it.
#[derive(Clone, Copy, Debug)]
struct Far {
    base: f64,
    per_diagonal: f64,
}

impl Far {
    /// The reach of `fbm`'s bound, where the early-out holds (gamma 1, a positive
    /// amplitude, some octaves) and the numbers are finite.
    fn new(pyro: bool, fbm: &BoundedFbm, radius: f64, amplitude: f64, gamma: f64) -> Option<Far> {
        let usable = gamma == 1.0 && amplitude > 0.0 && fbm.fbm.octaves > 0.0 && radius > 0.0;
        if !usable {
            return None;
        }
        let rest = fbm.rest() as f64;
        // The bound's test, 0.9999·s − 1.001·w − 1e-4 > amplitude · rest for the
        // distance s = |lsP| − 1 past the sphere and w half the voxel diagonal in local
        // units (pyroclastic; eroded: 0.9999·s − 1e-4 > amplitude · rest, w = 0), solved
        // for s and widened by a thousandth against rounding.
        let (base, per_w) = if pyro {
            ((amplitude * rest + 1e-4) / 0.9999, 1.001 / 0.9999)
        } else {
            (amplitude * (rest + 1e-4) / 0.9999, 0.0)
        };
        let far = Far { base: base * 1.001 + 1e-5, per_diagonal: per_w * 1.001 / (2.0 * radius) };
        (far.base.is_finite() && far.per_diagonal.is_finite()).then_some(far)
    }

    /// Whether `ws_p` is beyond the reach, `ws_offset` = `ws_p` − centre.
    #[inline(always)]
    fn beyond(&self, ws_offset: DVec3, radius: f64, ws_voxel_diagonal: f64) -> bool {
        let reach = radius * (1.0 + self.base + self.per_diagonal * ws_voxel_diagonal);
        ws_offset.length_squared() > reach * reach
    }
}

const FLOATS: [&str; 8] =
    ["radius", "scale", "octaves", "octave_gain", "lacunarity", "amplitude", "gamma", "antialiased_unused"];

impl PyroclasticPoint {
    pub fn from_params(p: &Params) -> Self {
        PyroclasticPoint {
            radius: p.f32("radius"),
            density: f3(p.vec3("density")),
            orientation: f3(p.vec3("orientation")),
            v: f3(p.vec3("v")),
            seed: p.i64("seed") as i32,
            scale: p.f32("scale"),
            octaves: p.f32("octaves"),
            octave_gain: p.f32("octave_gain"),
            lacunarity: p.f32("lacunarity"),
            amplitude: p.f32("amplitude"),
            gamma: p.f32("gamma"),
            pyroclastic: p.bool("pyroclastic") as i32,
            pyro_2d: p.bool("pyroclastic_2d") as i32,
            abs_noise: p.bool("absolute_noise") as i32,
        }
    }

    fn type_warnings(&self, t: &AttrTable) -> Vec<String> {
        let mut w = Vec::new();
        for name in FLOATS.iter().take(7) {
            w.extend(t.mismatch_warning(name, AttrType::Float, "PyroclasticPoint"));
        }
        for name in ["P", "v", "orientation", "density"] {
            w.extend(t.mismatch_warning(name, AttrType::Vector, "PyroclasticPoint"));
        }
        for name in ["seed", "pyroclastic", "pyroclastic_2d", "absolute_noise", "antialiased"] {
            w.extend(t.mismatch_warning(name, AttrType::Int, "PyroclasticPoint"));
        }
        w
    }

    fn point(&self, t: &AttrTable, i: usize) -> PointState {
        let vec = |n: &str, d: [f32; 3]| t.lookup_vector(n, d).at(i);
        let float = |n: &str, d: f32| t.lookup_float(n, d).at(i);
        let int = |n: &str, d: i32| t.lookup_int(n, d).at(i);
        let to_d = |v: [f32; 3]| DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64);
        let o = vec("orientation", self.orientation);
        // Euler XYZ (X applied first), Imath convention; lsP = lsPUnrot · Rᵀ = R⁻¹ · lsPUnrot.
        let rot = DQuat::from_rotation_z(o[2] as f64)
            * DQuat::from_rotation_y(o[1] as f64)
            * DQuat::from_rotation_x(o[0] as f64);
        let abs = int("absolute_noise", self.abs_noise) != 0;
        let pyro = int("pyroclastic", self.pyroclastic) != 0;
        let fbm = BoundedFbm::new(Fbm {
            noise: if abs { NoiseKind::AbsPerlin } else { NoiseKind::Perlin },
            scale: float("scale", self.scale),
            octaves: float("octaves", self.octaves),
            gain: float("octave_gain", self.octave_gain),
            lacunarity: float("lacunarity", self.lacunarity),
        });
        let (radius, amplitude, gamma) = (
            float("radius", self.radius) as f64,
            float("amplitude", self.amplitude) as f64,
            float("gamma", self.gamma) as f64,
        );
        PointState {
            center: to_d(vec("P", [0.0; 3])),
            velocity: to_d(vec("v", self.v)),
            radius,
            density: vec("density", self.density),
            inv_rotation: rot.inverse(),
            offset: DVec3::from_array(offset_vector(int("seed", self.seed) as i64)),
            fbm,
            amplitude,
            gamma,
            pyro,
            pyro_2d: int("pyroclastic_2d", self.pyro_2d) != 0,
            far: Far::new(pyro, &fbm, radius, amplitude, gamma),
        }
    }
}

/// A density displaced by fBm (PVR 7.5), the fractal being gamma(fBm(ns))·amplitude,
/// in the steps a bounded evaluation takes: the fBm values past which the density is
/// settled (`bounds`), then the density from what the fBm gave (`settled`), without
/// the octaves that cannot change it and bit-identical to the full evaluation. The
/// early-out needs gamma 1 and a positive amplitude, where the fractal grows with the
/// fBm. A batch of voxels (`PointState::sample_row`) takes the steps apart; one voxel
/// (`density`) takes them in turn.
#[derive(Clone, Copy, Debug)]
pub enum Displaced {
    /// `pyroclastic(sphere, fractal, filter_width)`, `sphere` = |P| − 1: 0 where even
    /// the largest displacement the remaining octaves allow cannot reach the point, 1
    /// where the smallest already covers it (the filter's clamp).
    Pyroclastic { sphere: f32, filter_width: f32 },
    /// `max(0, sphere + fractal)` (PVR 7.5.1), `sphere` = 1 − |P|: 0 where the remaining
    /// octaves cannot lift it off 0.
    Eroded { sphere: f64 },
}

impl Displaced {
    /// Whether the fBm may stop early: gamma 1 and a positive amplitude, where the
    /// fractal grows with it.
    pub fn bounded(gamma: f64, amplitude: f64) -> bool {
        gamma == 1.0 && amplitude > 0.0
    }

    /// The density for fBm value n, in full.
    pub fn full(&self, n: f32, gamma: f64, amplitude: f64) -> f32 {
        match *self {
            Displaced::Pyroclastic { sphere, filter_width } => {
                pyroclastic(sphere, (gamma64(n as f64, gamma) * amplitude) as f32, filter_width)
            }
            Displaced::Eroded { sphere } => (sphere + gamma64(n as f64, gamma) * amplitude).max(0.0) as f32,
        }
    }

    /// The fBm values below which, and above which, the density is settled (`bounded`
    /// only).
    pub fn bounds(&self, amplitude: f64) -> (f32, f32) {
        match *self {
            Displaced::Pyroclastic { sphere, filter_width } => {
                // d = clamp(fit(sphere - fractal, -w, w, 1, 0)): 0 beyond +w, 1 below -w.
                let w = filter_width * 0.5;
                let margin = 1e-4 * (1.0 + sphere.abs()) + 1e-3 * w;
                let amp = amplitude as f32;
                (div_exact32(sphere - w - margin, amp), div_exact32(sphere + w + margin, amp))
            }
            Displaced::Eroded { sphere } => {
                // 0 wherever n·amplitude ≤ −sphere; the margin is far above the rounding of both.
                let lo = -sphere / amplitude;
                let margin = 1e-4 * (1.0 + lo.abs());
                ((lo - margin) as f32, f32::INFINITY)
            }
        }
    }

    /// The density from the bounded fBm's result (`bounded` only); `full_fbm` gives the
    /// whole fBm where the result does not settle it.
    pub fn settled(&self, b: Bounded, gamma: f64, amplitude: f64, full_fbm: impl FnOnce() -> f32) -> f32 {
        match (b, self) {
            (Bounded::Below, _) => 0.0,
            (Bounded::Above, Displaced::Pyroclastic { .. }) => 1.0,
            (Bounded::Above, Displaced::Eroded { .. }) => self.full(full_fbm(), gamma, amplitude),
            (Bounded::Value(n), _) => self.full(n, gamma, amplitude),
        }
    }

    /// The density at noise position `ns()`, bit-identical to the full evaluation; `ns`
    /// is only called where the noise is evaluated.
    pub fn density(&self, fbm: &BoundedFbm, ns: impl Fn() -> [f32; 3], gamma: f64, amplitude: f64) -> f32 {
        if !Displaced::bounded(gamma, amplitude) {
            return self.full(fbm.fbm.eval(ns()), gamma, amplitude);
        }
        let (below, above) = self.bounds(amplitude);
        self.settled(fbm.eval(&ns, below, above), gamma, amplitude, || fbm.fbm.eval(ns()))
    }
}

impl PointState {
    /// Bounds radius: r + r·amplitude·range.max (PVR 7.5.3).
    fn total_radius(&self) -> f64 {
        let range = self.fbm.fbm.range().1 as f64;
        self.radius + range * self.amplitude * self.radius
    }

    /// PVR `PyroclasticPoint::getSample`.
    fn sample(&self, ws_p: DVec3, ws_voxel_diagonal: f64) -> Sample {
        if self.is_far(ws_p, ws_voxel_diagonal) {
            return self.sample_of(0.0);
        }
        let (ls_p, ls_len) = self.local(ws_p);
        let displaced = self.displaced(ls_len, self.filter_width(ws_voxel_diagonal));
        // The noise position is found only where the noise is evaluated.
        self.sample_of(displaced.density(&self.fbm, || self.ns(ls_p, ls_len), self.gamma, self.amplitude))
    }

    /// `sample` at each of a row's `ws_ps`, appended to `out`: the voxels' fBm
    /// evaluated as one batch (`BoundedFbm::eval_batch`), where it may stop early.
    fn sample_row(&self, ws_ps: &[DVec3], ws_voxel_diagonal: f64, scratch: &mut RowScratch, out: &mut Vec<Sample>) {
        let (gamma, amplitude) = (self.gamma, self.amplitude);
        if !Displaced::bounded(gamma, amplitude) {
            out.extend(ws_ps.iter().map(|&ws_p| self.sample(ws_p, ws_voxel_diagonal)));
            return;
        }
        let RowScratch { batch, pending } = scratch;
        batch.clear();
        pending.clear();
        let filter_width = self.filter_width(ws_voxel_diagonal);
        for &ws_p in ws_ps {
            if !self.is_far(ws_p, ws_voxel_diagonal) {
                let (ls_p, ls_len) = self.local(ws_p);
                let displaced = self.displaced(ls_len, filter_width);
                let ((below, above), ns) = (displaced.bounds(amplitude), self.ns(ls_p, ls_len));
                batch.push(ns, below, above);
                pending.push((out.len(), displaced, ns));
            }
            out.push(self.sample_of(0.0));
        }
        self.fbm.eval_batch(batch);
        for (k, &(at, displaced, ns)) in pending.iter().enumerate() {
            let d = displaced.settled(batch.result(k), gamma, amplitude, || self.fbm.fbm.eval(ns));
            out[at] = self.sample_of(d);
        }
    }

    /// The sample of density factor d: `density` × d, moving with the point.
    fn sample_of(&self, d: f32) -> Sample {
        Sample { value: self.density.map(|c| c * d), ws_velocity: self.velocity }
    }

    /// Beyond the early-out's reach (`Far`), where the density is 0.
    #[inline(always)]
    fn is_far(&self, ws_p: DVec3, ws_voxel_diagonal: f64) -> bool {
        self.far.is_some_and(|f| f.beyond(ws_p - self.center, self.radius, ws_voxel_diagonal))
    }

    /// `ws_p` in the point's space, and its length.
    #[inline(always)]
    fn local(&self, ws_p: DVec3) -> (DVec3, f64) {
        let ws_offset = ws_p - self.center;
        let r = self.radius;
        let ls_unrot =
            DVec3::new(div_exact64(ws_offset.x, r), div_exact64(ws_offset.y, r), div_exact64(ws_offset.z, r));
        let ls_p = self.inv_rotation * ls_unrot;
        // |ls_p|, found once for the projection onto the sphere and the distance to it.
        (ls_p, ls_p.length())
    }

    /// The filter width of voxels of that diagonal, in the point's units.
    fn filter_width(&self, ws_voxel_diagonal: f64) -> f32 {
        div_exact64(ws_voxel_diagonal, self.radius) as f32
    }

    /// How the density at local distance `ls_len` follows from the fBm.
    #[inline(always)]
    fn displaced(&self, ls_len: f64, filter_width: f32) -> Displaced {
        if self.pyro {
            Displaced::Pyroclastic { sphere: (ls_len - 1.0) as f32, filter_width }
        } else {
            Displaced::Eroded { sphere: 1.0 - ls_len }
        }
    }

    /// The noise position of a voxel: on the unit sphere in 2D mode, then offset.
    #[inline(always)]
    fn ns(&self, ls_p: DVec3, ls_len: f64) -> [f32; 3] {
        let mut ns_p = ls_p;
        if self.pyro && self.pyro_2d && ls_len != 0.0 {
            ns_p /= ls_len;
        }
        ns_p += self.offset;
        [ns_p.x as f32, ns_p.y as f32, ns_p.z as f32]
    }
}

/// A slab's reusable vectors for `PointState::sample_row`: the row's fBm batch, and per
/// evaluation the sample it goes to, its density rule and its noise position.
#[derive(Default)]
struct RowScratch {
    batch: FbmBatch,
    pending: Vec<(usize, Displaced, [f32; 3])>,
}

impl Rasterizer for PyroclasticPoint {
    fn type_name(&self) -> &'static str {
        "PyroclasticPoint"
    }

    fn ws_bounds(&self, geo: &Geometry, dt: f64) -> BBox {
        let mut b = BBox::EMPTY;
        let Some(t) = &geo.particles else { return b };
        for i in 0..t.len {
            let s = self.point(t, i);
            let pad = DVec3::splat(s.total_radius());
            let end = s.center + s.velocity * dt;
            for c in [s.center, end] {
                b.extend(c + pad);
                b.extend(c - pad);
            }
        }
        b
    }

    fn rasterize(&self, geo: &Geometry, buf: &mut VoxelBuffer, dt: f64, ctx: &ComputeCtx) -> Result<(), NodeError> {
        let Some(t) = &geo.particles else {
            return Ok(());
        };
        for i in 0..t.len {
            ctx.check_cancel()?;
            let s = self.point(t, i);
            let vs_bounds = buf.mapping.vs_sphere_bounds(s.center, s.total_radius());
            rasterize_rows(buf, &vs_bounds, dt, ctx, |ws_ps: &[DVec3], vsize, scratch: &mut RowScratch, out| {
                s.sample_row(ws_ps, vsize, scratch, out)
            })?;
        }
        Ok(())
    }

    fn describe(&self, geo: &Geometry) -> String {
        format!("Pyroclastic point primitive processing {} input points", geo.num_points())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::AttrData;

    fn defaults() -> PyroclasticPoint {
        PyroclasticPoint {
            radius: 1.0,
            density: [1.0; 3],
            orientation: [0.0; 3],
            v: [0.0; 3],
            seed: 1,
            scale: 1.0,
            octaves: 8.0,
            octave_gain: 0.5,
            lacunarity: 1.92,
            amplitude: 1.0,
            gamma: 1.0,
            pyroclastic: 1,
            pyro_2d: 1,
            abs_noise: 1,
        }
    }

    fn origin() -> Geometry {
        Geometry::particles_only(AttrTable { len: 1, attrs: vec![("P".into(), AttrData::Vector(vec![[0.0; 3]]))] })
    }

    #[test]
    fn default_bounds_are_pvrs() {
        let b = defaults().ws_bounds(&origin(), 0.0);
        assert_eq!(b.max, DVec3::splat(2.9921875));
        assert_eq!(b.min, DVec3::splat(-2.9921875));
    }

    #[test]
    fn centre_is_full_density_and_far_away_is_empty() {
        let p = defaults();
        let s = p.point(origin().particles.as_ref().unwrap(), 0);
        assert_eq!(s.sample(DVec3::splat(1e-3), DVec3::splat(0.03).length()).value, [1.0; 3]);
        assert_eq!(s.sample(DVec3::new(2.99, 0.0, 0.0), DVec3::splat(0.03).length()).value, [0.0; 3]);
    }

    #[test]
    fn surface_value_matches_the_formula_by_hand() {
        // Pyroclastic: clamp(fit(|lsP| - 1 - f, -w/2, w/2, 1, 0), 0, 1) with
        // f = fbm(lsP/|lsP| + offsetVector(1)) and w = |voxel size| / r.
        let p = defaults();
        let s = p.point(origin().particles.as_ref().unwrap(), 0);
        let ws = DVec3::new(0.3, 1.1, -0.4);
        let vsize = DVec3::splat(0.05);
        let off = offset_vector(1);
        let n = ws / ws.length() + DVec3::from_array(off);
        let f = s.fbm.fbm.eval([n.x as f32, n.y as f32, n.z as f32]);
        let w = (vsize.length() as f32) * 0.5;
        let d = ws.length() as f32 - 1.0 - f;
        let expect = (-((d + w) / (2.0 * w)) + 1.0).clamp(0.0, 1.0);
        let got = s.sample(ws, vsize.length()).value[0];
        assert!((got - expect).abs() < 1e-5, "{got} vs {expect}");
    }

    /// The early-out (`pyroclastic_decided`) changes no voxel: every sample over a 48³
    /// grid of the bounds equals the full-fBm formula bit for bit, for absolute and
    /// signed noise and several amplitudes and voxel sizes.
    #[test]
    fn early_out_samples_equal_the_full_fbm_bit_for_bit() {
        for (abs, amplitude, vsize) in [(1, 1.0, 0.05), (0, 0.6, 0.02), (1, 2.5, 0.2), (0, 1.0, 0.001)] {
            let p = PyroclasticPoint { abs_noise: abs, amplitude, ..defaults() };
            let s = p.point(origin().particles.as_ref().unwrap(), 0);
            let (r, vs) = (s.total_radius(), DVec3::splat(vsize));
            let mut decided = 0;
            for k in 0..48 {
                for j in 0..48 {
                    for i in 0..48 {
                        let ws = (DVec3::new(i as f64, j as f64, k as f64) / 47.0 * 2.0 - 1.0) * r;
                        let ls = s.inv_rotation * ((ws - s.center) / s.radius);
                        let n = s.offset + ls / ls.length();
                        let f = s.fbm.fbm.eval([n.x as f32, n.y as f32, n.z as f32]) as f64 * s.amplitude;
                        let w = (vs.length() / s.radius) as f32;
                        let d = pyroclastic((ls.length() - 1.0) as f32, f as f32, w);
                        let got = s.sample(ws, vs.length()).value;
                        assert_eq!(got.map(f32::to_bits), s.density.map(|c| (c * d).to_bits()), "at {ws}");
                        decided += (d == 0.0 || d == 1.0) as usize;
                    }
                }
            }
            assert!(decided > 48 * 48 * 48 / 2, "most voxels are empty or full: {decided}");
        }
    }

    /// A row's samples are `sample`'s, bit for bit: pyroclastic (2D and 3D) and eroded
    /// points, signed and absolute noise, gamma 1 and not, rows through the centre, the
    /// surface and past the reach, of every length around the batches' eight.
    #[test]
    fn a_rows_samples_are_each_voxels() {
        let kinds =
            [(1, 1, 1, 1.0, 1.0), (1, 0, 0, 0.6, 1.0), (0, 0, 1, 1.0, 1.0), (0, 0, 0, 0.4, 1.0), (1, 1, 1, 1.0, 1.7)];
        let mut rng = crate::util::rand::Rand48::new(13);
        let mut scratch = RowScratch::default();
        for (pyro, pyro_2d, abs, amplitude, gamma) in kinds {
            let p = PyroclasticPoint { pyroclastic: pyro, pyro_2d, abs_noise: abs, amplitude, gamma, ..defaults() };
            let s = p.point(origin().particles.as_ref().unwrap(), 0);
            let r = s.total_radius();
            let mut nonzero = 0;
            for n in 0..60 {
                let (y, z) = (rng.nextf_range(-1.0, 1.0) * r * 0.8, rng.nextf_range(-1.0, 1.0) * r * 0.8);
                let ws_ps: Vec<DVec3> = (0..n).map(|i| DVec3::new((i as f64 / 30.0 - 1.0) * r * 1.2, y, z)).collect();
                let diag = rng.nextf_range(0.0, 0.1);
                let mut row = Vec::new();
                s.sample_row(&ws_ps, diag, &mut scratch, &mut row);
                assert_eq!(row.len(), ws_ps.len());
                for (&ws_p, got) in ws_ps.iter().zip(&row) {
                    let want = s.sample(ws_p, diag);
                    assert_eq!(got.value.map(f32::to_bits), want.value.map(f32::to_bits), "at {ws_p}");
                    assert_eq!(got.ws_velocity, want.ws_velocity);
                    nonzero += (want.value[0] > 0.0) as usize;
                }
            }
            assert!(nonzero > 50, "{nonzero} voxels with density");
        }
    }

    /// Around the reach beyond which `Far` skips the noise (within 2% of it, in many
    /// directions, for both kinds of point, several amplitudes and voxel sizes), every
    /// sample equals the full-fBm formula bit for bit, and `Far` skips some of them.
    #[test]
    fn samples_near_the_far_reach_equal_the_full_fbm_bit_for_bit() {
        for (pyro, abs, amplitude, vsize) in
            [(1, 1, 1.0, 0.05), (1, 0, 0.6, 0.02), (1, 1, 2.5, 0.2), (0, 1, 1.0, 0.0), (0, 0, 0.3, 0.0)]
        {
            let p = PyroclasticPoint { pyroclastic: pyro, pyro_2d: pyro, abs_noise: abs, amplitude, ..defaults() };
            let s = p.point(origin().particles.as_ref().unwrap(), 0);
            let far = s.far.expect("gamma 1 and a positive amplitude have a reach");
            let diag = DVec3::splat(vsize).length();
            let reach = s.radius * (1.0 + far.base + far.per_diagonal * diag);
            let mut rng = crate::util::rand::Rand48::new(7);
            let mut skipped = 0;
            for _ in 0..4000 {
                let dir =
                    DVec3::new(rng.nextf_range(-1.0, 1.0), rng.nextf_range(-1.0, 1.0), rng.nextf_range(-1.0, 1.0));
                let ws = dir.normalize_or(DVec3::X) * reach * rng.nextf_range(0.98, 1.02);
                let ls = s.inv_rotation * ((ws - s.center) / s.radius);
                let f = if pyro == 1 { ls / ls.length() } else { ls } + s.offset;
                let f = s.fbm.fbm.eval([f.x as f32, f.y as f32, f.z as f32]) as f64 * s.amplitude;
                let d = if pyro == 1 {
                    pyroclastic((ls.length() - 1.0) as f32, f as f32, (diag / s.radius) as f32)
                } else {
                    (1.0 - ls.length() + f).max(0.0) as f32
                };
                let got = s.sample(ws, diag).value;
                assert_eq!(got.map(f32::to_bits), s.density.map(|c| (c * d).to_bits()), "at {ws}");
                skipped += far.beyond(ws - s.center, s.radius, diag) as usize;
            }
            assert!((1000..3000).contains(&skipped), "{skipped} of 4000 beyond the reach");
        }
    }

    /// The eroded (non-pyroclastic) early-out changes no voxel: every sample over a 40³
    /// grid of the bounds equals `max(0, 1 − |P| + fBm·amplitude)` bit for bit.
    #[test]
    fn eroded_early_out_samples_equal_the_full_fbm_bit_for_bit() {
        for (abs, amplitude) in [(1, 1.0), (0, 0.6), (1, 2.5)] {
            let p = PyroclasticPoint { abs_noise: abs, amplitude, pyroclastic: 0, pyro_2d: 0, ..defaults() };
            let s = p.point(origin().particles.as_ref().unwrap(), 0);
            let r = s.total_radius();
            let (mut zero, mut positive) = (0, 0);
            for k in 0..40 {
                for j in 0..40 {
                    for i in 0..40 {
                        let ws = (DVec3::new(i as f64, j as f64, k as f64) / 39.0 * 2.0 - 1.0) * r;
                        let ls = s.inv_rotation * ((ws - s.center) / s.radius);
                        let n = s.offset + ls;
                        let f = s.fbm.fbm.eval([n.x as f32, n.y as f32, n.z as f32]) as f64 * s.amplitude;
                        let d = (1.0 - ls.length() + f).max(0.0) as f32;
                        let got = s.sample(ws, DVec3::splat(0.05).length()).value;
                        assert_eq!(got.map(f32::to_bits), s.density.map(|c| (c * d).to_bits()), "at {ws}");
                        if d == 0.0 {
                            zero += 1;
                        } else {
                            positive += 1;
                        }
                    }
                }
            }
            assert!(zero > 1000 && positive > 1000, "{zero} empty, {positive} inside");
        }
    }
}
