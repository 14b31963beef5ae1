//! Geometry (PVR chapter 2): attribute tables and the Geometry value.

pub mod attr;
pub mod geometry;
pub mod particles;

pub use attr::{AttrData, AttrTable};
pub use geometry::Geometry;
