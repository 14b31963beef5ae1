//! The UniformRaymarcher (PVR 13.3, `UniformRaymarcher.cpp`) and its samplers (PVR 14.1–14.3,
//! `PhysicalSampler`, `DensitySampler`).
//!
//! Intervals from the volume are split so every sub-interval has the smallest step of
//! the intervals covering it; each is marched in equal steps (the last one shortened to
//! end at tEnd) sampling at step midpoints. Transmittance follows PVR's holdout
//! recurrences (T_e, T_h, T_m, T_alpha; pvr-reference-behaviour.md §1.7); primary rays
//! return T_alpha, secondary rays T_e. On early termination T_alpha becomes T_m, the value
//! it tends to, so holdout alpha follows the book (PVR sets 0, a bug).
//!
//! `UniformRaymarcher` params: `step_length` (1.0), `use_volume_step_length` (true),
//! `volume_step_length_multiplier` (1.0), `do_early_termination` (true),
//! `early_termination_threshold` (0.001), `sampler` (`physical` | `density`).

use std::sync::Arc;

use glam::{DVec3, Vec3A, Vec4};
use pvr_engine::{ComputeCtx, Data, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, Params, Value};
use serde_json::json;

use super::adaptive_raymarcher::AdaptiveRaymarcher;
use super::deep_curves::{DeepCurves, MAX_ROOM};
use super::intervals::Intervals;
use super::light::{Light, LightRay};
use super::lum_sink::{LumSink, Summed};
use super::march_steps::Step;
use super::phase::Phase;
use super::volume::{Attr, Interval, RaySampler, RayState, Volume};
use super::voxel_ray::SampleUser;
use crate::util::curve::{Color, ColorCurve};
use crate::util::expf::exp3;
use crate::util::math::any_positive;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SamplerKind {
    Physical,
    Density,
}

impl SamplerKind {
    /// The `sampler` param (`physical` | `density`).
    pub fn from_params(p: &Params) -> Self {
        if p.str("sampler") == "density" {
            SamplerKind::Density
        } else {
            SamplerKind::Physical
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct UniformRaymarcher {
    pub step_length: f64,
    pub use_volume_step_length: bool,
    pub step_multiplier: f64,
    pub early_termination: bool,
    pub threshold: f32,
    pub sampler: SamplerKind,
}

impl Default for UniformRaymarcher {
    fn default() -> Self {
        UniformRaymarcher {
            step_length: 1.0,
            use_volume_step_length: true,
            step_multiplier: 1.0,
            early_termination: true,
            threshold: 0.001,
            sampler: SamplerKind::Physical,
        }
    }
}

#[derive(Clone, Debug, Default)]
pub struct IntegrationResult {
    pub luminance: [f32; 3],
    pub transmittance: [f32; 3],
    pub deep_t: Option<ColorCurve>,
    pub deep_l: Option<ColorCurve>,
}

impl IntegrationResult {
    /// A ray that meets no volume (PVR's `IntegrationResult()`).
    pub fn empty() -> Self {
        IntegrationResult { luminance: [0.0; 3], transmittance: [1.0; 3], deep_t: None, deep_l: None }
    }
}

#[inline]
pub(super) fn mul(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] * b[0], a[1] * b[1], a[2] * b[2]]
}

/// Beer-Lambert's exp(−σ·dt) per channel (PVR 9.6), dt read as f32.
#[inline]
pub(super) fn exp_neg(s: [f32; 3], dt: f64) -> [f32; 3] {
    let d = dt as f32;
    if s[0] == s[1] && s[1] == s[2] {
        // Grey media (the common case): one exp, the same value three times.
        return [(-s[0] * d).exp(); 3];
    }
    exp3([-s[0] * d, -s[1] * d, -s[2] * d])
}

/// A ray's last `exp_neg`: its inputs and its value. A constant medium gives the same
/// extinction at every equal step of an interval, and `exp_neg` is a pure function, so a
/// repeat costs one vector compare instead of the exps, with the same bits.
///
/// Inputs that compare equal as floats give `exp_neg` the same bits: they are the same
/// bits but for the sign of a zero, and ±0 products give exp(±0) = 1 alike (and the same
/// grey test). NaN never compares equal, so a NaN input is always computed; the first
/// key is NaN, so nothing matches before a value is kept.
pub(super) struct ExpMemo {
    key: Vec4,
    value: [f32; 3],
}

impl Default for ExpMemo {
    fn default() -> Self {
        ExpMemo { key: Vec4::NAN, value: [0.0; 3] }
    }
}

impl ExpMemo {
    #[inline(always)]
    pub(super) fn exp_neg(&mut self, s: [f32; 3], dt: f64) -> [f32; 3] {
        // `exp_neg` reads dt as this f32 only.
        let key = Vec4::new(s[0], s[1], s[2], dt as f32);
        if key.cmpeq(self.key).all() {
            return self.value;
        }
        let v = exp_neg(s, dt);
        (self.key, self.value) = (key, v);
        v
    }
}

#[inline]
fn lerp3(a: [f32; 3], b: [f32; 3], t: [f32; 3]) -> [f32; 3] {
    [a[0] * (1.0 - t[0]) + b[0] * t[0], a[1] * (1.0 - t[1]) + b[1] * t[1], a[2] * (1.0 - t[2]) + b[2] * t[2]]
}

/// A sampler bound to one volume for one ray: which optional attributes the volume has
/// is asked once, not at every sample.
#[derive(Clone, Copy)]
pub struct BoundSampler {
    kind: SamplerKind,
    absorption: bool,
    emission: bool,
    /// The caller treats values ≤ 0 as none (`Volume::sample_physical_positive`).
    positive: bool,
}

impl BoundSampler {
    pub fn new(kind: SamplerKind, volume: &dyn Volume) -> Self {
        let (absorption, emission) = (volume.has(Attr::Absorption), volume.has(Attr::Emission));
        BoundSampler { kind, absorption, emission, positive: false }
    }

