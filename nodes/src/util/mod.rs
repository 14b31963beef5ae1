//! Shared math: Imath-compatible helpers, random streams, curves, boxes; zeroed bulk memory.

pub mod bbox;
pub mod curve;
pub mod lookup_curve;
pub mod math;
pub mod rand;
pub mod reference;
pub mod zeroed;
