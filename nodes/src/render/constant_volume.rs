//! `ConstantVolume` (PVR 12.2): constant attributes inside a transformed unit cube.
//!
//! | param | type | default | meaning |
//! |---|---|---|---|
//! | `transform` | transform or curve | identity TRS | local unit cube → world (SPEC §2); a curve moves it over the shutter |
//! | `attributes` | {name: colour} | `{"scattering": 1}` | attribute values; zero ones are dropped, as in PVR |
//! | `phase` | object | Isotropic | phase function |
//!
//! At a shutter time the world→local matrix is the element-wise lerp of the per-sample
//! inverse matrices (PVR). Step length: (t1 - t0) / (√max attribute · 20).

use std::sync::Arc;

use glam::{DMat4, DVec3};
use pvr_engine::{ComputeCtx, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, Params, Value};
use serde_json::{json, Value as J};

use super::phase::{phase_param, Phase};
use super::transform::{samples, validate_transform};
use super::volume::{
    attribute_info, physical_attrs, wanted_attrs, Attr, Interval, RaySampler, RayState, Volume, VolumeValue,
};
use super::voxel_volume::{parse_attributes, validate_attributes};
use crate::util::bbox::{intersect_box, BBox};

pub struct ConstantVolume {
    /// (time, world→local) per sample.
    ws_to_ls: Vec<(f64, DMat4)>,
    ls_to_ws: Vec<DMat4>,
    attrs: Vec<(Attr, [f32; 3])>,
    physical: [Option<[f32; 3]>; 3],
    /// The holdout value (0 without one), found once for every ray's binding.
    holdout: [f32; 3],
    max_attr: f32,
    phase: Phase,
    /// A still volume's world bounds, padded past rounding: points outside are outside
    /// the box, found with six compares instead of a transform (many volumes in one
    /// composite each reject most samples).
    cull: Option<BBox>,
}

fn lerp_matrices(s: &[(f64, DMat4)], t: f64) -> DMat4 {
    let i = s.partition_point(|x| x.0 <= t);
    if i == 0 {
        return s[0].1;
    }
    if i == s.len() {
        return s[s.len() - 1].1;
    }
    let (a, b) = (s[i - 1], s[i]);
    let f = (t - a.0) / (b.0 - a.0);
    let (x, y) = (a.1.to_cols_array(), b.1.to_cols_array());
    let mut out = [0.0; 16];
    for k in 0..16 {
        out[k] = x[k] * (1.0 - f) + y[k] * f;
    }
    DMat4::from_cols_array(&out)
}

/// The world bounds of the unit cube under `ls_to_ws`, padded by 1e-9 of their size and
/// distance from the origin: far more than the rounding of a world→local transform, so a
/// point outside them is outside the cube exactly. `None` for a non-finite matrix.
fn padded_bounds(ls_to_ws: &DMat4) -> Option<BBox> {
    let b = cube_bounds(ls_to_ws);
    let pad = 1e-9 * ((b.max - b.min).max_element() + b.max.abs().max(b.min.abs()).max_element());
    (b.min.is_finite() && b.max.is_finite() && pad.is_finite())
        .then(|| BBox { min: b.min - DVec3::splat(pad), max: b.max + DVec3::splat(pad) })
}

/// Whether a local point is in the closed unit cube, the volume's extent, read as
/// `min_element() >= 0 && max_element() <= 1`, whose min and max pass over NaN: no
/// coordinate but a NaN is outside [0, 1], and not all three are NaN. Written as those
/// compares: the NaN-aware min and max took ~30 instructions a sample.
#[inline]
fn in_unit_cube(ls_p: DVec3) -> bool {
    // Not `!(0.0..=1.0).contains(&c)`, which holds for NaN.
    #[allow(clippy::manual_range_contains)]
    let out = |c: f64| c < 0.0 || c > 1.0;
    !(out(ls_p.x) || out(ls_p.y) || out(ls_p.z) || (ls_p.x.is_nan() && ls_p.y.is_nan() && ls_p.z.is_nan()))
}

/// The world bounds of the unit cube's corners under `ls_to_ws`.
fn cube_bounds(ls_to_ws: &DMat4) -> BBox {
    let mut b = BBox::EMPTY;
    for c in BBox::UNIT.corners() {
        b.extend(ls_to_ws.transform_point3(c));
    }
    b
}

