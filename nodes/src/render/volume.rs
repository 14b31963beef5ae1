//! The Volume interface (PVR 12.1): attributes sampled at world points, and ray
//! intervals with step lengths. Attribute names are interned to small ids once, so the
//! raymarcher's inner loop never compares strings.

use std::sync::Arc;

use glam::DVec3;
use pvr_engine::Data;

use super::composite_volume::CompositeRay;
use super::constant_volume::ConstantRay;
use super::phase::Phase;
use super::voxel_ray::VoxelRay;
use crate::util::bbox::BBox;

/// Well-known attribute ids (PVR `VolumeAttr`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Attr {
    Scattering,
    Absorption,
    Emission,
    Holdout,
    Density,
}

impl Attr {
    pub const ALL: [Attr; 5] = [Attr::Scattering, Attr::Absorption, Attr::Emission, Attr::Holdout, Attr::Density];
    pub fn name(self) -> &'static str {
        match self {
            Attr::Scattering => "scattering",
            Attr::Absorption => "absorption",
            Attr::Emission => "emission",
            Attr::Holdout => "holdout",
            Attr::Density => "density",
        }
    }
    pub fn from_name(s: &str) -> Option<Attr> {
        Attr::ALL.into_iter().find(|a| a.name() == s)
    }
}

/// Per-ray state (PVR `RayState`).
#[derive(Clone, Copy, Debug)]
pub struct RayState {
    pub origin: DVec3,
    /// Normalised direction.
    pub dir: DVec3,
    pub t_min: f64,
    pub t_max: f64,
    pub depth: u32,
    pub time: f64,
    /// `TransmittanceOnly` rays skip lighting.
    pub transmittance_only: bool,
    pub deep_transmittance: bool,
    pub deep_luminance: bool,
    /// The deep curves keep the samples PVR's `removeDuplicates` drops: for a reader
    /// that passes over them (`ColorCurve::fixed_sample` does, see its tests).
    pub deep_duplicates: bool,
}

impl RayState {
    pub fn primary(origin: DVec3, dir: DVec3, time: f64) -> Self {
        RayState {
            origin,
            dir,
            t_min: 0.0,
            t_max: f64::MAX,
            depth: 0,
            time,
            transmittance_only: false,
            deep_transmittance: false,
            deep_luminance: false,
            deep_duplicates: false,
        }
    }
    /// A transmittance-only ray from `origin` to `target` (a shadow ray), one bounce deeper
    /// than its parent; `None` when the two points coincide.
    pub fn shadow(origin: DVec3, target: DVec3, time: f64, depth: u32) -> Option<Self> {
        let to_target = target - origin;
        let dist = to_target.length();
        (dist > 0.0).then(|| RayState {
            t_max: dist,
            depth,
            transmittance_only: true,
            ..RayState::primary(origin, to_target / dist, time)
        })
    }

    #[inline]
    pub fn at(&self, t: f64) -> DVec3 {
        self.origin + self.dir * t
    }
}

/// A ray segment to integrate, with its step length (PVR `Interval`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    pub t0: f64,
    pub t1: f64,
    pub step: f64,
}

pub trait Volume: Send + Sync {
    /// Class name for scene info, e.g. `VoxelVolume`.
    fn type_name(&self) -> &'static str;
    /// Value of an attribute at a world point; zero for attributes the volume lacks.
    fn sample(&self, attr: Attr, ws_p: DVec3, time: f64) -> [f32; 3];
    /// Absorption, emission and scattering at one point, the first two only when asked
    /// for (zero otherwise): what the physical sampler reads per step. Volumes whose
    /// attributes share a lookup (a voxel buffer) override it to look up once.
    #[inline]
    fn sample_physical(&self, ws_p: DVec3, time: f64, absorption: bool, emission: bool) -> [[f32; 3]; 3] {
        let sa = if absorption { self.sample(Attr::Absorption, ws_p, time) } else { [0.0; 3] };
        let l = if emission { self.sample(Attr::Emission, ws_p, time) } else { [0.0; 3] };
        [sa, l, self.sample(Attr::Scattering, ws_p, time)]
    }
    /// Appends ranges (t_a, t_b) of the ray inside `intervals` (this volume's, split,
    /// in order), in order, where the volume is exactly zero in every attribute (none
    /// when unknown). The raymarcher steps over samples there without taking them,
    /// which changes no bit.
    fn empty_ranges(&self, _ray: &RayState, _intervals: &[Interval], _out: &mut Vec<(f64, f64)>) {}
    /// `sample_physical` for a consumer that treats scattering and extinction ≤ 0 as none
    /// (the UniformRaymarcher's physical sampler lights and attenuates only where
    /// `max3 > 0`): where absorption and scattering are certainly ≤ 0 and emission is 0,
    /// a volume may return 0 without computing them. Composites must not call it on their children (a sum of signed
    /// values is not the sum of clamped ones), so by default it is `sample_physical`.
    #[inline]
    fn sample_physical_positive(&self, ws_p: DVec3, time: f64, absorption: bool, emission: bool) -> [[f32; 3]; 3] {
        self.sample_physical(ws_p, time, absorption, emission)
    }
    /// `sample_physical` bound to one ray, for volumes that can find their transform once
    /// per ray (a voxel buffer's voxel-space ray, a constant cube's local-space ray);
    /// `None`: sample point by point.
    fn bind_ray(&self, _ray: &RayState, _absorption: bool, _emission: bool) -> Option<RaySampler<'_>> {
        None
    }
    /// A world box outside which every attribute is exactly 0 at every time, and which a
    /// ray must meet to have an `intersect` interval (`None`: unknown). Composites test it
    /// before asking a child.
    fn zero_outside(&self) -> Option<BBox> {
        None
    }
    /// Whether every attribute is the same at every time (nothing moves): a ray's march
    /// through the volume then does not depend on the ray's time. `false`: unknown.
    fn still(&self) -> bool {
        false
    }
    /// Whether the volume has this attribute at all (lets samplers skip work).
    fn has(&self, attr: Attr) -> bool;
    /// Appends the intervals where the ray overlaps the volume.
    fn intersect(&self, ray: &RayState, out: &mut Vec<Interval>);
    fn ws_bounds(&self) -> BBox;
    fn phase(&self) -> &Phase;
    /// Whether `phase_at` ignores its angle everywhere (isotropic scattering): the
    /// raymarcher then finds no direction to its lights. Volumes that override
    /// `phase_at` must override this too.
    fn phase_ignores_angle(&self) -> bool {
        matches!(self.phase(), Phase::Isotropic)
    }
    /// The phase function at a point (composites weight their children's).
    fn phase_at(&self, _ws_p: DVec3, _time: f64, cos_theta: f32) -> f32 {
        self.phase().eval(cos_theta)
    }
    /// `phase_at` for several angles at one point (`out[j]` for `cos_theta[j]`); composites
    /// weigh their children once instead of once per angle.
    fn phase_at_each(&self, ws_p: DVec3, time: f64, cos_theta: &[f32], out: &mut [f32]) {
        for (o, &c) in out.iter_mut().zip(cos_theta) {
            *o = self.phase_at(ws_p, time, c);
        }
    }
    /// PVR's scene-info lines (`a scattering`, `i scattering : (4 6 8)`, ...).
    fn info(&self) -> Vec<String>;
}

