//! Grey dense voxels (`Storage::DenseGrey`): one float a voxel, x fastest, then y, then
//! z, each z plane padded so that planes do not share cache sets.
//!
//! A plane of 256 × 256 floats is 4,096 cache lines. The L1 picks a line's set (of 64)
//! from the low bits of its address, so the same row of every plane falls into one set,
//! whose 8 ways then hold 8 planes' rows. A ray marching along z reads a new plane at
//! every step, and its neighbour, which reads the same lines a moment later, finds them
//! evicted. So planes of 64 KB or more are padded to whole lines, 9 more than a multiple
//! of 64: each plane's rows sit 9 sets on from the last one's, and a cell's four rows
//! (y and y + 1 in two planes) spread over the sets. One line more per plane helped less
//! (28 → 30 M samples/s on the dense 256³ shadow kernel, one thread), 9 lines most
//! (40; 3, 5, 17, 21 and 33 lines gave 34–40). The padding costs under 4 KB a plane.

use super::buffer::V3f;
use crate::util::zeroed::zeroed;

/// Floats in a 64-byte cache line.
const LINE: usize = 16;

/// The L1's sets, and how many of them each plane moves its rows on.
const SETS: usize = 64;
const SHIFT: usize = 9;

/// Planes of fewer floats (64 KB) are left as they are: padding would cost more of them.
const SMALLEST_PADDED: usize = 16384;

#[derive(Clone, Debug, PartialEq)]
pub struct GreyVoxels {
    data: Vec<f32>,
    res: [usize; 3],
    sz: usize,
}

impl GreyVoxels {
    /// The floats from voxel (i, j, k) to (i, j, k + 1): the plane's res_x · res_y, or
    /// for planes of 64 KB or more, that many in whole lines, SHIFT more than a multiple
    /// of SETS.
    pub fn plane_stride(res: [usize; 3]) -> usize {
        let n = res[0] * res[1];
        if n < SMALLEST_PADDED {
            return n;
        }
        let lines = n.div_ceil(LINE);
        (lines + (SETS + SHIFT - lines % SETS) % SETS) * LINE
    }

    /// The floats a buffer of `res` holds, padding included.
    pub fn len_for(res: [usize; 3]) -> usize {
        match res[2] {
            0 => 0,
            nz => Self::plane_stride(res) * (nz - 1) + res[0] * res[1],
        }
    }

    /// Voxels laid out as `plane_stride` says (`data.len()` must be `len_for(res)`), or
    /// None where the length does not match.
    pub fn from_padded(data: Vec<f32>, res: [usize; 3]) -> Option<GreyVoxels> {
        (data.len() == Self::len_for(res)).then(|| GreyVoxels { data, res, sz: Self::plane_stride(res) })
    }

    /// Voxels in the plain x, y, z order in the first `res` product floats of `data`
    /// (`len_for(res)` floats, the rest zeros: already the padded size, so that nothing
    /// is reallocated), padded in place: planes move back to front, so none is
    /// overwritten before it has moved. None where the length does not match.
    pub fn from_unpadded(mut data: Vec<f32>, res: [usize; 3]) -> Option<GreyVoxels> {
        let (n, sz) = (res[0] * res[1], Self::plane_stride(res));
        if data.len() != Self::len_for(res) {
            return None;
        }
        if sz != n {
            for k in (1..res[2]).rev() {
                data.copy_within(k * n..(k + 1) * n, k * sz);
                data[(k - 1) * sz + n..k * sz].fill(0.0);
            }
        }
        Some(GreyVoxels { data, res, sz })
    }

    /// Dense three-channel voxels `d` (x, y, z order) that are all grey, in place: voxel
    /// v's value moves from word 3v to its padded index, front to back. That index is never
    /// past 3v (planes of 16 K floats or more gain at most 1 K), so no word is written
    /// before it is read. A word that already holds its value is not written, so pages never
    /// touched (empty space) stay unallocated; the freed tail goes back to the system.
    pub fn from_grey_rgb(d: Vec<V3f>, res: [usize; 3]) -> GreyVoxels {
        let (n, sz) = (res[0] * res[1], Self::plane_stride(res));
        let mut words: Vec<f32> = bytemuck::allocation::cast_vec(d);
        let put = |words: &mut [f32], to: usize, v: f32| {
            if words[to].to_bits() != v.to_bits() {
                words[to] = v;
            }
        };
        for k in 0..res[2] {
            for i in 0..n {
                let v = words[3 * (i + n * k)];
                put(&mut words, i + sz * k, v);
            }
            // The padding reads as zeros, as a decoded buffer's does.
            if k + 1 < res[2] {
                for to in k * sz + n..(k + 1) * sz {
                    put(&mut words, to, 0.0);
                }
            }
        }
        words.truncate(Self::len_for(res));
        words.shrink_to_fit();
        GreyVoxels { data: words, res, sz }
    }

