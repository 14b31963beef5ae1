//! The AdaptiveRaymarcher (PVR `AdaptiveRaymarcher.cpp`; pvr-reference-behaviour.md §1.7).
//!
//! Steps start at the interval's step length × `volume_step_length_multiplier` and are
//! shortened where the medium is optically thick relative to what is still visible: a
//! step ending with extinction σ and transmittance T may be at most
//! `(1/max σ) / sqrt(max T / threshold)` (with 10% slack) long, else it is retried at that
//! length. Samples are taken at step ends; T and L use the trapezoid rule
//! (`do_trapezoid_integration`) or the right-hand rectangle rule. No holdouts; the ray
//! always stops once max T < `early_termination_threshold`. Primary and secondary rays
//! return T_e. `sampler` is shared with the UniformRaymarcher.

use std::sync::Arc;

use pvr_engine::{ComputeCtx, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, Params, Value};
use serde_json::json;

use super::deep_curves::DeepCurves;
use super::light::Light;
use super::raymarcher::{exp_neg, BoundSampler, IntegrationResult, Raymarcher, RaymarcherValue, SamplerKind, Scratch};
use super::volume::{RayState, Volume};
use crate::util::math::max3;

/// A step is retried at most this many times (the suggested length converges quickly).
const MAX_RETRIES: usize = 16;

#[derive(Clone, Debug, PartialEq)]
pub struct AdaptiveRaymarcher {
    pub threshold: f32,
    pub step_multiplier: f64,
    pub trapezoid: bool,
    pub termination_threshold: f32,
    pub sampler: SamplerKind,
}

impl Default for AdaptiveRaymarcher {
    fn default() -> Self {
        AdaptiveRaymarcher {
            threshold: 0.1,
            step_multiplier: 4.0,
            trapezoid: true,
            termination_threshold: 0.001,
            sampler: SamplerKind::Physical,
        }
    }
}

/// Running state of one ray: transmittance, luminance and the last sample.
struct March {
    t: [f32; 3],
    l: [f32; 3],
    prev: ([f32; 3], [f32; 3]),
}

impl AdaptiveRaymarcher {
    pub fn from_params(p: &Params) -> Self {
        AdaptiveRaymarcher {
            threshold: p.f32("threshold"),
            step_multiplier: p.f64("volume_step_length_multiplier"),
            trapezoid: p.bool("do_trapezoid_integration"),
            termination_threshold: p.f32("early_termination_threshold"),
            sampler: SamplerKind::from_params(p),
        }
    }

    /// The longest step the error criterion allows after extinction `se` at transmittance `t`.
    fn suggested(&self, se: [f32; 3], t: [f32; 3]) -> f64 {
        let divisor = (max3(t) / self.threshold).sqrt() as f64;
        (1.0 / max3(se) as f64) / divisor
    }

    /// One step of length `dt` ending at sample `(sl, se)`: PVR's trapezoid (or rectangle) rule.
    fn advance(&self, m: &mut March, (sl, se): ([f32; 3], [f32; 3]), dt: f64) {
        let d = dt as f32;
        let (pl, ps) = m.prev;
        let sigma: [f32; 3] = std::array::from_fn(|c| if self.trapezoid { 0.5 * (ps[c] + se[c]) } else { se[c] });
        let e = exp_neg(sigma, dt);
        let mut t1 = [0.0f32; 3];
        for c in 0..3 {
            t1[c] = m.t[c] * e[c];
            m.l[c] += if self.trapezoid { 0.5 * (pl[c] * m.t[c] + sl[c] * t1[c]) * d } else { sl[c] * t1[c] * d };
        }
        m.t = t1;
        m.prev = (sl, se);
    }

    pub fn integrate(
        &self,
        ray: &RayState,
        volume: &dyn Volume,
        lights: &[Arc<Light>],
        scratch: &mut Scratch,
    ) -> IntegrationResult {
        let Scratch { march, deep_spare, .. } = scratch;
        let intervals = march.intervals(ray, volume);
        if intervals.is_empty() {
            return IntegrationResult::empty();
        }
        // Room for the base steps (adaptive ones may add more).
        let mut deep = DeepCurves::start(ray, intervals, |iv| iv.step * self.step_multiplier, deep_spare);
        let sampler = BoundSampler::new(self.sampler, volume);
        let mut m = March { t: [1.0; 3], l: [0.0; 3], prev: ([0.0; 3], [0.0; 3]) };
        'intervals: for iv in intervals.iter() {
            let (t_start, t_end) = (iv.t0.max(ray.t_min), iv.t1.min(ray.t_max));
            let base = iv.step * self.step_multiplier;
            let marchable = t_end > t_start && base > 0.0; // false for NaN too
            if !marchable {
                continue;
            }
            let mut t0 = t_start;
            m.prev = sampler.sample(ray, ray.at(t0), volume, lights);
            while t0 < t_end {
                let mut dt = base.min(t_end - t0);
                let mut s = sampler.sample(ray, ray.at(t0 + dt), volume, lights);
                for _ in 0..MAX_RETRIES {
                    let limit = self.suggested(s.1, m.t);
                    if dt <= 1.1 * limit {
                        break;
                    }
                    dt = limit;
                    s = sampler.sample(ray, ray.at(t0 + dt), volume, lights);
                }
                self.advance(&mut m, s, dt);
                t0 = if dt == t_end - t0 { t_end } else { t0 + dt };
                let terminate = max3(m.t) < self.termination_threshold;
                if terminate {
                    m.t = [0.0; 3];
                }
                deep.push(t0, m.t, m.l);
                if terminate {
                    break 'intervals;
                }
            }
        }
        deep.finish(m.l, m.t)
    }
}

