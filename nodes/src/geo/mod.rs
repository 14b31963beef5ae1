//! Geometry (PVR chapter 2): attribute tables, particles, polygons and meshes, and the
//! nodes that make or read them.

pub mod attr;
pub mod bgeo;
pub mod geo_ascii;
pub mod geometry;
pub mod inline;
pub mod particles;
pub mod ply;
pub mod read_geometry;

pub use attr::{AttrData, AttrTable};
pub use bgeo::select as bgeo_select;
pub use geometry::Geometry;
