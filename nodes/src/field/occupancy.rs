//! Where a voxel buffer is clear: the map empty-space skipping reads.
//!
//! The buffer is cut into 4³ tiles. A tile is zero when every voxel in it is 0 in every
//! channel (or unallocated); it is *clear* when it and its 26 neighbours are zero. Every
//! interpolation reads voxels within 2.5 of the point (`Interpolation::reach`), so any
//! point in a clear tile, or within 1.5 voxels of one, samples exactly 0: the slack
//! absorbs any rounding in where a ray's sample lands. (Most of a modeler's allocated
//! blocks around a pyroclastic sphere are zero beyond its surface.) Unlike block
//! allocation, which PVR's empty-space optimisers read and which therefore shapes the
//! sample grid, this map only lets a raymarcher step over samples that would be 0.

use rayon::prelude::*;

use super::buffer::Storage;
use super::VoxelBuffer;

/// Tile edge, in voxels: at least the largest interpolation reach plus 1.5.
pub const TILE: usize = 4;

pub struct Occupancy {
    /// Tiles per axis.
    pub tres: [usize; 3],
    clear: Vec<bool>,
}

impl Occupancy {
    pub fn of(buf: &VoxelBuffer) -> Occupancy {
        let res = buf.res();
        let tres = res.map(|r| r.div_ceil(TILE));
        let n = tres.iter().product::<usize>();
        let coords = |t: usize| [t % tres[0], (t / tres[0]) % tres[1], t / (tres[0] * tres[1])];
        let tile_of = |i: usize, j: usize, k: usize| i / TILE + tres[0] * (j / TILE + tres[1] * (k / TILE));
        // The tiles holding a nonzero voxel, found by reading the storage in its own order.
        let nonzero: Vec<usize> = match &buf.storage {
            Storage::Dense(d) => (0..res[2])
                .into_par_iter()
                .flat_map_iter(|k| {
                    // The slice's tiles, each noted once.
                    let mut seen = vec![false; tres[0] * tres[1]];
                    for j in 0..res[1] {
                        let row = &d[res[0] * (j + res[1] * k)..][..res[0]];
                        for (i, v) in row.iter().enumerate() {
                            if *v != [0.0; 3] {
                                seen[i / TILE + tres[0] * (j / TILE)] = true;
                            }
                        }
                    }
                    let base = tres[0] * tres[1] * (k / TILE);
                    seen.into_iter().enumerate().filter(|(_, s)| *s).map(move |(t, _)| base + t)
                })
                .collect(),
            Storage::Sparse(b) => {
                let (bs, o) = (b.block_size(), b.order);
                (0..b.blocks.len())
                    .into_par_iter()
                    .flat_map_iter(|bi| {
                        let mut hit = Vec::new();
                        if let Some(block) = &b.blocks[bi] {
                            let origin = [bi % b.bres[0], (bi / b.bres[0]) % b.bres[1], bi / (b.bres[0] * b.bres[1])];
                            for (vi, v) in block.iter().enumerate() {
                                let (i, j, k) = (vi & (bs - 1), (vi >> o) & (bs - 1), vi >> (2 * o));
                                let (i, j, k) = (origin[0] * bs + i, origin[1] * bs + j, origin[2] * bs + k);
                                if *v != [0.0; 3] && i < res[0] && j < res[1] && k < res[2] {
                                    hit.push(tile_of(i, j, k));
                                }
                            }
                        }
                        hit.sort_unstable();
                        hit.dedup();
                        hit
                    })
                    .collect()
            }
        };
        let mut zero = vec![true; n];
        for t in nonzero {
            zero[t] = false;
        }
        let is_zero = |x: i64, y: i64, z: i64| {
            let out = |v: i64, a: usize| v < 0 || v >= tres[a] as i64;
            // Beyond the grid, reads clamp to the edge voxels, which are in the grid.
            out(x, 0) || out(y, 1) || out(z, 2) || zero[x as usize + tres[0] * (y as usize + tres[1] * z as usize)]
        };
        let clear = (0..n)
            .into_par_iter()
            .map(|t| {
                let c = coords(t).map(|v| v as i64);
                (-1..=1).all(|dz| (-1..=1).all(|dy| (-1..=1).all(|dx| is_zero(c[0] + dx, c[1] + dy, c[2] + dz))))
            })
            .collect();
        Occupancy { tres, clear }
    }

    /// Whether tile (x, y, z) is clear.
    #[inline]
    pub fn is_clear(&self, x: usize, y: usize, z: usize) -> bool {
        self.clear[x + self.tres[0] * (y + self.tres[1] * z)]
    }

    /// The number of clear tiles.
    pub fn clear_tiles(&self) -> usize {
        self.clear.iter().filter(|c| **c).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Mapping;
    use crate::util::bbox::BBox;
    use glam::DVec3;

    #[test]
    fn tiles_are_wider_than_every_interpolation_reads_plus_the_slack() {
        use crate::field::interp::Interpolation;
        for name in Interpolation::NAMES {
            assert!(Interpolation::from_name(name).reach() + 1.5 <= TILE as f64, "{name}");
        }
    }

    #[test]
    fn clear_tiles_have_only_zero_neighbours() {
        let m = Mapping::from_bounds(&BBox { min: DVec3::ZERO, max: DVec3::ONE }, [40, 20, 22]);
        let mut sparse = VoxelBuffer::sparse(m.clone(), 8);
        sparse.set(1, 1, 1, [0.0; 3]); // allocated, still zero
        sparse.set(21, 10, 10, [0.0, 0.5, 0.0]); // tile (5, 2, 2)
        let o = Occupancy::of(&sparse);
        assert_eq!(o.tres, [10, 5, 6]);
        assert!(o.is_clear(0, 0, 0) && o.is_clear(3, 2, 2) && o.is_clear(9, 4, 5));
        for (x, y, z) in [(4, 1, 1), (5, 2, 2), (6, 3, 3), (4, 3, 1)] {
            assert!(!o.is_clear(x, y, z), "({x} {y} {z})");
        }
        assert_eq!(o.clear_tiles(), 300 - 27);
        let mut dense = VoxelBuffer::dense(m);
        dense.set(39, 19, 21, [1e-30, 0.0, 0.0]);
        let o = Occupancy::of(&dense);
        assert!(!o.is_clear(9, 4, 5) && !o.is_clear(8, 3, 4) && o.is_clear(7, 3, 4));
        assert_eq!(o.clear_tiles(), 300 - 8);
    }
}