/// A volume's physical sampler bound to one ray (`Volume::bind_ray`): a concrete type,
/// so each step costs no `dyn` call.
pub enum RaySampler<'a> {
    Voxels(VoxelRay<'a>),
    Constant(ConstantRay),
    Composite(CompositeRay<'a>),
}

impl RaySampler<'_> {
    /// Absorption, emission and scattering at ray distance `t` (`sample_physical`).
    #[inline]
    pub fn sample(&self, t: f64) -> [[f32; 3]; 3] {
        match self {
            RaySampler::Voxels(v) => v.sample(t),
            RaySampler::Constant(c) => c.sample(t),
            RaySampler::Composite(c) => c.sample(t),
        }
    }

    /// `sample` and the holdout at ray distance `t` together (one test of each cube),
    /// where the bound sampler has holdouts (constant cubes and their composites): None
    /// for voxels, whose holdouts are sampled point by point.
    #[inline]
    pub fn sample_with_holdout(&self, t: f64) -> Option<([[f32; 3]; 3], [f32; 3])> {
        match self {
            RaySampler::Voxels(_) => None,
            RaySampler::Constant(c) => Some(c.sample_with_holdout(t)),
            RaySampler::Composite(c) => Some(c.sample_with_holdout(t)),
        }
    }

    /// `volume.phase_at_each` at ray distance `t` (`ws_p` = `ray.at(t)`), `volume` being
    /// the one bound.
    #[inline]
    pub fn phase_at_each(
        &self,
        volume: &dyn Volume,
        (t, ws_p, time): (f64, DVec3, f64),
        cos_theta: &[f32],
        out: &mut [f32],
    ) {
        match self {
            RaySampler::Composite(c) => c.phase_at_each(t, ws_p, time, cos_theta, out),
            _ => volume.phase_at_each(ws_p, time, cos_theta, out),
        }
    }
}

/// The absorption, emission and scattering values of an attribute list, looked up once
/// at construction for `sample_physical`.
pub fn physical_attrs(attrs: &[(Attr, [f32; 3])]) -> [Option<[f32; 3]>; 3] {
    [Attr::Absorption, Attr::Emission, Attr::Scattering]
        .map(|attr| attrs.iter().find(|(a, _)| *a == attr).map(|(_, c)| *c))
}

/// Of `physical_attrs`, those a `sample_physical` call asks for (scattering always).
#[inline]
pub fn wanted_attrs(physical: &[Option<[f32; 3]>; 3], absorption: bool, emission: bool) -> [Option<[f32; 3]>; 3] {
    [physical[0].filter(|_| absorption), physical[1].filter(|_| emission), physical[2]]
}

/// PVR's scene-info lines for an attribute list: `a name` each, then `i name : (r g b)`.
pub fn attribute_info(attrs: &[(Attr, [f32; 3])]) -> Vec<String> {
    let fmt = |x: f32| crate::model::modeler::fmt_g(x as f64);
    let names = attrs.iter().map(|(a, _)| format!("a {}", a.name()));
    let values = attrs.iter().map(|(a, c)| format!("i {} : ({} {} {})", a.name(), fmt(c[0]), fmt(c[1]), fmt(c[2])));
    names.chain(values).collect()
}

/// The Volume port value.
pub struct VolumeValue(pub Arc<dyn Volume>);

impl Data for VolumeValue {
    fn summary(&self) -> String {
        self.0.type_name().to_string()
    }
    fn size_bytes(&self) -> usize {
        256
    }
}