    /// For the UniformRaymarcher, whose updates test `max3 > 0`: a sample whose
    /// scattering and extinction are ≤ 0 changes nothing, exactly as one of 0.
    pub fn for_uniform(kind: SamplerKind, volume: &dyn Volume) -> Self {
        BoundSampler { positive: true, ..BoundSampler::new(kind, volume) }
    }

    /// Sampler output at `ws_p`: (luminance, extinction).
    #[inline]
    pub fn sample(
        &self,
        ray: &RayState,
        ws_p: DVec3,
        volume: &dyn Volume,
        lights: &[Arc<Light>],
    ) -> ([f32; 3], [f32; 3]) {
        let mut sum = Summed::default();
        let se = self.sample_into(ray, ws_p, volume, lights, &mut sum);
        (sum.current(), se)
    }

    /// Starts a sample in `sink` with its emission and each light's in-scattering;
    /// returns the extinction.
    #[inline]
    pub fn sample_into<S: LumSink>(
        &self,
        ray: &RayState,
        ws_p: DVec3,
        volume: &dyn Volume,
        lights: &[Arc<Light>],
        sink: &mut S,
    ) -> [f32; 3] {
        self.point_sample(At { ray, t: 0.0, ws_p, bound: None }, volume, lights, sink)
    }

    /// `sample_into` at `at.ws_p`, asking the volume itself.
    #[inline]
    fn point_sample<S: LumSink>(&self, at: At, volume: &dyn Volume, lights: &[Arc<Light>], sink: &mut S) -> [f32; 3] {
        match self.kind {
            SamplerKind::Density => {
                let d = volume.sample(Attr::Density, at.ws_p, at.ray.time);
                sink.begin(d);
                d
            }
            SamplerKind::Physical => {
                physical_into(self.physical(volume, at.ws_p, at.ray.time), at, volume, lights, sink)
            }
        }
    }

    /// Absorption, emission and scattering at `ws_p`.
    #[inline]
    fn physical(&self, volume: &dyn Volume, ws_p: DVec3, time: f64) -> [[f32; 3]; 3] {
        if self.positive {
            volume.sample_physical_positive(ws_p, time, self.absorption, self.emission)
        } else {
            volume.sample_physical(ws_p, time, self.absorption, self.emission)
        }
    }

    /// The physical sampler bound to `ray`, where the volume offers one (`Volume::bind_ray`).
    pub fn bind_ray<'v>(&self, ray: &RayState, volume: &'v dyn Volume) -> Option<RaySampler<'v>> {
        match self.kind {
            SamplerKind::Physical => volume.bind_ray(ray, self.absorption, self.emission),
            SamplerKind::Density => None,
        }
    }

    /// `sample_into` at ray distance `t`, through what was bound to the ray. Inlined
    /// into each step of the march (out of line, the call costs a step 50 instructions).
    #[inline(always)]
    pub fn sample_at<S: LumSink>(
        &self,
        bound: &RayBinding,
        ray: &RayState,
        t: f64,
        volume: &dyn Volume,
        lights: &[Arc<Light>],
        sink: &mut S,
    ) -> [f32; 3] {
        let at = At { ray, t, ws_p: ray.at(t), bound: Some(bound) };
        match &bound.volume {
            Some(vr) => physical_into(vr.sample(t), at, volume, lights, sink),
            None => self.point_sample(at, volume, lights, sink),
        }
    }

    /// `sample_at`, and the holdout there: from the same test of each cube where the
    /// bound sampler has holdouts, else point by point.
    #[inline]
    pub fn sample_held_at<S: LumSink>(
        &self,
        bound: &RayBinding,
        ray: &RayState,
        t: f64,
        volume: &dyn Volume,
        lights: &[Arc<Light>],
        sink: &mut S,
    ) -> ([f32; 3], [f32; 3]) {
        match bound.volume.as_ref().and_then(|vr| vr.sample_with_holdout(t)) {
            Some((physical, hold)) => {
                let at = At { ray, t, ws_p: ray.at(t), bound: Some(bound) };
                (physical_into(physical, at, volume, lights, sink), hold)
            }
            None => {
                let hold = volume.sample(Attr::Holdout, ray.at(t), ray.time);
                (self.sample_at(bound, ray, t, volume, lights, sink), hold)
            }
        }
    }
}

/// Where a sample is: on `ray` at distance `t`, the world point `ws_p` = `ray.at(t)`,
/// with what was bound to the ray, if anything.
#[derive(Clone, Copy)]
struct At<'a> {
    ray: &'a RayState,
    t: f64,
    ws_p: DVec3,
    bound: Option<&'a RayBinding<'a>>,
}

/// What the UniformRaymarcher finds once per ray: the volume's bound sampler and each
/// light's view of the ray (empty for transmittance-only rays).
pub struct RayBinding<'a> {
    pub volume: Option<RaySampler<'a>>,
    pub lights: &'a [LightRay],
    /// `Volume::phase_ignores_angle`, asked once per ray.
    pub phase_ignores_angle: bool,
    /// The phase function's one value, where it has one along the whole ray: an
    /// isotropic cube or voxel volume, whose `phase_at` is its phase's, at any point.
    pub constant_phase: Option<f32>,
}

impl RayBinding<'_> {
    /// `constant_phase` for a ray bound to `sampler` in `volume`. A composite weighs its
    /// children's phases by their scattering, whose rounding depends on the point: it has
    /// no one value.
    fn constant_phase(sampler: Option<&RaySampler>, volume: &dyn Volume) -> Option<f32> {
        let single = matches!(sampler, Some(RaySampler::Constant(_) | RaySampler::Voxels(_)));
        (single && matches!(volume.phase(), Phase::Isotropic)).then(|| Phase::Isotropic.eval(0.0))
    }
}

/// Starts a sample in `sink` from its absorption, emission and scattering; returns the
/// extinction. Inlined into each loop, with `in_scatter`: out of line, the call and its
/// arguments took 3% of a lit cube's instructions.
#[inline(always)]
fn physical_into<S: LumSink>(
    [sa, l, ss]: [[f32; 3]; 3],
    at: At,
    volume: &dyn Volume,
    lights: &[Arc<Light>],
    sink: &mut S,
) -> [f32; 3] {
    sink.begin(l);
    if any_positive(ss) && !at.ray.transmittance_only {
        in_scatter(sink, ss, at, volume, lights);
    }
    extinction(sa, ss)
}

