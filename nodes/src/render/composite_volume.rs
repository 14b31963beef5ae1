//! `CompositeVolume` (PVR 12.4): the sum of its child volumes; their intervals are
//! concatenated (the raymarcher splits them, PVR 10.5). The phase function is the
//! children's, weighted per sample by each child's scattering (its largest component),
//! as PVR's composite phase function is.

use std::ops::ControlFlow;
use std::sync::Arc;

use glam::DVec3;
use pvr_engine::{ComputeCtx, NodeDecl, NodeError, NodeType, PortSpec, Value};

use super::constant_volume::ConstantRay;
use super::phase::Phase;
use super::volume::{Attr, Interval, RaySampler, RayState, Volume, VolumeValue};
use super::voxel_volume::as_volume;
use crate::util::bbox::{BBox, BoxSet, Slabs};
use crate::util::math::max3;

pub struct CompositeVolume {
    children: Vec<Arc<dyn Volume>>,
    /// Per child: has absorption, emission, scattering (children never change).
    has: Vec<[bool; 3]>,
    /// Per child: the box outside which it is 0 (`Volume::zero_outside`). A point outside
    /// is not asked for (it would add exact zeros), which saves a call per child.
    bounds: Vec<Option<BBox>>,
    /// The same boxes axis by axis, for testing rays against all of them.
    boxes: BoxSet,
    /// Every child's phase ignores the angle (`Volume::phase_ignores_angle`), and so
    /// does the weighted sum of them.
    ignores_angle: bool,
    /// Per attribute (`Attr::ALL`'s order): whether any child has it, asked once.
    has_any: [bool; 5],
    /// Every child binds a ray as a constant cube (`RaySampler::Constant`, whatever the
    /// ray), so the composite binds rays: found once, with any ray.
    binds: bool,
    /// Every child is still (`Volume::still`).
    still: bool,
}

/// The most angles `CompositeVolume::weighted_phases` weighs at once.
const PHASE_BATCH: usize = 16;

