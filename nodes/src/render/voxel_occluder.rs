//! Voxelized occlusion (PVR 15.1, 15.3–15.5).
//!
//! * `VoxelOcclusion` (inputs light, volume, optional raymarcher; param `resolution` of the
//!   longest edge): a dense buffer over the volume's world bounds holding, at every voxel
//!   centre, the transmittance toward the light (`res_i = int(size_i / max size · res)`).
//!   Its output is a VoxelBuffer, cached on disk.
//! * `VoxelOccluder` (inputs light, occlusion): shadows the light by trilinear lookups;
//!   outside the buffer (PVR's continuous data window) transmittance is 1.
//! * `OtfVoxelOccluder` (inputs light, volume, optional raymarcher; param `resolution`):
//!   the same values, traced lazily the first time a lookup needs them. It computes
//!   exactly the voxels the interpolation reads, so it equals `VoxelOccluder`; PVR's
//!   version computes a neighbourhood offset by half a voxel and reads uninitialised
//!   neighbours (a bug not copied here).

use std::sync::{Arc, OnceLock};

use glam::DVec3;
use pvr_engine::{ComputeCtx, Data, Decoder, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, PortSpec, Value};
use rayon::prelude::*;
use serde_json::json;

use super::light::{input_light, light_port, light_value, Occluder};
use super::raymarcher::{input_raymarcher, Raymarcher, Scratch};
use super::volume::{RayState, Volume};
use super::voxel_volume::as_volume;
use crate::field::buffer::V3f;
use crate::field::interp::{in_bounds_res, linear, linear_by};
use crate::field::{Mapping, VoxelBuffer};

/// What both voxel occluders share: the volume, the buffer mapping and the tracer.
struct Tracer {
    volume: Arc<dyn Volume>,
    raymarcher: Raymarcher,
    light: Arc<super::light::Light>,
    mapping: Mapping,
}

impl Tracer {
    fn from_ctx(ctx: &ComputeCtx) -> Result<(Tracer, Arc<super::light::Light>), NodeError> {
        let light = input_light(ctx)?;
        let volume = ctx
            .values("volume")
            .first()
            .and_then(as_volume)
            .ok_or_else(|| NodeError::msg("input 'volume' is not a volume"))?;
        let b = volume.ws_bounds();
        if b.is_empty() {
            return Err(NodeError::msg("the volume has no bounds to voxelize (e.g. a FractalCloud)"));
        }
        let size = b.size();
        let res = ctx.params.i64("resolution") as f64;
        let r = [0, 1, 2].map(|a| ((size[a] / size.max_element() * res) as usize).max(1));
        ctx.detail("Building VoxelOccluder");
        ctx.detail(format!("  Resolution: ({} {} {})", r[0], r[1], r[2]));
        let tracer = Tracer {
            volume,
            raymarcher: input_raymarcher(ctx)?,
            light: light.clone(),
            mapping: Mapping::from_bounds(&b, r),
        };
        Ok((tracer, light))
    }

    /// Transmittance from voxel (i, j, k)'s centre to the light.
    fn trace(&self, i: usize, j: usize, k: usize, scratch: &mut Scratch) -> V3f {
        let p = self.mapping.voxel_to_world(DVec3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5));
        let Some(ray) = RayState::shadow(p, self.light.position_for(p), 0.0, 1) else { return [1.0; 3] };
        self.raymarcher.integrate(&ray, self.volume.as_ref(), &[], scratch).transmittance
    }
}

pub struct VoxelOcclusionNode;

fn occlusion_params() -> Vec<ParamSpec> {
    vec![ParamSpec::new("resolution", ParamKind::Int { min: 1, max: 4096 }, json!(64), "voxels along the longest edge")]
}

fn occlusion_inputs() -> Vec<PortSpec> {
    vec![
        light_port(),
        PortSpec::one("volume", "Volume", "the scene volume that casts shadows"),
        PortSpec::optional("raymarcher", "Raymarcher", "raymarcher for shadow rays (default: PVR's)"),
    ]
}

