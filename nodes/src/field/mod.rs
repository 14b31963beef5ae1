//! Voxel buffers (PVR chapter 3): mappings, storage, interpolation.

pub mod buffer;
pub mod buffer_file;
pub mod dense_grey;
#[cfg(target_arch = "x86_64")]
mod dense_grey_avx2;
pub mod grey_voxels;
pub mod interp;
pub mod mapping;
pub mod occupancy;
mod packed;
pub mod vdb;

pub use buffer::VoxelBuffer;
pub use mapping::Mapping;
