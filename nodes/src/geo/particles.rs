//! `Particles` node (PVR `Geo::Particles`): a point cloud given inline as columns.
//!
//! | param | type | default | meaning |
//! |---|---|---|---|
//! | `points` | columns | `{"P": [[0, 0, 0]]}` | point attributes: 3-number arrays are vectors, integers ints, other numbers floats, strings strings; or explicit `{"type": "float", "values": [...]}` (types int, float, vector, string; `"size": N` for int[N]/float[N]) |
//!
//! Example: `{"type": "Particles", "params": {"points": {"P": [[0,0,0],[1,0,0]], "radius": [0.5, 0.25]}}}`

use std::sync::Arc;

use pvr_engine::{ComputeCtx, Data, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, Value};
use serde_json::{json, Value as J};

use super::attr::{AttrData, AttrTable};
use super::geometry::Geometry;

pub struct ParticlesNode;

impl NodeType for ParticlesNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "Particles",
            doc: "A point cloud given inline as attribute columns (PVR Geo::Particles, 2.2).",
            version: 1,
            inputs: vec![],
            output: "Geometry",
            params: vec![ParamSpec::new(
                "points",
                ParamKind::Json { validator: validate_columns, schema: "{name: column}" },
                json!({"P": [[0.0, 0.0, 0.0]]}),
                "point attribute columns; P (vector) holds positions",
            )],
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let table = columns_to_table(ctx.params.get("points").unwrap_or(&J::Null)).map_err(|e| NodeError::Param {
            path: format!("nodes.{}.params.points{}", ctx.node_id, e[0].0),
            message: e[0].1.clone(),
        })?;
        Ok(Arc::new(Geometry::particles_only(table)) as Arc<dyn Data>)
    }
}

/// Normalises point columns: every column becomes `{"type", "size", "values"}`.
pub fn validate_columns(v: &J) -> Result<J, Vec<(String, String)>> {
    let table = columns_to_table(v)?;
    let mut out = serde_json::Map::new();
    for (name, a) in &table.attrs {
        let col = match a {
            AttrData::Int { size, values } => {
                json!({"type": "int", "size": size, "values": values})
            }
            AttrData::Float { size, values } => {
                json!({"type": "float", "size": size, "values": values.iter().map(|x| *x as f64).collect::<Vec<_>>()})
            }
            AttrData::Vector(v) => {
                json!({"type": "vector", "values": v.iter().map(|p| p.iter().map(|x| *x as f64).collect::<Vec<_>>()).collect::<Vec<_>>()})
            }
            AttrData::Str { table, indices } => {
                json!({"type": "string", "values": indices.iter().map(|&i| table[i as usize].clone()).collect::<Vec<_>>()})
            }
        };
        out.insert(name.clone(), col);
    }
    Ok(J::Object(out))
}

fn num(v: &J) -> Option<f64> {
    v.as_f64().filter(|f| f.is_finite())
}

/// Parses columns (inferred or explicit types) into an attribute table.
pub fn columns_to_table(v: &J) -> Result<AttrTable, Vec<(String, String)>> {
    let obj =
        v.as_object().ok_or_else(|| vec![(String::new(), "expected an object of attribute columns".to_string())])?;
    let mut errs = Vec::new();
    let mut attrs = Vec::new();
    let mut len: Option<usize> = None;
    for (name, col) in obj {
        let path = format!(".{name}");
        match parse_column(col) {
            Ok(a) => {
                let n = a.len();
                match len {
                    Some(l) if l != n => errs.push((path, format!("column has {n} rows, others have {l}"))),
                    _ => len = Some(n),
                }
                attrs.push((name.clone(), a));
            }
            Err(m) => errs.push((path, m)),
        }
    }
    if let Some(a) = attrs.iter().find(|(n, _)| n == "P") {
        if !matches!(a.1, AttrData::Vector(_)) {
            errs.push((".P".into(), "P must be a vector column ([[x, y, z], ...])".into()));
        }
    } else {
        errs.push((String::new(), "missing the position column \"P\"".into()));
    }
    if errs.is_empty() {
        Ok(AttrTable { len: len.unwrap_or(0), attrs })
    } else {
        Err(errs)
    }
}