/// Extinction: scattering plus absorption.
#[inline(always)]
pub(super) fn extinction(sa: [f32; 3], ss: [f32; 3]) -> [f32; 3] {
    [ss[0] + sa[0], ss[1] + sa[1], ss[2] + sa[2]]
}

/// Lights per `phase_at_each` call.
const LIGHT_BATCH: usize = 16;

/// Adds each light's single scattering `σs·p·L·T` to the sample, in light order. Lights
/// go in batches of `LIGHT_BATCH` so that one `phase_at_each` call serves a batch
/// (composites weigh their children once per sample, not once per light). Up to four
/// lights are the same single batch in arrays of four (or one), not zeroing room for
/// sixteen at every sample.
#[inline(always)]
fn in_scatter<S: LumSink>(sink: &mut S, ss: [f32; 3], at: At, volume: &dyn Volume, lights: &[Arc<Light>]) {
    match lights.len() {
        0 => {}
        1 => in_scatter_by::<1, S>(sink, ss, at, volume, lights),
        2..=4 => in_scatter_by::<4, S>(sink, ss, at, volume, lights),
        _ => in_scatter_by::<LIGHT_BATCH, S>(sink, ss, at, volume, lights),
    }
}

/// `in_scatter` with per-batch arrays of `ROOM` lights (at least each batch's count).
#[inline(always)]
fn in_scatter_by<const ROOM: usize, S: LumSink>(
    sink: &mut S,
    ss: [f32; 3],
    at: At,
    volume: &dyn Volume,
    lights: &[Arc<Light>],
) {
    let At { ray, t, ws_p, bound } = at;
    let wo = -ray.dir;
    let light_rays = bound.map_or(&[][..], |b| b.lights);
    let sampler = bound.and_then(|b| b.volume.as_ref());
    // An isotropic phase needs no angle: no direction to normalise per light.
    let angles = !bound.map_or_else(|| volume.phase_ignores_angle(), |b| b.phase_ignores_angle);
    for (b, batch) in lights.chunks(LIGHT_BATCH).enumerate() {
        debug_assert!(batch.len() <= ROOM);
        let (mut seen, mut cos, mut phase) = ([([0.0f32; 3], [0.0f32; 3]); ROOM], [0.0f32; ROOM], [0.0f32; ROOM]);
        for (j, light) in batch.iter().enumerate() {
            let light_p = light.position_for(ws_p);
            seen[j] = light.sample_and_occlusion(light_rays.get(b * LIGHT_BATCH + j), t, ws_p, light_p, ray);
            if angles {
                cos[j] = (ws_p - light_p).normalize_or_zero().dot(wo) as f32;
            }
        }
        let n = batch.len();
        let constant = bound.and_then(|b| b.constant_phase);
        match (constant, sampler) {
            (Some(_), _) => {}
            (None, Some(s)) => s.phase_at_each(volume, (t, ws_p, ray.time), &cos[..n], &mut phase[..n]),
            (None, None) => volume.phase_at_each(ws_p, ray.time, &cos[..n], &mut phase[..n]),
        }
        for (j, ((ls, tr), p)) in seen[..n].iter().zip(&phase[..n]).enumerate() {
            let p = constant.unwrap_or(*p);
            sink.light(b * LIGHT_BATCH + j, [0, 1, 2].map(|c| ss[c] * p * ls[c] * tr[c]));
        }
    }
}

/// Reusable per-thread buffers, so marching a ray allocates nothing.
#[derive(Default)]
pub struct Scratch {
    pub(super) march: Intervals,
    light_rays: Vec<LightRay>,
    /// A deep T curve's buffer given back (`recycle`) for the next ray's.
    pub(super) deep_spare: Vec<(f32, Color)>,
}

impl Scratch {
    /// Runs `f` with this thread's scratch, for callers that march rays one at a time
    /// (occluders) and have no scratch of their own: no allocation per ray. Not reentrant:
    /// `f` must not march rays that reach it again (shadow rays carry no lights).
    pub fn with_thread_local<R>(f: impl FnOnce(&mut Scratch) -> R) -> R {
        thread_local!(static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default()));
        SCRATCH.with(|s| f(&mut s.borrow_mut()))
    }

    /// Keeps `curve`'s buffer for the next ray's deep T curve, where it is larger than
    /// the one kept and no larger than a curve's room at its start (a long ray's
    /// buffer is let go, not held by the thread).
    pub fn recycle(&mut self, curve: ColorCurve) {
        let capacity = curve.samples.capacity();
        if capacity > self.deep_spare.capacity() && capacity <= MAX_ROOM {
            self.deep_spare = curve.samples;
        }
    }

    /// The volume's intervals along `ray`, split to the smallest covering step, and the
    /// ranges of the ray where the volume is exactly zero.
    pub fn intervals_and_empty(&mut self, ray: &RayState, volume: &dyn Volume) -> (&[Interval], &[(f64, f64)]) {
        self.march.intervals_and_empty(ray, volume)
    }
}

/// A raymarcher value: the node graph passes one of these to Render and the occluders.
#[derive(Clone, Debug, PartialEq)]
pub enum Raymarcher {
    Uniform(UniformRaymarcher),
    Adaptive(AdaptiveRaymarcher),
}

impl Default for Raymarcher {
    fn default() -> Self {
        Raymarcher::Uniform(UniformRaymarcher::default())
    }
}

impl From<UniformRaymarcher> for Raymarcher {
    fn from(r: UniformRaymarcher) -> Self {
        Raymarcher::Uniform(r)
    }
}

impl Raymarcher {
    pub fn integrate(
        &self,
        ray: &RayState,
        volume: &dyn Volume,
        lights: &[Arc<Light>],
        scratch: &mut Scratch,
    ) -> IntegrationResult {
        match self {
            Raymarcher::Uniform(r) => r.integrate(ray, volume, lights, scratch),
            Raymarcher::Adaptive(r) => r.integrate(ray, volume, lights, scratch),
        }
    }
}

