//! Splats written in parallel with the bits of writing them one after another.
//!
//! Small points are splatted (PVR 7.4: `writeAntialiasedPoint`, `writePoint`,
//! `writeLine`), and float addition does not reorder: a voxel's value depends on the
//! order of the splats that touch it. So each voxel has one owner, the slab holding it
//! (a z-slice of a dense buffer, a row of blocks of a sparse one), and each slab, on its
//! own thread, runs every splat that may touch it in splat order, keeping only its own
//! voxels' writes. Every voxel then gets the same additions in the same order as from
//! the serial loop, for any thread count.
//!
//! A splat is given to the slabs its voxel rows may reach (found conservatively, so a
//! splat is never missed). Most reach one slab; one that straddles a slab's edge is run
//! by each of its slabs, each writing its part. Splats are bucketed by slab in groups of
//! `GROUP`, in parallel, and read back group by group, in order.

use glam::DVec3;
use rayon::prelude::*;

use super::raster::{write_antialiased_point, write_line_with, write_point, VoxelSink};
use crate::field::buffer::{SlabMut, V3f};
use crate::field::VoxelBuffer;

/// One splat, as `Point::rasterize` would write it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Splat {
    /// `writeAntialiasedPoint` (trilinear over eight voxels) or `writePoint` (one voxel).
    Point { vs_p: DVec3, value: V3f, antialiased: bool },
    /// `writeLine`: a smear of `max(2, ceil(length))` point splats from `start` to `end`.
    Line { start: DVec3, end: DVec3, value: V3f, antialiased: bool },
}

/// Splats bucketed per group.
const GROUP: usize = 4096;
/// Fewer splats than this are written in turn: not worth a task per slab.
const PARALLEL_FROM: usize = 256;

impl Splat {
    pub fn write(&self, buf: &mut impl VoxelSink) {
        match *self {
            Splat::Point { vs_p, value, antialiased: true } => write_antialiased_point(buf, vs_p, value),
            Splat::Point { vs_p, value, antialiased: false } => write_point(buf, vs_p, value),
            Splat::Line { start, end, value, antialiased } => write_line_with(buf, start, end, value, antialiased),
        }
    }

    /// Where it starts in z (voxel space), the order smears are written in.
    pub fn start_z(&self) -> f64 {
        match self {
            Splat::Point { vs_p, .. } => vs_p.z,
            Splat::Line { start, .. } => start.z,
        }
    }

    /// The voxel-space box of the positions it splats at, padded past their rounding
    /// (for a line, a lerp lies within a few ulps of its ends' box).
    fn vs_extent(&self) -> (DVec3, DVec3) {
        match *self {
            Splat::Point { vs_p, .. } => (vs_p, vs_p),
            Splat::Line { start, end, .. } => {
                let m = start.abs().max(end.abs()).max_element();
                let pad = DVec3::splat(1.0 + m * 1e-14);
                (start.min(end) - pad, start.max(end) + pad)
            }
        }
    }

    /// Inclusive j and k ranges of the voxels it may write, or `None` if it writes none.
    /// A splat whose positions are not finite may write anywhere (NaN casts to 0).
    fn rows(&self, res: [usize; 3]) -> Option<[(usize, usize); 2]> {
        let (lo, hi) = self.vs_extent();
        if !(lo.is_finite() && hi.is_finite()) {
            return Some([(0, res[1] - 1), (0, res[2] - 1)]);
        }
        // An antialiased splat writes ⌊p − ½⌋ and the next; a plain one writes ⌊p⌋.
        let (lo, hi) = (lo - DVec3::splat(0.5), hi + DVec3::splat(0.5));
        let axis = |a: usize, n: usize| {
            let (first, last) = (lo[a].floor(), hi[a].floor());
            (last >= 0.0 && first <= (n - 1) as f64).then(|| (first.max(0.0) as usize, (last as usize).min(n - 1)))
        };
        Some([axis(1, res[1])?, axis(2, res[2])?])
    }
}

