//! Shadow rays through one voxel buffer, or through constant cubes, in loops of their own.
//!
//! A transmittance-only secondary ray (a raymarched shadow, a transmittance-map pixel)
//! through a voxel volume without emission or holdouts needs only its extinction at each
//! step: no lights, no luminance, no holdout passes. This loop does just that, with the
//! buffer's storage and trilinear scheme resolved once per ray (constant cubes: their
//! bound sampler, and the ray's last `exp` kept), and gives the generic
//! loop's values bit for bit: its luminance is zero throughout (the generic loop adds
//! 0 · T · dt at every step), while T stays finite. A ray whose T does not (negative or
//! NaN voxels) is marched again by the generic loop, where 0 · ∞ makes its luminance NaN.
//! Grey voxels under grey scales (the usual density buffer) march one transmittance, not
//! three: every channel's sum is the same number, and T, which only falls, stays finite.

use glam::DVec3;

use super::deep_curves::DeepCurves;
use super::march_steps::{four_by_one, runs_by_four, RunSpan, Step, StepVisitor};
use super::raymarcher::{exp_neg, extinction, mul, ExpMemo, UniformRaymarcher};
use super::volume::{Interval, RaySampler, RayState};
use super::voxel_ray::{GreyLine, Lookup, VoxelRay};
#[cfg(target_arch = "x86_64")]
use crate::field::dense_grey::LineLanes;
use crate::field::dense_grey::{DenseGrey, GreyExtinction, GreySteps};
use crate::field::interp::{linear_dense, linear_dense_grey, linear_sparse};
use crate::util::math::any_positive;

impl UniformRaymarcher {
    /// The transmittance of a shadow ray through `vr` (recording `deep`, whose luminance
    /// curve holds `lum` throughout), or None where the generic loop must march it: the
    /// buffer is not read trilinearly, or T left the finite numbers.
    pub(super) fn march_voxels(
        &self,
        ray: &RayState,
        (intervals, empty): (&[Interval], &[(f64, f64)]),
        vr: &VoxelRay,
        deep: &mut DeepCurves,
        lum: [f32; 3],
    ) -> Option<[f32; 3]> {
        if let Some(line) = vr.grey_line() {
            return Some(self.march_grey(ray, (intervals, empty), &line, deep, lum));
        }
        let r = vr.res();
        match vr.lookup() {
            Lookup::LinearDense(d) => {
                let physical = |t| vr.sample_with(t, |vs| linear_dense(d, r, vs));
                self.march_extinction(ray, (intervals, empty), deep, lum, extinction_of(physical), exp_neg)
            }
            Lookup::LinearDenseGrey(g) => {
                let physical = |t| vr.sample_with(t, |vs| [linear_dense_grey(g, vs); 3]);
                self.march_extinction(ray, (intervals, empty), deep, lum, extinction_of(physical), exp_neg)
            }
            Lookup::LinearSparse(b) => {
                let physical = |t| vr.sample_with(t, |vs| linear_sparse(b, r, vs));
                self.march_extinction(ray, (intervals, empty), deep, lum, extinction_of(physical), exp_neg)
            }
            Lookup::Other => None,
        }
    }

    /// `march_extinction` along a `GreyLine`, whose three channels are one number: one
    /// transmittance, one `exp` per step. The extinction's sum is the generic one's,
    /// scattering plus absorption, each 0 where it is not wanted. The walk's runs of four
    /// samples take their steps at once (`DenseGrey::steps_x4_run`, the line's constants
    /// in lanes made once per ray: `line_lanes`); other samples wait in fours
    /// (`steps_x4_lanes`, or `_plain` without lanes). Then they update T in order; a
    /// run, or an empty step where deep curves are recorded, first empties the batch.
    /// Past an early termination, up to three lookups go unused.
    fn march_grey(
        &self,
        ray: &RayState,
        steps: (&[Interval], &[(f64, f64)]),
        line: &GreyLine,
        deep: &mut DeepCurves,
        lum: [f32; 3],
    ) -> [f32; 3] {
        let voxels = DenseGrey::new(line.voxels);
        let g = GreyRay {
            ray,
            intervals: steps.0,
            empty: steps.1,
            line_vs: (line.vs_o, line.vs_d),
            voxels,
            ext: line.ext,
            lum,
        };
        #[cfg(target_arch = "x86_64")]
        if g.voxels.lanes() {
            // SAFETY: lanes() holds: the processor has AVX2 and FMA.
            return unsafe {
                if deep.records() {
                    self.march_grey_lanes::<true>(&g, deep)
                } else {
                    self.march_grey_lanes::<false>(&g, deep)
                }
            };
        }
        self.march_grey_plain(&g, deep)
    }

