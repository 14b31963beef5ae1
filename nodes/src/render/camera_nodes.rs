//! `PerspectiveCamera` and `SphericalCamera` nodes (PVR 11.4–11.5).
//!
//! | param | type | default | meaning |
//! |---|---|---|---|
//! | `position` | vec3 or curve | 0 | world position over the shutter |
//! | `rotation` | vec3 or curve | 0 | Euler XYZ, degrees (PVR's orientation quaternion, slerped) |
//! | `fov` | float or curve | 45 | vertical field of view, degrees (perspective; PVR reads it at t = 0) |
//! | `clip` | [near, far] | [1, 100] | clip planes (perspective; they shape the projection, not the march) |
//! | `resolution` | [w, h] | [640, 480] | raster size |
//! | `time_samples` | int | 2 | transform samples over the shutter |

use std::sync::Arc;

use glam::{DQuat, DVec3};
use pvr_engine::{
    ComputeCtx, Data, Decoder, Encoder, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, Params, Value,
};
use serde_json::{json, Value as J};

use super::camera::{euler_xyz, Camera, Curve, Projection};

pub struct CameraValue {
    pub camera: Camera,
}

impl Data for CameraValue {
    fn summary(&self) -> String {
        self.camera.describe()
    }
    fn size_bytes(&self) -> usize {
        1024
    }
    fn encode(&self, enc: &mut Encoder) -> bool {
        encode_camera(&self.camera, enc);
        true
    }
}

pub fn encode_camera(c: &Camera, enc: &mut Encoder) {
    match c.projection {
        Projection::Perspective { fov_degrees, near, far } => {
            enc.u8(0);
            enc.f64s(&[fov_degrees, near, far]);
        }
        Projection::Spherical => enc.u8(1),
    }
    enc.u32(c.position.samples.len() as u32);
    for (t, p) in &c.position.samples {
        enc.f64s(&[*t, p.x, p.y, p.z]);
    }
    enc.u32(c.orientation.samples.len() as u32);
    for (t, q) in &c.orientation.samples {
        enc.f64s(&[*t, q.x, q.y, q.z, q.w]);
    }
    enc.u64(c.resolution[0] as u64);
    enc.u64(c.resolution[1] as u64);
    enc.u64(c.time_samples as u64);
}

pub fn decode_camera(dec: &mut Decoder) -> Result<Camera, String> {
    let projection = match dec.u8()? {
        0 => {
            let [fov_degrees, near, far] = dec.f64s::<3>()?;
            Projection::Perspective { fov_degrees, near, far }
        }
        1 => Projection::Spherical,
        k => return Err(format!("unknown projection {k}")),
    };
    let n = dec.u32()? as usize;
    let mut position = Vec::with_capacity(n.min(1024));
    for _ in 0..n {
        let [t, x, y, z] = dec.f64s::<4>()?;
        position.push((t, DVec3::new(x, y, z)));
    }
    let n = dec.u32()? as usize;
    let mut orientation = Vec::with_capacity(n.min(1024));
    for _ in 0..n {
        let [t, x, y, z, w] = dec.f64s::<5>()?;
        orientation.push((t, DQuat::from_xyzw(x, y, z, w)));
    }
    if position.is_empty() || orientation.is_empty() {
        return Err("camera without samples".into());
    }
    let res = [dec.u64()? as usize, dec.u64()? as usize];
    let ts = dec.u64()? as usize;
    Ok(Camera::new(projection, Curve { samples: position }, Curve { samples: orientation }, res, ts))
}

fn vec3_curve(p: &Params, name: &str) -> Curve<DVec3> {
    let s: Vec<(f64, DVec3)> =
        p.curve(name).into_iter().map(|(t, v)| (t, DVec3::from_array(pvr_engine::param::json_vec3(&v)))).collect();
    if s.is_empty() {
        Curve::constant(DVec3::ZERO)
    } else {
        Curve { samples: s }
    }
}

fn rotation_curve(p: &Params) -> Curve<DQuat> {
    let s: Vec<(f64, DQuat)> = vec3_curve(p, "rotation")
        .samples
        .into_iter()
        .map(|(t, r)| (t, euler_xyz(r * (std::f64::consts::PI / 180.0))))
        .collect();
    Curve { samples: s }
}