impl CompositeVolume {
    /// PVR `Phase::Composite` per angle: Σ pᵢ·wᵢ / Σ wᵢ over the children `weights` gives
    /// ((child, wᵢ) in child order; children with wᵢ = 0 add nothing), or the default
    /// phase where no child scatters. Angles go `PHASE_BATCH` at a time, each batch
    /// asking every child once.
    fn weighted_phases<'c, I: Iterator<Item = (&'c Arc<dyn Volume>, f32)>>(
        &self,
        weights: impl Fn() -> I,
        ws_p: DVec3,
        time: f64,
        cos_theta: &[f32],
        out: &mut [f32],
    ) {
        for (cos, out) in cos_theta.chunks(PHASE_BATCH).zip(out.chunks_mut(PHASE_BATCH)) {
            let n = cos.len();
            let (mut num, mut den, mut child) = ([0.0f32; PHASE_BATCH], 0.0f32, [0.0f32; PHASE_BATCH]);
            for (c, w) in weights() {
                if w != 0.0 {
                    c.phase_at_each(ws_p, time, cos, &mut child[..n]);
                    for j in 0..n {
                        num[j] += child[j] * w;
                    }
                    den += w;
                }
            }
            for j in 0..n {
                out[j] = if den == 0.0 { self.phase().eval(cos[j]) } else { num[j] / den };
            }
        }
    }

    /// The children that may scatter at `ws_p` with their weight there.
    fn weights_at(&self, ws_p: DVec3, time: f64) -> impl Iterator<Item = (&Arc<dyn Volume>, f32)> {
        self.near(ws_p).map(move |(c, has)| {
            let w = if has[2] { max3(c.sample(Attr::Scattering, ws_p, time)) } else { 0.0 };
            (c, w)
        })
    }

    pub fn new(children: Vec<Arc<dyn Volume>>) -> Self {
        let has =
            children.iter().map(|c| [Attr::Absorption, Attr::Emission, Attr::Scattering].map(|a| c.has(a))).collect();
        let bounds: Vec<Option<BBox>> = children.iter().map(|c| c.zero_outside()).collect();
        let boxes = BoxSet::new(&bounds);
        let ignores_angle = children.iter().all(|c| c.phase_ignores_angle());
        let has_any = Attr::ALL.map(|a| children.iter().any(|c| c.has(a)));
        let probe = RayState::primary(DVec3::ZERO, DVec3::X, 0.0);
        let binds = children.iter().all(|c| matches!(c.bind_ray(&probe, false, false), Some(RaySampler::Constant(_))));
        let still = children.iter().all(|c| c.still());
        CompositeVolume { children, has, bounds, boxes, ignores_angle, has_any, binds, still }
    }

    /// `f` of each child a ray may meet, with its index, in child order, until `f`
    /// breaks: those whose `zero_outside` box `slabs` (the ray's) meets, or that have
    /// none. The others are outside their cube all along the ray, so they have no
    /// interval and no span. The boxes are tested with the ray's inverse direction
    /// found once, where each child would transform the ray first.
    #[inline]
    fn each_met(
        &self,
        slabs: &Slabs,
        mut f: impl FnMut(usize, &Arc<dyn Volume>) -> ControlFlow<()>,
    ) -> ControlFlow<()> {
        // A chunk of the boxes at a time, tested together.
        const CHUNK: usize = 32;
        let mut met = [false; CHUNK];
        for first in (0..self.children.len()).step_by(CHUNK) {
            let met = &mut met[..(self.children.len() - first).min(CHUNK)];
            slabs.meets_each(&self.boxes, first, met);
            for (k, _) in met.iter().enumerate().filter(|(_, m)| **m) {
                f(first + k, &self.children[first + k])?;
            }
        }
        ControlFlow::Continue(())
    }

    /// The children that may be nonzero at `ws_p`, with their attribute flags.
    #[inline]
    fn near(&self, ws_p: DVec3) -> impl Iterator<Item = (&Arc<dyn Volume>, &[bool; 3])> {
        let near = move |b: &Option<BBox>| !b.is_some_and(|b| b.excludes(ws_p));
        self.children.iter().zip(&self.has).zip(&self.bounds).filter(move |(_, b)| near(b)).map(|(c, _)| c)
    }
}

/// A composite of constant cubes bound to one ray: the children the ray meets, each
/// bound to it (`ConstantRay`), in child order, with the ray's span through its cube.
/// Children the ray misses would add exact zeros, so they are not asked; the sums are
/// `sample_physical`'s and `phase_at_each`'s, up to the children's own rounding.
pub struct CompositeRay<'a> {
    composite: &'a CompositeVolume,
    children: Vec<ChildRay>,
}

/// A child the ray meets: its index, its bound ray, and the t range through its cube
/// (padded for rounding).
type ChildRay = (usize, ConstantRay, f64, f64);

thread_local! {
    /// Child lists of finished rays, reused: binding a ray allocates nothing.
    static CHILD_LISTS: std::cell::RefCell<Vec<Vec<ChildRay>>> =
        const { std::cell::RefCell::new(Vec::new()) };
}

impl Drop for CompositeRay<'_> {
    fn drop(&mut self) {
        let mut list = std::mem::take(&mut self.children);
        list.clear();
        let _ = CHILD_LISTS.try_with(|l| l.borrow_mut().push(list));
    }
}

