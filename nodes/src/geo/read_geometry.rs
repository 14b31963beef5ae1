//! `ReadGeometry` and `MergeGeometry`.
//!
//! `ReadGeometry` param `path`: classic Houdini binary geometry `.bgeo` (version 5, as
//! PVR's GPD reads it: particles, polygons, meshes, point attributes), its ASCII twin
//! `.geo` (particles and polygons; geo_ascii.rs), or pvr-graph's JSON
//! geometry (`.ply`: point clouds, see `ply.rs`; `.json`: `{"format": "pvr-geometry/1", "particles": {columns},
//! "polygons": {points, polygons, closed, poly_attrs}, "meshes": {points, meshes,
//! mesh_attrs, compute_derivatives}}`). Keyed by the file's bytes.
//!
//! `MergeGeometry` input `geometry` (list): particles, polygons and meshes appended in
//! order; attributes missing from one input read as zero.

use std::sync::Arc;

use pvr_engine::{ComputeCtx, Data, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, PortSpec, Value};
use serde_json::Value as J;

use super::attr::{AttrData, AttrTable};
use super::bgeo::read_bgeo;
use super::geo_ascii::read_geo_ascii;
use super::geometry::{Geometry, Meshes, Polygons};
use super::inline::{meshes_from, polygons_from};
use super::particles::columns_to_table;
use super::ply::read_ply;

pub fn read_json_geometry(text: &str) -> Result<Geometry, String> {
    let v: J = pvr_engine::strict_json::from_str(text)
        .map_err(|e| format!("line {}, column {}: {e}", e.line(), e.column()))?;
    match v.get("format").and_then(J::as_str) {
        Some("pvr-geometry/1") => {}
        other => return Err(format!("format {other:?}; expected \"pvr-geometry/1\"")),
    }
    let mut g = Geometry::default();
    if let Some(p) = v.get("particles") {
        g.particles = Some(columns_to_table(p).map_err(|e| format!("particles{}: {}", e[0].0, e[0].1))?);
    }
    if let Some(p) = v.get("polygons") {
        g.polygons = Some(polygons_from(p).map_err(|(k, e)| format!("polygons.{k}{}: {}", e[0].0, e[0].1))?);
    }
    if let Some(m) = v.get("meshes") {
        g.meshes = Some(meshes_from(m).map_err(|(k, e)| format!("meshes.{k}{}: {}", e[0].0, e[0].1))?);
    }
    Ok(g)
}

pub struct ReadGeometryNode;

impl NodeType for ReadGeometryNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "ReadGeometry",
            doc: "Reads Houdini .bgeo/.geo (classic version 5), PLY point clouds or pvr-graph JSON geometry (PVR Geometry::read).",
            version: 1,
            inputs: vec![],
            output: "Geometry",
            params: vec![ParamSpec::required(
                "path",
                ParamKind::InputPath,
                "geometry file (.bgeo, .geo, .ply or .json), relative to the graph file",
            )],
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let path = ctx.params.path("path");
        let bytes = std::fs::read(&path).map_err(|e| NodeError::msg(format!("cannot read {}: {e}", path.display())))?;
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_lowercase);
        let geo = match ext.as_deref() {
            Some("json") => read_json_geometry(&String::from_utf8_lossy(&bytes)),
            _ if bytes.starts_with(b"ply") => read_ply(&bytes).map(|r| {
                r.notes.into_iter().for_each(|n| ctx.detail(n));
                r.geometry
            }),
            _ if bytes.starts_with(b"Bgeo") => read_bgeo(&bytes).map_err(|e| e.to_string()),
            _ if bytes.starts_with(b"PGEOMETRY") => read_geo_ascii(&String::from_utf8_lossy(&bytes)),
            _ => {
                Err("unrecognised geometry: expected classic Houdini .bgeo/.geo (version 5), .ply or .json".to_string())
            }
        }
        .map_err(|m| NodeError::msg(format!("{}: {m}", path.display())))?;
        ctx.detail(format!(
            "Loaded file: {}",
            path.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default()
        ));
        Ok(Arc::new(geo) as Arc<dyn Data>)
    }
}

