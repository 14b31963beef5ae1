//! Classic Houdini ASCII geometry `.geo` version 5, the text twin of `.bgeo` (bgeo.rs):
//!
//! ```text
//! PGEOMETRY V5
//! NPoints 3 NPrims 2
//! NPointGroups 0 NPrimGroups 0
//! NPointAttrib 1 NVertexAttrib 0 NPrimAttrib 0 NAttrib 0
//! PointAttrib
//! radius 1 float 0.1            (name size type default; index: name 1 index N s1 .. sN)
//! 0 0 0 1 (0.5)                 (x y z w (attribute values))
//! ...
//! Part 2 0 1                    (particles: vertex count, point indices)
//! Run 2 Poly                    (a run: the type once, then one primitive per line)
//!  3 < 0 1 2                    (polygon: count, '<' closed or ':' open, indices)
//!  2 : 1 2
//! beginExtra / endExtra         (groups, detail attributes, extras: ignored)
//! ```
//!
//! Vertex attribute values (`[..]` after an index) and primitive attribute values (`[..]`
//! after a primitive) are skipped, as in PVR, which keeps point attributes only. Points
//! are copied per primitive exactly as the binary reader does. Errors name the byte offset.

use super::attr::{AttrData, AttrTable};
use super::bgeo::{closed_table, select};
use super::geometry::{Geometry, Poly, Polygons};

struct Tokens<'a> {
    text: &'a str,
    pos: usize,
}

type R<T> = Result<T, String>;

impl<'a> Tokens<'a> {
    /// The next token and its byte offset; brackets and parentheses are tokens of their own.
    fn next(&mut self) -> Option<(usize, &'a str)> {
        let b = self.text.as_bytes();
        while self.pos < b.len() && (b[self.pos].is_ascii_whitespace() || b[self.pos] == b'\\') {
            self.pos += 1;
        }
        if self.pos >= b.len() {
            return None;
        }
        let start = self.pos;
        if b"()[]".contains(&b[start]) {
            self.pos += 1;
        } else {
            while self.pos < b.len() && !b[self.pos].is_ascii_whitespace() && !b"()[]\\".contains(&b[self.pos]) {
                self.pos += 1;
            }
        }
        Some((start, &self.text[start..self.pos]))
    }
    fn token(&mut self, what: &str) -> R<(usize, &'a str)> {
        let at = self.pos;
        self.next().ok_or_else(|| format!("byte {at}: unexpected end of file (wanted {what})"))
    }
    fn expect(&mut self, word: &str) -> R<()> {
        match self.token(word)? {
            (_, t) if t == word => Ok(()),
            (at, t) => Err(format!("byte {at}: expected '{word}', found '{t}'")),
        }
    }
    fn parse<T: std::str::FromStr>(&mut self, what: &str) -> R<T> {
        Ok(self.parse_at(what)?.1)
    }
    /// A parsed value and the byte offset of its token.
    fn parse_at<T: std::str::FromStr>(&mut self, what: &str) -> R<(usize, T)> {
        let (at, t) = self.token(what)?;
        Ok((at, t.parse().map_err(|_| format!("byte {at}: expected {what}, found '{t}'"))?))
    }
    fn count(&mut self, what: &str, max: usize) -> R<usize> {
        let (at, n): (usize, usize) = self.parse_at(what)?;
        if n > max {
            return Err(format!("byte {at}: implausible {what} {n}"));
        }
        Ok(n)
    }
    /// Skips a bracketed `[..]` group if one follows.
    fn skip_group(&mut self) -> R<()> {
        let save = self.pos;
        if self.next().map(|t| t.1) != Some("[") {
            self.pos = save;
            return Ok(());
        }
        while self.token("']'")?.1 != "]" {}
        Ok(())
    }
}

/// One point attribute: its column and, for index attributes, the string table size.
struct Column {
    name: String,
    data: AttrData,
    size: usize,
}

fn read_dict(t: &mut Tokens, n: usize, npts: usize) -> R<Vec<Column>> {
    let mut cols = Vec::new();
    for _ in 0..n {
        let name = t.token("attribute name")?.1.to_string();
        let size = t.count("attribute size", 64)?;
        let (at, ty) = t.token("attribute type")?;
        let cap = npts.min(1 << 20);
        let data = match ty {
            "float" => AttrData::Float { size, values: Vec::with_capacity(cap * size) },
            "int" => AttrData::Int { size, values: Vec::with_capacity(cap * size) },
            "vector" => AttrData::Vector(Vec::with_capacity(cap)),
            "index" => {
                let k = t.count("index string count", 1 << 20)?;
                let mut table = vec![String::new()];
                for _ in 0..k {
                    table.push(t.token("index string")?.1.to_string());
                }
                AttrData::Str { table, indices: Vec::with_capacity(cap) }
            }
            other => return Err(format!("byte {at}: attribute '{name}' has unknown type '{other}'")),
        };
        if !matches!(data, AttrData::Str { .. }) {
            for _ in 0..if ty == "vector" { 3 } else { size } {
                t.parse::<f64>("attribute default")?;
            }
        }
        cols.push(Column { name, data, size });
    }
    Ok(cols)
}

