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
    /// Groups of `GROUP`³ tiles per axis (the last ones partial where `tres` is not a
    /// multiple of `GROUP`), and each group's `Group` state: a walk crosses a group whose
    /// tiles are all alike at once (`voxel_intersect::clear_layers`).
    pub gres: [usize; 3],
    groups: Vec<Group>,
}

/// Tiles per group edge.
pub const GROUP: usize = 8;

/// Whether a group's tiles are all clear, none is, or some are.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Group {
    Mixed,
    NoneClear,
    AllClear,
}

impl Occupancy {
    pub fn of(buf: &VoxelBuffer) -> Occupancy {
        let res = buf.res();
        let tres = res.map(|r| r.div_ceil(TILE));
        let n = tres.iter().product::<usize>();
        // Each tile is read until its first nonzero voxel (most nonzero tiles stop at once).
        let zero: Vec<bool> = (0..n)
            .into_par_iter()
            .with_min_len(256)
            .map(|t| {
                let tc = coords(t, tres);
                let lo = tc.map(|c| c * TILE);
                let hi = [0, 1, 2].map(|a| (lo[a] + TILE).min(res[a]));
                match buf.storage() {
                    Storage::Dense(d) => (lo[2]..hi[2]).all(|k| {
                        (lo[1]..hi[1]).all(|j| {
                            let row = res[0] * (j + res[1] * k);
                            d[row + lo[0]..row + hi[0]].iter().all(|v| *v == [0.0; 3])
                        })
                    }),
                    Storage::DenseGrey(g) => (lo[2]..hi[2])
                        .all(|k| (lo[1]..hi[1]).all(|j| g.row(j, k)[lo[0]..hi[0]].iter().all(|v| *v == 0.0))),
                    // A tile lies inside one block when blocks (powers of two) are ≥ 4.
                    Storage::Sparse(b) if b.block_size() >= TILE => {
                        let (o, m) = (b.order, b.block_size() - 1);
                        let bi = (lo[0] >> o) + b.bres[0] * ((lo[1] >> o) + b.bres[1] * (lo[2] >> o));
                        b.blocks[bi].as_ref().is_none_or(|block| {
                            (lo[2]..hi[2]).all(|k| {
                                (lo[1]..hi[1]).all(|j| {
                                    let row = ((j & m) << o) + ((k & m) << (2 * o));
                                    block[row + (lo[0] & m)..row + (lo[0] & m) + (hi[0] - lo[0])]
                                        .iter()
                                        .all(|v| *v == [0.0; 3])
                                })
                            })
                        })
                    }
                    Storage::Sparse(_) => (lo[2]..hi[2])
                        .all(|k| (lo[1]..hi[1]).all(|j| (lo[0]..hi[0]).all(|i| buf.value(i, j, k) == [0.0; 3]))),
                }
            })
            .collect();
        // Clear: zero with all 26 neighbours, the 3³ box's AND taken one axis at a time.
        let clear = (0..3).fold(zero, |v, a| zero_with_neighbours_along(&v, tres, a));
        let (gres, groups) = groups_of(tres, &clear);
        Occupancy { tres, clear, gres, groups }
    }

    /// The state of the group at flat index x + gres[0] · (y + gres[1] · z).
    #[inline]
    pub fn group_at(&self, i: usize) -> Group {
        self.groups[i]
    }

    /// Whether tile (x, y, z) is clear (the walk keeps the flat index: `is_clear_at`).
    #[cfg(test)]
    pub fn is_clear(&self, x: usize, y: usize, z: usize) -> bool {
        self.is_clear_at(flat([x, y, z], self.tres))
    }

    /// Whether the tile at flat index x + tres[0] · (y + tres[1] · z) is clear.
    #[inline]
    pub fn is_clear_at(&self, i: usize) -> bool {
        self.clear[i]
    }

    /// The number of clear tiles.
    #[cfg(test)]
    pub fn clear_tiles(&self) -> usize {
        self.clear.iter().filter(|c| **c).count()
    }
}

/// `zero` AND its two neighbours along axis `a`, cell by cell. Beyond the grid counts as
/// zero: reads clamp to the edge voxels, which are in the grid. Three of these make the
/// 3³ box's AND in 9 reads a tile, not 27.
fn zero_with_neighbours_along(zero: &[bool], tres: [usize; 3], a: usize) -> Vec<bool> {
    let stride = [1, tres[0], tres[0] * tres[1]][a];
    let mut out = Vec::with_capacity(zero.len());
    for z in 0..tres[2] {
        for y in 0..tres[1] {
            for x in 0..tres[0] {
                let (t, c) = (flat([x, y, z], tres), [x, y, z][a]);
                out.push(zero[t] && (c == 0 || zero[t - stride]) && (c + 1 == tres[a] || zero[t + stride]));
            }
        }
    }
    out
}