impl NodeType for VoxelOcclusionNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "VoxelOcclusion",
            doc: "Precomputes transmittance toward a light on a voxel grid over the volume (PVR 15.3). Disk-cached.",
            // 2: grey voxels kept one channel each (`VoxelBuffer::compact`).
            version: 2,
            inputs: occlusion_inputs(),
            output: "VoxelBuffer",
            params: occlusion_params(),
            disk_cache: true,
            sink: false,
            globals: &[],
        }
    }

    /// The occlusion buffer is the same for any intensity of its light.
    fn lighting_invariant(&self) -> bool {
        true
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let (tracer, _) = Tracer::from_ctx(ctx)?;
        let mut buf = VoxelBuffer::dense(tracer.mapping.clone());
        let r = buf.res();
        let done = std::sync::atomic::AtomicU64::new(0);
        let slabs = buf.slabs_mut((0, r[1] - 1), (0, r[2] - 1));
        let n = slabs.len() as u64;
        // One job per slice, so that an idle thread can take any of them (slices differ in work).
        slabs.into_par_iter().with_max_len(1).for_each(|mut slab| {
            if ctx.cancelled() {
                return;
            }
            let mut scratch = Scratch::default();
            let ((k0, k1), (j0, j1)) = (slab.k_range(), slab.j_range());
            for k in k0..=k1 {
                for j in j0..=j1 {
                    for i in 0..r[0] {
                        slab.add(i, j, k, tracer.trace(i, j, k, &mut scratch));
                    }
                }
            }
            ctx.progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1, n);
        });
        ctx.check_cancel()?;
        buf.compact();
        Ok(Arc::new(buf) as Arc<dyn Data>)
    }

    fn decode(&self, dec: &mut Decoder) -> Result<Value, String> {
        Ok(Arc::new(VoxelBuffer::decode_lazy(dec)?) as Arc<dyn Data>)
    }
}

struct BufferOccluder {
    buf: Arc<VoxelBuffer>,
}

impl Occluder for BufferOccluder {
    fn sample(&self, ws_p: DVec3, _light: DVec3, _ray: &RayState) -> [f32; 3] {
        let vs = self.buf.mapping.world_to_voxel(ws_p);
        if !in_bounds_res(self.buf.res(), vs) {
            return [1.0; 3];
        }
        linear(&self.buf, vs)
    }
    fn name(&self) -> &'static str {
        "VoxelOccluder"
    }
}

pub struct VoxelOccluderNode;

impl NodeType for VoxelOccluderNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "VoxelOccluder",
            doc: "Shadows a light with a precomputed VoxelOcclusion buffer (PVR 15.4).",
            version: 1,
            inputs: vec![light_port(), PortSpec::one("occlusion", "VoxelBuffer", "a VoxelOcclusion")],
            output: "Light",
            params: vec![],
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let light = input_light(ctx)?;
        let buf: Arc<VoxelBuffer> = ctx.input("occlusion")?;
        Ok(light_value(light.with_occluder(Arc::new(BufferOccluder { buf }))))
    }
}

struct OtfOccluder {
    tracer: Tracer,
    voxels: Vec<OnceLock<V3f>>,
}

impl Occluder for OtfOccluder {
    fn sample(&self, ws_p: DVec3, _light: DVec3, _ray: &RayState) -> [f32; 3] {
        let m = &self.tracer.mapping;
        let r = m.res;
        let vs = m.world_to_voxel(ws_p);
        if !in_bounds_res(r, vs) {
            return [1.0; 3];
        }
        linear_by(r, vs, |i, j, k| {
            *self.voxels[i + r[0] * (j + r[1] * k)]
                .get_or_init(|| Scratch::with_thread_local(|s| self.tracer.trace(i, j, k, s)))
        })
    }
    fn name(&self) -> &'static str {
        "OtfVoxelOccluder"
    }
}

pub struct OtfVoxelOccluderNode;

impl NodeType for OtfVoxelOccluderNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "OtfVoxelOccluder",
            doc: "Shadows a light with voxelized transmittance traced on first use (PVR 15.5).",
            version: 1,
            inputs: occlusion_inputs(),
            output: "Light",
            params: occlusion_params(),
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let (tracer, light) = Tracer::from_ctx(ctx)?;
        let n: usize = tracer.mapping.res.iter().product();
        let voxels = (0..n).map(|_| OnceLock::new()).collect();
        Ok(light_value(light.with_occluder(Arc::new(OtfOccluder { tracer, voxels }))))
    }
}
