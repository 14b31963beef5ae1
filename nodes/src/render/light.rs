//! Lights (PVR 14) and the occluder interface (PVR 15). A shadowed light is a light
//! passed through an occluder node, which returns the same light with its occluder set.
//!
//! `PointLight` params: `position` (vec3, 0), `intensity` (color, 1), `falloff` (bool,
//! false). Intensity is stored ×4π as PVR's `Light::setIntensity` does, so with the
//! isotropic phase function L_sc = σs·I·T. PVR's `setFalloffEnabled` always enables
//! falloff (a bug); here `falloff` is a real switch.

use std::sync::Arc;

use glam::DVec3;
use pvr_engine::{ComputeCtx, Data, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, PortSpec, Value};
use serde_json::json;

use super::phase::K_ISOTROPIC;
use super::volume::RayState;
use crate::model::modeler::fmt_g;

/// Returns the transmittance from a point toward a light.
pub trait Occluder: Send + Sync {
    fn sample(&self, ws_p: DVec3, light_pos: DVec3, ray: &RayState) -> [f32; 3];
    fn name(&self) -> &'static str;
}

/// No shadows (PVR `NullOccluder`).
pub struct NullOccluder;

impl Occluder for NullOccluder {
    fn sample(&self, _: DVec3, _: DVec3, _: &RayState) -> [f32; 3] {
        [1.0; 3]
    }
    fn name(&self) -> &'static str {
        "NullOccluder"
    }
}

#[derive(Clone)]
pub struct Light {
    pub kind: &'static str,
    pub position: DVec3,
    /// Stored intensity: the user's colour ×4π (`c / k_isotropic`).
    pub intensity: [f32; 3],
    pub falloff: bool,
    pub occluder: Arc<dyn Occluder>,
}

impl Light {
    /// Unshadowed radiance arriving at `ws_p` (PVR `LightSample`).
    #[inline]
    pub fn sample(&self, ws_p: DVec3) -> [f32; 3] {
        let f = if self.falloff {
            let d2 = (ws_p - self.position).length_squared();
            if d2 < 1.0 {
                (1.0 / d2).powf(0.25) as f32
            } else {
                (1.0 / d2) as f32
            }
        } else {
            1.0
        };
        [self.intensity[0] * f, self.intensity[1] * f, self.intensity[2] * f]
    }

    pub fn with_occluder(&self, occluder: Arc<dyn Occluder>) -> Light {
        Light { occluder, ..self.clone() }
    }

    pub fn info(&self) -> Vec<String> {
        let c = self.intensity.map(|x| (x * K_ISOTROPIC) as f64);
        vec![format!("i ({} {} {})", fmt_g(c[0]), fmt_g(c[1]), fmt_g(c[2])), format!("o {}", self.occluder.name())]
    }
}

pub struct LightValue(pub Arc<Light>);

impl Data for LightValue {
    fn summary(&self) -> String {
        format!(
            "{} at {}, occluder {}",
            self.0.kind,
            crate::model::modeler::fmt_v3(self.0.position),
            self.0.occluder.name()
        )
    }
    fn size_bytes(&self) -> usize {
        128
    }
}

pub fn light_value(l: Light) -> Value {
    Arc::new(LightValue(Arc::new(l)))
}

pub struct PointLightNode;

impl NodeType for PointLightNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "PointLight",
            doc: "An omnidirectional light at a point (PVR 14.2). Unshadowed until passed through an occluder.",
            version: 1,
            inputs: vec![],
            output: "Light",
            params: vec![
                ParamSpec::new("position", ParamKind::Vec3, json!([0.0, 0.0, 0.0]), "world-space position"),
                ParamSpec::new(
                    "intensity",
                    ParamKind::Color,
                    json!([1.0, 1.0, 1.0]),
                    "intensity (stored ×4π, PVR's convention)",
                ),
                ParamSpec::new(
                    "falloff",
                    ParamKind::Bool,
                    json!(false),
                    "inverse-square falloff (soft inside distance 1)",
                ),
            ],
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let p = ctx.params;
        let c = p.vec3("intensity");
        Ok(light_value(Light {
            kind: "PointLight",
            position: DVec3::from_array(p.vec3("position")),
            intensity: [c[0] as f32 / K_ISOTROPIC, c[1] as f32 / K_ISOTROPIC, c[2] as f32 / K_ISOTROPIC],
            falloff: p.bool("falloff"),
            occluder: Arc::new(NullOccluder),
        }))
    }
}

/// Reads the `light` input of an occluder node.
pub fn input_light(ctx: &ComputeCtx) -> Result<Arc<Light>, NodeError> {
    Ok(ctx.input::<LightValue>("light")?.0.clone())
}

pub fn light_port() -> PortSpec {
    PortSpec::one("light", "Light", "the light to shadow")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn light(falloff: bool) -> Light {
        Light {
            kind: "PointLight",
            position: DVec3::ZERO,
            intensity: [2.0; 3],
            falloff,
            occluder: Arc::new(NullOccluder),
        }
    }

    #[test]
    fn falloff_is_a_real_switch() {
        assert_eq!(light(false).sample(DVec3::new(4.0, 0.0, 0.0)), [2.0; 3]);
        assert_eq!(light(true).sample(DVec3::new(4.0, 0.0, 0.0)), [2.0 / 16.0; 3]);
    }

    #[test]
    fn intensity_is_stored_times_four_pi_and_printed_back() {
        let s = 1.5f32 / K_ISOTROPIC;
        assert!((s - 1.5 * 4.0 * std::f32::consts::PI).abs() < 1e-4);
        let l = Light { intensity: [s; 3], ..light(false) };
        assert_eq!(l.info()[0], "i (1.5 1.5 1.5)");
    }
}