impl ConstantVolume {
    pub fn new(p: &Params) -> ConstantVolume {
        let s = samples(p.get("transform").unwrap_or(&J::Null));
        let attrs = parse_attributes(p);
        let max_attr = attrs.iter().flat_map(|(_, c)| c.iter().copied()).fold(0.0f32, f32::max);
        let ls_to_ws: Vec<DMat4> = s.iter().map(|(_, m)| *m).collect();
        ConstantVolume {
            ws_to_ls: s.iter().map(|(t, m)| (*t, m.inverse())).collect(),
            cull: (ls_to_ws.len() == 1).then(|| padded_bounds(&ls_to_ws[0])).flatten(),
            ls_to_ws,
            physical: physical_attrs(&attrs),
            holdout: attrs.iter().find(|(a, _)| *a == Attr::Holdout).map_or([0.0; 3], |(_, v)| *v),
            attrs,
            max_attr,
            phase: p.get("phase").map(Phase::from_json).unwrap_or(Phase::Isotropic),
        }
    }

    /// Whether `ws_p` is in the box at `time`: its world→local image lies in [0, 1]³.
    #[inline]
    fn inside(&self, ws_p: DVec3, time: f64) -> bool {
        if self.cull.is_some_and(|b| b.excludes(ws_p)) {
            return false;
        }
        in_unit_cube(self.world_to_local(time).transform_point3(ws_p))
    }

    #[inline]
    fn world_to_local(&self, time: f64) -> DMat4 {
        if self.ws_to_ls.len() == 1 {
            self.ws_to_ls[0].1
        } else {
            lerp_matrices(&self.ws_to_ls, time)
        }
    }
}

/// A constant cube bound to one ray: its local-space ray (the transform at the ray's
/// time, found once) and the values asked for. Local points differ from `inside`'s in
/// rounding only.
#[derive(Debug)]
pub struct ConstantRay {
    ls_o: DVec3,
    ls_d: DVec3,
    values: [[f32; 3]; 3],
    /// The holdout value, 0 where the cube has none.
    holdout: [f32; 3],
    /// Where the ray is certainly inside (`certainly_inside`), empty where that is not
    /// known.
    inside: (f64, f64),
}

/// How far inside the unit cube the certain span keeps (`certainly_inside`).
const CERTAIN_MARGIN: f64 = 1e-6;

/// The span of t where the local point `ls_o + ls_d · t` is certainly in the unit cube,
/// whatever its rounding: the ray's span through the cube shrunk by `CERTAIN_MARGIN` on
/// every side. Its slabs and the point's sum round by under 1e-15 of the coordinates'
/// size, so where that size is below 1e3, a point the span holds is inside by a
/// million times more than its rounding. Empty (never true) elsewhere.
fn certainly_inside(ls_o: DVec3, ls_d: DVec3) -> (f64, f64) {
    let shrunk = BBox { min: DVec3::splat(CERTAIN_MARGIN), max: DVec3::splat(1.0 - CERTAIN_MARGIN) };
    match intersect_box(ls_o, ls_d, &shrunk) {
        Some((t0, t1)) if ls_o.abs().max_element() + ls_d.abs().max_element() * t0.abs().max(t1.abs()) < 1e3 => {
            (t0, t1)
        }
        _ => (f64::INFINITY, f64::NEG_INFINITY),
    }
}

impl ConstantRay {
    /// Whether the local point at t is in the closed unit cube (`in_unit_cube`), from
    /// two compares of t inside the certain span (which NaN fails).
    #[inline(always)]
    fn holds(&self, t: f64) -> bool {
        (t >= self.inside.0 && t <= self.inside.1) || in_unit_cube(self.ls_o + self.ls_d * t)
    }

    /// The ray's span through the cube, padded by far more than rounding: the ray is
    /// outside the cube at every other t. `None`: it misses.
    pub fn span(&self) -> Option<(f64, f64)> {
        let (t0, t1) = intersect_box(self.ls_o, self.ls_d, &BBox::UNIT)?;
        let pad = 1e-9 * (1.0 + t0.abs().max(t1.abs()));
        Some((t0 - pad, t1 + pad))
    }

    /// Absorption, emission and scattering at ray distance `t` (`sample_physical`).
    #[inline]
    pub fn sample(&self, t: f64) -> [[f32; 3]; 3] {
        if self.holds(t) {
            self.values
        } else {
            [[0.0; 3]; 3]
        }
    }