impl UniformRaymarcher {
    pub fn from_params(p: &Params) -> Self {
        UniformRaymarcher {
            step_length: p.f64("step_length"),
            use_volume_step_length: p.bool("use_volume_step_length"),
            step_multiplier: p.f64("volume_step_length_multiplier"),
            early_termination: p.bool("do_early_termination"),
            threshold: p.f32("early_termination_threshold"),
            sampler: SamplerKind::from_params(p),
        }
    }

    pub fn integrate(
        &self,
        ray: &RayState,
        volume: &dyn Volume,
        lights: &[Arc<Light>],
        scratch: &mut Scratch,
    ) -> IntegrationResult {
        self.integrate_into(ray, volume, lights, scratch, &mut Summed::default())
    }

    /// The step length through interval `iv`.
    #[inline]
    pub(super) fn step_of(&self, iv: &Interval) -> f64 {
        if self.use_volume_step_length {
            iv.step * self.step_multiplier
        } else {
            self.step_length
        }
    }

    /// `integrate` with the luminance going to `sink` (the result's luminance is its total).
    pub fn integrate_into<S: LumSink>(
        &self,
        ray: &RayState,
        volume: &dyn Volume,
        lights: &[Arc<Light>],
        scratch: &mut Scratch,
        sink: &mut S,
    ) -> IntegrationResult {
        // Stepping over empty space pays where steps are short beside the 4³ tiles walked
        // (about 2.4 one-voxel samples per tile crossed); at longer steps the walk costs
        // more than the samples it saves.
        let Scratch { march, light_rays, deep_spare } = scratch;
        let (intervals, empty) = if self.use_volume_step_length && self.step_multiplier <= 1.5 {
            march.intervals_and_empty(ray, volume)
        } else {
            (march.intervals(ray, volume), &[][..])
        };
        if intervals.is_empty() {
            return IntegrationResult::empty();
        }
        let mut deep = DeepCurves::start(ray, intervals, |iv| self.step_of(iv), deep_spare);
        let sampler = BoundSampler::for_uniform(self.sampler, volume);
        light_rays.clear();
        if !ray.transmittance_only {
            light_rays.extend(lights.iter().map(|l| LightRay::of(l, ray)));
            // None binds anything (point and distant lights, raymarched shadows): every
            // sample takes the point-by-point path without looking.
            if light_rays.iter().all(LightRay::is_none) {
                light_rays.clear();
            }
        }
        let bound_volume = sampler.bind_ray(ray, volume);
        let bound = RayBinding {
            constant_phase: RayBinding::constant_phase(bound_volume.as_ref(), volume),
            volume: bound_volume,
            lights: light_rays,
            phase_ignores_angle: volume.phase_ignores_angle(),
        };
        let primary = ray.depth == 0;
        let use_holdout = volume.has(Attr::Holdout);
        // Shadow rays without emission (voxel ones without holdouts): the extinction
        // alone, in loops of their own (`voxel_march`); the generic loop below where T
        // leaves the finite numbers.
        if ray.transmittance_only && !primary {
            let lum = sink.total();
            let marched = match &bound.volume {
                Some(RaySampler::Voxels(vr)) if !vr.emits() && !use_holdout => {
                    Some(self.march_voxels(ray, (intervals, empty), vr, &mut deep, lum))
                }
                Some(s @ (RaySampler::Constant(_) | RaySampler::Composite(_))) if !sampler.emission => {
                    Some(self.march_constant(ray, (intervals, empty), (s, use_holdout), &mut deep, lum))
                }
                _ => None,
            };
            match marched {
                Some(Some(t_e)) => return deep.finish(lum, t_e),
                // T left the finite numbers: the generic loop marches it again.
                Some(None) => deep = DeepCurves::start(ray, intervals, |iv| self.step_of(iv), deep_spare),
                None => {}
            }
        }
        // The sampling chosen once per ray, so that each common kind's is inlined into
        // its own copy of the loop; the rest through the bound sampler's match.
        let lit =
            Lit { march: self, ray, runs: (intervals, empty), deep: &mut deep, sink, bound: &bound, volume, lights };
        let (lum, t) = match &bound.volume {
            Some(RaySampler::Constant(c)) if use_holdout => lit.held(|t| c.sample_with_holdout(t)),
            Some(RaySampler::Constant(c)) => lit.run(|t| c.sample(t)),
            Some(RaySampler::Composite(c)) if use_holdout => lit.held(|t| c.sample_with_holdout(t)),
            Some(RaySampler::Composite(c)) => lit.run(|t| c.sample(t)),
            Some(RaySampler::Voxels(vr)) if !use_holdout => vr.with_sample(lit),
            _ => lit.any(&sampler, use_holdout),
        };
        deep.finish(lum, t)
    }

