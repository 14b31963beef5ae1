//! `Modeler` (PVR chapter 6): builds a voxel buffer around its primitives and rasterizes
//! them into it, in input order.
//!
//! | param | type | default | meaning |
//! |---|---|---|---|
//! | `resolution` | int or [x, y, z] | — | int: voxels along the longest edge (PVR `setResolution(res)`); list: exact |
//! | `voxel_size` | float | — | world-space voxel edge (PVR `setVoxelSize`); give this or `resolution` |
//! | `mapping` | `uniform` | uniform | buffer mapping |
//! | `structure` | `dense`\|`sparse` | dense | voxel storage |
//! | `block_size` | 8\|16\|32 | 16 | sparse block edge (blocks are allocated on first write) |
//! | `bounds` | [[x,y,z],[x,y,z]] | — | explicit world bounds instead of the primitives' |
//!
//! Reads `dt` (motion-blur smearing). Output is disk-cached.

use std::sync::Arc;

use glam::DVec3;
use pvr_engine::{
    CheckCtx, ComputeCtx, Data, Decoder, Diagnostic, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, Params,
    PortSpec, Value,
};
use serde_json::{json, Value as J};

use super::primitive::{Kind, Primitive, Rasterizer};
use crate::field::{Mapping, VoxelBuffer};
use crate::render::camera_nodes::CameraValue;
use crate::util::bbox::BBox;

pub struct ModelerNode;

fn validate_bounds(v: &J) -> Result<J, Vec<(String, String)>> {
    let err = |m: &str| Err(vec![(String::new(), m.to_string())]);
    let Some(a) = v.as_array().filter(|a| a.len() == 2) else {
        return err("expected [[min x, y, z], [max x, y, z]]");
    };
    let mut out = Vec::new();
    for (i, c) in a.iter().enumerate() {
        let p: Option<Vec<f64>> =
            c.as_array().filter(|c| c.len() == 3).and_then(|c| c.iter().map(|x| x.as_f64()).collect());
        match p {
            Some(p) if p.iter().all(|x| x.is_finite()) => out.push(p),
            _ => return Err(vec![(format!("[{i}]"), "expected [x, y, z] of finite numbers".into())]),
        }
    }
    if (0..3).any(|k| out[1][k] <= out[0][k]) {
        return err("max must exceed min on every axis");
    }
    Ok(json!(out))
}

