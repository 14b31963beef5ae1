//! `Polygons` and `Meshes` nodes: geometry given inline in the graph file (SPEC §5).
//!
//! * `Polygons`: `points` (columns, as for Particles), `polygons` (a list of point-index
//!   lists), `closed` (one bool per polygon, default false), `poly_attrs` (columns, one row
//!   per polygon). Points are duplicated per polygon so each polygon's points are
//!   contiguous, as PVR's line primitives expect.
//! * `Meshes`: `meshes` (a list of `{"rows": R, "cols": C}`; each takes the next R·C
//!   points, row-major), `points`, `mesh_attrs`, `compute_derivatives` (adds `dPds`,
//!   `dPdt`).

use std::sync::Arc;

use pvr_engine::{ComputeCtx, Data, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, Params, Value};
use serde_json::{json, Value as J};

use super::attr::AttrTable;
use super::bgeo::closed_table;
use super::geometry::{Geometry, Mesh, Meshes, Poly, Polygons};
use super::particles::{columns_to_table, validate_columns};

fn columns_or_empty(v: Option<&J>) -> Result<AttrTable, Vec<(String, String)>> {
    match v {
        None => Ok(AttrTable::default()),
        Some(J::Object(m)) if m.is_empty() => Ok(AttrTable::default()),
        Some(v) => columns_to_table_any(v),
    }
}

/// Columns without the P requirement (per-polygon / per-mesh tables).
fn columns_to_table_any(v: &J) -> Result<AttrTable, Vec<(String, String)>> {
    let mut with_p = v.clone();
    let n = v
        .as_object()
        .and_then(|m| m.values().next())
        .and_then(|c| c.as_array().or_else(|| c.get("values").and_then(J::as_array)))
        .map_or(0, Vec::len);
    if let Some(m) = with_p.as_object_mut() {
        m.entry("P").or_insert_with(|| json!(vec![[0.0, 0.0, 0.0]; n]));
    }
    let mut t = columns_to_table(&with_p)?;
    t.attrs.retain(|(name, _)| name != "P" || v.get("P").is_some());
    Ok(t)
}

fn validate_index_lists(v: &J) -> Result<J, Vec<(String, String)>> {
    let lists =
        v.as_array().ok_or_else(|| vec![(String::new(), "expected a list of point-index lists".to_string())])?;
    for (i, l) in lists.iter().enumerate() {
        let ok = l.as_array().is_some_and(|a| !a.is_empty() && a.iter().all(|x| x.as_u64().is_some()));
        if !ok {
            return Err(vec![(format!("[{i}]"), "expected a non-empty list of point indices".into())]);
        }
    }
    Ok(v.clone())
}

fn validate_bools(v: &J) -> Result<J, Vec<(String, String)>> {
    let a = v.as_array().ok_or_else(|| vec![(String::new(), "expected a list of booleans".to_string())])?;
    let mut out = Vec::new();
    for (i, x) in a.iter().enumerate() {
        out.push(
            pvr_engine::param::normalize(&ParamKind::Bool, x).map_err(|e| vec![(format!("[{i}]"), e[0].1.clone())])?,
        );
    }
    Ok(J::Array(out))
}

fn validate_any_columns(v: &J) -> Result<J, Vec<(String, String)>> {
    columns_to_table_any(v)?;
    Ok(v.clone())
}

fn validate_meshes(v: &J) -> Result<J, Vec<(String, String)>> {
    let a = v
        .as_array()
        .ok_or_else(|| vec![(String::new(), "expected a list of {\"rows\": R, \"cols\": C}".to_string())])?;
    for (i, m) in a.iter().enumerate() {
        let dims = (m.get("rows").and_then(J::as_u64), m.get("cols").and_then(J::as_u64));
        if !matches!(dims, (Some(r), Some(c)) if r >= 1 && c >= 1) {
            return Err(vec![(format!("[{i}]"), "expected {\"rows\": R, \"cols\": C} with R, C ≥ 1".into())]);
        }
    }
    Ok(v.clone())
}