    /// `march_grey_in` in AVX2 lanes, compiled for them so that the kernel inlines.
    ///
    /// # Safety
    /// Only where `g.voxels.lanes()` holds.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn march_grey_lanes<const RECORD: bool>(&self, g: &GreyRay, deep: &mut DeepCurves) -> [f32; 3] {
        self.march_grey_in::<RECORD, true>(g, deep)
    }

    /// `march_grey_in` one lookup at a time, where there are no lanes. One copy serves
    /// rays with and without deep curves: `push` does nothing where none is recorded.
    #[inline(never)]
    fn march_grey_plain(&self, g: &GreyRay, deep: &mut DeepCurves) -> [f32; 3] {
        self.march_grey_in::<true, false>(g, deep)
    }

    /// `march_grey`, recording the deep curves or not (a ray that records none needs no
    /// push per step, and its empty steps change nothing), in lanes or not. Its copies
    /// (`march_grey_lanes`, `march_grey_plain`) are out of line: inlined into
    /// `march_voxels` beside the other storages' loops, the step reloaded spilled
    /// registers from the stack.
    #[inline(always)]
    fn march_grey_in<const RECORD: bool, const LANES: bool>(&self, g: &GreyRay, deep: &mut DeepCurves) -> [f32; 3] {
        let m = GreyMarch { t_mid: [0.0; 4], dt: [0.0; 4], t1: [0.0; 4], n: 0, t_e: 1.0 };
        #[cfg(target_arch = "x86_64")]
        // SAFETY: LANES only in march_grey_lanes, where g.voxels.lanes() holds.
        let lanes = LANES.then(|| unsafe { g.voxels.line_lanes(g.line_vs, g.ext) });
        let mut w = GreyWalk::<RECORD, LANES> {
            rm: self,
            g,
            deep,
            m,
            #[cfg(target_arch = "x86_64")]
            lanes,
            stopped: false,
        };
        self.walk_runs(g.ray, g.intervals, g.empty, &mut w);
        if !w.stopped {
            w.batch();
        }
        [w.m.t_e; 3]
    }

    /// The waiting samples' steps, then their updates of T in order: whether the ray
    /// stops there (early termination). T never leaves [0, 1], so it needs no test for
    /// the finite numbers: a step multiplies it by exp(−σ · dt) only where σ > 0, and
    /// dt > 0, so by a factor in [0, 1] (`expf_fma` and `f32::exp` are monotonic, and 1
    /// at −0).
    #[inline(always)]
    fn grey_batch<const RECORD: bool>(
        &self,
        g: &GreyRay,
        #[cfg(target_arch = "x86_64")] lanes: Option<&LineLanes>,
        m: &mut GreyMarch,
        deep: &mut DeepCurves,
    ) -> bool {
        let n = std::mem::take(&mut m.n);
        if n == 0 {
            return false;
        }
        // Lanes past n repeat the first sample, and go unused.
        let pad = |v: &[f64; 4]| -> [f64; 4] {
            [v[0], v[(n > 1) as usize], v[2 * (n > 2) as usize], v[3 * (n > 3) as usize]]
        };
        let dt = pad(&m.dt);
        let t_mid = pad(&m.t_mid);
        #[cfg(target_arch = "x86_64")]
        let mut steps = match lanes {
            // SAFETY: lanes are made only where g.voxels.lanes() holds.
            Some(l) => unsafe { g.voxels.steps_x4_lanes(l, &t_mid, &dt) },
            None => g.voxels.steps_x4_plain(g.line_vs, g.ext, &t_mid),
        };
        #[cfg(not(target_arch = "x86_64"))]
        let mut steps = g.voxels.steps_x4_plain(g.line_vs, g.ext, &t_mid);
        complete_exps(&mut steps, || dt);
        self.grey_updates::<RECORD>(g, m, deep, steps, n)
    }

    /// Whether a grey march's T stops it (early termination: `terminates`, one channel).
    #[inline(always)]
    fn grey_stops(&self, t_e: f32) -> bool {
        t_e < self.grey_stop_below()
    }

    /// The T below which a grey march stops: the threshold with early termination, else
    /// −∞ (no T is below it).
    #[inline(always)]
    fn grey_stop_below(&self) -> f32 {
        if self.early_termination {
            self.threshold
        } else {
            f32::NEG_INFINITY
        }
    }

    /// The first `n` steps' updates of T, in order (Beer-Lambert over each step, PVR
    /// 9.6), from steps with every exponential (`complete_exps`): whether the ray stops
    /// there (early termination).
    #[inline(always)]
    fn grey_updates<const RECORD: bool>(
        &self,
        g: &GreyRay,
        m: &mut GreyMarch,
        deep: &mut DeepCurves,
        steps: GreySteps,
        n: usize,
    ) -> bool {
        // T stays in a register through the batch; a step without extinction multiplies
        // it by 1, which leaves its bits as they are (T is never NaN).
        let mut t_e = m.t_e;
        for k in 0..n {
            // Beer-Lambert over the step, PVR 9.6.
            t_e *= if steps.se[k] > 0.0 { steps.e[k] } else { 1.0 };
            let terminate = self.grey_stops(t_e);
            if terminate {
                t_e = 0.0;
            }
            if RECORD {
                deep.push(m.t1[k], [t_e; 3], g.lum);
            }
            if terminate {
                m.t_e = t_e;
                return true;
            }
        }
        m.t_e = t_e;
        false
    }

    /// The transmittance of a shadow ray through constant cubes (a bound `Constant` or
    /// `Composite` sampler) without emission, as `march_voxels` gives a voxel ray's: the
    /// generic loop's values, or None where T left the finite numbers (or for a voxel
    /// sampler, which is not a cube's). Its holdouts, where the volume has them, add to
    /// the extinction as there. A cube's extinction is the same at every step inside it,
    /// so a ray's last `exp` is kept.
    pub(super) fn march_constant(
        &self,
        ray: &RayState,
        steps: (&[Interval], &[(f64, f64)]),
        (sampler, holdout): (&RaySampler, bool),
        deep: &mut DeepCurves,
        lum: [f32; 3],
    ) -> Option<[f32; 3]> {
        // A copy of the loop for each kind of sampler, with and without holdouts, its
        // sampling inline (a shadow ray's holdout is extinction too, PVR
        // updateTransmittance).
        let plain = |[sa, _, ss]: [[f32; 3]; 3]| extinction(sa, ss);
        let held = |([sa, _, ss], h): ([[f32; 3]; 3], [f32; 3])| {
            let se = extinction(sa, ss);
            [se[0] + h[0], se[1] + h[1], se[2] + h[2]]
        };
        match (sampler, holdout) {
            (RaySampler::Constant(c), false) => self.march_constant_by(ray, steps, deep, lum, |t| plain(c.sample(t))),
            (RaySampler::Constant(c), true) => {
                self.march_constant_by(ray, steps, deep, lum, |t| held(c.sample_with_holdout(t)))
            }
            (RaySampler::Composite(c), false) => self.march_constant_by(ray, steps, deep, lum, |t| plain(c.sample(t))),
            (RaySampler::Composite(c), true) => {
                self.march_constant_by(ray, steps, deep, lum, |t| held(c.sample_with_holdout(t)))
            }
            // Not a cube's sampler (the caller sends none): the generic loop marches it.
            (RaySampler::Voxels(_), _) => None,
        }
    }

    /// `march_constant` with the extinction at ray distance t from `extinction_at`.
    #[inline(always)]
    fn march_constant_by(
        &self,
        ray: &RayState,
        steps: (&[Interval], &[(f64, f64)]),
        deep: &mut DeepCurves,
        lum: [f32; 3],
        extinction_at: impl Fn(f64) -> [f32; 3],
    ) -> Option<[f32; 3]> {
        let mut memo = ExpMemo::default();
        self.march_extinction(ray, steps, deep, lum, extinction_at, |s, dt| memo.exp_neg(s, dt))
    }

    /// The generic loop's transmittance updates (PVR updateTransmittance), for a secondary
    /// ray, from the extinction alone (`extinction_at(t)`, with the generic loop's sums;
    /// `exp` is `exp_neg`, or a memo of it).
    #[inline(always)]
    fn march_extinction(
        &self,
        ray: &RayState,
        (intervals, empty): (&[Interval], &[(f64, f64)]),
        deep: &mut DeepCurves,
        lum: [f32; 3],
        extinction_at: impl Fn(f64) -> [f32; 3],
        mut exp: impl FnMut([f32; 3], f64) -> [f32; 3],
    ) -> Option<[f32; 3]> {
        let mut t_e = [1.0f32; 3];
        let mut finite = true;
        self.walk(ray, intervals, empty, |step| {
            let (t_mid, dt, t1) = match step {
                Step::Empty { t1 } => {
                    deep.push(t1, t_e, lum);
                    return false;
                }
                Step::Sample { t_mid, dt, t1 } => (t_mid, dt, t1),
            };
            let se = extinction_at(t_mid);
            if any_positive(se) {
                t_e = mul(t_e, exp(se, dt));
                // A sum of finite values ≤ 3 · f32::MAX may overflow; that only sends the
                // ray to the generic loop, which gives the same T.
                if !(t_e[0] + t_e[1] + t_e[2]).is_finite() {
                    finite = false;
                    return true;
                }
            }
            // T is finite here: 1 at first, and tested after each change.
            let terminate = self.terminates_finite(t_e);
            if terminate {
                t_e = [0.0; 3];
            }
            deep.push(t1, t_e, lum);
            terminate
        });
        finite.then_some(t_e)
    }
}