fn parse_column(col: &J) -> Result<AttrData, String> {
    if let Some(obj) = col.as_object() {
        let ty = obj.get("type").and_then(J::as_str).ok_or("explicit column needs \"type\"")?;
        let size = obj.get("size").and_then(J::as_u64).unwrap_or(1) as usize;
        let values = obj.get("values").and_then(J::as_array).ok_or("explicit column needs \"values\"")?;
        return typed_column(ty, size, values);
    }
    let values = col.as_array().ok_or("a column is a list of values")?;
    let ty = match values.first() {
        None => "float",
        Some(J::Array(a)) if a.len() == 3 => "vector",
        Some(J::String(_)) => "string",
        Some(J::Number(_)) if values.iter().all(|v| v.is_i64() || v.is_u64()) => "int",
        Some(J::Number(_)) => "float",
        Some(_) => return Err("cannot infer the column type (use {\"type\": ..., \"values\": [...]})".into()),
    };
    typed_column(ty, 1, values)
}

fn typed_column(ty: &str, size: usize, values: &[J]) -> Result<AttrData, String> {
    let flat = |v: &J| -> Option<Vec<f64>> {
        match v {
            J::Array(a) if a.len() == size => a.iter().map(num).collect(),
            _ if size == 1 => num(v).map(|x| vec![x]),
            _ => None,
        }
    };
    match ty {
        "float" | "int" => {
            if size == 0 || size > 16 {
                return Err(format!("size {size} out of range [1, 16]"));
            }
            let mut out = Vec::with_capacity(values.len() * size);
            for (i, v) in values.iter().enumerate() {
                out.extend(flat(v).ok_or(format!("row {i}: expected {size} finite number(s)"))?);
            }
            if ty == "int" {
                if out.iter().any(|x| x.fract() != 0.0 || x.abs() > i32::MAX as f64) {
                    return Err("int column holds a non-integer".into());
                }
                Ok(AttrData::Int { size, values: out.iter().map(|x| *x as i32).collect() })
            } else {
                Ok(AttrData::Float { size, values: out.iter().map(|x| *x as f32).collect() })
            }
        }
        "vector" => {
            let mut out = Vec::with_capacity(values.len());
            for (i, v) in values.iter().enumerate() {
                let a = v.as_array().filter(|a| a.len() == 3).ok_or(format!("row {i}: expected [x, y, z]"))?;
                let p: Option<Vec<f64>> = a.iter().map(num).collect();
                let p = p.ok_or(format!("row {i}: expected finite numbers"))?;
                out.push([p[0] as f32, p[1] as f32, p[2] as f32]);
            }
            Ok(AttrData::Vector(out))
        }
        "string" => {
            let mut table = vec![String::new()];
            let mut indices = Vec::with_capacity(values.len());
            for (i, v) in values.iter().enumerate() {
                let s = v.as_str().ok_or(format!("row {i}: expected a string"))?;
                let idx = table.iter().position(|t| t == s).unwrap_or_else(|| {
                    table.push(s.to_string());
                    table.len() - 1
                });
                indices.push(idx as i32);
            }
            Ok(AttrData::Str { table, indices })
        }
        other => Err(format!("unknown column type '{other}' (int, float, vector, string)")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn column_types_are_inferred() {
        let t = columns_to_table(
            &json!({"P": [[0, 0, 0], [1, 2, 3]], "radius": [0.5, 1], "seed": [1, 2], "name": ["a", "b"]}),
        )
        .unwrap();
        assert_eq!(t.len, 2);
        assert_eq!(t.vector("P").unwrap()[1], [1.0, 2.0, 3.0]);
        assert_eq!(t.float("radius").unwrap(), &[0.5, 1.0]);
        assert_eq!(t.int("seed").unwrap(), &[1, 2]);
        assert_eq!(t.get("name").unwrap().type_name(), "string");
    }

    #[test]
    fn explicit_types_and_errors() {
        let t = columns_to_table(&json!({"P": [[0, 0, 0]], "w": {"type": "float", "values": [2]}})).unwrap();
        assert_eq!(t.float("w").unwrap(), &[2.0]);
        let e = columns_to_table(&json!({"P": [[0, 0, 0]], "r": [1.0, 2.0]})).unwrap_err();
        assert!(e[0].1.contains("rows"), "{e:?}");
        assert!(columns_to_table(&json!({"r": [1.0]})).is_err());
    }

    #[test]
    fn normalised_columns_hash_the_same_as_inferred_ones() {
        let a = validate_columns(&json!({"P": [[0, 0, 0]], "radius": [1]})).unwrap();
        let b = validate_columns(&json!({"P": [[0.0, 0.0, 0.0]], "radius": {"type": "int", "values": [1]}})).unwrap();
        assert_eq!(a, b);
    }
}