    /// Three channels a voxel in the plain x, y, z order.
    pub fn to_rgb(&self) -> Vec<V3f> {
        use rayon::prelude::*;
        let n = self.res[0] * self.res[1];
        let mut rgb = zeroed::<V3f>(n * self.res[2]);
        rgb.par_chunks_mut(n.max(1)).enumerate().for_each(|(k, plane)| {
            for (c, &v) in plane.iter_mut().zip(&self.data[k * self.sz..]) {
                *c = [v; 3];
            }
        });
        rgb
    }

    /// The floats, padding included (a plane every `sz` floats).
    #[inline(always)]
    pub fn data(&self) -> &[f32] {
        &self.data
    }

    #[inline(always)]
    pub fn res(&self) -> [usize; 3] {
        self.res
    }

    /// The row stride (res_x) and the plane stride.
    #[inline(always)]
    pub fn strides(&self) -> (usize, usize) {
        (self.res[0], self.sz)
    }

    #[inline(always)]
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.res[0] * j + self.sz * k
    }

    #[inline(always)]
    pub fn value(&self, i: usize, j: usize, k: usize) -> f32 {
        self.data[self.index(i, j, k)]
    }

    /// Row (j, k)'s res_x voxels.
    pub fn row(&self, j: usize, k: usize) -> &[f32] {
        let start = self.index(0, j, k);
        &self.data[start..start + self.res[0]]
    }

    pub fn memory_bytes(res: [usize; 3]) -> usize {
        Self::len_for(res) * std::mem::size_of::<f32>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Planes of 64 KB or more take whole lines, 9 more than a multiple of 64.
    #[test]
    fn planes_move_nine_sets_on() {
        let lines = |res| GreyVoxels::plane_stride(res) as f64 / 16.0;
        assert_eq!(lines([256, 256, 3]), 4096.0 + 9.0);
        assert_eq!(lines([512, 389, 50]), 12448.0 + 41.0);
        assert_eq!(lines([200, 200, 200]), 2500.0 + 5.0);
        assert_eq!(lines([250, 250, 250]), 3907.0 + 6.0);
        assert_eq!(lines([128, 128, 1]), 1033.0);
        for n in [128, 200, 256, 300, 389, 512, 1000] {
            assert_eq!(lines([n, n + 1, 2]) as usize % 64, 9, "{n}");
        }
        // Under 64 KB: unchanged.
        assert_eq!(GreyVoxels::plane_stride([127, 129, 9]), 127 * 129);
        assert_eq!(GreyVoxels::plane_stride([64, 64, 100]), 4096);
        assert_eq!(GreyVoxels::len_for([256, 256, 3]), 2 * 65680 + 65536);
        assert_eq!(GreyVoxels::len_for([7, 0, 0]), 0);
    }

    /// The three ways in (grey RGB in place, plain floats padded in place, padded floats)
    /// give the same voxels at the same indices, zero padding, and `to_rgb` gives the
    /// voxels back; for padded and unpadded shapes.
    #[test]
    fn every_way_in_gives_the_same_voxels() {
        for res in [[128, 128, 3], [130, 127, 2], [33, 40, 4], [256, 64, 1], [8, 8, 9], [256, 256, 0]] {
            let n: usize = res.iter().product();
            let plain: Vec<f32> = (0..n).map(|v| (v as f32 * 0.37).sin() + (v % 7 == 0) as u8 as f32).collect();
            let rgb: Vec<V3f> = plain.iter().map(|&v| [v; 3]).collect();
            let a = GreyVoxels::from_grey_rgb(rgb.clone(), res);
            let mut prefix = plain.clone();
            prefix.resize(GreyVoxels::len_for(res), 0.0);
            let b = GreyVoxels::from_unpadded(prefix, res).unwrap();
            let c = GreyVoxels::from_padded(a.data().to_vec(), res).unwrap();
            assert_eq!(a.data().len(), GreyVoxels::len_for(res), "{res:?}");
            for g in [&a, &b, &c] {
                assert_eq!(g.data(), a.data(), "{res:?}");
                assert_eq!(g.to_rgb(), rgb, "{res:?}");
                for k in 0..res[2] {
                    for j in 0..res[1] {
                        for i in 0..res[0] {
                            let v = plain[i + res[0] * (j + res[1] * k)];
                            assert_eq!(g.value(i, j, k).to_bits(), v.to_bits(), "{res:?} {i} {j} {k}");
                        }
                        assert_eq!(g.row(j, k)[..], plain[res[0] * (j + res[1] * k)..][..res[0]]);
                    }
                }
                let (n, sz) = (res[0] * res[1], g.strides().1);
                let pad: Vec<f32> = (1..res[2]).flat_map(|k| g.data()[k * sz - (sz - n)..k * sz].to_vec()).collect();
                assert!(pad.iter().all(|v| v.to_bits() == 0), "{res:?}");
            }
            assert!(GreyVoxels::from_padded(vec![0.0; GreyVoxels::len_for(res) + 1], res).is_none());
            assert!(GreyVoxels::from_unpadded(vec![0.0; GreyVoxels::len_for(res) + 1], res).is_none());
        }
    }
}