impl NodeType for ModelerNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "Modeler",
            doc: "Rasterizes primitives into a voxel buffer fitted to their bounds (PVR 6).",
            // 2: grey dense voxels kept one channel each (`VoxelBuffer::compact`).
            version: 2,
            inputs: vec![
                PortSpec::list("primitives", "Primitive", "primitives, rasterized in order"),
                PortSpec::optional("camera", "Camera", "perspective camera (required for frustum mapping)"),
            ],
            output: "VoxelBuffer",
            params: vec![
                ParamSpec::optional(
                    "resolution",
                    ParamKind::IntOrVec3 { min: 1, max: 1 << 20 },
                    "voxels on the longest edge, or [x, y, z]",
                ),
                ParamSpec::optional(
                    "voxel_size",
                    ParamKind::Float { min: 1e-9, max: f64::INFINITY },
                    "world-space voxel size (instead of resolution)",
                ),
                ParamSpec::new("mapping", ParamKind::Enum(&["uniform", "frustum"]), json!("uniform"), "buffer mapping"),
                ParamSpec::new("structure", ParamKind::Enum(&["dense", "sparse"]), json!("dense"), "voxel storage"),
                ParamSpec::new(
                    "block_size",
                    ParamKind::Int { min: 8, max: 32 },
                    json!(16),
                    "sparse block edge: 8, 16 or 32 voxels",
                ),
                ParamSpec::optional(
                    "bounds",
                    ParamKind::Json { validator: validate_bounds, schema: "[[x, y, z], [x, y, z]]" },
                    "explicit world-space bounds",
                ),
            ],
            disk_cache: true,
            sink: false,
            globals: &["dt"],
        }
    }

    fn check(&self, p: &Params, ctx: &CheckCtx) -> Vec<Diagnostic> {
        let mut errs = Vec::new();
        let (res, vsize) = (p.get("resolution").is_some(), p.get("voxel_size").is_some());
        if res == vsize {
            let m = if res { "give either resolution or voxel_size, not both" } else { "set resolution or voxel_size" };
            errs.push(ctx.error("resolution", m));
        }
        errs.extend(crate::field::buffer::check_block_size(p, ctx));
        let sparse = p.str("structure") == "sparse";
        if let (Some(J::Array(_)), false) = (p.get("resolution"), sparse) {
            let r = p.ivec3("resolution").map(|x| x as usize);
            let bytes = VoxelBuffer::dense_bytes(r);
            if bytes > ctx.memory_limit as u128 {
                errs.push(ctx.error("resolution", memory_message(r, bytes, ctx.memory_limit)));
            }
        }
        errs
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let prims: Vec<Arc<Primitive>> = ctx.list("primitives")?;
        let dt = ctx.globals.dt();
        let bounds = match ctx.params.get("bounds") {
            Some(b) => {
                let c = |i: usize| DVec3::from_array(pvr_engine::param::json_vec3(&b[i]));
                BBox { min: c(0), max: c(1) }
            }
            None => {
                let mut b = BBox::EMPTY;
                for p in &prims {
                    b.union(&p.ws_bounds(dt));
                }
                b
            }
        };
        if bounds.is_empty() {
            return Err(NodeError::msg("the primitives have empty bounds: nothing to model"));
        }
        ctx.detail(format!("Updated bounds to: ({}, {})", fmt_v3(bounds.min), fmt_v3(bounds.max)));
        let sparse = ctx.params.str("structure") == "sparse";
        let block_size = ctx.params.i64("block_size") as usize;
        if sparse {
            ctx.detail("Creating sparse buffer");
            ctx.detail(format!("  Setting block size to {block_size}"));
        } else {
            ctx.detail("Creating dense buffer");
        }
        let mapping = build_mapping(ctx, &bounds)?;
        let res = resolution(ctx.params, &mapping);
        let bytes = VoxelBuffer::dense_bytes(res);
        if !sparse && bytes > ctx.memory_limit as u128 {
            return Err(NodeError::Param {
                path: format!("nodes.{}.params.resolution", ctx.node_id),
                message: memory_message(res, bytes, ctx.memory_limit),
            });
        }
        ctx.detail(format!("Setting voxel buffer resolution to: ({} {} {})", res[0], res[1], res[2]));
        let mapping = mapping.with_res(res);
        let mut buf = if sparse { VoxelBuffer::sparse(mapping, block_size) } else { VoxelBuffer::dense(mapping) };
        for p in &prims {
            match &p.kind {
                Kind::Raster(r) => {
                    ctx.detail(r.describe(&p.geometry));
                    r.rasterize(&p.geometry, &mut buf, dt, ctx)?;
                }
                Kind::Instancer(inst) => {
                    // PVR: the instances go through a Point primitive with no params,
                    // into the same buffer.
                    ctx.detail(inst.describe(&p.geometry));
                    let (count, chunks) = inst.instantiate_chunks(&p.geometry, ctx)?;
                    ctx.detail(format!("  Output: {count} points"));
                    let point = super::point::Point::default();
                    ctx.detail(super::point::Point::describe_count(count));
                    for chunk in chunks {
                        point.rasterize(&chunk?, &mut buf, dt, ctx)?;
                    }
                }
            }
        }
        ctx.detail(format!("Voxel buffer memory use: {}MB", buf.memory_mb()));
        buf.compact();
        if buf.is_grey() {
            ctx.detail(format!("Grey voxels kept one channel each: {}MB", buf.memory_mb()));
        }
        Ok(Arc::new(buf) as Arc<dyn Data>)
    }

    fn decode(&self, dec: &mut Decoder) -> Result<Value, String> {
        Ok(Arc::new(VoxelBuffer::decode_lazy(dec)?) as Arc<dyn Data>)
    }
}

fn memory_message(res: [usize; 3], bytes: u128, limit: u64) -> String {
    format!(
        "a {}x{}x{} buffer needs {}, more than --memory-limit {}; lower the resolution or raise the limit",
        res[0],
        res[1],
        res[2],
        megabytes(bytes as f64),
        megabytes(limit as f64)
    )
}

/// `96.0 MB`; under 0.1 MB, in bytes (a limit of `1K` is not `0.0 MB`).
fn megabytes(bytes: f64) -> String {
    if bytes < 1e5 {
        format!("{bytes} bytes")
    } else {
        format!("{:.1} MB", bytes / 1e6)
    }
}

/// Imath-style vector print, `(-2.99219 -2.99219 -2.99219)`.
pub fn fmt_v3(v: DVec3) -> String {
    format!("({} {} {})", fmt_g(v.x), fmt_g(v.y), fmt_g(v.z))
}

