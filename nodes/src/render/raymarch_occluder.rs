//! `RaymarchOccluder` (PVR 14.8.3): shadows by marching a transmittance-only ray from the
//! sample point to the light through the scene volume, every time.

use std::sync::Arc;

use glam::DVec3;
use pvr_engine::{ComputeCtx, NodeDecl, NodeError, NodeType, PortSpec, Value};

use super::light::{input_light, light_port, light_value, Occluder};
use super::raymarcher::{input_raymarcher, Raymarcher, Scratch};
use super::volume::{RayState, Volume};
use super::voxel_volume::as_volume;

pub struct RaymarchOccluder {
    pub volume: Arc<dyn Volume>,
    pub raymarcher: Raymarcher,
}

impl Occluder for RaymarchOccluder {
    fn sample(&self, ws_p: DVec3, light: DVec3, ray: &RayState) -> [f32; 3] {
        let Some(shadow) = RayState::shadow(ws_p, light, ray.time, ray.depth + 1) else { return [1.0; 3] };
        Scratch::with_thread_local(|s| self.raymarcher.integrate(&shadow, self.volume.as_ref(), &[], s).transmittance)
    }
    fn name(&self) -> &'static str {
        "RaymarchOccluder"
    }
}

pub struct RaymarchOccluderNode;

impl NodeType for RaymarchOccluderNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "RaymarchOccluder",
            doc: "Shadows a light by raymarching toward it from every sample (PVR 14.8.3).",
            version: 1,
            inputs: vec![
                light_port(),
                PortSpec::one("volume", "Volume", "the scene volume that casts shadows"),
                PortSpec::optional("raymarcher", "Raymarcher", "raymarcher for shadow rays (default: PVR's)"),
            ],
            output: "Light",
            params: vec![],
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let light = input_light(ctx)?;
        let volume = ctx
            .values("volume")
            .first()
            .and_then(as_volume)
            .ok_or_else(|| NodeError::msg("input 'volume' is not a volume"))?;
        Ok(light_value(light.with_occluder(Arc::new(RaymarchOccluder { volume, raymarcher: input_raymarcher(ctx)? }))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::light::{Light, LightValue};
    use crate::testing::eval_graph;
    use crate::util::rand::Rand48;
    use serde_json::json;

    /// A smooth puff (density 1 - |P|) in a dense buffer, lit by a spot light (whose camera
    /// renders the map) through three occluders: their transmittances agree.
    #[test]
    fn voxel_occluder_and_transmittance_map_agree_with_the_raymarch_occluder() {
        let g = json!({"format": "pvr-graph/1", "nodes": {
            "points": {"type": "Particles", "params": {"points": {"P": [[0, 0, 0]]}}},
            "puff": {"type": "PyroclasticPoint", "inputs": {"geometry": "points"}, "params": {"amplitude": 0.0, "pyroclastic": false}},
            "density": {"type": "Modeler", "inputs": {"primitives": ["puff"]}, "params": {"resolution": 64}},
            "volume": {"type": "VoxelVolume", "inputs": {"buffer": "density"}, "params": {"attributes": {"scattering": 0.8}}},
            "light": {"type": "SpotLight", "params": {"position": [0, 0, 8], "fov": 30.0, "resolution": [1024, 1024]}},
            "march": {"type": "RaymarchOccluder", "inputs": {"light": "light", "volume": "volume"}},
            "occ": {"type": "VoxelOcclusion", "inputs": {"light": "light", "volume": "volume"}, "params": {"resolution": 128}},
            "voxel": {"type": "VoxelOccluder", "inputs": {"light": "light", "occlusion": "occ"}},
            "map": {"type": "TransmittanceMap", "inputs": {"light": "light", "volume": "volume"}, "params": {"samples": 64}},
            "tmap": {"type": "TransmittanceMapOccluder", "inputs": {"light": "light", "map": "map"}}}});
        let v = eval_graph(g, &["march", "voxel", "tmap"]);
        let light = |i: usize| -> Arc<Light> { pvr_engine::downcast::<LightValue>(&v[i]).unwrap().0.clone() };
        let (march, voxel, tmap) = (light(0), light(1), light(2));
        let mut rng = Rand48::new(2);
        let ray = RayState::primary(DVec3::ZERO, DVec3::Z, 0.0);
        let (mut worst_v, mut worst_t) = (0f32, 0f32);
        for _ in 0..300 {
            let p = DVec3::new(rng.nextf_range(-0.9, 0.9), rng.nextf_range(-0.9, 0.9), rng.nextf_range(-0.9, 0.9));
            let pos = march.position;
            let r = march.occluder.sample(p, pos, &ray)[0];
            worst_v = worst_v.max((voxel.occluder.sample(p, pos, &ray)[0] - r).abs());
            worst_t = worst_t.max((tmap.occluder.sample(p, pos, &ray)[0] - r).abs());
        }
        eprintln!("max difference from the raymarch occluder: voxel {worst_v:.2e}, transmittance map {worst_t:.2e}");
        assert!(worst_v < 1e-2 && worst_t < 1e-2, "voxel {worst_v}, map {worst_t}");
    }
}
