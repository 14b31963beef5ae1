//! Classic Houdini geometry, binary `.bgeo` version 5 (what PVR's bundled GPD reads;
//! pvr-reference-behaviour.md §4). Big-endian. Layout:
//!
//! ```text
//! "Bgeo" 'V' i32 version | i32 × 8 counts (points, prims, point groups, prim groups,
//! point/vertex/prim/detail attributes) | point attribute dictionary | points (4 floats P
//! + attribute data) | vertex and prim attribute dictionaries | prims (u32 type, or
//! 0xffffffff u16 run count + type) | detail attributes | groups | extras (skipped)
//! ```
//!
//! Prims: particles (0x8000: i32 n, vertices), polygons (0x1: i32 n, '<' closed or ':'
//! open, vertices), meshes (0x10: i32 cols, i32 rows, u32 flags, i32 basis, row-major
//! vertices). A vertex is a point index (u16 when there are at most 65535 points) plus
//! vertex attribute data. As in PVR, only point attributes are kept, particles' points
//! are gathered into one particle system, and every polygon gets its own copy of its
//! points. Every malformed file is refused with the byte offset of the problem.

use super::attr::{AttrData, AttrTable};
use super::geometry::{Geometry, Mesh, Meshes, Poly, Polygons};

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("byte {offset}: {message}")]
pub struct BgeoError {
    pub offset: usize,
    pub message: String,
}

struct Reader<'a> {
    d: &'a [u8],
    p: usize,
}