impl CompositeRay<'_> {
    /// The children whose (padded) span holds ray distance `t`, in child order, with
    /// their indices: the others are 0 there.
    #[inline]
    fn children_at(&self, t: f64) -> impl Iterator<Item = (usize, &ConstantRay)> {
        self.children.iter().filter(move |(_, _, t0, t1)| t >= *t0 && t <= *t1).map(|(i, c, _, _)| (*i, c))
    }

    /// Absorption, emission and scattering at ray distance `t` (`sample_physical`).
    #[inline]
    pub fn sample(&self, t: f64) -> [[f32; 3]; 3] {
        let mut out = [[0.0f32; 3]; 3];
        for (_, c) in self.children_at(t) {
            add_physical(&mut out, &c.sample(t));
        }
        out
    }

    /// `sample` and the children's holdouts at ray distance `t`, summed in child order
    /// (the sums `sample` and `sample(Attr::Holdout, ..)` make; a child without a holdout
    /// adds 0), with one test of each child's cube.
    #[inline]
    pub fn sample_with_holdout(&self, t: f64) -> ([[f32; 3]; 3], [f32; 3]) {
        let (mut physical, mut holdout) = ([[0.0f32; 3]; 3], [0.0f32; 3]);
        for (_, c) in self.children_at(t) {
            let (v, h) = c.sample_with_holdout(t);
            add_physical(&mut physical, &v);
            for k in 0..3 {
                holdout[k] += h[k];
            }
        }
        (physical, holdout)
    }

    /// `phase_at_each` at ray distance `t` (`ws_p` = `ray.at(t)`): the children's phase
    /// functions weighted by their scattering there.
    pub fn phase_at_each(&self, t: f64, ws_p: DVec3, time: f64, cos_theta: &[f32], out: &mut [f32]) {
        // A bound composite's children are cubes, whose phase ignores the angle only
        // where it is isotropic.
        if self.composite.ignores_angle {
            self.isotropic_phase_at_each(t, cos_theta, out)
        } else {
            self.weighted_phase_at_each(t, ws_p, time, cos_theta, out)
        }
    }

    /// `phase_at_each` through the children's own phases.
    fn weighted_phase_at_each(&self, t: f64, ws_p: DVec3, time: f64, cos_theta: &[f32], out: &mut [f32]) {
        let v = self.composite;
        let weights = || {
            self.children_at(t).filter(|(i, _)| v.has[*i][2]).map(move |(i, c)| (&v.children[i], max3(c.sample(t)[2])))
        };
        v.weighted_phases(weights, ws_p, time, cos_theta, out);
    }

    /// `phase_at_each` where every child's phase is the isotropic constant p: each
    /// angle's Σ p·wᵢ / Σ wᵢ is the same, so it is found once, without asking the
    /// children for their phases.
    fn isotropic_phase_at_each(&self, t: f64, cos_theta: &[f32], out: &mut [f32]) {
        let v = self.composite;
        let p = Phase::Isotropic.eval(0.0);
        let (mut num, mut den) = (0.0f32, 0.0f32);
        for (_, c) in self.children_at(t).filter(|(i, _)| v.has[*i][2]) {
            let w = max3(c.sample(t)[2]);
            if w != 0.0 {
                num += p * w;
                den += w;
            }
        }
        for (o, &cos) in out.iter_mut().zip(cos_theta) {
            *o = if den == 0.0 { v.phase().eval(cos) } else { num / den };
        }
    }
}

/// Adds a child's values to the sums, attribute by attribute and channel by channel.
#[inline(always)]
fn add_physical(out: &mut [[f32; 3]], v: &[[f32; 3]]) {
    for (o, v) in out.iter_mut().zip(v) {
        for k in 0..3 {
            o[k] += v[k];
        }
    }
}