/// How a buffer's voxels are split into slabs, and which slabs a range of rows touches:
/// for dense storage slab k is z-slice k; for sparse, row of blocks (bj, bk) is slab
/// bk · blocks_j + bj. The order is `VoxelBuffer::slabs_mut`'s.
#[derive(Clone, Copy)]
struct SlabGrid {
    /// log2 of the block size (0 for dense storage, whose slabs ignore j).
    order: u32,
    blocks_j: usize,
    dense: bool,
}

impl SlabGrid {
    fn of(buf: &VoxelBuffer) -> SlabGrid {
        match buf.blocks() {
            Some(b) => SlabGrid { order: b.order, blocks_j: b.bres[1], dense: false },
            None => SlabGrid { order: 0, blocks_j: 1, dense: true },
        }
    }

    fn each_slab(&self, [(j0, j1), (k0, k1)]: [(usize, usize); 2], mut f: impl FnMut(usize)) {
        if self.dense {
            (k0..=k1).for_each(f);
            return;
        }
        let o = self.order;
        for bk in k0 >> o..=k1 >> o {
            for bj in j0 >> o..=j1 >> o {
                f(bk * self.blocks_j + bj);
            }
        }
    }
}

/// A slab as a splat target: writes outside it are dropped (another slab makes them).
struct Owned<'a> {
    slab: SlabMut<'a>,
    res: [usize; 3],
    j: (usize, usize),
    k: (usize, usize),
}

impl VoxelSink for Owned<'_> {
    fn res(&self) -> [usize; 3] {
        self.res
    }
    #[inline]
    fn add(&mut self, i: usize, j: usize, k: usize, v: V3f) {
        if (self.j.0..=self.j.1).contains(&j) && (self.k.0..=self.k.1).contains(&k) {
            self.slab.add(i, j, k, v);
        }
    }
    fn rows(&self) -> Option<[(usize, usize); 2]> {
        Some([self.j, self.k])
    }
}