/// A sample's extinction from its absorption, emission and scattering.
#[inline(always)]
fn extinction_of(physical: impl Fn(f64) -> [[f32; 3]; 3]) -> impl Fn(f64) -> [f32; 3] {
    move |t| {
        let [sa, _, ss] = physical(t);
        extinction(sa, ss)
    }
}

/// The exponentials the lanes left out (`GreySteps::exact`), for steps `dt()` long.
#[inline(always)]
fn complete_exps(steps: &mut GreySteps, dt: impl FnOnce() -> [f64; 4]) {
    if steps.exact != 0b1111 {
        exps_one_by_one(steps, &dt());
    }
}

/// The exponentials the steps left out, by `f32::exp`: out of line, so that the
/// march's loop makes no call and keeps its registers.
#[cold]
#[inline(never)]
fn exps_one_by_one(steps: &mut GreySteps, dt: &[f64; 4]) {
    for k in (0..4).filter(|k| steps.exact >> k & 1 == 0) {
        steps.e[k] = (-steps.se[k] * dt[k] as f32).exp();
    }
    steps.exact = 0b1111;
}

/// A grey march's visitor of its steps (`march_grey_in`): samples wait in fours in
/// `m`, and a run of four (`StepVisitor::four`) goes to the lanes at once.
struct GreyWalk<'a, 'b, const RECORD: bool, const LANES: bool> {
    rm: &'a UniformRaymarcher,
    g: &'a GreyRay<'b>,
    deep: &'a mut DeepCurves,
    m: GreyMarch,
    /// The line in lanes, with LANES.
    #[cfg(target_arch = "x86_64")]
    lanes: Option<LineLanes>,
    /// Whether the march stopped (early termination).
    stopped: bool,
}