fn common_params() -> Vec<ParamSpec> {
    let anim = |k| ParamKind::Animated(Box::new(k));
    vec![
        ParamSpec::new(
            "position",
            anim(ParamKind::Vec3),
            json!([0.0, 0.0, 0.0]),
            "world position (constant or curve over the shutter)",
        ),
        ParamSpec::new(
            "rotation",
            anim(ParamKind::Vec3),
            json!([0.0, 0.0, 0.0]),
            "Euler XYZ rotation in degrees (constant or curve)",
        ),
        ParamSpec::new("resolution", ParamKind::Int2 { min: 1, max: 1 << 16 }, json!([640, 480]), "raster size [w, h]"),
        ParamSpec::new(
            "time_samples",
            ParamKind::Int { min: 1, max: 64 },
            json!(2),
            "transform samples over the shutter",
        ),
    ]
}

fn build(p: &Params, projection: Projection) -> Camera {
    let r = p.int2("resolution");
    Camera::new(
        projection,
        vec3_curve(p, "position"),
        rotation_curve(p),
        [r[0] as usize, r[1] as usize],
        p.i64("time_samples") as usize,
    )
}

fn validate_clip(v: &J) -> Result<J, Vec<(String, String)>> {
    let a: Option<Vec<f64>> = v.as_array().filter(|a| a.len() == 2).and_then(|a| a.iter().map(J::as_f64).collect());
    match a {
        Some(c) if c[0] > 0.0 && c[1] > c[0] && c[1].is_finite() => Ok(json!(c)),
        _ => Err(vec![(String::new(), "expected [near, far] with 0 < near < far".into())]),
    }
}

pub struct PerspectiveCameraNode;

impl NodeType for PerspectiveCameraNode {
    fn decl(&self) -> NodeDecl {
        let mut params = common_params();
        params.insert(
            2,
            ParamSpec::new(
                "fov",
                ParamKind::Animated(Box::new(ParamKind::Float { min: 1e-3, max: 179.999 })),
                json!(45.0),
                "vertical field of view, degrees",
            ),
        );
        params.insert(
            3,
            ParamSpec::new(
                "clip",
                ParamKind::Json { validator: validate_clip, schema: "[near, far]" },
                json!([1.0, 100.0]),
                "clip planes [near, far]",
            ),
        );
        NodeDecl {
            type_name: "PerspectiveCamera",
            doc: "A pinhole camera; unrotated it looks down world -Z (PVR 11.4).",
            version: 1,
            inputs: vec![],
            output: "Camera",
            params,
            disk_cache: true,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let p = ctx.params;
        let fov = p.curve("fov").first().and_then(|(_, v)| v.as_f64()).unwrap_or(45.0);
        let clip: Vec<f64> = p
            .get("clip")
            .and_then(J::as_array)
            .map(|a| a.iter().filter_map(J::as_f64).collect())
            .unwrap_or_else(|| vec![1.0, 100.0]);
        let camera = build(p, Projection::Perspective { fov_degrees: fov, near: clip[0], far: clip[1] });
        Ok(Arc::new(CameraValue { camera }))
    }

    fn decode(&self, dec: &mut Decoder) -> Result<Value, String> {
        Ok(Arc::new(CameraValue { camera: decode_camera(dec)? }))
    }
}

pub struct SphericalCameraNode;

impl NodeType for SphericalCameraNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "SphericalCamera",
            doc: "A latitude/longitude camera seeing all directions; screen z is distance (PVR 11.5).",
            version: 1,
            inputs: vec![],
            output: "Camera",
            params: common_params(),
            disk_cache: true,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        Ok(Arc::new(CameraValue { camera: build(ctx.params, Projection::Spherical) }))
    }

    fn decode(&self, dec: &mut Decoder) -> Result<Value, String> {
        Ok(Arc::new(CameraValue { camera: decode_camera(dec)? }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_encoding_round_trips() {
        let c = Camera::new(
            Projection::Perspective { fov_degrees: 30.0, near: 0.1, far: 10.0 },
            Curve { samples: vec![(0.0, DVec3::ZERO), (1.0, DVec3::X)] },
            Curve::constant(euler_xyz(DVec3::new(0.1, 0.2, 0.3))),
            [64, 48],
            3,
        );
        let mut e = Encoder::standalone();
        encode_camera(&c, &mut e);
        let b = e.into_bytes();
        assert_eq!(decode_camera(&mut Decoder::new(&b, vec![])).unwrap(), c);
    }
}
