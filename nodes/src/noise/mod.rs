//! Noise (PVR chapter 4): OSL gradient noise and fractional-octave fBm.

pub mod fbm;
pub mod fbm_batch;
pub mod perlin;
#[cfg(target_arch = "x86_64")]
mod perlin_avx2;
#[cfg(target_arch = "x86_64")]
mod perlin_sse2;

pub use fbm::Fbm;
pub use perlin::{perlin3, perlin3_vec, NoiseKind};