impl<const RECORD: bool, const LANES: bool> GreyWalk<'_, '_, RECORD, LANES> {
    #[inline(always)]
    fn batch(&mut self) -> bool {
        #[cfg(target_arch = "x86_64")]
        return self.rm.grey_batch::<RECORD>(self.g, self.lanes.as_ref(), &mut self.m, self.deep);
        #[cfg(not(target_arch = "x86_64"))]
        self.rm.grey_batch::<RECORD>(self.g, &mut self.m, self.deep)
    }

    /// A run of four in lanes from T = `t_e`: T after it, or None where it stops the
    /// march (`stop_below`: `grey_stop_below`, read once by the caller). Without deep
    /// curves, where every lane is the scalar step's and T stays above the threshold
    /// after the four (it only falls, so it did at each), T is their product in
    /// registers; elsewhere the steps go through `grey_updates` one by one.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn run_from(&mut self, t: &[f64; 5], t_e: f32, stop_below: f32) -> Option<f32> {
        let Some(l) = self.lanes.as_ref() else {
            self.m.t_e = t_e;
            return (!four_by_one(self, *t)).then_some(self.m.t_e);
        };
        // SAFETY (all three): lanes are made only where g.voxels.lanes() holds, and
        // this runs inside march_grey_lanes, compiled for AVX2 and FMA.
        let x4 = unsafe { self.g.voxels.steps_x4_run(l, t) };
        if !RECORD {
            if let Some(next) = unsafe { x4.transmit(t_e) } {
                // Not `grey_stops(next)` (T is never NaN).
                if next >= stop_below {
                    return Some(next);
                }
            }
        }
        if RECORD {
            self.m.t1 = [t[1], t[2], t[3], t[4]];
        }
        self.m.t_e = t_e;
        let mut steps = unsafe { self.g.voxels.finish_run(l, &x4, t) };
        complete_exps(&mut steps, || std::array::from_fn(|k| t[k + 1] - t[k]));
        let stops = self.rm.grey_updates::<RECORD>(self.g, &mut self.m, self.deep, steps, 4);
        (!stops).then_some(self.m.t_e)
    }

    /// `runs` in lanes without deep curves: the samples waiting go first, before the first
    /// run; then the runs follow one another (`run_from`), T in a register throughout.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn runs_in_lanes(&mut self, mut s: RunSpan) -> Option<(f64, f64)> {
        let Some(mut t) = s.next_run() else {
            return Some((s.t0, s.t1));
        };
        if self.batch() {
            self.stopped = true;
            return None;
        }
        let (mut t_e, stop_below) = (self.m.t_e, self.rm.grey_stop_below());
        loop {
            let Some(next) = self.run_from(&t, t_e, stop_below) else {
                self.stopped = true;
                return None;
            };
            t_e = next;
            s.after(t[4]);
            match s.next_run() {
                Some(next) => t = next,
                None => break,
            }
        }
        self.m.t_e = t_e;
        Some((s.t0, s.t1))
    }
}

