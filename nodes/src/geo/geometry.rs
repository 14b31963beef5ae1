//! The Geometry value (PVR `Geo::Geometry`, 2.2–2.5): particles, polygons and meshes,
//! each with its own point table, plus per-polygon and per-mesh attribute tables.
//!
//! The points of one polygon are contiguous (PVR's line primitives rely on it), so
//! polygons given by arbitrary point indices get their points duplicated, as PVR's
//! `Geometry::read` does for every Houdini polygon.

use pvr_engine::Data;

use super::attr::{AttrData, AttrTable};

/// One polygon: `count` contiguous points starting at `start`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Poly {
    pub start: usize,
    pub count: usize,
    pub closed: bool,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Polygons {
    pub points: AttrTable,
    pub polys: Vec<Poly>,
    /// One row per polygon.
    pub poly_attrs: AttrTable,
}

/// One mesh: rows × cols points starting at `start`, point = start + row·cols + col.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mesh {
    pub start: usize,
    pub rows: usize,
    pub cols: usize,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Meshes {
    pub points: AttrTable,
    pub meshes: Vec<Mesh>,
    /// One row per mesh.
    pub mesh_attrs: AttrTable,
}

impl Meshes {
    /// PVR `Meshes::computeDerivatives`: vector attributes `dPds` (along columns) and
    /// `dPdt` (along rows) by central differences, one-sided at the borders.
    pub fn compute_derivatives(&mut self) {
        let Some(p) = self.points.vector("P").map(|p| p.to_vec()) else { return };
        let (mut ds, mut dt) = (vec![[0.0f32; 3]; p.len()], vec![[0.0f32; 3]; p.len()]);
        let diff = |a: [f32; 3], b: [f32; 3], s: f32| [(b[0] - a[0]) * s, (b[1] - a[1]) * s, (b[2] - a[2]) * s];
        for m in &self.meshes {
            let at = |r: usize, c: usize| m.start + r * m.cols + c;
            for r in 0..m.rows {
                for c in 0..m.cols {
                    let (c0, c1) = (c.saturating_sub(1), (c + 1).min(m.cols - 1));
                    let (r0, r1) = (r.saturating_sub(1), (r + 1).min(m.rows - 1));
                    let sc = if c1 > c0 { 1.0 / (c1 - c0) as f32 } else { 0.0 };
                    let sr = if r1 > r0 { 1.0 / (r1 - r0) as f32 } else { 0.0 };
                    ds[at(r, c)] = diff(p[at(r, c0)], p[at(r, c1)], sc);
                    dt[at(r, c)] = diff(p[at(r0, c)], p[at(r1, c)], sr);
                }
            }
        }
        self.points.set_vector("dPds", ds);
        self.points.set_vector("dPdt", dt);
    }
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Geometry {
    /// Point table of the particle system; `P` is a vector attribute.
    pub particles: Option<AttrTable>,
    pub polygons: Option<Polygons>,
    pub meshes: Option<Meshes>,
    /// Global (detail) attributes, one row.
    pub global_attrs: AttrTable,
}

impl Geometry {
    pub fn num_points(&self) -> usize {
        self.particles.as_ref().map_or(0, |t| t.len)
    }
    pub fn particles_only(points: AttrTable) -> Geometry {
        Geometry { particles: Some(points), ..Default::default() }
    }
}

fn attr_list(t: &AttrTable) -> String {
    t.attrs.iter().map(|(n, a)| format!("{n}:{}", a.type_name())).collect::<Vec<_>>().join(", ")
}

impl Data for Geometry {
    fn summary(&self) -> String {
        let mut parts = Vec::new();
        if let Some(p) = &self.particles {
            parts.push(format!("{} points [{}]", p.len, attr_list(p)));
        }
        if let Some(p) = &self.polygons {
            parts.push(format!("{} polygons, {} points [{}]", p.polys.len(), p.points.len, attr_list(&p.points)));
        }
        if let Some(m) = &self.meshes {
            parts.push(format!("{} meshes, {} points [{}]", m.meshes.len(), m.points.len, attr_list(&m.points)));
        }
        if parts.is_empty() {
            "empty geometry".into()
        } else {
            parts.join("; ")
        }
    }
    fn size_bytes(&self) -> usize {
        self.particles.as_ref().map_or(0, AttrTable::bytes)
            + self.polygons.as_ref().map_or(0, |p| p.points.bytes() + p.polys.len() * 24)
            + self.meshes.as_ref().map_or(0, |m| m.points.bytes() + m.meshes.len() * 24)
            + 64
    }
}

impl AttrTable {
    /// Adds or replaces a vector attribute.
    pub fn set_vector(&mut self, name: &str, values: Vec<[f32; 3]>) {
        match self.attrs.iter_mut().find(|(n, _)| n == name) {
            Some((_, a)) => *a = AttrData::Vector(values),
            None => self.attrs.push((name.to_string(), AttrData::Vector(values))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivatives_use_central_differences_inside_and_one_sided_at_borders() {
        // A 2x3 mesh on the plane z = 0 with x = 2·col, y = 3·row.
        let p: Vec<[f32; 3]> =
            (0..2).flat_map(|r| (0..3).map(move |c| [2.0 * c as f32, 3.0 * r as f32, 0.0])).collect();
        let mut m = Meshes {
            points: AttrTable { len: 6, attrs: vec![("P".into(), AttrData::Vector(p))] },
            meshes: vec![Mesh { start: 0, rows: 2, cols: 3 }],
            mesh_attrs: AttrTable::default(),
        };
        m.compute_derivatives();
        let ds = m.points.vector("dPds").unwrap();
        let dt = m.points.vector("dPdt").unwrap();
        assert_eq!(ds[1], [2.0, 0.0, 0.0]);
        assert_eq!(ds[0], [2.0, 0.0, 0.0]);
        assert_eq!(dt[4], [0.0, 3.0, 0.0]);
    }
}