fn read_point(t: &mut Tokens, cols: &mut [Column]) -> R<[f32; 3]> {
    let p = [t.parse("x")?, t.parse("y")?, t.parse("z")?];
    t.parse::<f32>("w")?;
    if cols.is_empty() {
        return Ok(p);
    }
    t.expect("(")?;
    for c in cols.iter_mut() {
        match &mut c.data {
            AttrData::Float { values, .. } => {
                for _ in 0..c.size {
                    values.push(t.parse("float attribute value")?);
                }
            }
            AttrData::Int { values, .. } => {
                for _ in 0..c.size {
                    values.push(t.parse("int attribute value")?);
                }
            }
            AttrData::Vector(v) => v.push([t.parse("vector x")?, t.parse("vector y")?, t.parse("vector z")?]),
            AttrData::Str { table, indices } => {
                let (at, i): (usize, i32) = t.parse_at("index attribute value")?;
                if i < -1 || i + 1 >= table.len() as i32 {
                    return Err(format!("byte {at}: index {i} out of range for '{}'", c.name));
                }
                indices.push(i + 1);
            }
        }
    }
    t.expect(")")?;
    Ok(p)
}

fn header_count(t: &mut Tokens, word: &str, max: usize) -> R<usize> {
    t.expect(word)?;
    t.count(word, max)
}

/// Parses a `.geo` file.
pub fn read_geo_ascii(text: &str) -> R<Geometry> {
    let mut t = Tokens { text, pos: 0 };
    t.expect("PGEOMETRY")?;
    match t.token("version")? {
        (_, "V5") => {}
        (at, v) => return Err(format!("byte {at}: geometry version '{v}'; this reader handles V5 (classic)")),
    }
    let npts = header_count(&mut t, "NPoints", 1 << 28)?;
    let nprims = header_count(&mut t, "NPrims", 1 << 28)?;
    header_count(&mut t, "NPointGroups", 1 << 16)?;
    header_count(&mut t, "NPrimGroups", 1 << 16)?;
    let npa = header_count(&mut t, "NPointAttrib", 256)?;
    let (nva, nra) = (header_count(&mut t, "NVertexAttrib", 256)?, header_count(&mut t, "NPrimAttrib", 256)?);
    header_count(&mut t, "NAttrib", 256)?;
    if npts.saturating_mul(8) > text.len() {
        return Err(format!("byte 0: {npts} points cannot fit in {} bytes", text.len()));
    }
    let mut cols = Vec::new();
    if npa > 0 {
        t.expect("PointAttrib")?;
        cols = read_dict(&mut t, npa, npts)?;
    }
    let mut p = Vec::with_capacity(npts.min(1 << 20));
    for _ in 0..npts {
        p.push(read_point(&mut t, &mut cols)?);
    }
    let mut attrs = vec![("P".to_string(), AttrData::Vector(p))];
    attrs.extend(cols.into_iter().filter(|c| c.name != "P").map(|c| (c.name, c.data)));
    let points = AttrTable { len: npts, attrs };
    for (n, word) in [(nva, "VertexAttrib"), (nra, "PrimitiveAttrib")] {
        if n > 0 {
            t.expect(word)?;
            read_dict(&mut t, n, 0)?; // values are skipped with the primitives
        }
    }
    let (part_pts, poly_idx, polys) = read_prims(&mut t, nprims, npts)?;
    let mut geo = Geometry::default();
    if !part_pts.is_empty() {
        geo.particles = Some(select(&points, &part_pts));
    }
    if !polys.is_empty() {
        geo.polygons = Some(Polygons { points: select(&points, &poly_idx), poly_attrs: closed_table(&polys), polys });
    }
    Ok(geo)
}

type Prims = (Vec<usize>, Vec<usize>, Vec<Poly>);

