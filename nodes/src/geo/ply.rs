//! PLY point clouds (ASCII and binary, via ply-rs-bw) read as a particle system.
//!
//! The `vertex` element becomes one particle per vertex. `x y z` make `P` (required);
//! `nx ny nz` make `N`, `vx vy vz` make `v` (PVR's velocity), `red green blue` make `Cd`
//! (integer channels normalised to [0, 1], as colour tools write them) and `alpha` makes
//! `Alpha`. Every other scalar property keeps its name: floating-point types as float[1],
//! integer types as int[1]. List properties and other elements (faces, edges) are not part
//! of a point cloud; they are skipped and reported.

use std::io::Cursor;

use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{DefaultElement, ElementDef, Property, PropertyType, ScalarType};

use super::attr::{AttrData, AttrTable};
use super::geometry::Geometry;

/// A PLY file read as particles, with notes on what was skipped.
pub struct PlyPoints {
    pub geometry: Geometry,
    pub notes: Vec<String>,
}

/// Named vector attributes assembled from three scalar properties.
const VECTORS: [(&str, [&str; 3]); 4] =
    [("P", ["x", "y", "z"]), ("N", ["nx", "ny", "nz"]), ("v", ["vx", "vy", "vz"]), ("Cd", ["red", "green", "blue"])];

pub fn read_ply(data: &[u8]) -> Result<PlyPoints, String> {
    let parser = Parser::<DefaultElement>::new();
    let mut reader = Reader::new(Cursor::new(data));
    let at = |r: &Reader<Cursor<&[u8]>>| r.get_ref().position();
    let header = parser.read_header(&mut reader).map_err(|e| format!("byte {}: header: {e}", at(&reader)))?;
    let payload = parser.read_payload(&mut reader, &header).map_err(|e| format!("byte {}: {e}", at(&reader)))?;
    let mut notes: Vec<String> = header
        .elements
        .values()
        .filter(|e| e.name != "vertex")
        .map(|e| format!("skipped element '{}' ({} entries): PLY is read as a point cloud", e.name, e.count))
        .collect();
    let def = header.elements.get("vertex").ok_or("no 'vertex' element")?;
    let vertices = payload.get("vertex").map(Vec::as_slice).unwrap_or(&[]);
    let table = vertex_table(def, vertices, &mut notes)?;
    Ok(PlyPoints { geometry: Geometry::particles_only(table), notes })
}

fn vertex_table(def: &ElementDef, rows: &[DefaultElement], notes: &mut Vec<String>) -> Result<AttrTable, String> {
    let scalar = |name: &str| match def.properties.get(name).map(|p| &p.data_type) {
        Some(PropertyType::Scalar(t)) => Some(t),
        _ => None,
    };
    let mut attrs = Vec::new();
    let mut used: Vec<&str> = Vec::new();
    for (attr, names) in VECTORS {
        let Some(types) = names.iter().map(|n| scalar(n)).collect::<Option<Vec<&ScalarType>>>() else {
            if attr == "P" {
                return Err("vertex element lacks scalar properties x, y and z".into());
            }
            continue;
        };
        let column: Vec<[f32; 3]> = rows
            .iter()
            .map(|row| {
                let c = |i: usize| channel(attr, types[i], row.get(names[i]));
                [c(0), c(1), c(2)]
            })
            .collect();
        attrs.push((attr.to_string(), AttrData::Vector(column)));
        used.extend(names);
    }
    for (name, prop) in &def.properties {
        if used.contains(&name.as_str()) {
            continue;
        }
        let PropertyType::Scalar(t) = &prop.data_type else {
            notes.push(format!("skipped list property 'vertex.{name}'"));
            continue;
        };
        let (attr, data) = if name == "alpha" {
            ("Alpha".to_string(), float_column(rows, name, |p| channel("Cd", t, p)))
        } else if matches!(t, ScalarType::Float | ScalarType::Double) {
            (name.clone(), float_column(rows, name, |p| as_f64(p) as f32))
        } else {
            let values = rows.iter().map(|r| r.get(name.as_str()).map_or(0, |p| as_f64(Some(p)) as i32)).collect();
            (name.clone(), AttrData::Int { size: 1, values })
        };
        attrs.push((attr, data));
    }
    Ok(AttrTable { len: rows.len(), attrs })
}