impl<'a> Reader<'a> {
    fn err<T>(&self, m: impl Into<String>) -> Result<T, BgeoError> {
        Err(BgeoError { offset: self.p, message: m.into() })
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], BgeoError> {
        match self.p.checked_add(n).filter(|e| *e <= self.d.len()) {
            Some(e) => {
                let s = &self.d[self.p..e];
                self.p = e;
                Ok(s)
            }
            None => self.err(format!("unexpected end of file (wanted {n} more bytes)")),
        }
    }
    fn u8(&mut self) -> Result<u8, BgeoError> {
        Ok(self.take(1)?[0])
    }
    fn u16(&mut self) -> Result<u16, BgeoError> {
        Ok(u16::from_be_bytes([self.take(1)?[0], self.take(1)?[0]]))
    }
    fn u32(&mut self) -> Result<u32, BgeoError> {
        let b = self.take(4)?;
        Ok(u32::from_be_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn i32(&mut self) -> Result<i32, BgeoError> {
        Ok(self.u32()? as i32)
    }
    fn f32(&mut self) -> Result<f32, BgeoError> {
        Ok(f32::from_bits(self.u32()?))
    }
    fn count(&mut self, what: &str, max: usize) -> Result<usize, BgeoError> {
        let at = self.p;
        let n = self.i32()?;
        if n < 0 || n as usize > max {
            return Err(BgeoError { offset: at, message: format!("implausible {what} count {n}") });
        }
        Ok(n as usize)
    }
}

#[derive(Clone, Debug)]
enum Kind {
    Float,
    Int,
    Str,
    Index(Vec<String>),
    Vector,
}

#[derive(Clone, Debug)]
struct AttrDef {
    name: String,
    size: usize,
    kind: Kind,
}

impl AttrDef {
    fn bytes(&self) -> usize {
        match self.kind {
            Kind::Float | Kind::Int => 4 * self.size,
            Kind::Vector => 12,
            Kind::Index(_) => 4,
            Kind::Str => self.size,
        }
    }
}

fn read_dict(r: &mut Reader, n: usize) -> Result<Vec<AttrDef>, BgeoError> {
    let mut defs = Vec::with_capacity(n.min(256));
    for _ in 0..n {
        let len = r.u16()? as usize;
        let name = String::from_utf8_lossy(r.take(len)?).into_owned();
        let at = r.p;
        let size = r.u16()? as usize;
        let ty = r.i32()?;
        let kind = match ty {
            0 => Kind::Float,
            1 => Kind::Int,
            2 => Kind::Str,
            4 => {
                if size != 1 {
                    return Err(BgeoError { offset: at, message: format!("index attribute '{name}' has size {size}") });
                }
                let count = r.count("index string", 1 << 20)?;
                let mut strings = Vec::with_capacity(count.min(4096));
                for _ in 0..count {
                    let l = r.u16()? as usize;
                    strings.push(String::from_utf8_lossy(r.take(l)?).into_owned());
                }
                Kind::Index(strings)
            }
            5 => Kind::Vector,
            t => return Err(BgeoError { offset: at + 2, message: format!("attribute '{name}' has unknown type {t}") }),
        };
        if size == 0 || size > 64 {
            return Err(BgeoError { offset: at, message: format!("attribute '{name}' has size {size}") });
        }
        let def = AttrDef { name, size: if matches!(kind, Kind::Vector) { 3 } else { size }, kind };
        if !matches!(def.kind, Kind::Index(_)) {
            r.take(def.bytes())?; // default value
        }
        defs.push(def);
    }
    Ok(defs)
}

/// Columns being filled while points are read.
struct Columns {
    defs: Vec<AttrDef>,
    data: Vec<AttrData>,
}

impl Columns {
    fn new(defs: Vec<AttrDef>, n: usize) -> Columns {
        let data = defs
            .iter()
            .map(|d| match &d.kind {
                Kind::Float => AttrData::Float { size: d.size, values: Vec::with_capacity(n * d.size) },
                Kind::Int => AttrData::Int { size: d.size, values: Vec::with_capacity(n * d.size) },
                Kind::Vector => AttrData::Vector(Vec::with_capacity(n)),
                Kind::Index(t) => {
                    let mut table = vec![String::new()];
                    table.extend(t.iter().cloned());
                    AttrData::Str { table, indices: Vec::with_capacity(n) }
                }
                Kind::Str => AttrData::Str { table: vec![String::new()], indices: Vec::with_capacity(n) },
            })
            .collect();
        Columns { defs, data }
    }

    fn read_row(&mut self, r: &mut Reader) -> Result<(), BgeoError> {
        for (def, col) in self.defs.iter().zip(self.data.iter_mut()) {
            match col {
                AttrData::Float { values, .. } => {
                    for _ in 0..def.size {
                        values.push(r.f32()?);
                    }
                }
                AttrData::Int { values, .. } => {
                    for _ in 0..def.size {
                        values.push(r.i32()?);
                    }
                }
                AttrData::Vector(v) => v.push([r.f32()?, r.f32()?, r.f32()?]),
                AttrData::Str { table, indices } => match &def.kind {
                    Kind::Index(strings) => {
                        let at = r.p;
                        let i = r.i32()?;
                        if i < -1 || i >= strings.len() as i32 {
                            return Err(BgeoError {
                                offset: at,
                                message: format!("index {i} out of range for '{}'", def.name),
                            });
                        }
                        indices.push(i + 1); // entry 0 is ""
                    }
                    _ => {
                        let s = String::from_utf8_lossy(r.take(def.size)?).trim_end_matches('\0').to_string();
                        let idx = table.iter().position(|t| *t == s).unwrap_or_else(|| {
                            table.push(s);
                            table.len() - 1
                        });
                        indices.push(idx as i32);
                    }
                },
            }
        }
        Ok(())
    }

    fn into_table(self, len: usize, p: Vec<[f32; 3]>) -> AttrTable {
        let mut attrs = vec![("P".to_string(), AttrData::Vector(p))];
        for (def, col) in self.defs.into_iter().zip(self.data) {
            if def.name != "P" {
                attrs.push((def.name, col));
            }
        }
        AttrTable { len, attrs }
    }
}

/// Rows `idx` of a point table (PVR copies points per primitive).
pub fn select(t: &AttrTable, idx: &[usize]) -> AttrTable {
    let attrs = t
        .attrs
        .iter()
        .map(|(n, a)| {
            let col = match a {
                AttrData::Float { size, values } => AttrData::Float {
                    size: *size,
                    values: idx.iter().flat_map(|&i| values[i * size..(i + 1) * size].iter().copied()).collect(),
                },
                AttrData::Int { size, values } => AttrData::Int {
                    size: *size,
                    values: idx.iter().flat_map(|&i| values[i * size..(i + 1) * size].iter().copied()).collect(),
                },
                AttrData::Vector(v) => AttrData::Vector(idx.iter().map(|&i| v[i]).collect()),
                AttrData::Str { table, indices } => {
                    AttrData::Str { table: table.clone(), indices: idx.iter().map(|&i| indices[i]).collect() }
                }
            };
            (n.clone(), col)
        })
        .collect();
    AttrTable { len: idx.len(), attrs }
}

/// Parses a `.bgeo` file.
pub fn read_bgeo(data: &[u8]) -> Result<Geometry, BgeoError> {
    let mut r = Reader { d: data, p: 0 };
    if r.take(4)? != b"Bgeo" {
        return Err(BgeoError { offset: 0, message: "not a binary Houdini geometry file (no 'Bgeo' magic)".into() });
    }
    if r.u8()? != b'V' {
        return r.err("missing version marker 'V'");
    }
    let at = r.p;
    let version = r.i32()?;
    if version != 5 {
        return Err(BgeoError {
            offset: at,
            message: format!("bgeo version {version}; this reader handles version 5 (classic, pre-Houdini 12)"),
        });
    }
    let npts = r.count("point", 1 << 28)?;
    let nprims = r.count("primitive", 1 << 28)?;
    let (npgrp, nprgrp) = (r.count("point group", 1 << 16)?, r.count("primitive group", 1 << 16)?);
    let (npa, nva, nra, nda) = (
        r.count("point attribute", 256)?,
        r.count("vertex attribute", 256)?,
        r.count("primitive attribute", 256)?,
        r.count("detail attribute", 256)?,
    );
    let _ = (npgrp, nprgrp, nda);
    // Every point takes at least 16 bytes (homogeneous P), every primitive at least 4:
    // refuse counts the file cannot hold before allocating for them.
    let remaining = data.len() - r.p;
    if npts.saturating_mul(16) > remaining || nprims.saturating_mul(4) > remaining {
        return Err(BgeoError {
            offset: 9,
            message: format!("{npts} points and {nprims} primitives cannot fit in the {remaining} bytes that follow"),
        });
    }
    let defs = read_dict(&mut r, npa)?;
    let mut cols = Columns::new(defs, npts);
    let mut p = Vec::with_capacity(npts.min(1 << 24));
    for _ in 0..npts {
        let (x, y, z, _w) = (r.f32()?, r.f32()?, r.f32()?, r.f32()?);
        p.push([x, y, z]);
        cols.read_row(&mut r)?;
    }
    let points = cols.into_table(npts, p);
    let vtx_bytes: usize = read_dict(&mut r, nva)?.iter().map(AttrDef::bytes).sum();
    let prim_bytes: usize = read_dict(&mut r, nra)?.iter().map(AttrDef::bytes).sum();
    let read_vertex = |r: &mut Reader| -> Result<usize, BgeoError> {
        let at = r.p;
        let i = if npts <= 65535 { r.u16()? as usize } else { r.u32()? as usize };
        if i >= npts {
            return Err(BgeoError { offset: at, message: format!("vertex refers to point {i} of {npts}") });
        }
        r.take(vtx_bytes)?;
        Ok(i)
    };
    let (mut part_pts, mut poly_idx, mut polys, mut mesh_idx, mut meshes) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut i = 0;
    while i < nprims {
        let at = r.p;
        let mut ty = r.u32()?;
        let mut run = 1usize;
        if ty == 0xffff_ffff {
            run = r.u16()? as usize;
            if run < 2 {
                return Err(BgeoError { offset: at, message: format!("primitive run of {run}") });
            }
            ty = r.u32()?;
        }
        for _ in 0..run {
            if i >= nprims {
                return Err(BgeoError { offset: r.p, message: "more primitives than the header says".into() });
            }
            match ty {
                0x8000 => {
                    let n = r.count("particle vertex", npts)?;
                    for _ in 0..n {
                        part_pts.push(read_vertex(&mut r)?);
                    }
                }
                0x1 => {
                    let n = r.count("polygon vertex", 1 << 24)?;
                    let closed = match r.u8()? {
                        b'<' => true,
                        b':' => false,
                        c => {
                            return Err(BgeoError {
                                offset: r.p - 1,
                                message: format!("polygon closed flag {c:#x} is neither '<' nor ':'"),
                            })
                        }
                    };
                    polys.push(Poly { start: poly_idx.len(), count: n, closed });
                    for _ in 0..n {
                        poly_idx.push(read_vertex(&mut r)?);
                    }
                }
                0x10 => {
                    let cols = r.count("mesh column", 1 << 16)?;
                    let rows = r.count("mesh row", 1 << 16)?;
                    let (_flags, _basis) = (r.u32()?, r.i32()?);
                    meshes.push(Mesh { start: mesh_idx.len(), rows, cols });
                    for _ in 0..rows * cols {
                        mesh_idx.push(read_vertex(&mut r)?);
                    }
                }
                t => {
                    return Err(BgeoError {
                        offset: at,
                        message: format!("unsupported primitive type {t:#x} (particles, polygons and meshes are read)"),
                    })
                }
            }
            r.take(prim_bytes)?;
            i += 1;
        }
    }
    // Detail attributes, groups and Houdini's extras block follow; PVR ignores them.
    let mut geo = Geometry::default();
    if !part_pts.is_empty() {
        geo.particles = Some(select(&points, &part_pts));
    }
    if !polys.is_empty() {
        geo.polygons = Some(Polygons { points: select(&points, &poly_idx), poly_attrs: closed_table(&polys), polys });
    }
    if !meshes.is_empty() {
        geo.meshes = Some(Meshes {
            points: select(&points, &mesh_idx),
            mesh_attrs: AttrTable { len: meshes.len(), attrs: vec![] },
            meshes,
        });
    }
    Ok(geo)
}

/// PVR's poly table: int `is_closed` per polygon.
pub fn closed_table(polys: &[Poly]) -> AttrTable {
    AttrTable {
        len: polys.len(),
        attrs: vec![(
            "is_closed".into(),
            AttrData::Int { size: 1, values: polys.iter().map(|p| p.closed as i32).collect() },
        )],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::reference::reference_or_skip;

    fn names(t: &AttrTable) -> Vec<String> {
        t.attrs.iter().map(|(n, a)| format!("{n}:{}", a.type_name())).collect()
    }

    #[test]
    fn reads_the_five_reference_files() {
        let Some(dir) = reference_or_skip("reads_the_five_reference_files") else { return };
        let read = |p: &str| read_bgeo(&std::fs::read(dir.join(p)).unwrap()).unwrap();
        let g = read("instancing/sphere/sphere.bgeo");
        let p = g.particles.as_ref().unwrap();
        assert_eq!(
            (p.len, names(p)),
            (10, vec!["P:vector".into(), "radius:float[1]".into(), "seed:int[1]".into(), "fill:int[1]".into()])
        );
        assert_eq!(p.int("fill").unwrap()[5], 0);
        let g = read("rasterization/point/point.bgeo");
        let p = g.particles.as_ref().unwrap();
        assert_eq!(
            (p.len, names(p)),
            (5000, vec!["P:vector".into(), "radius:float[1]".into(), "density:float[1]".into()])
        );
        let g = read("rasterization/pyroclastic_point/point.bgeo");
        let p = g.particles.as_ref().unwrap();
        assert_eq!(
            (p.len, names(p)),
            (50, vec!["P:vector".into(), "radius:float[1]".into(), "density:float[1]".into(), "seed:int[1]".into()])
        );
        let g = read("rasterization/line/line.bgeo");
        let pl = g.polygons.as_ref().unwrap();
        assert_eq!((pl.polys.len(), pl.points.len), (6, 60));
        assert!(pl.polys.iter().all(|p| !p.closed && p.count == 10));
        assert_eq!(
            names(&pl.points),
            vec!["P:vector".to_string(), "radius:float[1]".into(), "density:float[1]".into()]
        );
        let g = read("instancing/line/line.bgeo");
        let pl = g.polygons.as_ref().unwrap();
        assert_eq!((pl.polys.len(), pl.points.len), (6, 60));
        let n: Vec<String> = names(&pl.points);
        for a in ["N:vector", "uv:float[3]", "T:vector", "u:float[1]", "radius:float[1]"] {
            assert!(n.contains(&a.to_string()), "{a} in {n:?}");
        }
        let g = read("instancing/surface/surface.bgeo");
        let m = g.meshes.as_ref().unwrap();
        assert_eq!((m.meshes.len(), m.points.len), (6, 600));
        assert!(m.meshes.iter().all(|m| m.rows == 10 && m.cols == 10));
        assert_eq!(names(&m.points), vec!["P:vector".to_string(), "N:vector".into()]);
    }

    #[test]
    fn malformed_files_report_the_byte_offset() {
        assert_eq!(read_bgeo(b"nope").unwrap_err().offset, 0);
        let mut v = b"BgeoV".to_vec();
        v.extend_from_slice(&4i32.to_be_bytes());
        let e = read_bgeo(&v).unwrap_err();
        assert_eq!(e.offset, 5);
        assert!(e.message.contains("version 4"));
        let mut v = b"BgeoV".to_vec();
        v.extend_from_slice(&5i32.to_be_bytes());
        v.extend_from_slice(&(-3i32).to_be_bytes());
        let e = read_bgeo(&v).unwrap_err();
        assert_eq!((e.offset, e.message.as_str()), (9, "implausible point count -3"));
        // Every truncation of a valid file is refused, never a panic.
        if let Some(dir) = crate::util::reference::reference_dir() {
            let d = std::fs::read(dir.join("instancing/sphere/sphere.bgeo")).unwrap();
            for n in 0..d.len() - 31 {
                let _ = read_bgeo(&d[..n]);
            }
        }
    }
}