impl<const RECORD: bool, const LANES: bool> StepVisitor for GreyWalk<'_, '_, RECORD, LANES> {
    #[inline(always)]
    fn visit(&mut self, step: Step) -> bool {
        self.stopped = match step {
            Step::Empty { .. } if !RECORD => false,
            Step::Empty { t1 } => {
                let stopped = self.batch();
                if !stopped {
                    self.deep.push(t1, [self.m.t_e; 3], self.g.lum);
                }
                stopped
            }
            Step::Sample { t_mid, dt, t1 } => {
                let m = &mut self.m;
                let k = m.n & 3; // m.n < 4: no bounds checks
                (m.t_mid[k], m.dt[k], m.t1[k]) = (t_mid, dt, t1);
                m.n += 1;
                m.n == 4 && self.batch()
            }
        };
        self.stopped
    }

    /// With lanes and without deep curves, in a loop of their own (`runs_in_lanes`).
    #[inline(always)]
    fn runs(&mut self, s: RunSpan) -> Option<(f64, f64)> {
        #[cfg(target_arch = "x86_64")]
        if LANES && !RECORD {
            return self.runs_in_lanes(s);
        }
        runs_by_four(self, s)
    }

    /// With lanes, the samples waiting go first, then these four at once, their t_mid
    /// and dt made in registers.
    #[inline(always)]
    fn four(&mut self, t: [f64; 5]) -> bool {
        #[cfg(target_arch = "x86_64")]
        if LANES {
            self.stopped = self.batch() || {
                let (t_e, stop_below) = (self.m.t_e, self.rm.grey_stop_below());
                match self.run_from(&t, t_e, stop_below) {
                    Some(next) => {
                        self.m.t_e = next;
                        false
                    }
                    None => true,
                }
            };
            return self.stopped;
        }
        four_by_one(self, t)
    }
}

/// What a grey march reads: the ray, its intervals and empty ranges, its line through the
/// voxels, the voxels, the extinction's scales, and the luminance its deep curve holds.
struct GreyRay<'a> {
    ray: &'a RayState,
    intervals: &'a [Interval],
    empty: &'a [(f64, f64)],
    line_vs: (DVec3, DVec3),
    voxels: DenseGrey<'a>,
    ext: GreyExtinction,
    lum: [f32; 3],
}

/// A grey march's transmittance, and the samples (up to four) waiting for lookups.
struct GreyMarch {
    t_mid: [f64; 4],
    dt: [f64; 4],
    t1: [f64; 4],
    n: usize,
    t_e: f32,
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use glam::DVec3;
    use pvr_engine::{NodeType, Params};
    use serde_json::{json, Map};

    use crate::field::buffer::Storage;
    use crate::field::dense_grey::NO_LANES;
    use crate::field::{Mapping, VoxelBuffer};
    use crate::render::composite_volume::CompositeVolume;
    use crate::render::constant_volume::{ConstantVolume, ConstantVolumeNode};
    use crate::render::raymarcher::{IntegrationResult, Scratch, UniformRaymarcher};
    use crate::render::volume::{RayState, Volume};
    use crate::render::voxel_volume::VoxelVolume;
    use crate::testing::Plain;
    use crate::util::bbox::BBox;
    use crate::util::rand::Rand48;

    /// A ball of `density(d)` (d up to 4.8 at the centre) in a 24 × 20 × 16 buffer over
    /// [-1, 1]³, dense or in 8³ blocks, grey voxels compacted.
    fn buffer(sparse: bool, density: impl Fn(f32) -> [f32; 3]) -> VoxelBuffer {
        let m = Mapping::from_bounds(&BBox { min: DVec3::splat(-1.0), max: DVec3::ONE }, [24, 20, 16]);
        let mut b = if sparse { VoxelBuffer::sparse(m, 8) } else { VoxelBuffer::dense(m) };
        for k in 0..16 {
            for j in 0..20 {
                for i in 0..24 {
                    let p = DVec3::new(i as f64 / 12.0 - 1.0, j as f64 / 10.0 - 1.0, k as f64 / 8.0 - 1.0);
                    let d = 0.8 - p.length() as f32;
                    if d > 0.0 {
                        b.set(i, j, k, density(d * 6.0));
                    }
                }
            }
        }
        b.compact();
        b
    }

    fn volume(b: VoxelBuffer) -> Arc<dyn Volume> {
        volume_with(b, json!({"scattering": [1.0, 0.5, 2.0], "absorption": 0.25}))
    }

    fn volume_with(b: VoxelBuffer, attributes: serde_json::Value) -> Arc<dyn Volume> {
        let mut p = Map::new();
        p.insert("attributes".into(), attributes);
        Arc::new(VoxelVolume::new(Arc::new(b), &Params::new(p, ".".into())))
    }

