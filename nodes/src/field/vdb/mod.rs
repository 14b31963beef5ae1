//! OpenVDB interchange: `ReadVDB` and `WriteVDB`.
//!
//! The reader and writer are our own (no maintained Rust crate writes VDB, and the one
//! reader does not refuse bad files cleanly). They follow OpenVDB's `io` code for file
//! format 222 to 224 (OpenVDB 3 to 11): `bytes` is a bounds-checked cursor, `blosc` the
//! blosc 1 frame decoder, `format` the constants and grid model, `read` and `write` the
//! file layout, and `convert` the reconciliation of VDB's index space (voxel centres at
//! integers) with PVR's voxel space (centres at i + 0.5).
//!
//! ```text
//! header   magic " BDV" i64 | version u32 | library u32 u32 | offsets u8 | uuid [36] | metadata
//! grids    count u32, then per grid:
//!          name | type "Tree_float_5_4_3" (+ "_HalfFloat") | instance parent | grid, block, end i64
//!          compression u32 | metadata | transform | topology | leaf buffers
//! topology buffers i32 | background | root tiles | root children → internal 5 → internal 4 → leaf masks
//! values   flag u8 | inactive values | selection mask | data (raw, or i64 size + zip/blosc)
//! ```

pub mod blosc;
pub mod bytes;
pub mod convert;
pub mod format;
pub mod nodes;
pub mod read;
pub mod write;

pub use convert::{grid_to_buffer, GridKind, ReadOptions, Structure};
pub use read::open;