/// `%g` with 6 significant digits, as iostream prints doubles.
pub fn fmt_g(x: f64) -> String {
    if x == 0.0 {
        return "0".into();
    }
    let exp = x.abs().log10().floor() as i32;
    if !(-5..6).contains(&exp) {
        let s = format!("{:.5e}", x);
        return s;
    }
    let decimals = (5 - exp).max(0) as usize;
    let s = format!("{:.*}", decimals, x);
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// The uniform mapping over the bounds, or a frustum fitted to them (PVR
/// `setupUniformMapping`, `setupFrustumMapping`), at a placeholder resolution.
fn build_mapping(ctx: &ComputeCtx, bounds: &BBox) -> Result<Mapping, NodeError> {
    if ctx.params.str("mapping") != "frustum" {
        ctx.detail("Using uniform/matrix mapping");
        return Ok(Mapping::from_bounds(bounds, [1, 1, 1]));
    }
    let param_err =
        |m: &str| NodeError::Param { path: format!("nodes.{}.inputs.camera", ctx.node_id), message: m.to_string() };
    let cam =
        ctx.input_opt::<CameraValue>("camera")?.ok_or_else(|| param_err("frustum mapping needs a camera input"))?;
    let cam = &cam.camera;
    if !cam.clips_behind() {
        return Err(param_err("frustum mapping needs a PerspectiveCamera"));
    }
    // Near and far: camera-space depth range of the bounds' corners, clamped at 0.
    let (mut near, mut far) = (f64::MAX, 0.0f64);
    for c in bounds.corners() {
        let z = cam.world_to_camera(c, 0.0).z;
        near = near.min(z);
        far = far.max(z);
    }
    let (near, far) = (near.max(0.0), far.max(0.0));
    if near <= 0.0 || far <= near {
        return Err(param_err(
            "the primitives' bounds reach behind the frustum camera; a frustum buffer must lie in front of it",
        ));
    }
    let fitted = cam.with_clip(near, far);
    ctx.detail("Using frustum mapping");
    Ok(Mapping::frustum(&fitted.screen_to_world_matrices(), fitted.camera_to_world_matrices(), near, far, [1, 1, 1]))
}

/// PVR `setResolution` / `setVoxelSize`: edge lengths between face centres; an int
/// resolution sets the voxel size from the longest edge (x and y only for frustum
/// mappings), then `floor(edge / size)` per axis.
fn resolution(p: &Params, m: &Mapping) -> [usize; 3] {
    let edges = m.edge_lengths();
    let from_size = |s: f64| [0, 1, 2].map(|a| ((edges[a] / s).floor() as usize).max(1));
    match p.get("resolution") {
        Some(J::Array(_)) => p.ivec3("resolution").map(|x| x as usize),
        Some(_) => {
            let r = p.ivec3("resolution")[0] as f64;
            let axes = if m.is_frustum() { 2 } else { 3 };
            from_size((0..axes).map(|a| edges[a] / r).fold(0.0, f64::max))
        }
        None => from_size(p.f64("voxel_size")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn int_resolution_fits_the_longest_edge() {
        let mut m = serde_json::Map::new();
        m.insert("resolution".into(), json!(200));
        let p = Params::new(m, ".".into());
        let b = BBox { min: DVec3::splat(-2.9921875), max: DVec3::splat(2.9921875) };
        assert_eq!(resolution(&p, &Mapping::from_bounds(&b, [1, 1, 1])), [200, 200, 200]);
        let mut m = serde_json::Map::new();
        m.insert("resolution".into(), json!(100));
        let p = Params::new(m, ".".into());
        let b = BBox { min: DVec3::ZERO, max: DVec3::new(2.0, 1.0, 0.5) };
        assert_eq!(resolution(&p, &Mapping::from_bounds(&b, [1, 1, 1])), [100, 50, 25]);
    }

    #[test]
    fn vectors_print_like_imath() {
        assert_eq!(fmt_v3(DVec3::splat(-2.9921875)), "(-2.99219 -2.99219 -2.99219)");
        assert_eq!(fmt_g(0.5), "0.5");
        assert_eq!(fmt_g(200.0), "200");
    }
}

#[cfg(test)]
mod trivial_tests {
    use crate::field::VoxelBuffer;
    use crate::testing::eval_graph;
    use crate::util::reference::reference_or_skip;
    use serde_json::json;

    fn trivial(res: i64) -> std::sync::Arc<VoxelBuffer> {
        let g = json!({"format": "pvr-graph/1", "nodes": {
            "points": {"type": "Particles", "params": {"points": {"P": [[0, 0, 0]]}}},
            "puff": {"type": "PyroclasticPoint", "inputs": {"geometry": "points"}},
            "density": {"type": "Modeler", "inputs": {"primitives": ["puff"]}, "params": {"resolution": res}}}});
        pvr_engine::downcast::<VoxelBuffer>(&eval_graph(g, &["density"])[0]).unwrap()
    }

    #[test]
    fn centre_voxel_of_a_default_pyroclastic_point_is_full() {
        let b = trivial(20);
        assert_eq!(b.res(), [20, 20, 20]);
        assert_eq!(b.value(10, 10, 10), [1.0; 3]);
        assert_eq!(b.value(0, 0, 0), [0.0; 3]);
    }

    #[test]
    fn trivial_buffer_matches_original_pvr_voxels() {
        let Some(dir) = reference_or_skip("trivial_buffer_matches_original_pvr_voxels") else {
            return;
        };
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("values/voxel-values.json")).unwrap()).unwrap();
        let t = &v["trivial"];
        let b = trivial(200);
        for s in t["samples_i_j_k_value"].as_array().unwrap() {
            let s: Vec<f64> = s.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
            let got = b.value(s[0] as usize, s[1] as usize, s[2] as usize)[0] as f64;
            assert!((got - s[3]).abs() <= 1e-6 * s[3].abs().max(1e-3), "voxel {:?}: {got} vs {}", &s[..3], s[3]);
        }
        let (mut nonzero, mut sum) = (0u64, 0f64);
        b.for_each(|_, _, _, v| {
            nonzero += (v[0] != 0.0) as u64;
            sum += v[0] as f64;
        });
        assert_eq!(nonzero, t["nonzero_voxels"].as_u64().unwrap());
        assert!((sum - t["sum_of_values"].as_f64().unwrap()).abs() < 1e-3, "sum {sum}");
    }
}

#[cfg(test)]
mod frustum_tests {
    use crate::field::VoxelBuffer;
    use crate::testing::eval_graph;
    use crate::util::reference::reference_or_skip;
    use serde_json::json;

    /// rendering/phase_isotropic's buffer: the standard ¼ camera and a PyroclasticPoint.
    fn phase_isotropic(structure: &str) -> std::sync::Arc<VoxelBuffer> {
        let fov = (2.0 * ((389.0 * 24.0 / 512.0) / 2.0 / 45.0f64).atan()).to_degrees();
        let g = json!({"format": "pvr-graph/1", "nodes": {
            "points": {"type": "Particles", "params": {"points": {"P": [[0, 0, 0]]}}},
            "puff": {"type": "PyroclasticPoint", "inputs": {"geometry": "points"}, "params": {
                "radius": 1.0, "orientation": [0.0, 5f64.to_radians(), 5f64.to_radians()], "density": 5.0,
                "scale": 1.5, "octaves": 8.0, "octave_gain": 0.5, "lacunarity": 1.92, "amplitude": 1.0}},
            "camera": {"type": "PerspectiveCamera", "params": {"position": [0, 0, 10], "fov": fov, "clip": [0.1, 1.0], "resolution": [512, 389]}},
            "density": {"type": "Modeler", "inputs": {"primitives": ["puff"], "camera": "camera"},
                "params": {"mapping": "frustum", "structure": structure, "block_size": 16, "resolution": [512, 389, 50]}}}});
        pvr_engine::downcast::<VoxelBuffer>(&eval_graph(g, &["density"])[0]).unwrap()
    }

    #[test]
    fn frustum_buffer_matches_original_pvr_voxels() {
        let Some(dir) = reference_or_skip("frustum_buffer_matches_original_pvr_voxels") else { return };
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("values/voxel-values.json")).unwrap()).unwrap();
        let t = &v["phase_isotropic_dense"];
        let b = phase_isotropic("dense");
        let mut bad = Vec::new();
        for s in t["samples_i_j_k_value"].as_array().unwrap() {
            let s: Vec<f64> = s.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
            let got = b.value(s[0] as usize, s[1] as usize, s[2] as usize)[0] as f64;
            // 1e-6 of the density range (5): surface voxels amplify float32 rounding of the
            // noise through the pyroclastic threshold's steep slope.
            if (got - s[3]).abs() > 5e-6 {
                bad.push(format!("{:?}: {got} vs {}", &s[..3], s[3]));
            }
        }
        assert!(bad.is_empty(), "{} of 380 voxels differ, e.g. {:?}", bad.len(), &bad[..bad.len().min(5)]);
        let (mut nonzero, mut sum) = (0u64, 0f64);
        b.for_each(|_, _, _, v| {
            nonzero += (v[0] != 0.0) as u64;
            sum += v[0] as f64;
        });
        assert_eq!(nonzero, t["nonzero_voxels"].as_u64().unwrap());
        assert!((sum / t["sum_of_values"].as_f64().unwrap() - 1.0).abs() < 1e-6, "sum {sum}");
        // The sparse buffer of the scene holds the same values.
        let s = phase_isotropic("sparse");
        for k in (0..50).step_by(7) {
            for j in (0..389).step_by(13) {
                for i in (0..512).step_by(11) {
                    assert_eq!(s.value(i, j, k), b.value(i, j, k));
                }
            }
        }
    }
}