fn param_error(ctx: &ComputeCtx, param: &str, e: Vec<(String, String)>) -> NodeError {
    NodeError::Param { path: format!("nodes.{}.params.{param}{}", ctx.node_id, e[0].0), message: e[0].1.clone() }
}

/// Builds polygons from params (also used by the JSON geometry reader).
pub fn polygons_from(p: &J) -> Result<Polygons, (String, Vec<(String, String)>)> {
    let points = columns_to_table(p.get("points").unwrap_or(&J::Null)).map_err(|e| ("points".to_string(), e))?;
    let lists = p.get("polygons").and_then(J::as_array).cloned().unwrap_or_default();
    let closed: Vec<bool> = p
        .get("closed")
        .and_then(J::as_array)
        .map(|a| a.iter().map(|b| b.as_bool().unwrap_or(false)).collect())
        .unwrap_or_default();
    if !closed.is_empty() && closed.len() != lists.len() {
        return Err((
            "closed".into(),
            vec![(String::new(), format!("{} flags for {} polygons", closed.len(), lists.len()))],
        ));
    }
    let mut idx = Vec::new();
    let mut polys = Vec::new();
    for (i, l) in lists.iter().enumerate() {
        let l: Vec<usize> =
            l.as_array().map(|a| a.iter().filter_map(|x| x.as_u64()).map(|x| x as usize).collect()).unwrap_or_default();
        if let Some(bad) = l.iter().find(|&&x| x >= points.len) {
            return Err((
                "polygons".into(),
                vec![(format!("[{i}]"), format!("point {bad} does not exist ({} points)", points.len))],
            ));
        }
        polys.push(Poly { start: idx.len(), count: l.len(), closed: closed.get(i).copied().unwrap_or(false) });
        idx.extend(l);
    }
    let mut poly_attrs = columns_or_empty(p.get("poly_attrs")).map_err(|e| ("poly_attrs".to_string(), e))?;
    if !poly_attrs.attrs.is_empty() && poly_attrs.len != polys.len() {
        return Err((
            "poly_attrs".into(),
            vec![(String::new(), format!("{} rows for {} polygons", poly_attrs.len, polys.len()))],
        ));
    }
    let closed_col = closed_table(&polys);
    poly_attrs.len = polys.len();
    poly_attrs.attrs.extend(closed_col.attrs);
    Ok(Polygons { points: super::bgeo_select(&points, &idx), polys, poly_attrs })
}

pub fn meshes_from(p: &J) -> Result<Meshes, (String, Vec<(String, String)>)> {
    let points = columns_to_table(p.get("points").unwrap_or(&J::Null)).map_err(|e| ("points".to_string(), e))?;
    let mut meshes = Vec::new();
    let mut start = 0;
    for m in p.get("meshes").and_then(J::as_array).cloned().unwrap_or_default() {
        let (rows, cols) = (m["rows"].as_u64().unwrap_or(1) as usize, m["cols"].as_u64().unwrap_or(1) as usize);
        meshes.push(Mesh { start, rows, cols });
        start += rows * cols;
    }
    if start != points.len {
        return Err((
            "meshes".into(),
            vec![(String::new(), format!("the meshes use {start} points, but {} are given", points.len))],
        ));
    }
    let mut mesh_attrs = columns_or_empty(p.get("mesh_attrs")).map_err(|e| ("mesh_attrs".to_string(), e))?;
    if !mesh_attrs.attrs.is_empty() && mesh_attrs.len != meshes.len() {
        return Err((
            "mesh_attrs".into(),
            vec![(String::new(), format!("{} rows for {} meshes", mesh_attrs.len, meshes.len()))],
        ));
    }
    mesh_attrs.len = meshes.len();
    let mut m = Meshes { points, meshes, mesh_attrs };
    if p.get("compute_derivatives").and_then(J::as_bool).unwrap_or(false) {
        m.compute_derivatives();
    }
    Ok(m)
}

fn as_json(p: &Params) -> J {
    J::Object(p.values.clone())
}

pub struct PolygonsNode;