    /// A shadow ray from 3 units out, in a random direction, through a random point of
    /// the cube of side `spread` at the origin; even rays record their deep curves.
    fn shadow_ray(rng: &mut Rand48, i: usize, spread: f64) -> RayState {
        let dir = DVec3::new(rng.nextf() - 0.5, rng.nextf() - 0.5, rng.nextf() - 0.5).normalize();
        let target = DVec3::new(rng.nextf() - 0.5, rng.nextf() - 0.5, rng.nextf() - 0.5) * spread;
        let mut ray = RayState::primary(target - dir * 3.0, dir, 0.0);
        (ray.depth, ray.transmittance_only, ray.deep_transmittance) = (1, true, i.is_multiple_of(2));
        ray
    }

    /// `ray` marched through `v` and through `plain` (the generic loop): the same bits,
    /// deep curves included. `v`'s result.
    fn march_both(
        rm: &UniformRaymarcher,
        ray: &RayState,
        v: &dyn Volume,
        plain: &Plain,
        scratch: &mut Scratch,
    ) -> IntegrationResult {
        let a = rm.integrate(ray, v, &[], scratch);
        let b = rm.integrate(ray, plain, &[], scratch);
        assert_eq!(a.transmittance.map(f32::to_bits), b.transmittance.map(f32::to_bits), "{ray:?}");
        assert_eq!(a.luminance.map(f32::to_bits), b.luminance.map(f32::to_bits), "{ray:?}");
        assert_eq!(format!("{:?}", a.deep_t), format!("{:?}", b.deep_t), "{ray:?}");
        a
    }

    /// Shadow rays through each volume: this loop (the volume's own) and the generic one
    /// (through `Plain`, which binds nothing) give the same bits, deep curves included.
    #[test]
    fn shadow_rays_match_the_generic_loop_bit_for_bit() {
        let grey = buffer(false, |d| [d; 3]);
        assert!(matches!(grey.storage(), Storage::DenseGrey(_)));
        let volumes = [
            volume(grey.clone()),
            // Grey voxels and grey scales: one transmittance for all channels.
            volume_with(grey.clone(), json!({"scattering": 1.5, "absorption": 0.25})),
            volume_with(grey.clone(), json!({"scattering": 0.75})),
            volume_with(buffer(false, |d| [d - 200.0; 3]), json!({"scattering": 1.5})),
            volume(buffer(false, |d| [d, d * 0.5, 0.1])),
            volume(buffer(true, |d| [d; 3])),
            // Strongly negative in red: T goes to infinity there, and the generic loop
            // (whose luminance becomes 0 · ∞ = NaN) takes the ray over.
            volume(buffer(false, |d| [d - 200.0, d, d])),
        ];
        let mut rng = Rand48::new(3);
        let mut scratch = Scratch::default();
        let (mut shadowed, mut nan) = (0, 0);
        // Grey lines in AVX2 lanes (where the processor has them), then one at a time.
        for (no_lanes, v) in [false, true].into_iter().flat_map(|n| volumes.iter().map(move |v| (n, v))) {
            NO_LANES.with(|c| c.set(no_lanes));
            let plain = Plain(v.clone());
            for early_termination in [true, false] {
                let rm = UniformRaymarcher { early_termination, ..Default::default() };
                for i in 0..300 {
                    let ray = shadow_ray(&mut rng, i, 1.0);
                    let a = march_both(&rm, &ray, v.as_ref(), &plain, &mut scratch);
                    shadowed += (a.transmittance[2] < 0.5) as usize;
                    nan += a.luminance[0].is_nan() as usize;
                }
            }
        }
        NO_LANES.with(|c| c.set(false));
        // Not vacuous: shadows fall, and the negative volumes' rays went to the generic loop.
        assert!(shadowed > 2000 && nan > 200, "{shadowed} shadowed, {nan} NaN");
    }

