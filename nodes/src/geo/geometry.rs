//! The Geometry value (PVR `Geo::Geometry`): particles (and, later, polygons and meshes)
//! with their attribute tables.

use pvr_engine::Data;

use super::attr::AttrTable;

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Geometry {
    /// Point table of the particle system; `P` is a vector attribute.
    pub particles: Option<AttrTable>,
}

impl Geometry {
    pub fn num_points(&self) -> usize {
        self.particles.as_ref().map_or(0, |t| t.len)
    }
}

impl Data for Geometry {
    fn summary(&self) -> String {
        let p = self.particles.as_ref();
        let attrs: Vec<String> =
            p.map(|t| t.attrs.iter().map(|(n, a)| format!("{n}:{}", a.type_name())).collect()).unwrap_or_default();
        format!("{} points [{}]", self.num_points(), attrs.join(", "))
    }
    fn size_bytes(&self) -> usize {
        self.particles.as_ref().map_or(0, AttrTable::bytes) + 64
    }
}