impl NodeType for PolygonsNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "Polygons",
            doc: "Polygons (open or closed point lists) given inline (PVR Geo::Polygons, 2.3).",
            version: 1,
            inputs: vec![],
            output: "Geometry",
            params: vec![
                ParamSpec::required(
                    "points",
                    ParamKind::Json { validator: validate_columns, schema: "{name: column}" },
                    "point attribute columns; P holds positions",
                ),
                ParamSpec::required(
                    "polygons",
                    ParamKind::Json { validator: validate_index_lists, schema: "[[point index, ...], ...]" },
                    "point indices of each polygon",
                ),
                ParamSpec::new(
                    "closed",
                    ParamKind::Json { validator: validate_bools, schema: "[bool, ...]" },
                    json!([]),
                    "closed flag per polygon (default open)",
                ),
                ParamSpec::new(
                    "poly_attrs",
                    ParamKind::Json { validator: validate_any_columns, schema: "{name: column}" },
                    json!({}),
                    "per-polygon attribute columns",
                ),
            ],
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }
    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let polys = polygons_from(&as_json(ctx.params)).map_err(|(p, e)| param_error(ctx, &p, e))?;
        Ok(Arc::new(Geometry { polygons: Some(polys), ..Default::default() }) as Arc<dyn Data>)
    }
}

pub struct MeshesNode;

impl NodeType for MeshesNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "Meshes",
            doc: "Row-major point grids given inline (PVR Geo::Meshes, 2.4).",
            version: 1,
            inputs: vec![],
            output: "Geometry",
            params: vec![
                ParamSpec::required(
                    "points",
                    ParamKind::Json { validator: validate_columns, schema: "{name: column}" },
                    "point attribute columns, mesh after mesh",
                ),
                ParamSpec::required(
                    "meshes",
                    ParamKind::Json { validator: validate_meshes, schema: "[{rows, cols}, ...]" },
                    "mesh sizes; each takes the next rows·cols points",
                ),
                ParamSpec::new(
                    "mesh_attrs",
                    ParamKind::Json { validator: validate_any_columns, schema: "{name: column}" },
                    json!({}),
                    "per-mesh attribute columns",
                ),
                ParamSpec::new(
                    "compute_derivatives",
                    ParamKind::Bool,
                    json!(false),
                    "add dPds and dPdt point attributes",
                ),
            ],
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }
    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let m = meshes_from(&as_json(ctx.params)).map_err(|(p, e)| param_error(ctx, &p, e))?;
        Ok(Arc::new(Geometry { meshes: Some(m), ..Default::default() }) as Arc<dyn Data>)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polygon_points_are_duplicated_per_polygon() {
        let p = polygons_from(&json!({"points": {"P": [[0, 0, 0], [1, 0, 0], [2, 0, 0]]}, "polygons": [[0, 1, 2], [2, 1]], "closed": [true, false]})).unwrap();
        assert_eq!(p.points.len, 5);
        assert_eq!(p.polys[1], Poly { start: 3, count: 2, closed: false });
        assert_eq!(p.points.vector("P").unwrap()[3], [2.0, 0.0, 0.0]);
        assert_eq!(p.poly_attrs.int("is_closed").unwrap(), &[1, 0]);
        assert!(polygons_from(&json!({"points": {"P": [[0, 0, 0]]}, "polygons": [[0, 3]]})).is_err());
    }

    #[test]
    fn meshes_take_consecutive_points() {
        let pts: Vec<[f64; 3]> = (0..10).map(|i| [i as f64, 0.0, 0.0]).collect();
        let m = meshes_from(&json!({"points": {"P": pts}, "meshes": [{"rows": 2, "cols": 2}, {"rows": 3, "cols": 2}], "compute_derivatives": true})).unwrap();
        assert_eq!(m.meshes[1], Mesh { start: 4, rows: 3, cols: 2 });
        assert!(m.points.vector("dPds").is_some());
        assert!(meshes_from(&json!({"points": {"P": pts}, "meshes": [{"rows": 2, "cols": 2}]})).is_err());
    }
}
