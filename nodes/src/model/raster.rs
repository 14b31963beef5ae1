//! The rasterization loop (PVR 7.1, `RasterizationPrim::rasterize`) and splat writers
//! (`ModelingUtils.h`).
//!
//! Voxels are visited in the discrete bounds of a primitive (floor/ceil, padded by one
//! voxel, clipped to the data window), sampled at their centres, and positive samples are
//! added in float32. The loop runs in parallel over slabs (z-slices, or rows of sparse
//! blocks): each voxel is written by exactly one sample per primitive, so the sum is the
//! same for any thread count. Samples that move (velocity · dt) are smeared with
//! antialiased splats; those writes cross voxels, so they are gathered in parallel and
//! applied in voxel order (in parallel too, each voxel's in that order: `splat.rs`).

use glam::DVec3;
use pvr_engine::{ComputeCtx, NodeError};
use rayon::prelude::*;

use super::splat::{write_splats, Splat};
use crate::field::buffer::V3f;
use crate::field::VoxelBuffer;
use crate::util::bbox::BBox;
use crate::util::math::max3;

/// What `getSample` hands back: a value and the world-space velocity it moves with.
#[derive(Clone, Copy, Default)]
pub struct Sample {
    pub value: V3f,
    pub ws_velocity: DVec3,
}

/// Inclusive voxel index bounds of a voxel-space box, padded and clipped (PVR
/// `discreteBounds` + `rasterize`). `None` if it misses the buffer.
pub fn discrete_bounds(vs: &BBox, res: [usize; 3]) -> Option<([usize; 3], [usize; 3])> {
    let mut lo = [0usize; 3];
    let mut hi = [0usize; 3];
    for a in 0..3 {
        let min = vs.min[a].floor() - 1.0;
        let max = vs.max[a].ceil() + 1.0;
        let top = res[a] as f64 - 1.0;
        if max < 0.0 || min > top || !min.is_finite() || !max.is_finite() {
            return None;
        }
        lo[a] = min.max(0.0) as usize;
        hi[a] = max.min(top) as usize;
    }
    Some((lo, hi))
}

/// Runs `sample(wsP, |wsVoxelSize|)` over the voxels of `vs_bounds` and adds the results.
/// Every primitive reads only the length of the voxel's world-space diagonal, so it is
/// found once per slice here, not once per voxel.
pub fn rasterize<F>(
    buf: &mut VoxelBuffer,
    vs_bounds: &BBox,
    dt: f64,
    ctx: &ComputeCtx,
    sample: F,
) -> Result<(), NodeError>
where
    F: Fn(DVec3, f64) -> Sample + Sync,
{
    rasterize_rows(buf, vs_bounds, dt, ctx, |ws_ps: &[DVec3], ws_voxel_diagonal, _: &mut (), out| {
        out.extend(ws_ps.iter().map(|&ws_p| sample(ws_p, ws_voxel_diagonal)));
    })
}