    /// PVR's raymarch loop (`UniformRaymarcher::integrate`, PVR 13.3.1–13.3.2; holdouts, 10.8): at each step
    /// `sample` starts the sample in `sink` and gives the extinction and the holdout;
    /// returns the luminance and the transmittance (T_alpha for primary rays, PVR 10.8).
    #[inline(always)]
    fn march_lit<S: LumSink>(
        &self,
        ray: &RayState,
        (intervals, empty): (&[Interval], &[(f64, f64)]),
        deep: &mut DeepCurves,
        sink: &mut S,
        sample: impl Fn(f64, &mut S) -> ([f32; 3], [f32; 3]),
    ) -> ([f32; 3], [f32; 3]) {
        let primary = ray.depth == 0;
        let (mut t_e, mut t_h, mut t_m, mut t_alpha) = ([1.0f32; 3], [1.0f32; 3], [0.0f32; 3], [1.0f32; 3]);
        let (mut holdout_exp, mut extinction_exp) = (ExpMemo::default(), ExpMemo::default());
        // Until a holdout is met or T_e leaves the finite numbers, T_m is +0 and T_alpha
        // is T_e, bit for bit: lerp3(T_alpha, +0, 1) is +0 and lerp3(+0, T_alpha, e_e) is
        // T_alpha · e_e for T_alpha ≥ 0 and e_e finite (a zero plus the product). So
        // neither is kept, and their lerps are not made, until then.
        let mut alpha_is_e = primary;
        self.walk(ray, intervals, empty, |step| {
            let (t_mid, dt, t1) = match step {
                // Exactly zero here (Volume::empty_ranges): the sample would change
                // nothing but add a point to the deep curve.
                Step::Empty { t1 } => {
                    deep.push_with(t1, t_e, || sink.total());
                    return false;
                }
                Step::Sample { t_mid, dt, t1 } => (t_mid, dt, t1),
            };
            let (mut se, hold) = sample(t_mid, sink);
            // PVR updateTransmittance.
            let mut e_h = [1.0f32; 3];
            let held = primary && any_positive(hold);
            if !primary {
                for c in 0..3 {
                    se[c] += hold[c];
                }
            } else if held {
                e_h = holdout_exp.exp_neg(hold, dt);
                t_h = mul(t_h, e_h);
            }
            let (mut e_e, t_e_before) = ([1.0f32; 3], t_e);
            if any_positive(se) {
                e_e = extinction_exp.exp_neg(se, dt);
                t_e = mul(t_e, e_e);
            }
            if alpha_is_e && (held || !all_finite(t_e)) {
                // The two leave T_e here: they are what they have been all along.
                (t_m, t_alpha, alpha_is_e) = ([0.0; 3], t_e_before, false);
            }
            if primary && !alpha_is_e {
                // PVR 10.8: T_m and T_alpha tend toward each other. Both are updated from
                // the previous step's values (PVR's code updates T_m first and feeds the
                // new value to T_alpha, which biases overlapping holdout passes so they
                // no longer add up); without holdouts e_h = 1 and both agree.
                let (m, a) = (lerp3(t_alpha, t_m, e_h), lerp3(t_m, t_alpha, e_e));
                t_m = m;
                t_alpha = a;
            }
            sink.accumulate(mul(t_e, t_h), dt as f32);
            let terminate = self.terminates(t_e);
            if terminate {
                // T_alpha tends toward T_m as T_e goes to 0 (PVR 10.8). PVR sets it to 0,
                // which makes held-out regions fully opaque in alpha; without holdouts
                // T_m is 0 and the two agree.
                t_e = [0.0; 3];
                t_alpha = t_m;
            }
            deep.push_with(t1, t_e, || sink.total());
            terminate
        });
        (sink.total(), if primary && !alpha_is_e { t_alpha } else { t_e })
    }
}

/// Whether no channel is infinite or NaN: x − x is 0 for a finite x and NaN for the
/// rest, one vector compare for the three.
#[inline(always)]
#[expect(clippy::eq_op, reason = "x − x is the test: 0 for finite x, NaN otherwise")]
fn all_finite(v: [f32; 3]) -> bool {
    let v = Vec3A::from_array(v);
    (v - v).cmpeq(Vec3A::ZERO).all()
}

/// A lit march's ray and where its samples go (`UniformRaymarcher::march_lit`), for a
/// given way of sampling.
struct Lit<'r, 'b, S> {
    march: &'r UniformRaymarcher,
    ray: &'r RayState,
    runs: (&'r [Interval], &'r [(f64, f64)]),
    deep: &'r mut DeepCurves,
    sink: &'r mut S,
    bound: &'r RayBinding<'b>,
    volume: &'r dyn Volume,
    lights: &'r [Arc<Light>],
}

impl<S: LumSink> Lit<'_, '_, S> {
    /// The march where `sample` gives absorption, emission and scattering, and the
    /// holdout, at ray distance t.
    #[inline(always)]
    fn held(self, sample: impl Fn(f64) -> ([[f32; 3]; 3], [f32; 3])) -> ([f32; 3], [f32; 3]) {
        let Lit { march, ray, runs, deep, sink, bound, volume, lights } = self;
        march.march_lit(ray, runs, deep, sink, |t, sink| {
            let (physical, hold) = sample(t);
            let at = At { ray, t, ws_p: ray.at(t), bound: Some(bound) };
            (physical_into(physical, at, volume, lights, sink), hold)
        })
    }

    /// The march through whatever `sampler` has bound, point by point where nothing is.
    fn any(self, sampler: &BoundSampler, use_holdout: bool) -> ([f32; 3], [f32; 3]) {
        let Lit { march, ray, runs, deep, sink, bound, volume, lights } = self;
        march.march_lit(ray, runs, deep, sink, |t, sink| {
            if use_holdout {
                sampler.sample_held_at(bound, ray, t, volume, lights, sink)
            } else {
                (sampler.sample_at(bound, ray, t, volume, lights, sink), [0.0; 3])
            }
        })
    }
}

/// Without holdouts.
impl<S: LumSink> SampleUser for Lit<'_, '_, S> {
    type Out = ([f32; 3], [f32; 3]);

    #[inline(always)]
    fn run(self, sample: impl Fn(f64) -> [[f32; 3]; 3]) -> Self::Out {
        self.held(|t| (sample(t), [0.0; 3]))
    }
}

impl UniformRaymarcher {
    /// Whether a ray with transmittance `t_e` stops here (early termination):
    /// `max3(t_e) < threshold`, whose `max` passes over NaN channels, as two vector
    /// compares: no channel at or above the threshold (finite: a parameter in [0, 1]),
    /// and one channel a number.
    #[inline(always)]
    pub(super) fn terminates(&self, t_e: [f32; 3]) -> bool {
        debug_assert!(self.threshold.is_finite());
        let v = Vec3A::from_array(t_e);
        let below = !v.cmpge(Vec3A::splat(self.threshold)).any();
        self.early_termination & below & v.cmpeq(v).any()
    }

    /// `terminates` for a T without NaN: its maximum by plain compares, which agree with
    /// `max`'s (that passes over NaN) where there is none.
    #[inline(always)]
    pub(super) fn terminates_finite(&self, t_e: [f32; 3]) -> bool {
        debug_assert!(!t_e.iter().any(|x| x.is_nan()));
        let max = |a: f32, b: f32| if a > b { a } else { b };
        self.early_termination && max(max(t_e[0], t_e[1]), t_e[2]) < self.threshold
    }
}