/// Appends table `b` to `a` (attributes missing on either side read as zero).
fn append(a: &mut AttrTable, b: &AttrTable) {
    let (na, nb) = (a.len, b.len);
    let mut names: Vec<String> = a.attrs.iter().map(|(n, _)| n.clone()).collect();
    for (n, _) in &b.attrs {
        if !names.contains(n) {
            names.push(n.clone());
        }
    }
    let mut out = Vec::new();
    for n in names {
        let (x, y) = (a.get(&n), b.get(&n));
        let Some(template) = x.or(y) else { continue }; // every name comes from a or b
        let pad = |t: &AttrData, rows: usize| -> AttrData {
            match t {
                AttrData::Int { size, .. } => AttrData::Int { size: *size, values: vec![0; rows * size] },
                AttrData::Float { size, .. } => AttrData::Float { size: *size, values: vec![0.0; rows * size] },
                AttrData::Vector(_) => AttrData::Vector(vec![[0.0; 3]; rows]),
                AttrData::Str { .. } => AttrData::Str { table: vec![String::new()], indices: vec![0; rows] },
            }
        };
        let (x, y) = (x.cloned().unwrap_or_else(|| pad(template, na)), y.cloned().unwrap_or_else(|| pad(template, nb)));
        let merged = match (x, y) {
            (AttrData::Int { size, mut values }, AttrData::Int { size: s2, values: v2 }) if size == s2 => {
                values.extend(v2);
                AttrData::Int { size, values }
            }
            (AttrData::Float { size, mut values }, AttrData::Float { size: s2, values: v2 }) if size == s2 => {
                values.extend(v2);
                AttrData::Float { size, values }
            }
            (AttrData::Vector(mut v), AttrData::Vector(v2)) => {
                v.extend(v2);
                AttrData::Vector(v)
            }
            (AttrData::Str { mut table, mut indices }, AttrData::Str { table: t2, indices: i2 }) => {
                for i in i2 {
                    let s = &t2[i as usize];
                    let idx = table.iter().position(|t| t == s).unwrap_or_else(|| {
                        table.push(s.clone());
                        table.len() - 1
                    });
                    indices.push(idx as i32);
                }
                AttrData::Str { table, indices }
            }
            (x, _) => {
                // Same name, different types: keep the first input's column, padded.
                let mut t = AttrTable { len: na, attrs: vec![(n.clone(), x)] };
                let p = AttrTable { len: nb, attrs: vec![(n.clone(), pad(template, nb))] };
                append(&mut t, &p);
                t.attrs.remove(0).1
            }
        };
        out.push((n, merged));
    }
    a.attrs = out;
    a.len = na + nb;
}

pub fn merge(inputs: &[Arc<Geometry>]) -> Geometry {
    let mut g = Geometry::default();
    for i in inputs {
        if let Some(p) = &i.particles {
            append(g.particles.get_or_insert_with(AttrTable::default), p);
        }
        if let Some(p) = &i.polygons {
            let dst = g.polygons.get_or_insert_with(Polygons::default);
            let offset = dst.points.len;
            append(&mut dst.points, &p.points);
            append(&mut dst.poly_attrs, &p.poly_attrs);
            dst.polys.extend(p.polys.iter().map(|q| super::geometry::Poly { start: q.start + offset, ..*q }));
        }
        if let Some(m) = &i.meshes {
            let dst = g.meshes.get_or_insert_with(Meshes::default);
            let offset = dst.points.len;
            append(&mut dst.points, &m.points);
            append(&mut dst.mesh_attrs, &m.mesh_attrs);
            dst.meshes.extend(m.meshes.iter().map(|q| super::geometry::Mesh { start: q.start + offset, ..*q }));
        }
    }
    g
}

pub struct MergeGeometryNode;

impl NodeType for MergeGeometryNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "MergeGeometry",
            doc: "Appends geometries: particles, polygons and meshes in input order.",
            version: 1,
            inputs: vec![PortSpec::list("geometry", "Geometry", "geometries to merge, in order")],
            output: "Geometry",
            params: vec![],
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }
    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        Ok(Arc::new(merge(&ctx.list::<Geometry>("geometry")?)) as Arc<dyn Data>)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn merged_particles_pad_missing_attributes_with_zero() {
        let a = Geometry::particles_only(columns_to_table(&json!({"P": [[0, 0, 0]], "radius": [0.5]})).unwrap());
        let b =
            Geometry::particles_only(columns_to_table(&json!({"P": [[1, 0, 0], [2, 0, 0]], "seed": [3, 4]})).unwrap());
        let m = merge(&[Arc::new(a), Arc::new(b)]);
        let p = m.particles.unwrap();
        assert_eq!(p.len, 3);
        assert_eq!(p.float("radius").unwrap(), &[0.5, 0.0, 0.0]);
        assert_eq!(p.int("seed").unwrap(), &[0, 3, 4]);
    }

    #[test]
    fn json_geometry_reads_all_three_kinds() {
        let g = read_json_geometry(
            r#"{"format": "pvr-geometry/1", "particles": {"P": [[0,0,0]]},
            "polygons": {"points": {"P": [[0,0,0],[1,0,0]]}, "polygons": [[0, 1]]},
            "meshes": {"points": {"P": [[0,0,0],[1,0,0],[0,1,0],[1,1,0]]}, "meshes": [{"rows": 2, "cols": 2}]}}"#,
        )
        .unwrap();
        assert_eq!(g.num_points(), 1);
        assert_eq!(g.polygons.unwrap().polys.len(), 1);
        assert_eq!(g.meshes.unwrap().meshes.len(), 1);
        assert!(read_json_geometry(r#"{"format": "x"}"#).is_err());
    }
}