/// `rasterize` with the samples of a row of voxels (along x) found at once:
/// `sample_row(ws_ps, |wsVoxelSize|, scratch, out)` appends the sample at each of
/// `ws_ps` to `out`, with a scratch of each slab's own.
pub fn rasterize_rows<S, F>(
    buf: &mut VoxelBuffer,
    vs_bounds: &BBox,
    dt: f64,
    ctx: &ComputeCtx,
    sample_row: F,
) -> Result<(), NodeError>
where
    S: Default,
    F: Fn(&[DVec3], f64, &mut S, &mut Vec<Sample>) + Sync,
{
    let res = buf.res();
    let Some((lo, hi)) = discrete_bounds(vs_bounds, res) else {
        return Ok(());
    };
    let mapping = buf.mapping.clone();
    // Voxel → local is a division per axis (PVR 3.4): x's are found once for every row.
    let res_f = mapping.res_f();
    let ls = |v: usize, a: usize| (v as f64 + 0.5) / res_f[a];
    let ls_xs: Vec<f64> = (lo[0]..=hi[0]).map(|i| ls(i, 0)).collect();
    let done = std::sync::atomic::AtomicU64::new(0);
    let slabs = buf.slabs_mut((lo[1], hi[1]), (lo[2], hi[2]));
    let total = slabs.len() as u64;
    // One job per slab (`with_max_len`): slabs differ widely in work, and rayon would
    // otherwise hand a thread a run of slabs that no idle thread can take a part of.
    let moving: Vec<Vec<Splat>> = slabs
        .into_par_iter()
        .with_max_len(1)
        .map(|mut slab| {
            let mut moves = Vec::new();
            if ctx.cancelled() {
                return moves;
            }
            let (mut scratch, mut ws_ps, mut samples) = (S::default(), Vec::new(), Vec::new());
            let ((k0, k1), (j0, j1)) = (slab.k_range(), slab.j_range());
            for k in k0.max(lo[2])..=k1.min(hi[2]) {
                let ws_voxel_diagonal = mapping.ws_voxel_size(k).length();
                let ls_z = ls(k, 2);
                for j in j0.max(lo[1])..=j1.min(hi[1]) {
                    let ls_y = ls(j, 1);
                    // `mapping.voxel_to_world(vs_p)`, its divisions found above.
                    ws_ps.clear();
                    mapping.local_to_world_row(&ls_xs, ls_y, ls_z, &mut ws_ps);
                    samples.clear();
                    sample_row(&ws_ps, ws_voxel_diagonal, &mut scratch, &mut samples);
                    debug_assert_eq!(samples.len(), ws_ps.len(), "a sample for every voxel of the row");
                    for ((i, &ws_p), s) in (lo[0]..=hi[0]).zip(&ws_ps).zip(&samples) {
                        if max3(s.value) <= 0.0 {
                            continue;
                        }
                        if s.ws_velocity.length_squared() == 0.0 {
                            slab.add(i, j, k, s.value);
                        } else {
                            let vs_p = DVec3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5);
                            let end = mapping.world_to_voxel(ws_p + s.ws_velocity * dt);
                            moves.push(Splat::Line { start: vs_p, end, value: s.value, antialiased: true });
                        }
                    }
                }
            }
            let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            ctx.progress(d, total);
            moves
        })
        .collect();
    ctx.check_cancel()?;
    // Smears go in voxel order (z, y, x), as one slab per z-layer gathered them: rows of
    // blocks list each layer's slices row by row, and the stable sort by z interleaves them.
    // They are written in parallel, in that order (`write_splats`).
    let mut moving: Vec<Splat> = moving.into_iter().flatten().collect();
    moving.sort_by(|a, b| a.start_z().total_cmp(&b.start_z()));
    write_splats(buf, &moving);
    Ok(())
}

/// What the splat writers add to: a whole buffer, or the part of it one thread owns
/// (`splat::write_splats`). `add` is the buffer's: value + v per channel, in float32.
pub trait VoxelSink {
    fn res(&self) -> [usize; 3];
    fn add(&mut self, i: usize, j: usize, k: usize, v: V3f);
    /// The rows (inclusive j and k ranges) whose writes it keeps, where it keeps only
    /// some: a smear then skips its steps that cannot reach them.
    fn rows(&self) -> Option<[(usize, usize); 2]> {
        None
    }
}

impl VoxelSink for VoxelBuffer {
    fn res(&self) -> [usize; 3] {
        VoxelBuffer::res(self)
    }
    fn add(&mut self, i: usize, j: usize, k: usize, v: V3f) {
        VoxelBuffer::add(self, i, j, k, v)
    }
}

/// Antialiased splat (PVR `writeAntialiasedPoint`): trilinear weights over the eight
/// voxels around `vs_p`; every in-bounds neighbour is written, even with weight 0.
pub fn write_antialiased_point(buf: &mut impl VoxelSink, vs_p: DVec3, value: V3f) {
    let res = buf.res();
    let p = vs_p - DVec3::splat(0.5);
    let c = p.floor();
    let mut frac = (c + DVec3::ONE) - p;
    for k in 0..2 {
        for j in 0..2 {
            for i in 0..2 {
                let (x, y, z) = (c.x as i64 + i, c.y as i64 + j, c.z as i64 + k);
                let inside = x >= 0
                    && y >= 0
                    && z >= 0
                    && (x as usize) < res[0]
                    && (y as usize) < res[1]
                    && (z as usize) < res[2];
                if inside {
                    let w = (frac.x * frac.y * frac.z) as f32;
                    buf.add(x as usize, y as usize, z as usize, [value[0] * w, value[1] * w, value[2] * w]);
                }
                frac.x = 1.0 - frac.x;
            }
            frac.y = 1.0 - frac.y;
        }
        frac.z = 1.0 - frac.z;
    }
}

/// Non-antialiased splat (PVR `writePoint`): the whole value into voxel floor(vsP).
pub fn write_point(buf: &mut impl VoxelSink, vs_p: DVec3, value: V3f) {
    let r = buf.res();
    let c = vs_p.floor();
    if c.min_element() >= 0.0 && (c.x as usize) < r[0] && (c.y as usize) < r[1] && (c.z as usize) < r[2] {
        buf.add(c.x as usize, c.y as usize, c.z as usize, value);
    }
}

