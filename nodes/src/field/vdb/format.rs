//! OpenVDB file-format constants and the grid data model shared by the reader and writer
//! (OpenVDB `io/Archive.cc`, `io/Compression.h`, `tree/RootNode.h`, `InternalNode.h`,
//! `LeafNode.h`). Only the standard 5-4-3 tree is used by production files.

use glam::DMat4;

pub const MAGIC: i64 = 0x5644_4220; // " BDV"
/// Node-mask compression and per-grid compression flags (OpenVDB 3.0).
pub const MIN_VERSION: u32 = 222;
/// Multi-pass I/O: the format OpenVDB 6 to 11 write.
pub const VERSION: u32 = 224;

pub const COMPRESS_ZIP: u32 = 0x1;
pub const COMPRESS_ACTIVE_MASK: u32 = 0x2;
pub const COMPRESS_BLOSC: u32 = 0x4;

/// Per-node flag saying which inactive values were left out (`io::readCompressedValues`).
pub mod mask_meta {
    pub const NO_MASK_OR_INACTIVE_VALS: u8 = 0;
    pub const NO_MASK_AND_MINUS_BG: u8 = 1;
    pub const NO_MASK_AND_ONE_INACTIVE_VAL: u8 = 2;
    pub const MASK_AND_NO_INACTIVE_VALS: u8 = 3;
    pub const MASK_AND_ONE_INACTIVE_VAL: u8 = 4;
    pub const MASK_AND_TWO_INACTIVE_VALS: u8 = 5;
    pub const NO_MASK_AND_ALL_VALS: u8 = 6;
}

pub const HALF_SUFFIX: &str = "_HalfFloat";
/// OpenVDB separates a duplicate grid name from its index with this byte.
pub const UNIQUE_SUFFIX_SEP: char = '\u{1e}';

/// log2 of the node edge per level, root children first: 5-4-3.
pub const LOG2_INTERNAL5: u32 = 5;
pub const LOG2_INTERNAL4: u32 = 4;
pub const LOG2_LEAF: u32 = 3;
pub const LEAF_VOXELS: usize = 512;
/// Voxel edge of an internal-5 node: 2^(5+4+3).
pub const ROOT_CHILD_SPAN: i32 = 4096;

/// Scalar type and component count of a grid's values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ValueType {
    pub comps: usize,
    pub double: bool,
}

impl ValueType {
    /// From the tree type's value name (`Tree_<name>_5_4_3`).
    pub fn from_name(name: &str) -> Option<ValueType> {
        match name {
            "float" => Some(ValueType { comps: 1, double: false }),
            "double" => Some(ValueType { comps: 1, double: true }),
            "vec3s" => Some(ValueType { comps: 3, double: false }),
            "vec3d" => Some(ValueType { comps: 3, double: true }),
            _ => None,
        }
    }
    pub fn name(&self) -> &'static str {
        match (self.comps, self.double) {
            (1, false) => "float",
            (1, true) => "double",
            (_, false) => "vec3s",
            (_, true) => "vec3d",
        }
    }
    /// Bytes of one full-precision value.
    pub fn size(&self) -> usize {
        self.comps * if self.double { 8 } else { 4 }
    }
}

/// A grid metadata value. Types pvr-graph does not use keep only their type name.
#[derive(Clone, Debug, PartialEq)]
pub enum Meta {
    Str(String),
    Bool(bool),
    Int(i64),
    Float(f64),
    Vec3i([i32; 3]),
    Mat4d([f64; 16]),
    Other(String),
}

/// An 8³ leaf: its origin in index space, active mask (x-major bit order,
/// `n = x·64 + y·8 + z`) and `512 · comps` values, active and inactive alike.
#[derive(Clone, Debug, PartialEq)]
pub struct Leaf {
    pub origin: [i32; 3],
    pub mask: [u64; 8],
    pub values: Vec<f32>,
}

/// A constant cube of `size³` voxels stored above leaf level.
#[derive(Clone, Debug, PartialEq)]
pub struct Tile {
    pub origin: [i32; 3],
    pub size: i32,
    pub value: [f32; 3],
    pub active: bool,
}

/// One grid, fully read.
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    pub name: String,
    pub value_type: ValueType,
    pub half: bool,
    pub background: [f32; 3],
    /// Index space → world space, column-vector convention (OpenVDB's row-vector
    /// matrix transposed). Index point ijk is the centre of voxel ijk.
    pub index_to_world: DMat4,
    /// The map's OpenVDB type name (`UniformScaleTranslateMap`, `AffineMap`, ...).
    pub map_type: String,
    pub metadata: Vec<(String, Meta)>,
    pub leaves: Vec<Leaf>,
    pub tiles: Vec<Tile>,
}

impl Grid {
    pub fn meta(&self, name: &str) -> Option<&Meta> {
        self.metadata.iter().find(|(n, _)| n == name).map(|(_, m)| m)
    }
    pub fn class(&self) -> &str {
        match self.meta("class") {
            Some(Meta::Str(s)) => s,
            _ => "unknown",
        }
    }
    pub fn active_voxel_count(&self) -> u64 {
        let leaf: u64 = self.leaves.iter().map(|l| l.mask.iter().map(|w| w.count_ones() as u64).sum::<u64>()).sum();
        let tiles: u64 = self.tiles.iter().filter(|t| t.active).map(|t| (t.size as u64).pow(3)).sum();
        leaf + tiles
    }
}

/// Coordinates of bit `n` in a node of edge 2^log2 (x-major: `n = (x << 2·log2) + (y << log2) + z`).
#[inline]
pub fn bit_xyz(n: usize, log2: u32) -> [i32; 3] {
    let m = (1usize << log2) - 1;
    [(n >> (2 * log2)) as i32, ((n >> log2) & m) as i32, (n & m) as i32]
}

#[inline]
pub fn bit_on(mask: &[u64], n: usize) -> bool {
    mask[n >> 6] >> (n & 63) & 1 == 1
}

pub fn count_on(mask: &[u64]) -> usize {
    mask.iter().map(|w| w.count_ones() as usize).sum()
}

/// Sort key of a leaf origin in a 5-4-3 tree's depth-first order.
pub fn tree_order(o: [i32; 3]) -> ([i32; 3], usize, usize) {
    let root = o.map(|v| v.div_euclid(ROOT_CHILD_SPAN) * ROOT_CHILD_SPAN);
    let idx = |shift: u32, log2: u32| {
        let c = o.map(|v| ((v.rem_euclid(ROOT_CHILD_SPAN) >> shift) & ((1 << log2) - 1)) as usize);
        (c[0] << (2 * log2)) + (c[1] << log2) + c[2]
    };
    (root, idx(7, 5), idx(3, 4))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bit_order_is_x_major() {
        assert_eq!(bit_xyz(0, 3), [0, 0, 0]);
        assert_eq!(bit_xyz(1, 3), [0, 0, 1]);
        assert_eq!(bit_xyz(8, 3), [0, 1, 0]);
        assert_eq!(bit_xyz(64 * 5 + 8 * 2 + 7, 3), [5, 2, 7]);
        assert_eq!(bit_xyz((31 << 10) + 3, 5), [31, 0, 3]);
        let mask = [0b1010u64, 1 << 63];
        assert!(bit_on(&mask, 1) && !bit_on(&mask, 2) && bit_on(&mask, 127));
        assert_eq!(count_on(&mask), 3);
    }
}