    /// `sample` and the holdout (`sample(Attr::Holdout, ..)`) at `t`, from one test of
    /// the cube.
    #[inline]
    pub fn sample_with_holdout(&self, t: f64) -> ([[f32; 3]; 3], [f32; 3]) {
        if self.holds(t) {
            (self.values, self.holdout)
        } else {
            ([[0.0; 3]; 3], [0.0; 3])
        }
    }
}

impl Volume for ConstantVolume {
    fn type_name(&self) -> &'static str {
        "ConstantVolume"
    }

    #[inline]
    fn sample(&self, attr: Attr, ws_p: DVec3, time: f64) -> [f32; 3] {
        let Some((_, v)) = self.attrs.iter().find(|(a, _)| *a == attr) else { return [0.0; 3] };
        if self.inside(ws_p, time) {
            *v
        } else {
            [0.0; 3]
        }
    }

    /// One transform for every attribute asked for (the values `sample` returns).
    #[inline]
    fn sample_physical(&self, ws_p: DVec3, time: f64, absorption: bool, emission: bool) -> [[f32; 3]; 3] {
        let vals = wanted_attrs(&self.physical, absorption, emission);
        let mut out = [[0.0f32; 3]; 3];
        if vals.iter().all(Option::is_none) {
            return out;
        }
        if self.inside(ws_p, time) {
            for (o, v) in out.iter_mut().zip(vals) {
                if let Some(v) = v {
                    *o = v;
                }
            }
        }
        out
    }

    fn bind_ray(&self, ray: &RayState, absorption: bool, emission: bool) -> Option<RaySampler<'_>> {
        let m = self.world_to_local(ray.time);
        let values = wanted_attrs(&self.physical, absorption, emission).map(|v| v.unwrap_or([0.0; 3]));
        let (ls_o, ls_d) = (m.transform_point3(ray.origin), m.transform_vector3(ray.dir));
        let inside = certainly_inside(ls_o, ls_d);
        Some(RaySampler::Constant(ConstantRay { ls_o, ls_d, values, holdout: self.holdout, inside }))
    }

    fn has(&self, attr: Attr) -> bool {
        self.attrs.iter().any(|(a, _)| *a == attr)
    }

    fn zero_outside(&self) -> Option<BBox> {
        self.cull
    }

    /// One transform: no curve over the shutter.
    fn still(&self) -> bool {
        self.ws_to_ls.len() == 1
    }

    fn intersect(&self, ray: &RayState, out: &mut Vec<Interval>) {
        let m = self.world_to_local(ray.time);
        let (o, d) = (m.transform_point3(ray.origin), m.transform_vector3(ray.dir));
        if let Some((t0, t1)) = intersect_box(o, d, &BBox::UNIT) {
            let step = (t1 - t0) / (self.max_attr.sqrt() as f64 * 20.0);
            out.push(Interval { t0, t1, step });
        }
    }

    fn ws_bounds(&self) -> BBox {
        let mut b = BBox::EMPTY;
        for m in &self.ls_to_ws {
            b.union(&cube_bounds(m));
        }
        b
    }

    fn phase(&self) -> &Phase {
        &self.phase
    }

    fn info(&self) -> Vec<String> {
        let mut lines = attribute_info(&self.attrs);
        lines.push(format!("p {}", self.phase.name()));
        lines
    }
}

pub struct ConstantVolumeNode;