fn read_prims(t: &mut Tokens, nprims: usize, npts: usize) -> R<Prims> {
    let (mut part, mut idx, mut polys) = (Vec::new(), Vec::new(), Vec::new());
    let mut i = 0;
    while i < nprims {
        let (at, mut ty) = t.token("primitive")?;
        let mut run = 1;
        if ty == "Run" {
            run = t.count("run length", nprims - i)?;
            ty = t.token("run primitive type")?.1;
        }
        for _ in 0..run {
            match ty {
                "Part" => {
                    let n = t.count("particle vertex count", npts)?;
                    read_vertices(t, n, npts, &mut part)?
                }
                "Poly" => {
                    let n = t.count("polygon vertex count", 1 << 24)?;
                    let closed = match t.token("'<' or ':'")? {
                        (_, "<") => true,
                        (_, ":") => false,
                        (at, c) => return Err(format!("byte {at}: polygon flag '{c}' is neither '<' nor ':'")),
                    };
                    polys.push(Poly { start: idx.len(), count: n, closed });
                    read_vertices(t, n, npts, &mut idx)?;
                }
                other => {
                    return Err(format!(
                        "byte {at}: primitive '{other}' is not read from ASCII .geo (particles and polygons are; \
                         save meshes as .bgeo)"
                    ))
                }
            }
            t.skip_group()?; // primitive attribute values
            i += 1;
        }
    }
    Ok((part, idx, polys))
}

fn read_vertices(t: &mut Tokens, n: usize, npts: usize, out: &mut Vec<usize>) -> R<()> {
    for _ in 0..n {
        let (at, i): (usize, usize) = t.parse_at("point index")?;
        if i >= npts {
            return Err(format!("byte {at}: vertex refers to point {i} of {npts}"));
        }
        out.push(i);
        t.skip_group()?; // vertex attribute values
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const GEO: &str = "PGEOMETRY V5\nNPoints 4 NPrims 3\nNPointGroups 0 NPrimGroups 0\n\
        NPointAttrib 3 NVertexAttrib 1 NPrimAttrib 0 NAttrib 0\nPointAttrib\nradius 1 float 0.1\n\
        v 3 vector 0 0 0\nname 1 index 2 a b\n\
        0 0 0 1 (0.5 1 0 0 0)\n1 0 0 1 (0.25 0 1 0 1)\n1 1 0 1 (1 0 0 1 -1)\n0 1 0 1 (2 0 0 0 0)\n\
        VertexAttrib\nuv 3 float 0 0 0\n\
        Part 2 0 [0 0 0] 3 [0 0 0]\nRun 2 Poly\n 3 < 0 [0 0 0] 1 [1 0 0] 2 [1 1 0]\n 2 : 2 [0 0 0] 3 [0 0 0]\n\
        beginExtra\nendExtra\n";

    #[test]
    fn particles_and_polygons_copy_their_points_and_attributes() {
        let g = read_geo_ascii(GEO).unwrap();
        let p = g.particles.unwrap();
        assert_eq!(p.len, 2);
        assert_eq!(p.vector("P").unwrap(), &[[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
        assert_eq!(p.float("radius").unwrap(), &[0.5, 2.0]);
        assert_eq!(p.vector("v").unwrap()[0], [1.0, 0.0, 0.0]);
        let pl = g.polygons.unwrap();
        assert_eq!(pl.polys.len(), 2);
        assert!(pl.polys[0].closed && !pl.polys[1].closed);
        assert_eq!(pl.points.len, 5);
        assert_eq!(pl.points.float("radius").unwrap(), &[0.5, 0.25, 1.0, 1.0, 2.0]);
        let Some(AttrData::Str { table, indices }) = pl.points.get("name") else { panic!() };
        assert_eq!(
            (table.as_slice(), indices.as_slice()),
            (&["".into(), "a".into(), "b".into()][..], &[1, 2, 0, 0, 1][..])
        );
        assert_eq!(pl.poly_attrs.int("is_closed").unwrap(), &[1, 0]);
    }

    #[test]
    fn malformed_files_name_the_byte() {
        let e = read_geo_ascii("PGEOMETRY V4\n").unwrap_err();
        assert!(e.starts_with("byte 10:") && e.contains("V4"), "{e}");
        let bad = GEO.replace("2 : 2", "2 : 9");
        let e = read_geo_ascii(&bad).unwrap_err();
        assert!(e.contains("point 9 of 4"), "{e}");
        let at: usize = e["byte ".len()..e.find(':').unwrap()].parse().unwrap();
        assert_eq!(&bad[at..at + 1], "9");
        let mesh = GEO.replace("Run 2 Poly", "Mesh 2 2 Bilinear");
        assert!(read_geo_ascii(&mesh).unwrap_err().contains("Mesh"));
        for n in 0..GEO.len() {
            let _ = read_geo_ascii(&GEO[..n]); // never panics
        }
    }
}