/// Cell (x, y, z)'s flat index x + res[0] · (y + res[1] · z) in a grid of `res` cells.
#[inline]
fn flat([x, y, z]: [usize; 3], res: [usize; 3]) -> usize {
    x + res[0] * (y + res[1] * z)
}

/// The cell at flat index `i` (`flat`'s inverse).
fn coords(i: usize, res: [usize; 3]) -> [usize; 3] {
    [i % res[0], (i / res[0]) % res[1], i / (res[0] * res[1])]
}

/// Each `GROUP`³ group's state from the tiles' clear flags.
fn groups_of(tres: [usize; 3], clear: &[bool]) -> ([usize; 3], Vec<Group>) {
    let gres = tres.map(|r| r.div_ceil(GROUP));
    let groups = (0..gres.iter().product::<usize>())
        .into_par_iter()
        .with_min_len(64)
        .map(|g| {
            let gc = coords(g, gres);
            let tiles = |a: usize| gc[a] * GROUP..(gc[a] * GROUP + GROUP).min(tres[a]);
            let (mut any, mut all) = (false, true);
            for z in tiles(2) {
                for y in tiles(1) {
                    for x in tiles(0) {
                        let c = clear[flat([x, y, z], tres)];
                        (any, all) = (any | c, all & c);
                    }
                }
            }
            match (any, all) {
                (_, true) => Group::AllClear,
                (false, _) => Group::NoneClear,
                _ => Group::Mixed,
            }
        })
        .collect();
    (gres, groups)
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

    /// A group is all clear, none clear or mixed as its tiles are, partial groups at the
    /// far faces included.
    #[test]
    fn groups_are_as_their_tiles() {
        let m = Mapping::from_bounds(&BBox { min: DVec3::ZERO, max: DVec3::ONE }, [40, 36, 70]);
        let mut b = VoxelBuffer::dense(m);
        // Tiles 10 × 9 × 18 in groups 2 × 2 × 3 (of 8³ tiles, the far ones partial).
        let o = Occupancy::of(&b);
        assert_eq!(o.gres, [2, 2, 3]);
        assert!((0..12).all(|g| o.group_at(g) == Group::AllClear));
        // One voxel in tile (9, 8, 17): tiles (8..=9, 7..=8, 16..=17) are not clear. They
        // fill the partial group (1, 1, 2) (tiles 8..=9, 8, 16..=17) and are some of the
        // tiles of group (1, 0, 2) (y tiles 0..=7).
        b.set(39, 35, 69, [0.5; 3]);
        let o = Occupancy::of(&b);
        let at = |x: usize, y: usize, z: usize| o.group_at(x + 2 * (y + 2 * z));
        assert_eq!((at(1, 1, 2), at(1, 0, 2)), (Group::NoneClear, Group::Mixed));
        assert_eq!((0..12).filter(|&g| o.group_at(g) == Group::AllClear).count(), 10);
        // Every voxel set: no tile is clear.
        crate::field::buffer::fill(&mut b, |_| [1.0; 3]);
        let o = Occupancy::of(&b);
        assert!((0..12).all(|g| o.group_at(g) == Group::NoneClear));
    }

    /// The three one-axis passes are the 3³ box's AND as written out, 27 reads a tile
    /// (past the grid counting as zero), on grids thin and thick in every axis.
    #[test]
    fn axis_passes_are_the_box_and() {
        let mut rng = crate::util::rand::Rand48::new(8);
        for tres in [[1, 1, 1], [5, 3, 7], [10, 1, 4], [2, 9, 1], [8, 8, 8]] {
            for density in [0.02, 0.2, 0.6] {
                let n = tres.iter().product::<usize>();
                let zero: Vec<bool> = (0..n).map(|_| rng.nextf() > density).collect();
                let is_zero = |c: [i64; 3]| {
                    (0..3).any(|a| c[a] < 0 || c[a] >= tres[a] as i64) || zero[flat(c.map(|v| v as usize), tres)]
                };
                let want: Vec<bool> = (0..n)
                    .map(|t| {
                        let c = coords(t, tres).map(|v| v as i64);
                        (-1..=1)
                            .all(|dz| (-1..=1).all(|dy| (-1..=1).all(|dx| is_zero([c[0] + dx, c[1] + dy, c[2] + dz]))))
                    })
                    .collect();
                let got = (0..3).fold(zero.clone(), |v, a| zero_with_neighbours_along(&v, tres, a));
                assert_eq!(got, want, "{tres:?} at {density}");
            }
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
        // The same voxel, grey, kept one channel each.
        let mut grey = VoxelBuffer::dense(dense.mapping.clone());
        grey.set(39, 19, 21, [1e-30; 3]);
        grey.compact();
        assert!(matches!(grey.storage(), Storage::DenseGrey(_)));
        let g = Occupancy::of(&grey);
        assert_eq!(g.clear, o.clear);
    }
}
