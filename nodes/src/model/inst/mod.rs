//! Instantiation primitives (PVR chapter 8): they turn input geometry into point clouds
//! with PVR's exact random streams; the Modeler rasterizes those points with a default
//! `Point` into the same buffer.

pub mod columns;
pub mod line;
pub mod sphere;
pub mod surface;

use glam::DVec3;
use serde_json::json;

use std::sync::Arc;

use pvr_engine::{ComputeCtx, NodeDecl, NodeError, ParamKind, ParamSpec, Value};

use crate::geo::Geometry;
use crate::model::primitive::{Instancer, Primitive};

use crate::geo::attr::{AttrTable, AttrType};

pub(crate) const ANY: ParamKind = ParamKind::Float { min: f64::NEG_INFINITY, max: f64::INFINITY };

/// The noise params shared by the instancers (`*_scale` is a vector for Line and
/// Surface, a float for Sphere).
pub(crate) fn noise_params(vector_scale: bool) -> Vec<ParamSpec> {
    let scale = |name: &'static str, doc: &'static str| {
        if vector_scale {
            ParamSpec::new(name, ParamKind::Vec3, json!([1.0, 1.0, 1.0]), doc)
        } else {
            ParamSpec::new(name, ParamKind::Float { min: 1e-9, max: f64::INFINITY }, json!(1.0), doc)
        }
    };
    vec![
        ParamSpec::new("density_noise", ParamKind::Bool, json!(false), "modulate instance density with fBm"),
        scale("density_noise_scale", "density noise feature size"),
        ParamSpec::new(
            "density_noise_octaves",
            ParamKind::Float { min: 0.0, max: 64.0 },
            json!(8.0),
            "density fBm octaves",
        ),
        ParamSpec::new("density_noise_octave_gain", ANY, json!(0.5), "density fBm gain"),
        ParamSpec::new("density_noise_lacunarity", ANY, json!(1.92), "density fBm lacunarity"),
        ParamSpec::new("displacement_noise", ParamKind::Bool, json!(false), "displace instances with vector fBm"),
        scale("displacement_noise_scale", "displacement noise feature size"),
        ParamSpec::new(
            "displacement_noise_octaves",
            ParamKind::Float { min: 0.0, max: 64.0 },
            json!(8.0),
            "displacement fBm octaves",
        ),
        ParamSpec::new("displacement_noise_octave_gain", ANY, json!(0.5), "displacement fBm gain"),
        ParamSpec::new("displacement_noise_lacunarity", ANY, json!(1.92), "displacement fBm lacunarity"),
        ParamSpec::new("displacement_noise_amplitude", ANY, json!(1.0), "displacement amplitude"),
        ParamSpec::new("seed", ParamKind::Int { min: 0, max: u32::MAX as i64 }, json!(1), "random seed (Rand48)"),
        ParamSpec::new(
            "instance_radius",
            ParamKind::Float { min: 0.0, max: f64::INFINITY },
            json!(0.01),
            "radius of each instance point",
        ),
        ParamSpec::new(
            "num_points",
            ParamKind::Int { min: 0, max: 1 << 31 },
            json!(1000),
            "instances per input element",
        ),
    ]
}

/// The instancers' shared compute: warn about mistyped attributes on the points they
/// read (`points`), then wrap the geometry with the instancer for the Modeler.
pub(crate) fn instancer_primitive(
    ctx: &ComputeCtx,
    decl: NodeDecl,
    points: impl Fn(&Geometry) -> Option<&AttrTable>,
    instancer: Arc<dyn Instancer>,
) -> Result<Value, NodeError> {
    let geometry: Arc<Geometry> = ctx.input("geometry")?;
    if let Some(t) = points(&geometry) {
        attribute_type_warnings(t, &decl.params, decl.type_name).into_iter().for_each(|w| ctx.warn(w));
    }
    Ok(Arc::new(Primitive::instancer(geometry, instancer)))
}

/// The instancers read every per-point param from a same-named attribute of the param's
/// type (PVR's AttrVisitor); an attribute of another type is ignored, and said so here.
pub(crate) fn attribute_type_warnings(t: &AttrTable, params: &[ParamSpec], prim: &str) -> Vec<String> {
    let wanted = params.iter().filter_map(|p| match p.kind {
        ParamKind::Bool | ParamKind::Int { .. } => Some((p.name, AttrType::Int)),
        ParamKind::Float { .. } => Some((p.name, AttrType::Float)),
        ParamKind::Vec3 | ParamKind::Color => Some((p.name, AttrType::Vector)),
        _ => None,
    });
    std::iter::once(("P", AttrType::Vector))
        .chain(wanted)
        .filter_map(|(n, ty)| t.mismatch_warning(n, ty, prim))
        .collect()
}

pub(crate) fn to_d(v: [f32; 3]) -> DVec3 {
    DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)
}

pub(crate) fn f3(v: [f64; 3]) -> [f32; 3] {
    [v[0] as f32, v[1] as f32, v[2] as f32]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::particles::columns_to_table;

    #[test]
    fn attributes_of_another_type_than_the_param_are_reported() {
        let t = columns_to_table(
            &json!({"P": [[0, 0, 0]], "num_points": [2.5], "seed": [3], "density_noise_scale": [[1, 1, 1]]}),
        )
        .unwrap();
        let w = attribute_type_warnings(&t, &noise_params(false), "SphereInstancer");
        assert_eq!(w.len(), 2, "{w:?}");
        assert!(w[0].contains("'density_noise_scale' is vector") && w[1].contains("'num_points' is float[1]"), "{w:?}");
        assert!(attribute_type_warnings(&t, &noise_params(true), "LineInstancer").len() == 1);
    }
}