    /// A ray along a slab of 32 voxels, then 32 clear ones, one step a voxel: its samples
    /// in the slab all come in runs of four and those past it are empty steps, so where T
    /// falls below the threshold in a run (the 14th sample), that run must stop the march.
    #[test]
    fn a_run_that_crosses_the_threshold_stops_the_march() {
        let m = Mapping::from_bounds(&BBox { min: DVec3::ZERO, max: DVec3::new(64.0, 8.0, 8.0) }, [64, 8, 8]);
        let mut b = VoxelBuffer::dense(m);
        for (i, j, k) in (0..32).flat_map(|i| (0..8).flat_map(move |j| (0..8).map(move |k| (i, j, k)))) {
            b.set(i, j, k, [1.0; 3]);
        }
        b.compact();
        let v = volume_with(b, json!({"scattering": 0.5}));
        let mut ray = RayState::primary(DVec3::new(-1.0, 4.0, 4.0), DVec3::X, 0.0);
        (ray.depth, ray.transmittance_only) = (1, true);
        let mut scratch = Scratch::default();
        for no_lanes in [false, true] {
            NO_LANES.with(|c| c.set(no_lanes));
            for (early_termination, want) in [(true, 0.0), (false, (-0.5f32).exp().powi(32))] {
                let rm = UniformRaymarcher { early_termination, ..Default::default() };
                let a = march_both(&rm, &ray, v.as_ref(), &Plain(v.clone()), &mut scratch);
                assert!((a.transmittance[0] - want).abs() <= want * 1e-5, "{:?} against {want}", a.transmittance);
            }
        }
        NO_LANES.with(|c| c.set(false));
    }

    /// Two slabs with clear voxels between them, marched at eight step lengths (so that
    /// the empty range begins at every offset from the steps): runs up to it, up to three
    /// samples waiting in the batch around it (too few steps are left for a run), then
    /// runs again: the generic loop's bits. (The waiting samples lie in the zero voxels
    /// around the clear tiles, so their order against the next run does not show in T.)
    #[test]
    fn runs_around_an_empty_range_give_the_generic_loops_bits() {
        let m = Mapping::from_bounds(&BBox { min: DVec3::ZERO, max: DVec3::new(64.0, 8.0, 8.0) }, [64, 8, 8]);
        let mut b = VoxelBuffer::dense(m);
        for (i, j, k) in (0..64).flat_map(|i| (0..8).flat_map(move |j| (0..8).map(move |k| (i, j, k)))) {
            let d = match i {
                0..20 => 0.3 + 0.05 * (i % 7) as f32,
                44.. => 0.2 + 0.03 * (i % 5) as f32,
                _ => 0.0,
            };
            b.set(i, j, k, [d; 3]);
        }
        b.compact();
        let v = volume_with(b, json!({"scattering": 0.37}));
        let mut scratch = Scratch::default();
        for k in 0..8 {
            let mut ray = RayState::primary(DVec3::new(-1.0, 4.0, 4.0), DVec3::X, 0.0);
            (ray.depth, ray.transmittance_only) = (1, true);
            let (mut intervals, mut empty) = (vec![], vec![]);
            v.intersect(&ray, &mut intervals);
            v.empty_ranges(&ray, &intervals, &mut empty);
            assert!(!empty.is_empty(), "no empty range along {ray:?}");
            for no_lanes in [false, true] {
                NO_LANES.with(|c| c.set(no_lanes));
                for early_termination in [true, false] {
                    let step_multiplier = [1.0, 1.3, 1.7, 2.2, 2.6, 3.1, 3.5, 3.9][k];
                    let rm = UniformRaymarcher { early_termination, step_multiplier, ..Default::default() };
                    march_both(&rm, &ray, v.as_ref(), &Plain(v.clone()), &mut scratch);
                }
            }
        }
        NO_LANES.with(|c| c.set(false));
    }

    /// Camera rays lit by two point lights through voxels of each storage (dense grey,
    /// dense, sparse), constant cubes and composites, with and without holdouts: the lit
    /// march's loops, each specialised to its volume's sampling, and the generic one
    /// (through `Plain`, which binds nothing) give the same bits, deep curves included.
    #[test]
    fn lit_camera_rays_match_the_generic_loop_bit_for_bit() {
        use crate::render::light::{Light, NullOccluder};
        let light = |i: usize| {
            Arc::new(Light {
                kind: "PointLight",
                position: DVec3::new(3.0 - 5.0 * i as f64, 2.0, -1.5),
                cone: None,
                intensity: [1.0, 0.5, 0.25 + i as f32],
                falloff: true,
                direction: None,
                occluder: Arc::new(NullOccluder),
            })
        };
        let lights: Vec<Arc<Light>> = (0..2).map(light).collect();
        let mut rng = Rand48::new(8);
        let scatters = cube(&mut rng, json!({"scattering": [3.0, 1.0, 0.5]}));
        let emits = cube(&mut rng, json!({"scattering": 2.0, "absorption": 0.5, "emission": [0.5, 0.2, 0.1]}));
        let holds = cube(&mut rng, json!({"scattering": 1.0, "holdout": [2.0, 1.0, 4.0]}));
        let volumes: Vec<Arc<dyn Volume>> = vec![
            volume(buffer(false, |d| [d; 3])),
            volume(buffer(false, |d| [d, d * 0.5, 0.1])),
            volume(buffer(true, |d| [d; 3])),
            scatters.clone(),
            emits.clone(),
            holds.clone(),
            Arc::new(CompositeVolume::new(vec![scatters.clone(), emits])),
            Arc::new(CompositeVolume::new(vec![scatters, holds.clone()])),
        ];
        assert!(matches!(
            volumes[0].bind_ray(&RayState::primary(DVec3::ZERO, DVec3::Z, 0.0), false, false),
            Some(crate::render::volume::RaySampler::Voxels(_))
        ));
        let mut scratch = Scratch::default();
        let (mut lit, mut held) = (0, 0);
        for v in &volumes {
            let plain = Plain(v.clone());
            for early_termination in [true, false] {
                let rm = UniformRaymarcher { early_termination, ..Default::default() };
                for i in 0..200 {
                    let mut ray = shadow_ray(&mut rng, i, 1.0);
                    (ray.depth, ray.transmittance_only) = (0, false);
                    let a = rm.integrate(&ray, v.as_ref(), &lights, &mut scratch);
                    let b = rm.integrate(&ray, &plain, &lights, &mut scratch);
                    assert_eq!(a.transmittance.map(f32::to_bits), b.transmittance.map(f32::to_bits), "{ray:?}");
                    assert_eq!(a.luminance.map(f32::to_bits), b.luminance.map(f32::to_bits), "{ray:?}");
                    assert_eq!(format!("{:?}", (&a.deep_t, &a.deep_l)), format!("{:?}", (&b.deep_t, &b.deep_l)));
                    lit += (a.luminance[2] > 0.0) as usize;
                    held += (Arc::ptr_eq(v, &holds) && a.transmittance[0] < 0.9) as usize;
                }
            }
        }
        // Not vacuous: rays are lit, and held out.
        assert!(lit > 1000 && held > 50, "{lit} lit, {held} held out");
    }