pub struct AdaptiveRaymarcherNode;

impl NodeType for AdaptiveRaymarcherNode {
    fn decl(&self) -> NodeDecl {
        let positive = ParamKind::Float { min: 1e-9, max: f64::INFINITY };
        NodeDecl {
            type_name: "AdaptiveRaymarcher",
            doc: "Raymarcher that shortens steps where the visible medium is thick; trapezoid rule (PVR AdaptiveRaymarcher).",
            version: 1,
            inputs: vec![],
            output: "Raymarcher",
            params: vec![
                ParamSpec::new("threshold", positive.clone(), json!(0.1), "error threshold: smaller gives shorter steps"),
                ParamSpec::new(
                    "volume_step_length_multiplier",
                    positive,
                    json!(4.0),
                    "initial step: the volume's step length times this",
                ),
                ParamSpec::new("do_trapezoid_integration", ParamKind::Bool, json!(true), "trapezoid rule (else rectangle)"),
                ParamSpec::new(
                    "early_termination_threshold",
                    ParamKind::Float { min: 0.0, max: 1.0 },
                    json!(0.001),
                    "stop once transmittance falls below this",
                ),
                ParamSpec::new("sampler", ParamKind::Enum(&["physical", "density"]), json!("physical"), "raymarch sampler"),
            ],
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        ctx.detail(format!("Threshold: {}", ctx.params.f32("threshold")));
        Ok(Arc::new(RaymarcherValue(Raymarcher::Adaptive(AdaptiveRaymarcher::from_params(ctx.params)))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::constant_volume::ConstantVolume;
    use crate::render::constant_volume::ConstantVolumeNode;
    use crate::testing::params;
    use glam::DVec3;

    fn slab(attrs: serde_json::Value) -> ConstantVolume {
        ConstantVolume::new(&params(
            &ConstantVolumeNode.decl(),
            json!({"transform": {"scale": [1.0, 1.0, 2.0]}, "attributes": attrs}),
        ))
    }

    fn march(rm: &AdaptiveRaymarcher, v: &ConstantVolume) -> IntegrationResult {
        let ray = RayState::primary(DVec3::new(0.0, 0.0, 5.0), DVec3::NEG_Z, 0.0);
        rm.integrate(&ray, v, &[], &mut Scratch::default())
    }

    #[test]
    fn transmittance_and_emission_converge_to_the_analytic_slab() {
        // A slab 2 units deep along z (the unit cube scaled), absorbing σ = 1.3, emitting Le = 2.
        let (sigma, le, d) = (1.3f32, 2.0f32, 2.0f32);
        let v = slab(json!({"absorption": sigma, "emission": le}));
        let t_exact = (-sigma * d).exp();
        let l_exact = le * (1.0 - t_exact) / sigma;
        for (threshold, tol) in [(0.1f32, 2e-2f32), (0.01, 5e-3), (0.001, 2e-3)] {
            let rm = AdaptiveRaymarcher { threshold, termination_threshold: 0.0, ..Default::default() };
            let r = march(&rm, &v);
            // Constant extinction: the trapezoid product of exponentials is exact.
            assert!((r.transmittance[0] - t_exact).abs() < 1e-5, "{:?} vs {t_exact}", r.transmittance);
            assert!((r.luminance[0] - l_exact).abs() < tol * l_exact, "{threshold}: {:?} vs {l_exact}", r.luminance);
        }
    }

    #[test]
    fn a_thick_medium_gets_shorter_steps_and_terminates() {
        let v = slab(json!({"absorption": 40.0, "emission": 1.0}));
        let rm = AdaptiveRaymarcher { termination_threshold: 0.001, ..Default::default() };
        let ray =
            RayState { deep_transmittance: true, ..RayState::primary(DVec3::new(0.0, 0.0, 5.0), DVec3::NEG_Z, 0.0) };
        let r = rm.integrate(&ray, &v, &[], &mut Scratch::default());
        let deep = &r.deep_t.as_ref().unwrap().samples;
        assert_eq!(r.transmittance, [0.0; 3]);
        // The first step is cut to the criterion at T = 1: (1/σ)/sqrt(1/threshold), 10% slack.
        let first = (deep[1].0 - deep[0].0) as f64;
        assert!(first <= 1.1 / (40.0 * 10f64.sqrt()) + 1e-6, "first step {first}");
        // Later steps grow as the visible transmittance falls.
        assert!(deep[2].0 - deep[1].0 > deep[1].0 - deep[0].0, "{deep:?}");
        // Luminance of a thick emitter: Le/σ·(1 - T_end); the trapezoid rule over steps of
        // optical depth ~0.3 overestimates it by a few percent at the default threshold.
        assert!((r.luminance[0] / (1.0 / 40.0) - 1.0).abs() < 0.04, "{:?}", r.luminance);
    }
}
