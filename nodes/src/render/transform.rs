//! Object transforms (SPEC §2): `{"translate", "rotate" (Euler XYZ degrees) or
//! "rotate_radians", "scale" (number or vector)}` with PVR's `trsTransform` convention
//! (the unit cube is centred on the origin, scaled, rotated X then Y then Z, then
//! translated), or `{"matrix": 4×4 rows}` in PVR's row-vector convention; either may be
//! a `{"curve": [[t, transform], ...]}` over the shutter.

use glam::{DMat4, DVec3};
use serde_json::{json, Value as J};

use super::camera::euler_xyz;

fn vec3(v: &J) -> Option<[f64; 3]> {
    let a = v.as_array().filter(|a| a.len() == 3)?;
    let out: Option<Vec<f64>> = a.iter().map(|x| x.as_f64().filter(|f| f.is_finite())).collect();
    out.map(|o| [o[0], o[1], o[2]])
}

fn one(v: &J) -> Result<J, String> {
    let obj = v.as_object().ok_or("expected {\"translate\", \"rotate\", \"scale\"} or {\"matrix\": [[...] x4]}")?;
    if let Some(m) = obj.get("matrix") {
        if obj.len() != 1 {
            return Err("\"matrix\" cannot be combined with translate/rotate/scale".into());
        }
        let rows = m.as_array().filter(|r| r.len() == 4).ok_or("matrix must have 4 rows")?;
        let mut out = Vec::new();
        for r in rows {
            let r: Option<Vec<f64>> = r
                .as_array()
                .filter(|r| r.len() == 4)
                .and_then(|r| r.iter().map(|x| x.as_f64().filter(|f| f.is_finite())).collect());
            out.push(r.ok_or("each matrix row has 4 finite numbers")?);
        }
        return Ok(json!({ "matrix": out }));
    }
    for k in obj.keys() {
        if !["translate", "rotate", "rotate_radians", "scale"].contains(&k.as_str()) {
            return Err(format!("unknown transform key '{k}' (translate, rotate, rotate_radians, scale, matrix)"));
        }
    }
    if obj.contains_key("rotate") && obj.contains_key("rotate_radians") {
        return Err("give rotate (degrees) or rotate_radians, not both".into());
    }
    let get = |k: &str, d: [f64; 3]| -> Result<[f64; 3], String> {
        match obj.get(k) {
            None => Ok(d),
            Some(J::Number(n)) if k == "scale" => n.as_f64().map(|s| [s; 3]).ok_or("bad scale".into()),
            Some(v) => vec3(v).ok_or(format!("{k} must be [x, y, z] of finite numbers")),
        }
    };
    let rot = match obj.get("rotate_radians") {
        Some(_) => get("rotate_radians", [0.0; 3])?,
        None => get("rotate", [0.0; 3])?.map(f64::to_radians),
    };
    Ok(json!({"translate": get("translate", [0.0; 3])?, "rotate_radians": rot, "scale": get("scale", [1.0; 3])?}))
}

/// Validator: a transform or a curve of transforms.
pub fn validate_transform(v: &J) -> Result<J, Vec<(String, String)>> {
    if let Some(c) = v.get("curve") {
        let samples = c
            .as_array()
            .filter(|s| !s.is_empty())
            .ok_or_else(|| vec![(".curve".to_string(), "expected [[t, transform], ...]".to_string())])?;
        let mut out = Vec::new();
        let mut last = f64::NEG_INFINITY;
        for (i, s) in samples.iter().enumerate() {
            let pair = s
                .as_array()
                .filter(|p| p.len() == 2)
                .ok_or_else(|| vec![(format!(".curve[{i}]"), "expected [t, transform]".to_string())])?;
            let t = pair[0]
                .as_f64()
                .filter(|t| (0.0..=1.0).contains(t) && *t > last)
                .ok_or_else(|| vec![(format!(".curve[{i}][0]"), "times increase within [0, 1]".to_string())])?;
            last = t;
            out.push(json!([t, one(&pair[1]).map_err(|m| vec![(format!(".curve[{i}][1]"), m)])?]));
        }
        return Ok(json!({ "curve": out }));
    }
    one(v).map_err(|m| vec![(String::new(), m)])
}

/// The local→world matrix of one normalised transform.
pub fn matrix(v: &J) -> DMat4 {
    if let Some(m) = v.get("matrix").and_then(J::as_array) {
        let mut rows = [[0.0; 4]; 4];
        for (r, row) in rows.iter_mut().zip(m) {
            for (c, x) in r.iter_mut().zip(row.as_array().into_iter().flatten()) {
                *c = x.as_f64().unwrap_or(0.0);
            }
        }
        // Row-vector rows become glam's columns.
        return DMat4::from_cols_array_2d(&rows);
    }
    let g = |k: &str| DVec3::from_array(vec3(&v[k]).unwrap_or([0.0; 3]));
    DMat4::from_translation(g("translate"))
        * DMat4::from_quat(euler_xyz(g("rotate_radians")))
        * DMat4::from_scale(g("scale"))
        * DMat4::from_translation(DVec3::splat(-0.5))
}

/// (time, local→world) samples of a normalised transform or curve.
pub fn samples(v: &J) -> Vec<(f64, DMat4)> {
    match v.get("curve").and_then(J::as_array) {
        Some(s) => s.iter().filter_map(|p| Some((p.get(0)?.as_f64()?, matrix(p.get(1)?)))).collect(),
        None => vec![(0.0, matrix(v))],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trs_centres_the_unit_cube_first() {
        let t = validate_transform(&json!({"translate": [1, 2, 3], "scale": 2})).unwrap();
        let m = matrix(&t);
        assert_eq!(m.transform_point3(DVec3::splat(0.5)), DVec3::new(1.0, 2.0, 3.0));
        assert_eq!(m.transform_point3(DVec3::ONE), DVec3::new(2.0, 3.0, 4.0));
        let r = matrix(&validate_transform(&json!({"rotate": [0, 0, 90]})).unwrap());
        assert!((r.transform_point3(DVec3::new(1.0, 0.5, 0.5)) - DVec3::new(0.0, 0.5, 0.0)).length() < 1e-12);
        assert!(validate_transform(&json!({"rotate": [0, 0, 90], "rotate_radians": [0, 0, 1]})).is_err());
    }

    #[test]
    fn matrices_are_row_vector_rows() {
        let m = matrix(
            &validate_transform(&json!({"matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [5, 6, 7, 1]]})).unwrap(),
        );
        assert_eq!(m.transform_point3(DVec3::ZERO), DVec3::new(5.0, 6.0, 7.0));
    }
}