/// Writes `splats` into `buf` in parallel, with the same bits as
/// `splats.iter().for_each(|s| s.write(buf))`.
pub fn write_splats(buf: &mut VoxelBuffer, splats: &[Splat]) {
    let res = buf.res();
    if splats.len() < PARALLEL_FROM {
        splats.iter().for_each(|s| s.write(buf));
        return;
    }
    if res.contains(&0) {
        return;
    }
    let grid = SlabGrid::of(buf);
    let slabs = buf.slabs_mut((0, res[1] - 1), (0, res[2] - 1));
    // Per group, per slab: the group's splats that may write there, in order.
    let buckets: Vec<Vec<Vec<u32>>> = splats
        .par_chunks(GROUP)
        .map(|group| {
            let mut lists = vec![Vec::new(); slabs.len()];
            for (n, s) in group.iter().enumerate() {
                if let Some(rows) = s.rows(res) {
                    grid.each_slab(rows, |slab| lists[slab].push(n as u32));
                }
            }
            lists
        })
        .collect();
    slabs.into_par_iter().with_max_len(1).enumerate().for_each(|(at, slab)| {
        let (j, k) = (slab.j_range(), slab.k_range());
        let mut owned = Owned { slab, res, j, k };
        for (g, lists) in buckets.iter().enumerate() {
            for &n in &lists[at] {
                splats[g * GROUP + n as usize].write(&mut owned);
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Mapping;
    use crate::util::bbox::BBox;
    use crate::util::rand::Rand48;

    fn mapping(res: [usize; 3]) -> Mapping {
        Mapping::from_bounds(&BBox { min: DVec3::ZERO, max: DVec3::ONE }, res)
    }

    /// Splats crowded into a small buffer, so that most voxels take many in turn, with
    /// positions past every edge, on voxel centres and edges, lines short, long and
    /// across slabs, and a NaN position. More than one group of them.
    fn splats(rng: &mut Rand48, res: [usize; 3], n: usize) -> Vec<Splat> {
        let r = DVec3::new(res[0] as f64, res[1] as f64, res[2] as f64);
        let mut p = |pad: f64| {
            DVec3::new(rng.nextf(), rng.nextf(), rng.nextf()) * (r + DVec3::splat(2.0 * pad)) - DVec3::splat(pad)
        };
        let mut out: Vec<Splat> = (0..n)
            .map(|i| {
                let value = [1.0 + (i % 7) as f32 * 0.1, 0.3, (i % 13) as f32 * 1e-3];
                let (vs_p, antialiased) = (p(1.5), i % 5 != 0);
                match i % 9 {
                    0 => Splat::Line { start: vs_p, end: p(3.0), value, antialiased },
                    1 => Splat::Line { start: vs_p, end: vs_p + DVec3::new(0.3, 0.6, -0.2), value, antialiased },
                    2 => Splat::Point { vs_p: vs_p.floor() + DVec3::splat(0.5), value, antialiased },
                    3 => Splat::Point { vs_p: vs_p.floor(), value, antialiased },
                    _ => Splat::Point { vs_p, value, antialiased },
                }
            })
            .collect();
        out.push(Splat::Point { vs_p: DVec3::new(f64::NAN, 2.0, 3.0), value: [1.0; 3], antialiased: true });
        out
    }

    fn bits(buf: &VoxelBuffer) -> Vec<u32> {
        let mut out = vec![];
        buf.for_each(|_, _, _, v| out.extend(v.map(f32::to_bits)));
        out
    }

    /// The parallel writer gives every voxel the serial loop's bits, allocates the same
    /// blocks, on dense and sparse buffers (blocks of 8: many slabs) and any thread count.
    #[test]
    fn parallel_splats_have_the_serial_bits() {
        let res = [13, 21, 19];
        let mut rng = Rand48::new(3);
        let splats = splats(&mut rng, res, 3 * GROUP + 100);
        for sparse in [false, true] {
            let new = || if sparse { VoxelBuffer::sparse(mapping(res), 8) } else { VoxelBuffer::dense(mapping(res)) };
            let mut serial = new();
            splats.iter().for_each(|s| s.write(&mut serial));
            for threads in [1, 3] {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                let mut parallel = new();
                pool.install(|| write_splats(&mut parallel, &splats));
                assert!(bits(&serial) == bits(&parallel), "sparse {sparse}, {threads} threads");
                if sparse {
                    assert_eq!(parallel.blocks().unwrap().allocated(), serial.blocks().unwrap().allocated());
                }
            }
            // The NaN splat's voxels read NaN (as they do written one by one); the rest add up.
            let values = bits(&serial).into_iter().step_by(3).map(f32::from_bits);
            let (nan, total) =
                values.fold((0, 0.0), |(n, t), v| if v.is_nan() { (n + 1, t) } else { (n, t + v as f64) });
            assert!(nan > 0 && total > 1000.0, "{nan} NaN, {total} in all");
        }
    }

    /// Every voxel a splat writes lies in the rows `rows` gives it.
    #[test]
    fn rows_hold_every_voxel_written() {
        struct Record(Vec<[usize; 3]>, [usize; 3]);
        impl VoxelSink for Record {
            fn res(&self) -> [usize; 3] {
                self.1
            }
            fn add(&mut self, i: usize, j: usize, k: usize, _: V3f) {
                self.0.push([i, j, k]);
            }
        }
        let res = [9, 10, 11];
        let mut rng = Rand48::new(11);
        let (mut written, mut none) = (0, 0);
        for s in splats(&mut rng, res, 5000) {
            let mut rec = Record(vec![], res);
            s.write(&mut rec);
            match s.rows(res) {
                Some([(j0, j1), (k0, k1)]) => {
                    for [_, j, k] in &rec.0 {
                        assert!((j0..=j1).contains(j) && (k0..=k1).contains(k), "{s:?}: ({j}, {k})");
                    }
                    written += rec.0.len();
                }
                None => {
                    assert!(rec.0.is_empty(), "{s:?} writes {:?}", rec.0);
                    none += 1;
                }
            }
        }
        assert!(written > 10_000 && none > 50, "{written} writes, {none} splats writing nothing");
    }
}
