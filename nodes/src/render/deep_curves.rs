//! The deep transmittance and luminance curves a ray records (PVR 13.2.1; the deep
//! shadows of a transmittance map's pixels, 15.2), and how a march ends into its
//! `IntegrationResult`.

use super::raymarcher::IntegrationResult;
use super::volume::{Interval, RayState};
use crate::util::curve::{Color, ColorCurve};

/// The most points a curve is given room for at its start (64 KB, from the heap, not a
/// mapping of its own): a ray ending early does not pay for the length it might have had.
pub const MAX_ROOM: usize = 1 << 12;

/// The deep T and L curves a ray records when asked: they start at (t0, T=1 / L=0), get a
/// point per step end and lose duplicates at the end (PVR `removeDuplicates`), unless the
/// ray keeps them.
pub struct DeepCurves {
    t: Option<ColorCurve>,
    l: Option<ColorCurve>,
    /// `RayState::deep_duplicates`.
    duplicates: bool,
}

impl DeepCurves {
    /// Curves starting at the first interval, with room for a point per step of
    /// `step(interval)` through the intervals, so that a ray's curve does not grow by
    /// reallocation, copy after copy. The T curve takes `spare`'s buffer (left empty),
    /// one a map pixel gave back (`Scratch::recycle`), so that tracing a map allocates
    /// no curve per ray.
    #[inline]
    pub fn start(
        ray: &RayState,
        intervals: &[Interval],
        step: impl Fn(&Interval) -> f64,
        spare: &mut Vec<(f32, Color)>,
    ) -> Self {
        let t0 = intervals.first().map_or(0.0, |iv| iv.t0) as f32;
        let steps = || -> f64 {
            let span = |iv: &Interval| iv.t1.min(ray.t_max) - iv.t0.max(ray.t_min);
            intervals.iter().map(|iv| (span(iv) / step(iv)).max(0.0)).sum()
        };
        let room =
            (ray.deep_transmittance || ray.deep_luminance).then(|| (steps() as usize).saturating_add(2).min(MAX_ROOM));
        let curve = |mut samples: Vec<(f32, Color)>, v: [f32; 3]| {
            samples.clear();
            samples.reserve(room.unwrap_or(1));
            samples.push((t0, v));
            ColorCurve { samples }
        };
        DeepCurves {
            t: ray.deep_transmittance.then(|| curve(std::mem::take(spare), [1.0; 3])),
            l: ray.deep_luminance.then(|| curve(Vec::new(), [0.0; 3])),
            duplicates: ray.deep_duplicates,
        }
    }
    /// Whether any curve is recorded (else `push` does nothing).
    #[inline]
    pub fn records(&self) -> bool {
        self.t.is_some() || self.l.is_some()
    }
    #[inline]
    pub fn push(&mut self, t: f64, transmittance: [f32; 3], luminance: [f32; 3]) {
        self.push_with(t, transmittance, || luminance);
    }
    /// `push`, with the luminance computed only when a luminance curve is recorded.
    #[inline]
    pub fn push_with(&mut self, t: f64, transmittance: [f32; 3], luminance: impl FnOnce() -> [f32; 3]) {
        if let Some(c) = self.t.as_mut() {
            c.samples.push((t as f32, transmittance));
        }
        if let Some(c) = self.l.as_mut() {
            c.samples.push((t as f32, luminance()));
        }
    }
    #[inline]
    pub fn finish(mut self, luminance: [f32; 3], transmittance: [f32; 3]) -> IntegrationResult {
        if !self.duplicates {
            for c in [self.t.as_mut(), self.l.as_mut()].into_iter().flatten() {
                c.remove_duplicates();
            }
        }
        IntegrationResult { luminance, transmittance, deep_t: self.t, deep_l: self.l }
    }
}
