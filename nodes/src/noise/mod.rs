//! Noise (PVR chapter 4): OSL gradient noise and fractional-octave fBm.

pub mod fbm;
pub mod perlin;

pub use fbm::Fbm;
pub use perlin::{perlin3, perlin3_vec, NoiseKind};
