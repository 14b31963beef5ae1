//! Ray intervals of voxel buffers (PVR `VoxelVolume.cpp`): the unit box in local space for
//! uniform mappings, six planes for frustum mappings, and empty-space optimisation for
//! sparse buffers, which turns runs of allocated blocks along the ray into intervals.
//!
//! Every interval steps one voxel along the ray (`makeInterval`). Each run restarts the
//! step grid, so sample positions depend on which blocks exist, as in PVR.

use glam::DVec3;

use super::volume::{Interval, RayState};
use crate::field::buffer::Blocks;
use crate::field::mapping::Mapping;
use crate::field::VoxelBuffer;
use crate::util::bbox::{intersect_box, BBox};

/// PVR `makeInterval`: step = (t1 - t0) / |vsFar - vsNear|, one voxel along the ray.
pub fn make_interval(ray: &RayState, t0: f64, t1: f64, m: &Mapping) -> Interval {
    let (vs_near, vs_far) = (m.world_to_voxel(ray.at(t0)), m.world_to_voxel(ray.at(t1)));
    let voxels = (vs_far - vs_near).length();
    Interval { t0, t1, step: (t1 - t0) / voxels }
}

/// The interval where the ray crosses the buffer (before empty-space optimisation).
pub fn intersect(buf: &VoxelBuffer, ray: &RayState) -> Option<Interval> {
    let m = &buf.mapping;
    let (t0, t1) = if m.is_frustum() {
        intersect_frustum(m, ray)?
    } else {
        // Local space with an unnormalised direction, so t stays world t (PVR §5.13).
        let o = m.world_to_local_at(ray.origin, ray.time);
        let d = m.world_to_local_dir(ray.dir);
        intersect_box(o, d, &BBox { min: DVec3::ZERO, max: DVec3::ONE })?
    };
    Some(make_interval(ray, t0, t1, m))
}

/// Imath `Plane3` through three points.
struct Plane {
    normal: DVec3,
    distance: f64,
}

impl Plane {
    fn new(a: DVec3, b: DVec3, c: DVec3) -> Plane {
        let normal = (b - a).cross(c - a).normalize_or_zero();
        Plane { normal, distance: normal.dot(a) }
    }
    fn intersect_t(&self, ray: &RayState) -> Option<f64> {
        let d = self.normal.dot(ray.dir);
        (d != 0.0).then(|| -(self.normal.dot(ray.origin) - self.distance) / d)
    }
}

/// PVR `FrustumMappingIntersection`: planes through the world-space corners of the local
/// cube; a plane whose normal faces along the ray bounds t1, the others t0 (clamped to 0).
fn intersect_frustum(m: &Mapping, ray: &RayState) -> Option<(f64, f64)> {
    let c = (BBox { min: DVec3::ZERO, max: DVec3::ONE }).corners().map(|p| m.local_to_world_at(p, ray.time));
    let planes = [
        Plane::new(c[4], c[0], c[6]),
        Plane::new(c[1], c[5], c[3]),
        Plane::new(c[4], c[5], c[0]),
        Plane::new(c[2], c[3], c[6]),
        Plane::new(c[0], c[1], c[2]),
        Plane::new(c[5], c[4], c[7]),
    ];
    let (mut t0, mut t1) = (f64::MIN, f64::MAX);
    for p in &planes {
        if let Some(t) = p.intersect_t(ray) {
            if ray.dir.dot(p.normal) > 0.0 {
                t1 = t1.min(t);
            } else {
                t0 = t0.max(t);
            }
        }
    }
    (t0 < t1).then_some((t0.max(0.0), t1))
}

/// PVR `handleNaN`: NaN and inf become DBL_MAX.
fn finite_or_max(v: DVec3) -> DVec3 {
    let f = |x: f64| if x.is_finite() { x } else { f64::MAX };
    DVec3::new(f(v.x), f(v.y), f(v.z))
}

/// `V3i(vsP)` truncates toward zero, then clips to the extents; then block coordinates.
fn start_block(vs: DVec3, res: [usize; 3], order: u32) -> [i64; 3] {
    let clip = |v: f64, n: usize| ((v as i64).clamp(0, n as i64 - 1)) >> order;
    [clip(vs.x, res[0]), clip(vs.y, res[1]), clip(vs.z, res[2])]
}

fn valid(b: &Blocks, x: i64, y: i64, z: i64) -> bool {
    x >= 0 && y >= 0 && z >= 0 && (x as usize) < b.bres[0] && (y as usize) < b.bres[1] && (z as usize) < b.bres[2]
}

fn allocated(b: &Blocks, x: i64, y: i64, z: i64) -> bool {
    valid(b, x, y, z) && b.is_allocated(x as usize, y as usize, z as usize)
}