pub struct RaymarcherValue(pub Raymarcher);

impl Data for RaymarcherValue {
    fn summary(&self) -> String {
        match &self.0 {
            Raymarcher::Uniform(r) => format!("UniformRaymarcher ({:?} sampler)", r.sampler),
            Raymarcher::Adaptive(r) => {
                format!("AdaptiveRaymarcher ({:?} sampler, threshold {})", r.sampler, r.threshold)
            }
        }
    }
    fn size_bytes(&self) -> usize {
        64
    }
}

pub struct UniformRaymarcherNode;

pub fn raymarcher_params() -> Vec<ParamSpec> {
    vec![
        ParamSpec::new(
            "step_length",
            ParamKind::Float { min: 1e-9, max: f64::INFINITY },
            json!(1.0),
            "fixed step length (when use_volume_step_length is off)",
        ),
        ParamSpec::new("use_volume_step_length", ParamKind::Bool, json!(true), "use each interval's own step length"),
        ParamSpec::new(
            "volume_step_length_multiplier",
            ParamKind::Float { min: 1e-9, max: f64::INFINITY },
            json!(1.0),
            "multiplier on volume step lengths",
        ),
        ParamSpec::new(
            "do_early_termination",
            ParamKind::Bool,
            json!(true),
            "stop once transmittance falls below the threshold",
        ),
        ParamSpec::new(
            "early_termination_threshold",
            ParamKind::Float { min: 0.0, max: 1.0 },
            json!(0.001),
            "early-termination threshold",
        ),
        ParamSpec::new("sampler", ParamKind::Enum(&["physical", "density"]), json!("physical"), "raymarch sampler"),
    ]
}

impl NodeType for UniformRaymarcherNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "UniformRaymarcher",
            doc: "Fixed-step raymarcher with early termination and holdouts (PVR 13.3).",
            version: 1,
            inputs: vec![],
            output: "Raymarcher",
            params: raymarcher_params(),
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        Ok(Arc::new(RaymarcherValue(UniformRaymarcher::from_params(ctx.params).into())))
    }
}