/// Motion smear (PVR `writeLine<Antialiased>`): n = max(2, ceil(length)) splats of
/// value / n.
pub fn write_line_with(buf: &mut impl VoxelSink, start: DVec3, end: DVec3, value: V3f, antialiased: bool) {
    let n = ((end - start).length().ceil() as usize).max(2);
    let v = [value[0] / n as f32, value[1] / n as f32, value[2] / n as f32];
    let steps = buf.rows().map_or(0..n, |rows| steps_reaching(start, end, n, rows));
    for i in steps {
        let p = start.lerp(end, i as f64 / (n - 1) as f64);
        if antialiased {
            write_antialiased_point(buf, p, v);
        } else {
            write_point(buf, p, v);
        }
    }
}

/// The steps i of an n-step smear from `start` to `end` (at start + (end − start) ·
/// i/(n − 1)) that may write to the rows `[(j0, j1), (k0, k1)]`, widened: a step writes
/// rows within 1.5 of its position, and the window is 2 past that, plus a step at each
/// end against the rounding of the lerp and of the division here. All of them where a
/// position is not finite.
fn steps_reaching(start: DVec3, end: DVec3, n: usize, rows: [(usize, usize); 2]) -> std::ops::Range<usize> {
    let last = (n - 1) as f64;
    let mut range = (0.0f64, last);
    for (a, (lo, hi)) in [(1, rows[0]), (2, rows[1])] {
        let (s, d) = (start[a], end[a] - start[a]);
        let (w_lo, w_hi) = (lo as f64 - 3.5, hi as f64 + 4.5);
        if !(s.is_finite() && d.is_finite()) {
            return 0..n;
        }
        if d == 0.0 {
            if s < w_lo || s > w_hi {
                return 0..0;
            }
            continue;
        }
        let (t0, t1) = ((w_lo - s) / d * last, (w_hi - s) / d * last);
        let (t0, t1) = if d > 0.0 { (t0, t1) } else { (t1, t0) };
        range = (range.0.max(t0.floor() - 1.0), range.1.min(t1.ceil() + 1.0));
    }
    if range.0 > range.1 {
        return 0..0;
    }
    range.0.max(0.0) as usize..(range.1.min(last) as usize + 1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Mapping;
    use pvr_engine::events::NullSink;
    use pvr_engine::Globals;

    /// Every step of a smear that writes into a window of rows is among `steps_reaching`,
    /// and the steps are fewer than all where the smear crosses many rows.
    #[test]
    fn a_smear_skips_only_steps_that_miss_the_rows() {
        struct Rows(Vec<[usize; 3]>);
        impl VoxelSink for Rows {
            fn res(&self) -> [usize; 3] {
                [64; 3]
            }
            fn add(&mut self, i: usize, j: usize, k: usize, _: V3f) {
                self.0.push([i, j, k]);
            }
        }
        let mut rng = crate::util::rand::Rand48::new(17);
        let (mut skipped, mut total) = (0, 0);
        for _ in 0..3000 {
            let mut p = || DVec3::new(rng.nextf(), rng.nextf(), rng.nextf()) * 70.0 - DVec3::splat(3.0);
            let (start, end) = (p(), p());
            let (j0, k0) = ((rng.nextf() * 60.0) as usize, (rng.nextf() * 60.0) as usize);
            let rows = [(j0, j0 + (rng.nextf() * 4.0) as usize), (k0, k0 + 7)];
            let n = ((end - start).length().ceil() as usize).max(2);
            let steps = steps_reaching(start, end, n, rows);
            for i in 0..n {
                let mut rec = Rows(vec![]);
                write_antialiased_point(&mut rec, start.lerp(end, i as f64 / (n - 1) as f64), [1.0; 3]);
                let reaches = rec
                    .0
                    .iter()
                    .any(|v| (rows[0].0..=rows[0].1).contains(&v[1]) && (rows[1].0..=rows[1].1).contains(&v[2]));
                assert!(
                    !reaches || steps.contains(&i),
                    "step {i} of {n} from {start} to {end} reaches {rows:?}, not in {steps:?}"
                );
            }
            (skipped, total) = (skipped + n - steps.len(), total + n);
        }
        assert!(skipped * 2 > total, "{skipped} of {total} steps skipped");
    }

    /// Samples that move are smeared in voxel order after the still ones are added: the
    /// parallel smears give the bits of that serial loop, on dense and sparse buffers.
    #[test]
    fn moving_samples_are_smeared_as_one_after_another() {
        let res = [20, 18, 22];
        let sample = |ws_p: DVec3, _: f64| {
            let value = [(ws_p.x * 3.0 + ws_p.y) as f32, 0.5, (ws_p.z * ws_p.z) as f32];
            let still = ((ws_p.x * 40.0) as i64 + (ws_p.y * 40.0) as i64) % 3 == 0;
            let ws_velocity = if still { DVec3::ZERO } else { DVec3::new(0.13, -0.07, 0.05) * ws_p.z };
            Sample { value, ws_velocity }
        };
        let vs_bounds = BBox { min: DVec3::new(2.3, 1.0, 0.5), max: DVec3::new(17.2, 16.0, 21.0) };
        let (params, g) = (pvr_engine::Params::new(Default::default(), ".".into()), Globals::default());
        let ctx = ComputeCtx::for_test(&params, vec![], &g, &NullSink);
        for sparse in [false, true] {
            let mapping = Mapping::from_bounds(&BBox { min: DVec3::ZERO, max: DVec3::ONE }, res);
            let new =
                || if sparse { VoxelBuffer::sparse(mapping.clone(), 8) } else { VoxelBuffer::dense(mapping.clone()) };
            let mut parallel = new();
            rasterize(&mut parallel, &vs_bounds, 1.0, &ctx, sample).unwrap();
            // The serial loop: still samples added, then the smears in (z, y, x) order.
            let mut serial = new();
            let (lo, hi) = discrete_bounds(&vs_bounds, res).unwrap();
            let mut smears = vec![];
            for k in lo[2]..=hi[2] {
                for j in lo[1]..=hi[1] {
                    for i in lo[0]..=hi[0] {
                        let ls = |v: usize, a: usize| (v as f64 + 0.5) / mapping.res_f()[a];
                        let ws_p = mapping.local_to_world(DVec3::new(ls(i, 0), ls(j, 1), ls(k, 2)));
                        let s = sample(ws_p, 0.0);
                        let vs_p = DVec3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5);
                        if s.ws_velocity == DVec3::ZERO {
                            serial.add(i, j, k, s.value);
                        } else {
                            smears.push((vs_p, mapping.world_to_voxel(ws_p + s.ws_velocity), s.value));
                        }
                    }
                }
            }
            assert!(smears.len() > 1000, "{} smears", smears.len());
            smears.into_iter().for_each(|(start, end, value)| write_line_with(&mut serial, start, end, value, true));
            let bits = |b: &VoxelBuffer| {
                let mut out = vec![];
                b.for_each(|_, _, _, v| out.extend(v.map(f32::to_bits)));
                out
            };
            assert!(bits(&parallel) == bits(&serial), "sparse {sparse}");
        }
    }

    fn buffer(n: usize) -> VoxelBuffer {
        VoxelBuffer::dense(Mapping::from_bounds(&BBox { min: DVec3::ZERO, max: DVec3::splat(n as f64) }, [n, n, n]))
    }

    #[test]
    fn antialiased_splat_deposits_its_whole_value() {
        let mut b = buffer(4);
        write_antialiased_point(&mut b, DVec3::new(1.7, 2.2, 1.5), [1.0, 2.0, 4.0]);
        let mut sum = 0.0f32;
        b.for_each(|_, _, _, v| sum += v[0]);
        assert!((sum - 1.0).abs() < 1e-6);
        // At a voxel centre, everything lands in that voxel.
        let mut b = buffer(4);
        write_antialiased_point(&mut b, DVec3::splat(1.5), [1.0; 3]);
        assert_eq!(b.value(1, 1, 1), [1.0; 3]);
    }

    #[test]
    fn smear_spreads_value_along_the_motion() {
        let mut b = buffer(8);
        write_line_with(&mut b, DVec3::new(1.5, 1.5, 1.5), DVec3::new(5.5, 1.5, 1.5), [5.0; 3], true);
        // n = 4 splats of 1.25 at x = 1.5, 2.83, 4.17, 5.5.
        let mut sum = 0.0f32;
        b.for_each(|_, _, _, v| sum += v[0]);
        assert!((sum - 5.0).abs() < 1e-5);
        assert!((b.value(1, 1, 1)[0] - 1.25).abs() < 1e-6);
        assert!((b.value(5, 1, 1)[0] - 1.25).abs() < 1e-6);
    }

    #[test]
    fn discrete_bounds_pad_and_clip() {
        let vs = BBox { min: DVec3::new(1.2, -3.0, 2.0), max: DVec3::new(2.5, 0.5, 9.0) };
        assert_eq!(discrete_bounds(&vs, [10, 10, 5]), Some(([0, 0, 1], [4, 2, 4])));
        let off = BBox { min: DVec3::splat(20.0), max: DVec3::splat(21.0) };
        assert_eq!(discrete_bounds(&off, [10, 10, 10]), None);
    }
}