/// Empty-space optimisation for sparse uniform buffers (PVR `SparseUniformOptimizer`):
/// an Amanatides–Woo walk over blocks; each run of allocated blocks becomes an interval
/// from the local-space box intersection of its first and last block.
pub fn optimize_uniform(buf: &VoxelBuffer, blocks: &Blocks, ray: &RayState, iv: Interval, out: &mut Vec<Interval>) {
    let m = &buf.mapping;
    let bs = blocks.block_size() as f64;
    let start = start_block(m.world_to_voxel_at(ray.at(iv.t0), ray.time), m.res, blocks.order);
    let (bs_pos, bs_dir) = (m.world_to_voxel(ray.origin) / bs, m.local_to_voxel(m.world_to_local_dir(ray.dir)) / bs);
    let sgn = [bs_dir.x, bs_dir.y, bs_dir.z].map(|d| (d > 0.0) as i64 - (d < 0.0) as i64);
    let [mut x, mut y, mut z] = start;
    let cell = DVec3::new(
        (x + (sgn[0] > 0) as i64) as f64,
        (y + (sgn[1] > 0) as i64) as f64,
        (z + (sgn[2] > 0) as i64) as f64,
    );
    let mut t_max = finite_or_max((cell - bs_pos) / bs_dir);
    let t_delta =
        finite_or_max(DVec3::new(sgn[0] as f64 / bs_dir.x, sgn[1] as f64 / bs_dir.y, sgn[2] as f64 / bs_dir.z));
    let mut run = allocated(blocks, x, y, z);
    let (mut last, mut start_run) = (start, start);
    // Every step moves one block along an axis whose sign is non-zero, so the walk leaves
    // the grid after at most the sum of the block counts.
    let limit = blocks.bres.iter().sum::<usize>() + 3;
    let mut steps = 0;
    while valid(blocks, x, y, z) && steps <= limit {
        if blocks.is_allocated(x as usize, y as usize, z as usize) {
            if !run {
                start_run = [x, y, z];
                run = true;
            }
        } else if run {
            out.push(run_interval(buf, blocks, ray, start_run, last));
            run = false;
        }
        last = [x, y, z];
        if t_max.x < t_max.y && t_max.x < t_max.z {
            x += sgn[0];
            t_max.x += t_delta.x;
        } else if t_max.y < t_max.z {
            y += sgn[1];
            t_max.y += t_delta.y;
        } else {
            z += sgn[2];
            t_max.z += t_delta.z;
        }
        steps += 1;
    }
    if run {
        out.push(run_interval(buf, blocks, ray, start_run, last));
    }
}

fn block_t(buf: &VoxelBuffer, blocks: &Blocks, ray: &RayState, b: [i64; 3]) -> Option<(f64, f64)> {
    let m = &buf.mapping;
    let bs = blocks.block_size() as f64;
    let vs_min = DVec3::new(b[0] as f64 * bs, b[1] as f64 * bs, b[2] as f64 * bs);
    let ls = BBox { min: m.voxel_to_local(vs_min), max: m.voxel_to_local(vs_min + DVec3::splat(bs)) };
    intersect_box(m.world_to_local_at(ray.origin, ray.time), m.world_to_local_dir(ray.dir), &ls)
}

fn run_interval(buf: &VoxelBuffer, blocks: &Blocks, ray: &RayState, first: [i64; 3], last: [i64; 3]) -> Interval {
    let (a0, a1) = block_t(buf, blocks, ray, first).unwrap_or((0.0, 0.0));
    let (b0, b1) = block_t(buf, blocks, ray, last).unwrap_or((a0, a1));
    make_interval(ray, a0.min(a1), b0.max(b1), &buf.mapping)
}

/// Empty-space optimisation for sparse frustum buffers (PVR `SparseFrustumOptimizer`):
/// only primary rays whose start and end lie in the same block column; runs along the
/// column become intervals bounded by the distances to the block z planes.
pub fn optimize_frustum(
    buf: &VoxelBuffer,
    blocks: &Blocks,
    ray: &RayState,
    iv: Interval,
    out: &mut Vec<Interval>,
) -> bool {
    if ray.transmittance_only || ray.depth != 0 {
        return false;
    }
    let m = &buf.mapping;
    let vs_start = m.world_to_voxel(ray.at(iv.t0));
    let (b0, b1) =
        (start_block(vs_start, m.res, blocks.order), start_block(m.world_to_voxel(ray.at(iv.t1)), m.res, blocks.order));
    if b0[0] != b1[0] || b0[1] != b1[1] {
        return false;
    }
    let bs = blocks.block_size() as f64;
    let interval = |first: i64, last: i64| {
        let ws_start = m.voxel_to_world(DVec3::new(vs_start.x, vs_start.y, first as f64 * bs));
        let ws_end = m.voxel_to_world(DVec3::new(vs_start.x, vs_start.y, (last + 1) as f64 * bs));
        make_interval(ray, (ws_start - ray.origin).length(), (ws_end - ray.origin).length(), m)
    };
    let (x, y) = (b0[0], b0[1]);
    let mut run = allocated(blocks, x, y, b0[2]);
    let (mut start_run, mut last) = (b0[2], b0[2]);
    for z in b0[2]..=b1[2] {
        if allocated(blocks, x, y, z) {
            if !run {
                start_run = z;
                run = true;
            }
        } else if run {
            out.push(interval(start_run, last));
            run = false;
        }
        last = z;
    }
    if run {
        out.push(interval(start_run, last));
    }
    true
}