impl Volume for CompositeVolume {
    fn type_name(&self) -> &'static str {
        "CompositeVolume"
    }

    /// Bound when every child is a constant cube (each binds as a `ConstantRay`).
    fn bind_ray(&self, ray: &RayState, absorption: bool, emission: bool) -> Option<RaySampler<'_>> {
        if !self.binds {
            return None;
        }
        let children = CHILD_LISTS.with(|l| l.borrow_mut().pop()).unwrap_or_default();
        // Dropped (back to the pool) if a child does not bind.
        let mut bound = CompositeRay { composite: self, children };
        let slabs = Slabs::new(ray.origin, ray.dir);
        let each = self.each_met(&slabs, |i, c| {
            let has = self.has[i];
            let Some(RaySampler::Constant(child)) = c.bind_ray(ray, absorption && has[0], emission && has[1]) else {
                return ControlFlow::Break(());
            };
            if let Some((t0, t1)) = child.span() {
                bound.children.push((i, child, t0, t1));
            }
            ControlFlow::Continue(())
        });
        each.is_continue().then_some(RaySampler::Composite(bound))
    }

    #[inline]
    fn sample(&self, attr: Attr, ws_p: DVec3, time: f64) -> [f32; 3] {
        let mut out = [0.0f32; 3];
        for (c, _) in self.near(ws_p).filter(|(c, _)| c.has(attr)) {
            let v = c.sample(attr, ws_p, time);
            for k in 0..3 {
                out[k] += v[k];
            }
        }
        out
    }

    /// Each child's attributes in one call, summed per attribute in child order (the sums
    /// `sample` makes).
    fn sample_physical(&self, ws_p: DVec3, time: f64, absorption: bool, emission: bool) -> [[f32; 3]; 3] {
        let mut out = [[0.0f32; 3]; 3];
        for (c, has) in self.near(ws_p) {
            let want = [absorption && has[0], emission && has[1], has[2]];
            if !want.contains(&true) {
                continue;
            }
            let v = c.sample_physical(ws_p, time, want[0], want[1]);
            for a in (0..3).filter(|&a| want[a]) {
                for k in 0..3 {
                    out[a][k] += v[a][k];
                }
            }
        }
        out
    }

    fn has(&self, attr: Attr) -> bool {
        self.has_any[attr as usize]
    }

    fn still(&self) -> bool {
        self.still
    }

    /// Each child's intervals, in child order; a child the ray cannot meet is not asked.
    fn intersect(&self, ray: &RayState, out: &mut Vec<Interval>) {
        let slabs = Slabs::new(ray.origin, ray.dir);
        let _ = self.each_met(&slabs, |_, c| {
            c.intersect(ray, out);
            ControlFlow::Continue(())
        });
    }

    fn ws_bounds(&self) -> BBox {
        let mut b = BBox::EMPTY;
        for c in &self.children {
            b.union(&c.ws_bounds());
        }
        b
    }

    fn phase(&self) -> &Phase {
        &Phase::Isotropic
    }

    fn phase_ignores_angle(&self) -> bool {
        self.ignores_angle
    }

    /// PVR `Phase::Composite`: Σ pᵢ·wᵢ / Σ wᵢ with wᵢ the child's scattering here.
    fn phase_at(&self, ws_p: DVec3, time: f64, cos_theta: f32) -> f32 {
        let mut out = [0.0f32];
        self.phase_at_each(ws_p, time, &[cos_theta], &mut out);
        out[0]
    }

    /// The same sums as `phase_at`, per angle, with each child's weight sampled once per
    /// batch of angles.
    fn phase_at_each(&self, ws_p: DVec3, time: f64, cos_theta: &[f32], out: &mut [f32]) {
        self.weighted_phases(|| self.weights_at(ws_p, time), ws_p, time, cos_theta, out);
    }

    fn info(&self) -> Vec<String> {
        self.children
            .iter()
            .flat_map(|c| {
                std::iter::once(format!("({})", c.type_name())).chain(c.info().into_iter().map(|l| format!("  {l}")))
            })
            .collect()
    }
}

pub struct CompositeVolumeNode;

