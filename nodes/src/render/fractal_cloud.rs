//! `FractalCloud` (PVR's, not in the book; pvr-reference-behaviour.md): density
//! `(1 - |P| + fBm(P)) · density`, unclamped, inside a box of ±(1 + range)·√3; step
//! 0.1 / ln(1 + density). Params: `density` (1), `noise` (perlin | abs_perlin), `scale`
//! (1), `octaves` (8), `octave_gain` (0.5), `lacunarity` (1.92), `phase`.

use std::sync::Arc;

use glam::DVec3;
use pvr_engine::{ComputeCtx, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, Params, Value};
use serde_json::json;

use super::phase::{phase_param, Phase};
use super::volume::{Attr, Interval, RayState, Volume, VolumeValue};
use crate::noise::fbm::{Bounded, BoundedFbm};
use crate::noise::{Fbm, NoiseKind};
use crate::util::bbox::{intersect_box, BBox};

pub struct FractalCloud {
    fbm: BoundedFbm,
    density: f32,
    reach: f64,
    phase: Phase,
}

impl FractalCloud {
    pub fn new(p: &Params) -> FractalCloud {
        let fbm = Fbm {
            noise: if p.str("noise") == "abs_perlin" { NoiseKind::AbsPerlin } else { NoiseKind::Perlin },
            scale: p.f32("scale"),
            octaves: p.f32("octaves"),
            gain: p.f32("octave_gain"),
            lacunarity: p.f32("lacunarity"),
        };
        let reach = (1.0 + fbm.range().1 as f64) * 3f64.sqrt();
        FractalCloud {
            fbm: BoundedFbm::new(fbm),
            density: p.f32("density"),
            reach,
            phase: p.get("phase").map(Phase::from_json).unwrap_or(Phase::Isotropic),
        }
    }
}

impl Volume for FractalCloud {
    fn type_name(&self) -> &'static str {
        "FractalCloud"
    }

    fn sample(&self, attr: Attr, ws_p: DVec3, _time: f64) -> [f32; 3] {
        if attr != Attr::Scattering {
            return [0.0; 3];
        }
        let f = self.fbm.fbm.eval([ws_p.x as f32, ws_p.y as f32, ws_p.z as f32]);
        let v = (1.0 - ws_p.length() as f32 + f) * self.density;
        [v; 3]
    }

    /// Where even the largest fBm the remaining octaves allow keeps 1 − |P| + fBm below 0,
    /// 0 without evaluating them; elsewhere `sample`'s value, bit for bit.
    fn sample_physical_positive(&self, ws_p: DVec3, _time: f64, _a: bool, _e: bool) -> [[f32; 3]; 3] {
        let p = [ws_p.x as f32, ws_p.y as f32, ws_p.z as f32];
        let len = ws_p.length() as f32;
        // A margin far above f32 rounding: below it, the density is certainly negative.
        let below = (len - 1.0) - 1e-4 * (1.0 + len);
        let f = match self.fbm.eval(|| p, below, f32::INFINITY) {
            Bounded::Below => return [[0.0; 3]; 3],
            Bounded::Value(f) => f,
            Bounded::Above => self.fbm.fbm.eval(p),
        };
        [[0.0; 3], [0.0; 3], [(1.0 - len + f) * self.density; 3]]
    }

    fn has(&self, attr: Attr) -> bool {
        attr == Attr::Scattering
    }

    /// The cloud has no time.
    fn still(&self) -> bool {
        true
    }

    fn intersect(&self, ray: &RayState, out: &mut Vec<Interval>) {
        let b = BBox { min: DVec3::splat(-self.reach), max: DVec3::splat(self.reach) };
        if let Some((t0, t1)) = intersect_box(ray.origin, ray.dir, &b) {
            out.push(Interval { t0, t1, step: 0.1 / (1.0 + self.density as f64).ln() });
        }
    }

    /// PVR returns an empty box.
    fn ws_bounds(&self) -> BBox {
        BBox::EMPTY
    }

    fn phase(&self) -> &Phase {
        &self.phase
    }

    fn info(&self) -> Vec<String> {
        vec!["a scattering".into(), format!("p {}", self.phase.name())]
    }
}

pub struct FractalCloudNode;

impl NodeType for FractalCloudNode {
    fn decl(&self) -> NodeDecl {
        let any = ParamKind::Float { min: f64::NEG_INFINITY, max: f64::INFINITY };
        NodeDecl {
            type_name: "FractalCloud",
            doc: "A procedural fBm cloud around the origin (PVR's FractalCloud).",
            version: 1,
            inputs: vec![],
            output: "Volume",
            params: vec![
                ParamSpec::new(
                    "density",
                    ParamKind::Float { min: 0.0, max: f64::INFINITY },
                    json!(1.0),
                    "density scale",
                ),
                ParamSpec::new("noise", ParamKind::Enum(&["perlin", "abs_perlin"]), json!("perlin"), "noise function"),
                ParamSpec::new("scale", ParamKind::Float { min: 1e-9, max: f64::INFINITY }, json!(1.0), "fBm scale"),
                ParamSpec::new("octaves", ParamKind::Float { min: 0.0, max: 64.0 }, json!(8.0), "fBm octaves"),
                ParamSpec::new("octave_gain", any.clone(), json!(0.5), "fBm gain"),
                ParamSpec::new("lacunarity", any, json!(1.92), "fBm lacunarity"),
                phase_param(),
            ],
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        Ok(Arc::new(VolumeValue(Arc::new(FractalCloud::new(ctx.params)))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::raymarcher::{Scratch, UniformRaymarcher};
    use crate::testing::{params, Plain};

    #[test]
    fn fractal_cloud_skips_noise_only_where_it_changes_nothing() {
        let cloud = |noise: &str| {
            FractalCloud::new(&params(
                &FractalCloudNode.decl(),
                json!({"noise": noise, "octaves": 6.0, "lacunarity": 2.04, "density": 10.0}),
            ))
        };
        let mut rng = crate::util::rand::Rand48::new(8);
        let rm = UniformRaymarcher { early_termination: false, ..Default::default() };
        let mut scratch = Scratch::default();
        for noise in ["perlin", "abs_perlin"] {
            let (fast, full) = (cloud(noise), Plain(Arc::new(cloud(noise))));
            let mut zeroed = 0;
            for _ in 0..20_000 {
                let p = DVec3::new(rng.nextf_range(-4.0, 4.0), rng.nextf_range(-4.0, 4.0), rng.nextf_range(-4.0, 4.0));
                let (got, want) =
                    (fast.sample_physical_positive(p, 0.0, false, false)[2], fast.sample(Attr::Scattering, p, 0.0));
                if got != want {
                    assert!(got == [0.0; 3] && want[0] <= 0.0, "at {p}: {got:?} vs {want:?}");
                    zeroed += 1;
                }
            }
            assert!(zeroed > 5_000, "{zeroed}");
            for _ in 0..40 {
                let o = DVec3::new(rng.nextf_range(-6.0, 6.0), rng.nextf_range(-6.0, 6.0), 8.0);
                let ray = RayState { deep_transmittance: true, ..RayState::primary(o, (-o).normalize(), 0.0) };
                let (a, b) =
                    (rm.integrate(&ray, &fast, &[], &mut scratch), rm.integrate(&ray, &full, &[], &mut scratch));
                assert_eq!(a.transmittance.map(f32::to_bits), b.transmittance.map(f32::to_bits));
                assert_eq!(a.deep_t, b.deep_t);
            }
        }
    }
}