fn float_column(rows: &[DefaultElement], name: &str, f: impl Fn(Option<&Property>) -> f32) -> AttrData {
    AttrData::Float { size: 1, values: rows.iter().map(|r| f(r.get(name))).collect() }
}

/// A vector component; colour channels stored as integers are normalised by their range.
fn channel(attr: &str, t: &ScalarType, p: Option<&Property>) -> f32 {
    let v = as_f64(p);
    let range = match t {
        ScalarType::UChar => 255.0,
        ScalarType::UShort => 65535.0,
        _ => 1.0,
    };
    (if attr == "Cd" { v / range } else { v }) as f32
}

fn as_f64(p: Option<&Property>) -> f64 {
    match p {
        Some(Property::Char(v)) => *v as f64,
        Some(Property::UChar(v)) => *v as f64,
        Some(Property::Short(v)) => *v as f64,
        Some(Property::UShort(v)) => *v as f64,
        Some(Property::Int(v)) => *v as f64,
        Some(Property::UInt(v)) => *v as f64,
        Some(Property::Float(v)) => *v as f64,
        Some(Property::Double(v)) => *v,
        _ => 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ASCII: &str = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
        property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nproperty float radius\n\
        property int seed\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n\
        0 0 0 255 0 51 0.5 7\n1 2 3 0 255 0 0.25 8\n-1 0.5 4 0 0 255 1 9\n3 0 1 2\n";

    #[test]
    fn ascii_vertices_become_particles_with_named_attributes() {
        let r = read_ply(ASCII.as_bytes()).unwrap();
        let p = r.geometry.particles.unwrap();
        assert_eq!(p.len, 3);
        assert_eq!(p.vector("P").unwrap()[1], [1.0, 2.0, 3.0]);
        assert_eq!(p.vector("Cd").unwrap()[0], [1.0, 0.0, 0.2]);
        assert_eq!(p.float("radius").unwrap(), &[0.5, 0.25, 1.0]);
        assert_eq!(p.int("seed").unwrap(), &[7, 8, 9]);
        assert_eq!(r.notes.len(), 1);
        assert!(r.notes[0].contains("face"), "{:?}", r.notes);
    }

    fn binary(n_declared: usize, points: &[[f32; 3]]) -> Vec<u8> {
        let head = format!(
            "ply\nformat binary_little_endian 1.0\nelement vertex {n_declared}\n\
             property float x\nproperty float y\nproperty float z\nproperty double density\nend_header\n"
        );
        let mut d = head.into_bytes();
        for (i, p) in points.iter().enumerate() {
            for c in p {
                d.extend_from_slice(&c.to_le_bytes());
            }
            d.extend_from_slice(&(i as f64 * 0.5).to_le_bytes());
        }
        d
    }

    #[test]
    fn binary_little_endian_reads_exact_floats() {
        let r = read_ply(&binary(2, &[[0.1, -2.0, 3.5], [1e-3, 4.0, 5.0]])).unwrap();
        let p = r.geometry.particles.unwrap();
        assert_eq!(p.vector("P").unwrap(), &[[0.1, -2.0, 3.5], [1e-3, 4.0, 5.0]]);
        assert_eq!(p.float("density").unwrap(), &[0.0, 0.5]);
    }

    #[test]
    fn malformed_files_are_refused_with_a_position() {
        let d = binary(3, &[[0.0; 3], [1.0; 3]]);
        let e = read_ply(&d).err().unwrap();
        assert!(e.starts_with("byte "), "{e}");
        let no_xyz = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n";
        assert!(read_ply(no_xyz.as_bytes()).err().unwrap().contains("x, y and z"));
        assert!(read_ply(b"not a ply").err().unwrap().contains("header"));
        for n in 0..ASCII.len() {
            let _ = read_ply(&ASCII.as_bytes()[..n]); // never panics
        }
    }
}