/// The optional `raymarcher` input, or PVR's default UniformRaymarcher.
pub fn input_raymarcher(ctx: &ComputeCtx) -> Result<Raymarcher, NodeError> {
    Ok(ctx.input_opt::<RaymarcherValue>("raymarcher")?.map(|r| r.0.clone()).unwrap_or_default())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::phase::Phase;
    use crate::util::bbox::{intersect_box, BBox};
    use crate::util::math::max3;

    /// A homogeneous box of absorption σ and emission (for analytic checks), with a
    /// holdout `hold` where x > 0.3 (for PVR 10.8's updates).
    struct Slab {
        sigma: f32,
        emission: f32,
        step: f64,
        hold: f32,
    }

    impl Volume for Slab {
        fn type_name(&self) -> &'static str {
            "Slab"
        }
        fn sample(&self, attr: Attr, p: DVec3, _: f64) -> [f32; 3] {
            let inside = p.abs().max_element() <= 1.0;
            match attr {
                Attr::Absorption if inside => [self.sigma; 3],
                Attr::Emission if inside => [self.emission; 3],
                Attr::Holdout if inside && p.x > 0.3 => [self.hold; 3],
                _ => [0.0; 3],
            }
        }
        fn has(&self, a: Attr) -> bool {
            matches!(a, Attr::Absorption | Attr::Emission) || (a == Attr::Holdout && self.hold != 0.0)
        }
        fn intersect(&self, ray: &RayState, out: &mut Vec<Interval>) {
            if let Some((t0, t1)) = intersect_box(ray.origin, ray.dir, &self.ws_bounds()) {
                out.push(Interval { t0, t1, step: self.step });
            }
        }
        fn ws_bounds(&self) -> BBox {
            BBox { min: DVec3::splat(-1.0), max: DVec3::splat(1.0) }
        }
        fn phase(&self) -> &Phase {
            &Phase::Isotropic
        }
        fn info(&self) -> Vec<String> {
            vec![]
        }
    }

    /// A primary ray's T_alpha is PVR 10.8's recursion, step by step as written (T_m and
    /// T_alpha lerped at every step, from the previous step's values), bit for bit:
    /// without holdouts (where the march keeps T_alpha as T_e), with a holdout met
    /// part way (where it starts keeping both), and ending early or not.
    /// Early termination and the finite test by vector compares give `max3(t) <
    /// threshold` and `is_finite` on every channel for every mix of ±0, tiny, ordinary,
    /// threshold-sized, huge and infinite values and NaN, at the thresholds' ends.
    #[test]
    fn termination_and_finiteness_tests_are_the_scalar_ones() {
        let xs = [0.0f32, -0.0, 1e-40, 5e-4, 1e-3, 0.5, 1.0, 2.0, 3e38, f32::INFINITY, f32::NEG_INFINITY, f32::NAN];
        for threshold in [0.0f32, 1e-3, 0.01, 1.0] {
            let rm = UniformRaymarcher { threshold, ..UniformRaymarcher::default() };
            let off = UniformRaymarcher { early_termination: false, ..rm.clone() };
            for &a in &xs {
                for &b in &xs {
                    for &c in &xs {
                        let t = [a, b, c];
                        assert_eq!(rm.terminates(t), max3(t) < threshold, "{t:?} at {threshold}");
                        assert!(!off.terminates(t));
                        assert_eq!(all_finite(t), t.iter().all(|x| x.is_finite()), "{t:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn t_alpha_is_the_recursion_as_written() {
        for (sigma, hold) in [(0.8, 0.0), (0.8, 2.0), (0.0, 1.5), (3.0, 0.5), (40.0, 0.0)] {
            for early_termination in [false, true] {
                let v = Slab { sigma, emission: 0.0, step: 0.05, hold };
                let ray = RayState::primary(DVec3::new(-5.0, 0.1, 0.05), DVec3::new(1.0, 0.02, 0.01).normalize(), 0.0);
                let rm = UniformRaymarcher { early_termination, ..Default::default() };
                let got = rm.integrate(&ray, &v, &[], &mut Scratch::default()).transmittance;
                let mut ivs = Vec::new();
                v.intersect(&ray, &mut ivs);
                let (mut t_e, mut t_m, mut t_alpha) = ([1.0f32; 3], [0.0f32; 3], [1.0f32; 3]);
                rm.walk(&ray, &ivs, &[], |step| {
                    let Step::Sample { t_mid, dt, .. } = step else { return false };
                    let p = ray.at(t_mid);
                    let (sa, h) = (v.sample(Attr::Absorption, p, 0.0), v.sample(Attr::Holdout, p, 0.0));
                    let e_h = if any_positive(h) { exp_neg(h, dt) } else { [1.0; 3] };
                    let e_e = if any_positive(sa) { exp_neg(sa, dt) } else { [1.0; 3] };
                    t_e = mul(t_e, e_e);
                    (t_m, t_alpha) = (lerp3(t_alpha, t_m, e_h), lerp3(t_m, t_alpha, e_e));
                    let stop = rm.terminates(t_e);
                    if stop {
                        (t_e, t_alpha) = ([0.0; 3], t_m);
                    }
                    stop
                });
                let want = t_alpha.map(f32::to_bits);
                assert_eq!(got.map(f32::to_bits), want, "σ {sigma}, holdout {hold}, early {early_termination}");
            }
        }
    }

    /// The memo gives `exp_neg`'s bits for runs of equal inputs and for any change of
    /// one channel or of the step (as the f32 it is read as), NaN and -0 included.
    #[test]
    fn the_exp_memo_gives_exp_negs_bits() {
        let mut rng = crate::util::rand::Rand48::new(31);
        let mut memo = ExpMemo::default();
        let (mut s, mut dt) = ([0.5f32, 0.5, 0.5], 0.1f64);
        let (mut repeats, mut n) = (0, 0);
        for i in 0..20_000 {
            match i % 10 {
                0 => s[(rng.nextf() * 3.0) as usize] = rng.nextf_range(0.0, 20.0) as f32,
                1 => dt = rng.nextf_range(0.001, 0.5),
                // A step that rounds to the same f32, and one an f32 ulp away.
                2 => dt *= 1.0 + 1e-12,
                3 => dt = f32::from_bits((dt as f32).to_bits() + 1) as f64,
                4 if i % 1000 == 4 => s = [f32::NAN, -0.0, 3.0],
                5 if i % 1000 == 5 => s = [1.0; 3],
                // A zero, then the same zero of the other sign (equal as floats).
                6 if i % 1000 == 6 => s = [0.0, 2.0, 2.0],
                7 if i % 1000 == 7 => s = [-0.0, 2.0, 2.0],
                _ => repeats += 1,
            }
            let want = exp_neg(s, dt).map(f32::to_bits);
            assert_eq!(memo.exp_neg(s, dt).map(f32::to_bits), want, "{s:?} over {dt}");
            n += 1;
        }
        assert!(repeats * 2 > n, "{repeats} repeats of {n}");
    }

    /// In-scattering from any number of lights (one, a batch of four, one batch of
    /// sixteen and more than one) is each light's σs·p·L·T added in light order, with
    /// an isotropic phase (which skips the angles) and a Henyey-Greenstein one.
    #[test]
    fn in_scatter_adds_every_light_in_order() {
        let hg = crate::render::constant_volume::ConstantVolume::new(&crate::testing::params(
            &crate::render::constant_volume::ConstantVolumeNode.decl(),
            json!({"transform": {"scale": 10.0}, "phase": {"type": "HenyeyGreenstein", "g": 0.7}}),
        ));
        let slab = Slab { sigma: 0.5, emission: 0.0, step: 0.1, hold: 0.0 };
        assert!(slab.phase_ignores_angle() && !hg.phase_ignores_angle());
        in_scatter_adds_every_light_in_order_in(&slab);
        in_scatter_adds_every_light_in_order_in(&hg);
    }

    /// An isotropic cube or voxel volume has one phase value along a ray, its
    /// `phase_at` anywhere; a Henyey-Greenstein cube, a composite and an unbound ray
    /// have none. Rays lit through it read what the point-by-point path reads.
    #[test]
    fn isotropic_single_volumes_have_a_constant_phase() {
        use crate::render::composite_volume::CompositeVolume;
        use crate::render::constant_volume::{ConstantVolume, ConstantVolumeNode};
        use crate::render::light::NullOccluder;
        use crate::testing::{params, Plain};
        let cube = |phase: serde_json::Value| -> Arc<dyn Volume> {
            let mut p = json!({"transform": {"scale": 2.0}, "attributes": {"scattering": [2.0, 1.0, 0.5]}});
            if !phase.is_null() {
                p["phase"] = phase;
            }
            Arc::new(ConstantVolume::new(&params(&ConstantVolumeNode.decl(), p)))
        };
        let (iso, hg) = (cube(serde_json::Value::Null), cube(json!({"type": "HenyeyGreenstein", "g": 0.4})));
        let composite: Arc<dyn Volume> = Arc::new(CompositeVolume::new(vec![iso.clone(), iso.clone()]));
        let ray = RayState::primary(DVec3::new(0.3, 0.2, -5.0), DVec3::Z, 0.0);
        let phase_of = |v: &dyn Volume| RayBinding::constant_phase(v.bind_ray(&ray, false, false).as_ref(), v);
        assert_eq!(phase_of(iso.as_ref()), Some(iso.phase_at(DVec3::new(0.3, 0.2, 0.5), 0.0, -0.3)));
        assert_eq!((phase_of(hg.as_ref()), phase_of(composite.as_ref())), (None, None));
        assert_eq!(RayBinding::constant_phase(None, iso.as_ref()), None);
        let light = |i: usize| {
            Arc::new(Light {
                kind: "PointLight",
                position: DVec3::new(3.0 - i as f64, 2.0, -1.0 + i as f64),
                cone: None,
                intensity: [1.0, 0.5 + i as f32, 0.25],
                falloff: true,
                direction: None,
                occluder: Arc::new(NullOccluder),
            })
        };
        let lights: Vec<Arc<Light>> = (0..3).map(light).collect();
        let rm = UniformRaymarcher { early_termination: false, ..Default::default() };
        let plain = Plain(iso.clone());
        let (a, b) = (
            rm.integrate(&ray, iso.as_ref(), &lights, &mut Scratch::default()),
            rm.integrate(&ray, &plain, &lights, &mut Scratch::default()),
        );
        assert!(a.luminance[0] > 0.0);
        assert_eq!(a.luminance.map(f32::to_bits), b.luminance.map(f32::to_bits));
    }

    fn in_scatter_adds_every_light_in_order_in(v: &dyn Volume) {
        use crate::render::light::NullOccluder;
        let ray = RayState::primary(DVec3::new(0.1, -0.2, -5.0), DVec3::new(0.05, 0.02, 1.0).normalize(), 0.0);
        let (t, ss) = (5.3, [0.7, 0.5, 0.25]);
        let ws_p = ray.at(t);
        for n in [0usize, 1, 3, 4, 5, 16, 17, 40] {
            let lights: Vec<Arc<Light>> = (0..n)
                .map(|i| {
                    Arc::new(Light {
                        kind: "PointLight",
                        position: DVec3::new(3.0 * (i as f64).sin(), 2.0 + i as f64 * 0.1, -3.0 + 0.2 * i as f64),
                        cone: None,
                        intensity: [1.0 + i as f32, 0.5, 0.25 * i as f32],
                        falloff: true,
                        direction: None,
                        occluder: Arc::new(NullOccluder),
                    })
                })
                .collect();
            let mut sink = Summed::default();
            sink.begin([0.0; 3]);
            in_scatter(&mut sink, ss, At { ray: &ray, t, ws_p, bound: None }, v, &lights);
            let mut want = [0.0f32; 3];
            for l in &lights {
                let light_p = l.position_for(ws_p);
                let (ls, tr) = l.sample_and_occlusion(None, t, ws_p, light_p, &ray);
                let p = v.phase_at(ws_p, 0.0, (ws_p - light_p).normalize_or_zero().dot(-ray.dir) as f32);
                for c in 0..3 {
                    want[c] += ss[c] * p * ls[c] * tr[c];
                }
            }
            assert_eq!(sink.current().map(f32::to_bits), want.map(f32::to_bits), "{n} lights");
        }
    }

    fn march(v: &Slab, depth: u32) -> IntegrationResult {
        let mut ray = RayState::primary(DVec3::new(0.0, 0.0, -5.0), DVec3::Z, 0.0);
        ray.depth = depth;
        let rm = UniformRaymarcher { early_termination: false, ..Default::default() };
        rm.integrate(&ray, v, &[], &mut Scratch::default())
    }

    /// A deep T curve given back to the scratch is the next ray's buffer, and the
    /// curve marched into it is the one a fresh scratch gives, bit for bit.
    #[test]
    fn a_recycled_deep_curve_is_the_next_rays_buffer() {
        let v = Slab { sigma: 0.7, emission: 0.0, step: 0.05, hold: 0.0 };
        let rm = UniformRaymarcher { early_termination: false, ..Default::default() };
        let deep_ray = |x: f64| {
            let mut ray = RayState::primary(DVec3::new(x, 0.0, -5.0), DVec3::Z, 0.0);
            (ray.depth, ray.transmittance_only, ray.deep_transmittance) = (1, true, true);
            ray
        };
        let bits =
            |c: &ColorCurve| c.samples.iter().map(|(t, v)| (t.to_bits(), v.map(f32::to_bits))).collect::<Vec<_>>();
        let mut scratch = Scratch::default();
        let first = rm.integrate(&deep_ray(0.1), &v, &[], &mut scratch).deep_t.unwrap();
        let buffer = first.samples.as_ptr();
        scratch.recycle(first);
        assert!(scratch.deep_spare.capacity() > 40, "the spare holds the curve's room");
        let second = rm.integrate(&deep_ray(0.2), &v, &[], &mut scratch).deep_t.unwrap();
        assert_eq!(second.samples.as_ptr(), buffer, "the second ray's curve is in the first's buffer");
        assert!(scratch.deep_spare.capacity() == 0, "taken, not copied");
        let fresh = rm.integrate(&deep_ray(0.2), &v, &[], &mut Scratch::default()).deep_t.unwrap();
        assert_eq!(bits(&second), bits(&fresh));
        // The start, and a point at the end of each of the 40 steps through the slab.
        assert_eq!(second.samples.len(), 41);
        // A buffer past a curve's starting room is let go, not held by the thread.
        scratch.recycle(ColorCurve { samples: Vec::with_capacity(MAX_ROOM + 1) });
        assert_eq!(scratch.deep_spare.capacity(), 0);
        scratch.recycle(second);
        assert_eq!(scratch.deep_spare.as_ptr(), buffer);
    }

    #[test]
    fn transmittance_follows_beer_lambert() {
        for step in [0.5, 0.1, 0.013] {
            let r = march(&Slab { sigma: 0.7, emission: 0.0, step, hold: 0.0 }, 1);
            let expect = (-0.7f32 * 2.0).exp();
            assert!(((r.transmittance[0] - expect) / expect).abs() < 1e-4, "step {step}: {:?}", r.transmittance);
        }
    }

    #[test]
    fn emission_matches_pvrs_discrete_sum() {
        let (sigma, le, step) = (0.5f32, 2.0f32, 0.25);
        let r = march(&Slab { sigma, emission: le, step, hold: 0.0 }, 0);
        let n = (2.0 / step) as i32;
        let expect: f32 = (0..n).map(|k| le * (-sigma * (k + 1) as f32 * step as f32).exp() * step as f32).sum();
        assert!((r.luminance[0] - expect).abs() < 1e-6, "{} vs {expect}", r.luminance[0]);
    }
}