    /// A constant cube turned, moved and scaled at random, with `attributes`.
    fn cube(rng: &mut Rand48, attributes: serde_json::Value) -> Arc<dyn Volume> {
        let p = crate::testing::params(
            &ConstantVolumeNode.decl(),
            json!({"transform": {"translate": [rng.nextf() - 0.5, rng.nextf() - 0.5, rng.nextf() - 0.5],
                                 "rotate_radians": [rng.nextf() * 6.0, rng.nextf() * 6.0, rng.nextf() * 6.0],
                                 "scale": 0.3 + rng.nextf() * 0.6},
                   "attributes": attributes}),
        );
        Arc::new(ConstantVolume::new(&p))
    }

    /// Shadow rays through constant cubes, alone and in composites, with and without
    /// holdouts: this loop and the generic one (through `Plain`) give the same bits, deep
    /// curves included; with emission, or where T overflows (negative scattering), the
    /// generic loop marches.
    #[test]
    fn shadow_rays_through_constant_cubes_match_the_generic_loop_bit_for_bit() {
        let mut rng = Rand48::new(21);
        let attrs = [json!({"scattering": [3.0, 1.0, 0.5]}), json!({"scattering": 2.0, "absorption": 0.5})];
        let mut cubes: Vec<Arc<dyn Volume>> = (0..6).map(|i| cube(&mut rng, attrs[i % 2].clone())).collect();
        let composite: Arc<dyn Volume> = Arc::new(CompositeVolume::new(cubes.clone()));
        let emits = cube(&mut rng, json!({"scattering": 1.0, "emission": [0.5, 0.2, 0.1]}));
        let overflows = cube(&mut rng, json!({"scattering": [-2000.0, 1.0, 1.0]}));
        // Holdouts are a shadow ray's extinction too: alone, and beside scattering.
        let holds = cube(&mut rng, json!({"holdout": [2.0, 1.0, 4.0]}));
        let held: Arc<dyn Volume> = Arc::new(CompositeVolume::new(vec![cubes[0].clone(), holds.clone()]));
        cubes.extend([composite, emits.clone(), overflows.clone(), holds, held]);
        let mut scratch = Scratch::default();
        let (mut shadowed, mut infinite, mut lit) = (0, 0, 0);
        for v in &cubes {
            let plain = Plain(v.clone());
            for early_termination in [true, false] {
                let rm = UniformRaymarcher { early_termination, ..Default::default() };
                for i in 0..400 {
                    let ray = shadow_ray(&mut rng, i, 0.8);
                    let a = march_both(&rm, &ray, v.as_ref(), &plain, &mut scratch);
                    shadowed += (a.transmittance[2] < 0.5) as usize;
                    infinite += (Arc::ptr_eq(v, &overflows) && !a.transmittance[0].is_finite()) as usize;
                    lit += (Arc::ptr_eq(v, &emits) && a.luminance[0] > 0.0) as usize;
                }
            }
        }
        assert!(shadowed > 2000 && infinite > 50 && lit > 50, "{shadowed} shadowed, {infinite} infinite, {lit} lit");
    }
}
