//! Shared math: Imath-compatible helpers, random streams, curves, boxes; zeroed bulk memory
//! and cached data unpacked on first use.

pub mod bbox;
pub mod curve;
pub mod expf;
pub mod lookup_curve;
pub mod math;
pub mod rand;
pub mod reference;
pub mod unpack_once;
pub mod zeroed;