impl NodeType for ConstantVolumeNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "ConstantVolume",
            doc: "Constant attributes inside a transformed unit cube, optionally moving over the shutter (PVR 12.2).",
            version: 1,
            inputs: vec![],
            output: "Volume",
            params: vec![
                ParamSpec::new(
                    "transform",
                    ParamKind::Json {
                        validator: validate_transform,
                        schema: "{translate, rotate, scale} | {matrix} | {curve}",
                    },
                    json!({"translate": [0.0, 0.0, 0.0], "rotate_radians": [0.0, 0.0, 0.0], "scale": [1.0, 1.0, 1.0]}),
                    "local unit cube to world",
                ),
                ParamSpec::new(
                    "attributes",
                    ParamKind::Json { validator: validate_attributes, schema: "{attribute: colour}" },
                    json!({"scattering": [1.0, 1.0, 1.0]}),
                    "attribute values",
                ),
                phase_param(),
            ],
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        Ok(Arc::new(VolumeValue(Arc::new(ConstantVolume::new(ctx.params)))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::raymarcher::{Scratch, UniformRaymarcher};

    fn slab(sigma: f32) -> ConstantVolume {
        let p = crate::testing::params(
            &ConstantVolumeNode.decl(),
            json!({"transform": {"scale": 2.0}, "attributes": {"absorption": sigma}}),
        );
        ConstantVolume::new(&p)
    }

    /// `in_unit_cube` is the min/max test it stands for, at every mix of coordinates
    /// inside, on the faces, outside, infinite and NaN.
    #[test]
    fn the_unit_cube_test_is_the_min_max_test() {
        let vals =
            [f64::NEG_INFINITY, -1.0, -1e-300, -0.0, 0.0, 1e-300, 0.5, 1.0, 1.0 + 1e-15, 2.0, f64::INFINITY, f64::NAN];
        let mut inside = 0;
        for &x in &vals {
            for &y in &vals {
                for &z in &vals {
                    let p = DVec3::new(x, y, z);
                    let want = p.min_element() >= 0.0 && p.max_element() <= 1.0;
                    assert_eq!(in_unit_cube(p), want, "{p:?}");
                    inside += want as usize;
                }
            }
        }
        // Five values of the twelve are in [0, 1]; NaN, passed over, makes six, less the
        // all-NaN point.
        assert_eq!(inside, 6 * 6 * 6 - 1);
    }

    /// A bound ray's cube test from its certain span is the point's own test, at t
    /// inside, near and outside the span, for rays through the middle, grazing faces
    /// and edges, nearly parallel to a face, far away and huge, and at NaN.
    #[test]
    fn the_certain_span_only_holds_points_inside() {
        let mut rng = crate::util::rand::Rand48::new(17);
        let mut r = |lo: f64, hi: f64| rng.nextf_range(lo, hi);
        let (mut spans, mut tests) = (0, 0);
        for case in 0..4000 {
            let ls_o = match case % 4 {
                0 => DVec3::new(r(-3.0, 4.0), r(-3.0, 4.0), r(-3.0, 4.0)),
                1 => DVec3::new(r(0.0, 1.0), 1.0, r(0.0, 1.0)),
                2 => DVec3::new(r(-1e4, 1e4), r(-1e4, 1e4), r(-1e4, 1e4)),
                _ => DVec3::new(r(-1.0, 2.0), r(0.0, 1.0), r(-1.0, 2.0)),
            };
            let mut ls_d = DVec3::new(r(-1.0, 1.0), r(-1.0, 1.0), r(-1.0, 1.0));
            if case % 3 == 0 {
                ls_d.y *= 1e-12;
            }
            let ray = ConstantRay {
                ls_o,
                ls_d,
                values: [[1.0; 3]; 3],
                holdout: [0.0; 3],
                inside: certainly_inside(ls_o, ls_d),
            };
            let (t0, t1) = ray.inside;
            if t0 <= t1 {
                spans += 1;
            }
            let Some((c0, c1)) = intersect_box(ls_o, ls_d, &BBox::UNIT) else { continue };
            for k in 0..=40 {
                // Across the cube's own span and a little beyond, and the span's ends.
                let t = c0 + (c1 - c0) * (k as f64 / 40.0 * 1.2 - 0.1);
                for t in [t, t0, t1, t0.next_down(), t1.next_up()] {
                    assert_eq!(ray.holds(t), in_unit_cube(ls_o + ls_d * t), "case {case} at {t}: {ray:?}");
                    tests += 1;
                }
            }
            assert_eq!(ray.holds(f64::NAN), in_unit_cube(ls_o + ls_d * f64::NAN));
        }
        assert!(spans > 1000 && tests > 100_000, "{spans} spans, {tests} tests");
    }

    #[test]
    fn culling_by_bounds_never_changes_inside() {
        let p = crate::testing::params(
            &ConstantVolumeNode.decl(),
            json!({"transform": {"translate": [0.3, -2.0, 1.0], "rotate_radians": [0.7, 2.1, -0.4], "scale": [0.2, 3.0, 1.1]}}),
        );
        let v = ConstantVolume::new(&p);
        assert!(v.cull.is_some());
        let uncull = ConstantVolume { cull: None, ..ConstantVolume::new(&p) };
        let mut rng = crate::util::rand::Rand48::new(5);
        let (mut inside, m) = (0, v.ls_to_ws[0]);
        for i in 0..200_000 {
            // Around the box and on its faces and corners (local coordinates 0 and 1).
            let mut ls = DVec3::new(rng.nextf_range(-0.2, 1.2), rng.nextf_range(-0.2, 1.2), rng.nextf_range(-0.2, 1.2));
            ls[i % 3] = [0.0, 1.0][i % 2];
            let ws = m.transform_point3(ls);
            assert_eq!(v.inside(ws, 0.0), uncull.inside(ws, 0.0), "at {ws}");
            inside += v.inside(ws, 0.0) as usize;
        }
        assert!(inside > 10_000, "{inside}");
    }

    #[test]
    fn a_bound_ray_samples_what_a_moving_cube_holds_at_the_rays_time() {
        let p = crate::testing::params(
            &ConstantVolumeNode.decl(),
            json!({"transform": {"curve": [[0, {"scale": 2.0}], [1, {"translate": [1.5, 0, 0], "rotate_radians": [0, 0, 0.4], "scale": 2.0}]]},
                   "attributes": {"scattering": [1, 2, 3], "absorption": 0.5}}),
        );
        let v = ConstantVolume::new(&p);
        let (mut inside, mut outside) = (0, 0);
        for time in [0.0, 0.3, 1.0] {
            let ray = RayState::primary(DVec3::new(-3.0, 0.2, 0.3), DVec3::new(1.0, 0.1, 0.05).normalize(), time);
            let Some(RaySampler::Constant(bound)) = v.bind_ray(&ray, true, false) else { panic!("a constant ray") };
            for i in 0..400 {
                let t = i as f64 * 0.02;
                let want = v.sample_physical(ray.at(t), time, true, false);
                assert_eq!(bound.sample(t), want, "t {t} at time {time}");
                if want[2] == [1.0, 2.0, 3.0] {
                    inside += 1;
                } else {
                    outside += 1;
                }
            }
        }
        assert!(inside > 100 && outside > 100, "{inside} in, {outside} out");
        // It moves, so a ray's march depends on its time.
        assert!(!v.still());
    }

    /// A cube with one transform is still: what it holds at a point is the same at any
    /// time.
    #[test]
    fn a_cube_without_a_curve_is_still() {
        let p = crate::testing::params(&ConstantVolumeNode.decl(), json!({"transform": {"translate": [0.5, 0, 0]}}));
        let v = ConstantVolume::new(&p);
        assert!(v.still());
        let ws_p = DVec3::new(0.9, 0.5, 0.5);
        assert_eq!(v.sample(Attr::Scattering, ws_p, 0.0), [1.0; 3]);
        assert_eq!(v.sample(Attr::Scattering, ws_p, 0.7), [1.0; 3]);
    }

    #[test]
    fn transmittance_through_a_slab_is_beer_lambert_at_any_step() {
        let v = slab(0.8);
        let ray = RayState { depth: 1, ..RayState::primary(DVec3::new(0.2, -0.1, 5.0), DVec3::NEG_Z, 0.0) };
        for mult in [1.0, 0.37, 0.05] {
            let rm = UniformRaymarcher { step_multiplier: mult, early_termination: false, ..Default::default() };
            let t = rm.integrate(&ray, &v, &[], &mut Scratch::default()).transmittance[0];
            let expect = (-0.8f32 * 2.0).exp();
            assert!(((t - expect) / expect).abs() < 1e-4, "mult {mult}: {t} vs {expect}");
        }
    }

    #[test]
    fn emission_converges_to_the_analytic_integral() {
        let p = crate::testing::params(
            &ConstantVolumeNode.decl(),
            json!({"transform": {"scale": 2.0}, "attributes": {"absorption": 0.5, "emission": 2.0}}),
        );
        let v = ConstantVolume::new(&p);
        let ray = RayState::primary(DVec3::new(0.0, 0.0, 5.0), DVec3::NEG_Z, 0.0);
        let analytic = 2.0 * (1.0 - (-0.5f64 * 2.0).exp()) / 0.5;
        let mut last_err = f64::MAX;
        for mult in [4.0, 1.0, 0.25, 0.0625] {
            let rm = UniformRaymarcher { step_multiplier: mult, early_termination: false, ..Default::default() };
            let l = rm.integrate(&ray, &v, &[], &mut Scratch::default()).luminance[0] as f64;
            let err = (l - analytic).abs();
            assert!(err < last_err, "error shrinks with the step");
            last_err = err;
        }
        assert!(last_err / analytic < 2e-3, "{last_err}");
    }
}