impl NodeType for CompositeVolumeNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "CompositeVolume",
            doc: "The sum of several volumes, with scattering-weighted phase functions (PVR 12.4).",
            version: 1,
            inputs: vec![PortSpec::list("volumes", "Volume", "child volumes")],
            output: "Volume",
            params: vec![],
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let children = ctx
            .values("volumes")
            .iter()
            .map(|v| as_volume(v).ok_or_else(|| NodeError::msg("an input of 'volumes' is not a volume")))
            .collect::<Result<_, _>>()?;
        Ok(Arc::new(VolumeValue(Arc::new(CompositeVolume::new(children)))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::constant_volume::{ConstantVolume, ConstantVolumeNode};
    use serde_json::json;

    use crate::render::raymarcher::{Scratch, UniformRaymarcher};
    use crate::testing::{params, Plain};

    fn cube(z: f64, attrs: serde_json::Value) -> Arc<dyn Volume> {
        Arc::new(ConstantVolume::new(&params(
            &ConstantVolumeNode.decl(),
            json!({"transform": {"translate": [0, 0, z], "scale": 1.0}, "attributes": attrs}),
        )))
    }

    /// `n` cubes scattered around the origin, rotated and scaled at random, with rising
    /// scattering, a second attribute `second` and Henyey-Greenstein phases.
    fn random_cubes(rng: &mut crate::util::rand::Rand48, n: usize, second: &str) -> Vec<Arc<dyn Volume>> {
        (0..n)
            .map(|i| {
                let p = params(
                    &ConstantVolumeNode.decl(),
                    json!({"transform": {"translate": [rng.nextf() - 0.5, rng.nextf() - 0.5, rng.nextf() - 0.5],
                                         "rotate_radians": [rng.nextf() * 6.0, rng.nextf() * 6.0, rng.nextf() * 6.0],
                                         "scale": 0.2 + rng.nextf() * 0.5},
                           "attributes": {"scattering": [1.0 + i as f64, 2.0, 0.5], second: 0.1 * i as f64},
                           "phase": {"type": "HenyeyGreenstein", "g": 0.1 * (i % 15) as f64 - 0.5}}),
                );
                Arc::new(ConstantVolume::new(&p)) as Arc<dyn Volume>
            })
            .collect()
    }

    #[test]
    fn children_outside_their_bounds_are_not_asked_and_sums_do_not_change() {
        let mut rng = crate::util::rand::Rand48::new(4);
        // More than a chunk of boxes (`each_met` tests 32 at a time).
        let children = random_cubes(&mut rng, 40, "emission");
        assert!(children.iter().all(|c| c.zero_outside().is_some()));
        let fast = CompositeVolume::new(children.clone());
        let slow = CompositeVolume::new(children.into_iter().map(|c| Arc::new(Plain(c)) as Arc<dyn Volume>).collect());
        assert!(slow.bounds.iter().all(Option::is_none));
        let cos = [0.3f32, -0.7, 0.95];
        for _ in 0..20_000 {
            let p = DVec3::new(rng.nextf() - 0.5, rng.nextf() - 0.5, rng.nextf() - 0.5) * 1.6;
            assert_eq!(fast.sample_physical(p, 0.0, true, true), slow.sample_physical(p, 0.0, true, true), "at {p}");
            assert_eq!(fast.sample(Attr::Emission, p, 0.0), slow.sample(Attr::Emission, p, 0.0));
            let (mut a, mut b) = ([0.0f32; 3], [0.0f32; 3]);
            fast.phase_at_each(p, 0.0, &cos, &mut a);
            slow.phase_at_each(p, 0.0, &cos, &mut b);
            assert_eq!(a.map(f32::to_bits), b.map(f32::to_bits), "at {p}");
        }
        // Rays that miss a child's box get no interval from it: skipping it changes none.
        let (mut skipped, mut kept) = (0, 0);
        for _ in 0..5_000 {
            let o = DVec3::new(rng.nextf_range(-2.0, 2.0), rng.nextf_range(-2.0, 2.0), rng.nextf_range(-2.0, 2.0));
            let target = DVec3::new(rng.nextf() - 0.5, rng.nextf() - 0.5, rng.nextf() - 0.5) * 1.2;
            let ray = RayState::primary(o, (target - o).normalize(), 0.0);
            let (mut a, mut b) = (vec![], vec![]);
            fast.intersect(&ray, &mut a);
            slow.intersect(&ray, &mut b);
            assert_eq!(format!("{a:?}"), format!("{b:?}"), "{ray:?}");
            let slabs = Slabs::new(ray.origin, ray.dir);
            let missed = fast.bounds.iter().flatten().filter(|b| slabs.intersect(b).is_none()).count();
            (skipped, kept) = (skipped + missed, kept + a.len());
            // The bound ray has exactly the children whose own binding has a span, with
            // that span: the children it did not bind had none.
            let Some(RaySampler::Composite(bound)) = fast.bind_ray(&ray, true, true) else { panic!("binds") };
            let spans =
                |c: &[ChildRay]| c.iter().map(|&(i, _, t0, t1)| (i, t0.to_bits(), t1.to_bits())).collect::<Vec<_>>();
            let want: Vec<ChildRay> = (fast.children.iter().enumerate())
                .filter_map(|(i, c)| match c.bind_ray(&ray, true, true) {
                    Some(RaySampler::Constant(r)) => r.span().map(|(t0, t1)| (i, r, t0, t1)),
                    _ => panic!("a cube binds"),
                })
                .collect();
            assert_eq!(spans(&bound.children), spans(&want), "{ray:?}");
        }
        assert!(skipped > 10_000 && kept > 5_000, "{skipped} children skipped, {kept} intervals");
        // Any attribute is the composite's where a child has it.
        for a in Attr::ALL {
            assert_eq!(fast.has(a), fast.children.iter().any(|c| c.has(a)), "{a:?}");
        }
    }

    #[test]
    fn a_bound_composite_ray_sums_and_weighs_what_the_point_path_does() {
        let mut rng = crate::util::rand::Rand48::new(9);
        let children = random_cubes(&mut rng, 10, "absorption");
        let v = CompositeVolume::new(children.clone());
        let cos = [0.3f32, -0.7, 0.95];
        let (mut met, mut inside) = (0, 0);
        for _ in 0..200 {
            let o = DVec3::new(rng.nextf_range(-2.0, 2.0), rng.nextf_range(-2.0, 2.0), 3.0);
            let target = DVec3::new(rng.nextf() - 0.5, rng.nextf() - 0.5, rng.nextf() - 0.5);
            let ray = RayState::primary(o, (target - o).normalize(), 0.0);
            let Some(RaySampler::Composite(bound)) = v.bind_ray(&ray, true, false) else {
                panic!("constant children bind")
            };
            met += bound.children.len();
            for i in 0..300 {
                let t = i as f64 * 0.02;
                let ws_p = ray.at(t);
                let want = v.sample_physical(ws_p, 0.0, true, false);
                assert_eq!(bound.sample(t), want, "t {t}");
                let (mut a, mut b) = ([0.0f32; 3], [0.0f32; 3]);
                bound.phase_at_each(t, ws_p, 0.0, &cos, &mut a);
                v.phase_at_each(ws_p, 0.0, &cos, &mut b);
                assert_eq!(a.map(f32::to_bits), b.map(f32::to_bits), "t {t}");
                inside += (want[2] != [0.0; 3]) as usize;
            }
        }
        assert!(inside > 1000 && met < 200 * 10, "{inside} samples inside, {met} children met");
        // A child that does not bind (here one seen through `Plain`) leaves the composite unbound.
        let mut mixed = children;
        mixed.push(Arc::new(Plain(mixed[0].clone())));
        let ray = RayState::primary(DVec3::new(0.0, 0.0, 3.0), DVec3::NEG_Z, 0.0);
        assert!(CompositeVolume::new(mixed).bind_ray(&ray, true, false).is_none());
    }

    /// A ray's bound holdout, of a composite or of one cube, is the point path's
    /// `sample(Attr::Holdout, ..)`; children without a holdout add nothing.
    #[test]
    fn a_bound_ray_holds_out_what_the_point_path_does() {
        let mut rng = crate::util::rand::Rand48::new(11);
        let mut children = random_cubes(&mut rng, 8, "holdout");
        children.extend(random_cubes(&mut rng, 4, "absorption"));
        let single = children[3].clone();
        let v = CompositeVolume::new(children);
        let mut held = 0;
        for _ in 0..200 {
            let o = DVec3::new(rng.nextf_range(-2.0, 2.0), rng.nextf_range(-2.0, 2.0), 3.0);
            let target = DVec3::new(rng.nextf() - 0.5, rng.nextf() - 0.5, rng.nextf() - 0.5);
            let ray = RayState::primary(o, (target - o).normalize(), 0.0);
            for vol in [&v as &dyn Volume, single.as_ref()] {
                let bound = vol.bind_ray(&ray, true, false).expect("constant cubes bind");
                for i in 0..300 {
                    let t = i as f64 * 0.02;
                    let want = vol.sample(Attr::Holdout, ray.at(t), 0.0);
                    let got = bound.sample_with_holdout(t).map(|(physical, h)| {
                        assert_eq!(physical, bound.sample(t), "t {t}");
                        h.map(f32::to_bits)
                    });
                    assert_eq!(got, Some(want.map(f32::to_bits)), "t {t}");
                    held += (want != [0.0; 3]) as usize;
                }
            }
        }
        assert!(held > 1000, "{held} samples held out");
    }

    /// A composite's phase ignores the angle exactly when every child's does: then its
    /// weighted sum reads the same at every angle, else it does not.
    #[test]
    fn a_composite_ignores_the_angle_when_every_child_does() {
        let iso = [cube(0.0, json!({"scattering": 1.0})), cube(0.5, json!({"scattering": [3.0, 1.0, 2.0]}))];
        let hg: Arc<dyn Volume> = Arc::new(ConstantVolume::new(&params(
            &ConstantVolumeNode.decl(),
            json!({"attributes": {"scattering": 2.0}, "phase": {"type": "HenyeyGreenstein", "g": 0.6}}),
        )));
        assert!(iso.iter().all(|c| c.phase_ignores_angle()) && !hg.phase_ignores_angle());
        let phases = |v: &CompositeVolume| {
            let mut out = [0.0f32; 3];
            v.phase_at_each(DVec3::new(0.0, 0.0, 0.3), 0.0, &[-0.9, 0.1, 0.8], &mut out);
            out
        };
        let all_iso = CompositeVolume::new(iso.to_vec());
        let p = phases(&all_iso);
        assert!(all_iso.phase_ignores_angle() && p[0] == p[1] && p[1] == p[2], "{p:?}");
        let mixed = CompositeVolume::new(vec![iso[0].clone(), hg]);
        let p = phases(&mixed);
        assert!(!mixed.phase_ignores_angle() && p[0] != p[2], "{p:?}");
        assert!(!CompositeVolume::new(vec![Arc::new(Plain(mixed.children[1].clone()))]).phase_ignores_angle());
    }

    /// A composite is still when every child is.
    #[test]
    fn a_composite_is_still_when_every_child_is() {
        let moving: Arc<dyn Volume> = Arc::new(ConstantVolume::new(&params(
            &ConstantVolumeNode.decl(),
            json!({"transform": {"curve": [[0, {"scale": 1.0}], [1, {"translate": [1, 0, 0]}]]}}),
        )));
        let still = cube(0.0, json!({"scattering": 1.0}));
        assert!(still.still() && !moving.still());
        assert!(CompositeVolume::new(vec![still.clone(), still.clone()]).still());
        assert!(!CompositeVolume::new(vec![still, moving]).still());
        // Unknown (the default) is not still.
        assert!(!Plain(cube(0.0, json!({"scattering": 1.0}))).still());
    }

    /// PVR 10.8's example: A in front of B, disjoint. Rendering A with B held out plus B
    /// with A held out equals rendering both, in luminance and alpha.
    #[test]
    fn holdout_passes_of_disjoint_volumes_add_up() {
        let (a, b) = (
            json!({"absorption": 1.2, "emission": [0.5, 1.0, 2.0]}),
            json!({"absorption": 0.7, "emission": [3.0, 1.0, 0.2]}),
        );
        let hold = |v: &serde_json::Value| json!({"holdout": v["absorption"]});
        let comp = |x: serde_json::Value, y: serde_json::Value| CompositeVolume::new(vec![cube(1.0, x), cube(-1.0, y)]);
        let ray = RayState::primary(DVec3::new(0.1, 0.05, 5.0), DVec3::NEG_Z, 0.0);
        let rm = UniformRaymarcher { early_termination: false, ..Default::default() };
        let run = |v: &CompositeVolume| {
            let r = rm.integrate(&ray, v, &[], &mut Scratch::default());
            (r.luminance, 1.0 - (r.transmittance[0] + r.transmittance[1] + r.transmittance[2]) / 3.0)
        };
        let (l_a, alpha_a) = run(&comp(a.clone(), hold(&b)));
        let (l_b, alpha_b) = run(&comp(hold(&a), b.clone()));
        let (l, alpha) = run(&comp(a, b));
        for c in 0..3 {
            assert!((l_a[c] + l_b[c] - l[c]).abs() < 1e-5, "L channel {c}: {} + {} vs {}", l_a[c], l_b[c], l[c]);
        }
        assert!((alpha_a + alpha_b - alpha).abs() < 1e-5, "{alpha_a} + {alpha_b} vs {alpha}");
        assert!(alpha_b > 0.0 && alpha_a > alpha_b * 0.1);
    }
    /// A composite of isotropic cubes finds its phase once per sample, with the bits of
    /// weighing each child's: cubes overlapping or apart, some without scattering and
    /// some scattering 0, at points inside some, all or none of them, for 1 to 20 angles.
    #[test]
    fn isotropic_cubes_weigh_their_phases_once() {
        let mut rng = crate::util::rand::Rand48::new(23);
        let mut checked = [0usize; 2];
        for case in 0..200 {
            let children: Vec<Arc<dyn Volume>> = (0..1 + case % 8)
                .map(|k| {
                    let s = [0.0, 0.3, rng.nextf() * 4.0, rng.nextf()][(rng.nextf() * 4.0) as usize];
                    let attrs =
                        if k == 3 { json!({"absorption": 1.0}) } else { json!({"scattering": [s, 2.0 * s, 0.5]}) };
                    cube(rng.nextf_range(-0.2, 0.2), attrs)
                })
                .collect();
            let v = CompositeVolume::new(children);
            assert!(v.ignores_angle);
            let ray = RayState::primary(DVec3::new(rng.nextf_range(0.2, 0.45), 0.1, 5.0), DVec3::NEG_Z, 0.0);
            let Some(RaySampler::Composite(bound)) = v.bind_ray(&ray, true, true) else { panic!("cubes bind") };
            let cos: Vec<f32> = (0..1 + case % 20).map(|_| rng.nextf_range(-1.0, 1.0) as f32).collect();
            for _ in 0..50 {
                let t = rng.nextf_range(3.2, 5.8);
                let (mut fast, mut slow) = (vec![0.0f32; cos.len()], vec![1.0f32; cos.len()]);
                bound.phase_at_each(t, ray.at(t), 0.0, &cos, &mut fast);
                bound.weighted_phase_at_each(t, ray.at(t), 0.0, &cos, &mut slow);
                assert_eq!(
                    fast.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                    slow.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                    "case {case} at {t}"
                );
                checked[usize::from(fast[0] != Phase::Isotropic.eval(0.0))] += 1;
            }
        }
        // Both the plain constant (no child scatters there, or one does) and rounded sums.
        assert!(checked.iter().all(|&k| k > 500), "{checked:?}");
    }
}
