//! Ray intervals of voxel buffers (PVR `VoxelVolume.cpp`): the unit box in local space for
//! uniform mappings, six planes for frustum mappings, and empty-space optimisation for
//! sparse buffers, which turns runs of allocated blocks along the ray into intervals.
//!
//! Every interval steps one voxel along the ray (`makeInterval`). Each run restarts the
//! step grid, so sample positions depend on which blocks exist, as in PVR.

use glam::{DMat4, DVec3};

use super::volume::{Interval, RayState};
use crate::field::buffer::Blocks;
use crate::field::mapping::Mapping;
use crate::field::occupancy::{Group, Occupancy, GROUP, TILE};
use crate::field::VoxelBuffer;
use crate::util::bbox::{intersect_box, BBox};

/// PVR `makeInterval`: step = (t1 - t0) / |vsFar - vsNear|, one voxel along the ray.
pub fn make_interval(ray: &RayState, t0: f64, t1: f64, m: &Mapping) -> Interval {
    let (vs_near, vs_far) = (m.world_to_voxel(ray.at(t0)), m.world_to_voxel(ray.at(t1)));
    let voxels = (vs_far - vs_near).length();
    Interval { t0, t1, step: (t1 - t0) / voxels }
}

/// The interval where the ray crosses the buffer (before empty-space optimisation); a
/// frustum buffer's planes from `planes` where they are the ray's.
pub fn intersect(buf: &VoxelBuffer, ray: &RayState, planes: Option<&FrustumPlanes>) -> Option<Interval> {
    let m = &buf.mapping;
    let (t0, t1) = if m.is_frustum() {
        intersect_frustum(m, ray, planes)?
    } else {
        // Local space with an unnormalised direction, so t stays world t (PVR §5.13).
        let o = m.world_to_local_at(ray.origin, ray.time);
        let d = m.world_to_local_dir(ray.dir);
        intersect_box(o, d, &BBox::UNIT)?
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

/// A frustum buffer's six planes at its mapping's matrix for time 0, made once per volume
/// (`VoxelVolume`). A ray whose time gives that very matrix, bit for bit, reads them: the
/// planes are a function of the matrix alone, so these are the bits it would make. That
/// is every ray at time 0, and a still camera's rays wherever its equal time samples
/// interpolate back to the same bits (about half of all times). Other rays make their own.
pub struct FrustumPlanes {
    lps_to_ws: DMat4,
    planes: [Plane; 6],
}

impl FrustumPlanes {
    /// None for uniform mappings.
    pub fn of(m: &Mapping) -> Option<FrustumPlanes> {
        let lps_to_ws = m.lps_to_ws_at(0.0)?;
        Some(FrustumPlanes { lps_to_ws, planes: planes_of(lps_to_ws) })
    }
}

/// PVR `FrustumMappingIntersection`'s planes through the world-space corners of the local
/// cube, projected by `lps_to_ws` (`Mapping::lps_to_ws_at`).
fn planes_of(lps_to_ws: DMat4) -> [Plane; 6] {
    let mut c = BBox::UNIT.corners();
    for p in &mut c {
        *p = lps_to_ws.project_point3(*p);
    }
    [
        Plane::new(c[4], c[0], c[6]),
        Plane::new(c[1], c[5], c[3]),
        Plane::new(c[4], c[5], c[0]),
        Plane::new(c[2], c[3], c[6]),
        Plane::new(c[0], c[1], c[2]),
        Plane::new(c[5], c[4], c[7]),
    ]
}

/// PVR `FrustumMappingIntersection`: a plane whose normal faces along the ray bounds t1,
/// the others t0 (clamped to 0). The planes are `cached`'s where its matrix is the ray's.
fn intersect_frustum(m: &Mapping, ray: &RayState, cached: Option<&FrustumPlanes>) -> Option<(f64, f64)> {
    let lps_to_ws = m.lps_to_ws_at(ray.time)?;
    let same =
        |a: &DMat4| a.to_cols_array().iter().zip(&lps_to_ws.to_cols_array()).all(|(x, y)| x.to_bits() == y.to_bits());
    let made;
    let planes = match cached {
        Some(c) if same(&c.lps_to_ws) => &c.planes,
        _ => {
            made = planes_of(lps_to_ws);
            &made
        }
    };
    let (mut t0, mut t1) = (f64::MIN, f64::MAX);
    for p in planes {
        if let Some(t) = p.intersect_t(ray) {
            if ray.dir.dot(p.normal) > 0.0 {
                t1 = t1.min(t);
            } else {
                t0 = t0.max(t);
            }
        }
    }
    // PVR clamps t0 after the t0 < t1 test, so a frustum behind the ray yields an empty
    // (t0 > t1) interval that marches nothing; it is dropped here instead.
    let t0 = t0.max(0.0);
    (t0 < t1).then_some((t0, t1))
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
    let ls_ray = LocalRay { origin: m.world_to_local_at(ray.origin, ray.time), dir: m.world_to_local_dir(ray.dir) };
    let mut run = allocated(blocks, x, y, z);
    let (mut last, mut start_run) = (start, start);
    // Every step moves one block along an axis whose sign is non-zero, so the walk leaves
    // the grid after at most the sum of the block counts.
    let limit = blocks.bres.iter().sum::<usize>() + 3;
    let mut steps = 0;
    // The block's index in the table follows the walk (only read while in the grid).
    let (bx, bxy) = (blocks.bres[0] as i64, (blocks.bres[0] * blocks.bres[1]) as i64);
    let stride = [sgn[0], sgn[1] * bx, sgn[2] * bxy];
    let mut idx = x + bx * y + bxy * z;
    // In the grid at the start; each step moves one axis, so only that one is tested.
    let on_axis = |c: i64, a: usize| c >= 0 && (c as usize) < blocks.bres[a];
    let mut in_grid = valid(blocks, x, y, z);
    while in_grid && steps <= limit {
        if blocks.blocks[idx as usize].is_some() {
            if !run {
                start_run = [x, y, z];
                run = true;
            }
        } else if run {
            out.push(run_interval(buf, blocks, ray, &ls_ray, [start_run, last]));
            run = false;
        }
        last = [x, y, z];
        in_grid = if t_max.x < t_max.y && t_max.x < t_max.z {
            x += sgn[0];
            idx += stride[0];
            t_max.x += t_delta.x;
            on_axis(x, 0)
        } else if t_max.y < t_max.z {
            y += sgn[1];
            idx += stride[1];
            t_max.y += t_delta.y;
            on_axis(y, 1)
        } else {
            z += sgn[2];
            idx += stride[2];
            t_max.z += t_delta.z;
            on_axis(z, 2)
        };
        steps += 1;
    }
    if run {
        out.push(run_interval(buf, blocks, ray, &ls_ray, [start_run, last]));
    }
}

/// The ray in local space (origin, unnormalised direction), computed once per walk.
struct LocalRay {
    origin: DVec3,
    dir: DVec3,
}

fn block_t(buf: &VoxelBuffer, blocks: &Blocks, ls_ray: &LocalRay, b: [i64; 3]) -> Option<(f64, f64)> {
    let m = &buf.mapping;
    let bs = blocks.block_size() as f64;
    let vs_min = DVec3::new(b[0] as f64 * bs, b[1] as f64 * bs, b[2] as f64 * bs);
    let ls = BBox { min: m.voxel_to_local(vs_min), max: m.voxel_to_local(vs_min + DVec3::splat(bs)) };
    intersect_box(ls_ray.origin, ls_ray.dir, &ls)
}

fn run_interval(buf: &VoxelBuffer, blocks: &Blocks, ray: &RayState, ls_ray: &LocalRay, run: [[i64; 3]; 2]) -> Interval {
    let (a0, a1) = block_t(buf, blocks, ls_ray, run[0]).unwrap_or((0.0, 0.0));
    let (b0, b1) = block_t(buf, blocks, ls_ray, run[1]).unwrap_or((a0, a1));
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

/// Empty-space skipping inside intervals, for any ray (shadow rays of frustum buffers
/// have no optimiser): appends the parts of [t0, t1] where the ray crosses clear tiles
/// ([`Occupancy`]), merged and in order. Every sample there is exactly 0.
///
/// Local space is a projective image of world space (a frustum mapping's perspective),
/// so the ray is a line there too: homogeneous h(t) = A + t·B with A = M·(o, 1) and
/// B = M·(d, 0), and while w stays positive the voxel point res·(A + t·B)/(A_w + t·B_w)
/// runs along the straight segment between its ends, in order. The walk crosses that
/// segment's 4³ tiles a layer at a time (`clear_layers`), in a parameter u ∈ [0, 1]
/// linear in tile space, so each layer costs a multiply, not a divide; only the ends of
/// the clear runs are taken back to ray distances. Rounding moves them by ulps, which
/// the clear tiles' slack absorbs (`Occupancy`). The ranges need not be every clear
/// tile's: any part of them is as exact, since a sample there is 0 either way.
pub fn empty_ranges(buf: &VoxelBuffer, occ: &Occupancy, ray: &RayState, t0: f64, t1: f64, out: &mut Vec<(f64, f64)>) {
    let m = &buf.mapping;
    let mat = m.world_to_local_matrix_at(ray.time);
    let (ha, hb) = (mat * ray.origin.extend(1.0), mat * ray.dir.extend(0.0));
    let w = |t: f64| ha.w + t * hb.w;
    if !(w(t0) > 0.0 && w(t1) > 0.0 && t0 < t1) {
        return;
    }
    // Tile space: voxel coordinates over the tile size.
    let tiles_per_ls = m.res_f() / TILE as f64;
    let ts_at = |t: f64| [0, 1, 2].map(|a| tiles_per_ls[a] * (ha[a] + t * hb[a]) / w(t));
    let (p0, p1) = (ts_at(t0), ts_at(t1));
    let d = [0, 1, 2].map(|a| p1[a] - p0[a]);
    // The layers' axis, and u back to t through it: ls_b = A_b + t·B_b over w(t).
    let b = (0..3).max_by(|&i, &j| d[i].abs().total_cmp(&d[j].abs())).unwrap_or(0);
    let t_at = |u: f64| {
        if u <= 0.0 {
            return t0;
        }
        if u >= 1.0 {
            return t1;
        }
        let ls = (p0[b] + u * d[b]) / tiles_per_ls[b];
        (ls * ha.w - ha[b]) / (hb[b] - ls * hb.w)
    };
    clear_layers(occ, (p0, d), b, |u0, u1| {
        let (a, z) = (t_at(u0), t_at(u1));
        match out.last_mut() {
            Some(last) if last.1 == a => last.1 = z,
            _ if a < z => out.push((a, z)),
            _ => {}
        }
    });
}

/// `f(u0, u1)` for each run of clear tiles along the segment p0 + u·d, u ∈ [0, 1], in
/// tile space (merged, in order), walked one layer of tiles at a time across axis `b`,
/// the one it moves most along. Within a layer it moves at most one tile along each
/// other axis, so the (up to) 2 × 2 tiles its ends lie in hold it: where all four are
/// clear, so is its part in that layer. Every layer costs the same work, with no branch
/// on which face comes next (Amanatides–Woo's tile-by-tile choice of axis, which the
/// branch predictor often missed). A run may so miss a clear tile
/// whose layer also holds an unclear one: that only samples a zero.
///
/// Across the layers of one `GROUP`³ group it moves at most `GROUP` tiles along the
/// other axes, so the 2 × 2 groups its ends there lie in hold it: where these are all
/// clear or all not clear, the group's layers are crossed at once, with the runs (the
/// same bits) that the layers one at a time give.
fn clear_layers(occ: &Occupancy, (p0, d): ([f64; 3], [f64; 3]), b: usize, mut f: impl FnMut(f64, f64)) {
    let inv_d = 1.0 / d[b];
    let res = occ.tres.map(|r| r as i64);
    // Finite ends and a finite 1 / d_b: no u below is NaN.
    if !p0.iter().chain(&d).chain([&inv_d]).all(|v| v.is_finite()) || res.contains(&0) {
        return;
    }
    let across = Across::new(occ, (p0, d), b);
    let hi_b = (res[b] - 1) as f64;
    let (first, last) = (tile(p0[b], hi_b), tile(p0[b] + d[b], hi_b));
    let sgn = if last >= first { 1 } else { -1 };
    let (stride_b, g_stride_b) = (across.stride_b, across.g_stride_b);
    // Where the segment leaves layer `layer` (its far face), kept in [u_in, 1]: finite
    // (a finite face and 1 / d_b give a finite or infinite product, not NaN). The faces'
    // u grow with the layers, so this is also where it leaves every layer before.
    let leaves = |layer: i64, u_in: f64| {
        if layer == last {
            return 1.0;
        }
        let face = (layer + (sgn > 0) as i64) as f64;
        clamp((face - p0[b]) * inv_d, u_in, 1.0)
    };
    let (mut u_in, mut t_in) = (0.0, across.tiles(0.0));
    let mut run: Option<(f64, f64)> = None;
    let mut add = |u_in: f64, u_out: f64| {
        if u_out > u_in {
            run = match run {
                Some((r0, r1)) if r1 == u_in => Some((r0, u_out)),
                Some(r) => {
                    f(r.0, r.1);
                    Some((u_in, u_out))
                }
                None => Some((u_in, u_out)),
            };
        }
    };
    let group = GROUP as i64;
    // A layer's place in its group, and its group's first layer (layers are ≥ 0).
    let in_group = |layer: i64| (layer as u64 % GROUP as u64) as i64;
    let mut layer = first;
    loop {
        // A group's first layer along the walk: its layers at once, where they are alike.
        if layer == first || in_group(layer) == if sgn > 0 { 0 } else { group - 1 } {
            let g_first = layer - in_group(layer);
            let g_end = if sgn > 0 { (g_first + group - 1).min(last) } else { g_first.max(last) };
            let u_out = leaves(g_end, u_in);
            let t_out = across.tiles(u_out);
            let (c_in, c_out, base) = (across.cell(t_in), across.cell(t_out), g_first / group * g_stride_b);
            let g = |i: i64| occ.group_at(i as usize);
            let state = g(base + c_in[0] + c_in[1]);
            let alike = state != Group::Mixed
                && g(base + c_out[0] + c_in[1]) == state
                && g(base + c_in[0] + c_out[1]) == state
                && g(base + c_out[0] + c_out[1]) == state;
            if alike {
                if state == Group::AllClear {
                    add(u_in, u_out);
                }
                if g_end == last {
                    break;
                }
                (u_in, t_in, layer) = (u_out, t_out, g_end + sgn);
                continue;
            }
        }
        let u_out = leaves(layer, u_in);
        let t_out = across.tiles(u_out);
        let (o_in, o_out, base) = (across.offsets(t_in), across.offsets(t_out), layer * stride_b);
        let clear = |i: i64| occ.is_clear_at(i as usize);
        let four = clear(base + o_in[0] + o_in[1])
            & clear(base + o_out[0] + o_in[1])
            & clear(base + o_in[0] + o_out[1])
            & clear(base + o_out[0] + o_out[1]);
        if four {
            add(u_in, u_out);
        }
        if layer == last {
            break;
        }
        (u_in, t_in, layer) = (u_out, t_out, layer + sgn);
    }
    if let Some((r0, r1)) = run {
        f(r0, r1);
    }
}

/// The segment p0 + u·d along the two axes other than the layers' (`b + 1`, `b + 2`,
/// mod 3), held apart so that the walk's per-layer work reads no axis index: the tiles
/// the segment is in at u, and their parts of the tiles' and the groups' flat indices.
struct Across {
    p0: [f64; 2],
    d: [f64; 2],
    hi: [f64; 2],
    stride: [i64; 2],
    g_stride: [i64; 2],
    stride_b: i64,
    g_stride_b: i64,
}

impl Across {
    fn new(occ: &Occupancy, (p0, d): ([f64; 3], [f64; 3]), b: usize) -> Across {
        let (res, gres) = (occ.tres.map(|r| r as i64), occ.gres.map(|r| r as i64));
        let strides = [1, res[0], res[0] * res[1]];
        let g_strides = [1, gres[0], gres[0] * gres[1]];
        let axes = [(b + 1) % 3, (b + 2) % 3];
        Across {
            p0: axes.map(|a| p0[a]),
            d: axes.map(|a| d[a]),
            hi: axes.map(|a| (res[a] - 1) as f64),
            stride: axes.map(|a| strides[a]),
            g_stride: axes.map(|a| g_strides[a]),
            stride_b: strides[b],
            g_stride_b: g_strides[b],
        }
    }

    /// The tiles along the two axes at u (finite, as p0 and d are).
    #[inline(always)]
    fn tiles(&self, u: f64) -> [i64; 2] {
        [tile(self.p0[0] + u * self.d[0], self.hi[0]), tile(self.p0[1] + u * self.d[1], self.hi[1])]
    }

    /// The tiles' parts of a tile's flat index.
    #[inline(always)]
    fn offsets(&self, t: [i64; 2]) -> [i64; 2] {
        [t[0] * self.stride[0], t[1] * self.stride[1]]
    }

    /// The parts of the flat index of the group the tiles are in (tiles are ≥ 0).
    #[inline(always)]
    fn cell(&self, t: [i64; 2]) -> [i64; 2] {
        let g = |t: i64| (t as u64 / GROUP as u64) as i64;
        [g(t[0]) * self.g_stride[0], g(t[1]) * self.g_stride[1]]
    }
}

/// The tile at tile coordinate v (not NaN) on an axis whose last tile is `hi`: a point a
/// rounding outside the grid lies in an edge tile (whose slack covers it). The clamp
/// comes first, so that the truncation, which is the floor from 0 up, needs no check
/// (Rust's saturating `as` made the walk half as long again).
#[inline(always)]
fn tile(v: f64, hi: f64) -> i64 {
    // SAFETY: v is not NaN (at worst ±∞), and the clamp puts it in [0, hi], hi < 2^63:
    // its truncation fits an i64.
    unsafe { clamp(v, 0.0, hi).to_int_unchecked::<i64>() }
}

/// `v.clamp(lo, hi)` for v not NaN, without `f64::clamp`'s check that lo ≤ hi (which the
/// walk's bounds always are): two compares.
#[inline(always)]
fn clamp(v: f64, lo: f64, hi: f64) -> f64 {
    // In this order the compares are one max and one min.
    let v = if v > lo { v } else { lo };
    if v < hi {
        v
    } else {
        hi
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::rand::Rand48;

    /// A sparse uniform buffer over [-1, 1]³ with a random set of allocated blocks.
    fn random_sparse(seed: u64, res: [usize; 3], block: usize, fill: f64) -> VoxelBuffer {
        let m = Mapping::from_bounds(&BBox { min: DVec3::new(-1.0, -0.8, -1.2), max: DVec3::new(1.0, 0.9, 1.1) }, res);
        let mut b = VoxelBuffer::sparse(m, block);
        let mut rng = Rand48::new(seed);
        let bres = b.blocks().unwrap().bres;
        for bk in 0..bres[2] {
            for bj in 0..bres[1] {
                for bi in 0..bres[0] {
                    if rng.nextf() < fill {
                        b.set(bi * block, bj * block, bk * block, [1.0; 3]);
                    }
                }
            }
        }
        b
    }

    fn random_ray(rng: &mut Rand48, kind: usize) -> RayState {
        let o = DVec3::new(rng.nextf_range(-3.0, 3.0), rng.nextf_range(-3.0, 3.0), rng.nextf_range(-3.0, 3.0));
        let target = DVec3::new(rng.nextf_range(-0.9, 0.9), rng.nextf_range(-0.7, 0.8), rng.nextf_range(-1.1, 1.0));
        let mut dir = (target - o).normalize();
        match kind {
            // Axis-aligned rays, from outside or inside.
            1 => dir = [DVec3::X, DVec3::NEG_Y, DVec3::Z, DVec3::NEG_X][(rng.nextf() * 4.0) as usize % 4],
            // Grazing: nearly parallel to a face.
            2 => dir = DVec3::new(1.0, 1e-7, rng.nextf_range(-1e-6, 1e-6)).normalize(),
            _ => {}
        }
        let origin = if kind == 1 { target } else { o };
        RayState::primary(origin, dir, 0.0)
    }

    /// The blocks the ray passes through between t0 and t1, sampled finely.
    fn crossed(buf: &VoxelBuffer, ray: &RayState, t0: f64, t1: f64) -> Vec<(f64, [usize; 3], bool)> {
        let blocks = buf.blocks().unwrap();
        let bs = blocks.block_size() as f64;
        let n = 4000;
        let mut out = Vec::new();
        for s in 0..n {
            let t = t0 + (t1 - t0) * (s as f64 + 0.5) / n as f64;
            let vs = buf.mapping.world_to_voxel(ray.at(t));
            let r = buf.res();
            if vs.min_element() < 0.0 || vs.x >= r[0] as f64 || vs.y >= r[1] as f64 || vs.z >= r[2] as f64 {
                continue;
            }
            let b = [(vs.x / bs) as usize, (vs.y / bs) as usize, (vs.z / bs) as usize];
            out.push((t, b, blocks.is_allocated(b[0], b[1], b[2])));
        }
        out
    }

    #[test]
    fn uniform_eso_covers_every_allocated_block_and_skips_empty_runs() {
        let mut rng = Rand48::new(1);
        for case in 0..300 {
            let block = [8, 16][case % 2];
            let buf = random_sparse(case as u64, [37, 29, 45], block, 0.35);
            let ray = random_ray(&mut rng, case % 3);
            let Some(full) = intersect(&buf, &ray, None) else { continue };
            let mut ivs = Vec::new();
            optimize_uniform(&buf, buf.blocks().unwrap(), &ray, full, &mut ivs);
            let tol = 1e-9 * (1.0 + full.t1.abs());
            for (t, b, alloc) in crossed(&buf, &ray, full.t0, full.t1) {
                let inside = ivs.iter().any(|iv| t >= iv.t0 - tol && t <= iv.t1 + tol);
                if alloc {
                    assert!(inside, "case {case}: allocated block {b:?} at t={t} not covered by {ivs:?}");
                }
            }
            // Inside an interval the ray never crosses more than one unallocated block in a row.
            for iv in &ivs {
                let mut run: Vec<[usize; 3]> = Vec::new();
                for (_, b, alloc) in crossed(&buf, &ray, iv.t0, iv.t1) {
                    if alloc {
                        run.clear();
                    } else if !run.contains(&b) {
                        run.push(b);
                        assert!(run.len() <= 1, "case {case}: empty run {run:?} inside {iv:?}");
                    }
                }
                assert!(iv.t1 >= iv.t0 && iv.step > 0.0, "{iv:?}");
            }
        }
    }

    /// The layer walk's runs lie in clear tiles only (up to a rounding at a face), in
    /// order, and find most of the clear length a dense brute-force sampling finds.
    #[test]
    fn clear_layers_find_only_clear_tiles_and_most_of_them() {
        let buf = random_sparse(11, [64, 48, 40], 8, 0.3);
        let occ = Occupancy::of(&buf);
        let tres = occ.tres.map(|r| r as f64);
        let mut rng = Rand48::new(29);
        let (mut found, mut clear_len) = (0.0, 0.0);
        for case in 0..3000 {
            let p0 = [0, 1, 2].map(|a| rng.nextf() * tres[a]);
            let mut p1 = [0, 1, 2].map(|a| rng.nextf() * tres[a]);
            if case % 4 == 0 {
                // Along an axis, or nearly.
                p1 = [p0[0], p0[1] + 1e-9 * (case % 3) as f64, p1[2]];
            }
            let d = [0, 1, 2].map(|a| p1[a] - p0[a]);
            let b = (0..3).max_by(|&i, &j| d[i].abs().total_cmp(&d[j].abs())).unwrap();
            let mut runs = Vec::new();
            clear_layers(&occ, (p0, d), b, |u0, u1| runs.push((u0, u1)));
            let at = |u: f64| [0, 1, 2].map(|a| p0[a] + u * d[a]);
            let clear_at = |p: [f64; 3]| {
                let t = [0, 1, 2].map(|a| (p[a].floor() as usize).min(occ.tres[a] - 1));
                occ.is_clear(t[0], t[1], t[2])
            };
            let on_face = |p: [f64; 3]| p.iter().any(|v| (v - v.round()).abs() < 1e-9);
            assert!(runs.iter().all(|r| 0.0 <= r.0 && r.0 < r.1 && r.1 <= 1.0), "case {case}: {runs:?}");
            assert!(runs.windows(2).all(|w| w[0].1 < w[1].0), "case {case}: not merged in order: {runs:?}");
            for &(u0, u1) in &runs {
                found += u1 - u0;
                for k in 0..=32 {
                    let p = at(u0 + (u1 - u0) * k as f64 / 32.0);
                    assert!(clear_at(p) || on_face(p), "case {case}: {p:?} in run {u0}..{u1} is not clear");
                }
            }
            clear_len += (0..400).filter(|&k| clear_at(at((k as f64 + 0.5) / 400.0))).count() as f64 / 400.0;
        }
        // Degenerate segments give no run: a subnormal major axis (1 / d_b = ∞), NaN, ∞.
        for d in [[1e-310, 0.0, 0.0], [f64::NAN, 1.0, 0.0], [f64::INFINITY, 0.0, 0.0], [0.0; 3]] {
            let b = (0..3).max_by(|&i, &j| d[i].abs().total_cmp(&d[j].abs())).unwrap();
            clear_layers(&occ, ([1.5, 2.5, 3.5], d), b, |u0, u1| panic!("{d:?}: run {u0}..{u1}"));
        }
        // Not vacuous, and not much lost to the layers' 2 × 2 tiles.
        assert!(clear_len > 300.0 && found > 0.8 * clear_len, "found {found} of {clear_len}");
    }

    /// `clear_layers` as it was before groups: every layer one at a time (the reference
    /// for the group skips).
    fn clear_layers_one_by_one(occ: &Occupancy, (p0, d): ([f64; 3], [f64; 3]), b: usize) -> Vec<(f64, f64)> {
        let mut runs: Vec<(f64, f64)> = Vec::new();
        let inv_d = 1.0 / d[b];
        let res = occ.tres.map(|r| r as i64);
        if !p0.iter().chain(&d).chain([&inv_d]).all(|v| v.is_finite()) {
            return runs;
        }
        let hi = res.map(|r| (r - 1) as f64);
        let tile_at = |a: usize, u: f64| tile(p0[a] + u * d[a], hi[a]);
        let (first, last) = (tile_at(b, 0.0), tile_at(b, 1.0));
        let sgn = if last >= first { 1 } else { -1 };
        let at = |u: f64| {
            let mut t = [0i64; 3];
            for a in [(b + 1) % 3, (b + 2) % 3] {
                t[a] = tile_at(a, u);
            }
            t
        };
        let (mut u_in, mut layer) = (0.0, first);
        loop {
            let end = layer == last;
            let face = (layer + (sgn > 0) as i64) as f64;
            let u_out = if end { 1.0 } else { ((face - p0[b]) * inv_d).clamp(u_in, 1.0) };
            let (ti, to) = (at(u_in), at(u_out));
            let four = [(ti, ti), (to, ti), (ti, to), (to, to)].iter().all(|(p, q)| {
                let mut c = [0i64; 3];
                c[b] = layer;
                c[(b + 1) % 3] = p[(b + 1) % 3];
                c[(b + 2) % 3] = q[(b + 2) % 3];
                occ.is_clear(c[0] as usize, c[1] as usize, c[2] as usize)
            });
            if four && u_out > u_in {
                match runs.last_mut() {
                    Some(r) if r.1 == u_in => r.1 = u_out,
                    _ => runs.push((u_in, u_out)),
                }
            }
            if end {
                return runs;
            }
            (u_in, layer) = (u_out, layer + sgn);
        }
    }

    /// Crossing a group of tiles at once gives the runs, bit for bit, that crossing its
    /// layers one at a time gives: through a ball of filled voxels (groups none of whose
    /// tiles is clear), the clear space around it (groups all clear) and scattered specks
    /// (mixed groups), with partial groups at the far faces, along every axis and both ways.
    #[test]
    fn group_skips_give_the_one_layer_at_a_time_runs() {
        let res = [150, 120, 101];
        let m = Mapping::from_bounds(&BBox { min: DVec3::ZERO, max: DVec3::ONE }, res);
        let mut buf = VoxelBuffer::dense(m);
        let mut rng = Rand48::new(17);
        let centre = DVec3::new(70.0, 60.0, 50.0);
        for k in 0..res[2] {
            for j in 0..res[1] {
                for i in 0..res[0] {
                    let p = DVec3::new(i as f64, j as f64, k as f64);
                    if p.distance(centre) < 45.0 || rng.nextf() < 5e-6 {
                        buf.set(i, j, k, [1.0; 3]);
                    }
                }
            }
        }
        let occ = Occupancy::of(&buf);
        let count = |g: Group| (0..occ.gres.iter().product()).filter(|&i| occ.group_at(i) == g).count();
        let (none, all, mixed) = (count(Group::NoneClear), count(Group::AllClear), count(Group::Mixed));
        assert!(none >= 4 && all >= 15 && mixed >= 15, "{none} none clear, {all} all clear, {mixed} mixed");
        let tres = occ.tres.map(|r| r as f64);
        let mut runs_found = 0;
        for case in 0..20000 {
            let p0 = [0, 1, 2].map(|a| rng.nextf_range(-1.0, tres[a] + 1.0));
            let mut p1 = [0, 1, 2].map(|a| rng.nextf_range(-1.0, tres[a] + 1.0));
            if case % 5 == 0 {
                // Along an axis, or nearly.
                let a = case % 3;
                p1 = std::array::from_fn(|k| if k == a { p1[k] } else { p0[k] + 1e-9 * (case % 2) as f64 });
            }
            let d = [0, 1, 2].map(|a| p1[a] - p0[a]);
            let b = (0..3).max_by(|&i, &j| d[i].abs().total_cmp(&d[j].abs())).unwrap();
            let mut runs = Vec::new();
            clear_layers(&occ, (p0, d), b, |u0, u1| runs.push((u0, u1)));
            let want = clear_layers_one_by_one(&occ, (p0, d), b);
            let bits = |r: &[(f64, f64)]| r.iter().map(|(a, b)| (a.to_bits(), b.to_bits())).collect::<Vec<_>>();
            assert_eq!(bits(&runs), bits(&want), "case {case}: {p0:?} → {p1:?}");
            runs_found += runs.len();
        }
        assert!(runs_found > 10000, "{runs_found} runs");
    }

    #[test]
    fn uniform_eso_terminates_for_degenerate_rays() {
        let buf = random_sparse(3, [16, 16, 16], 8, 0.5);
        for dir in [DVec3::X, DVec3::Y, DVec3::Z, DVec3::new(1e-300, 0.0, 1.0).normalize()] {
            let ray = RayState::primary(DVec3::new(0.1, 0.1, 0.1), dir, 0.0);
            let full = intersect(&buf, &ray, None).unwrap();
            let mut ivs = Vec::new();
            optimize_uniform(&buf, buf.blocks().unwrap(), &ray, full, &mut ivs);
            assert!(ivs.len() <= 16);
        }
    }

    #[test]
    fn frustum_intersection_spans_near_to_far() {
        use crate::render::camera::{Camera, Curve, Projection};
        let cam = Camera::new(
            Projection::Perspective { fov_degrees: 30.0, near: 2.0, far: 6.0 },
            Curve::constant(DVec3::new(0.0, 0.0, 10.0)),
            Curve::constant(glam::DQuat::IDENTITY),
            [64, 48],
            2,
        );
        let m =
            Mapping::frustum(&cam.screen_to_world_matrices(), cam.camera_to_world_matrices(), 2.0, 6.0, [64, 48, 20]);
        let buf = VoxelBuffer::dense(m);
        let ray = RayState::primary(DVec3::new(0.0, 0.0, 10.0), DVec3::NEG_Z, 0.0);
        let iv = intersect(&buf, &ray, None).unwrap();
        assert!((iv.t0 - 2.0).abs() < 1e-9 && (iv.t1 - 6.0).abs() < 1e-9, "{iv:?}");
        // The near and far planes land on the ends of the voxel z range.
        let (near, far) = (buf.mapping.world_to_voxel(ray.at(2.0)), buf.mapping.world_to_voxel(ray.at(6.0)));
        assert!(near.z.abs() < 1e-9 && (far.z - 20.0).abs() < 1e-9, "{near} {far}");
        assert!((near.x - 32.0).abs() < 1e-9 && (near.y - 24.0).abs() < 1e-9);
        // A ray outside the frustum misses.
        assert!(intersect(&buf, &RayState::primary(DVec3::new(0.0, 0.0, 10.0), DVec3::Z, 0.0), None).is_none());
    }

    /// A frustum buffer's planes made once give the bits of planes made per ray, for a
    /// still camera (whose rays all read them) and a moving one (whose rays at other times
    /// make their own).
    #[test]
    fn frustum_planes_made_once_are_the_rays_own() {
        use crate::render::camera::{Camera, Curve, Projection};
        let mut rng = Rand48::new(8);
        for moving in [false, true] {
            let mut position = Curve::constant(DVec3::new(0.3, -0.2, 10.0));
            if moving {
                position.samples.push((1.0, DVec3::new(1.3, 0.4, 9.0)));
            }
            let projection = Projection::Perspective { fov_degrees: 35.0, near: 2.0, far: 6.0 };
            let cam = Camera::new(projection, position, Curve::constant(glam::DQuat::IDENTITY), [64, 48], 2);
            let m = Mapping::frustum(
                &cam.screen_to_world_matrices(),
                cam.camera_to_world_matrices(),
                2.0,
                6.0,
                [64, 48, 20],
            );
            let buf = VoxelBuffer::dense(m);
            let planes = FrustumPlanes::of(&buf.mapping).unwrap();
            let (mut hit, mut read) = (0, 0);
            for i in 0..2000 {
                let dir = DVec3::new(rng.nextf() - 0.5, rng.nextf() - 0.5, -1.0).normalize();
                let time = if i % 4 == 0 { 0.0 } else { rng.nextf() };
                let ray = RayState::primary(DVec3::new(0.0, 0.0, 10.0), dir, time);
                let (a, b) = (intersect(&buf, &ray, Some(&planes)), intersect(&buf, &ray, None));
                let bits = |iv: Option<Interval>| iv.map(|iv| [iv.t0, iv.t1, iv.step].map(f64::to_bits));
                assert_eq!(bits(a), bits(b), "moving {moving}, {ray:?}");
                hit += a.is_some() as usize;
                read += (buf.mapping.lps_to_ws_at(time).unwrap() == planes.lps_to_ws) as usize;
            }
            // Not vacuous: rays cross the frustum; the moving camera's rays read the planes
            // made once only at time 0, the still one's also where its two equal samples
            // interpolate back to the same bits (about half the times).
            assert!(hit > 500, "{hit} rays cross");
            assert!(if moving { read == 500 } else { read > 800 }, "moving {moving}: {read} read");
        }
    }

    #[test]
    fn frustum_world_voxel_round_trip() {
        use crate::render::camera::{euler_xyz, Camera, Curve, Projection};
        let cam = Camera::new(
            Projection::Perspective { fov_degrees: 40.0, near: 1.0, far: 9.0 },
            Curve::constant(DVec3::new(1.0, 2.0, 10.0)),
            Curve::constant(euler_xyz(DVec3::new(0.1, -0.2, 0.05))),
            [80, 60],
            2,
        );
        let m =
            Mapping::frustum(&cam.screen_to_world_matrices(), cam.camera_to_world_matrices(), 1.0, 9.0, [80, 60, 30]);
        let mut rng = Rand48::new(8);
        for _ in 0..200 {
            let vs = DVec3::new(rng.nextf_range(0.0, 80.0), rng.nextf_range(0.0, 60.0), rng.nextf_range(0.0, 30.0));
            let ws = m.voxel_to_world(vs);
            let back = m.voxel_to_world(m.world_to_voxel(ws));
            assert!((back - ws).length() <= 1e-9 * ws.length().max(1.0), "{ws} vs {back}");
        }
        // Voxels grow with depth.
        assert!(m.ws_voxel_size(29).x > m.ws_voxel_size(0).x);
        // The mapping survives the buffer encoding exactly.
        let mut enc = pvr_engine::Encoder::standalone();
        m.encode_into(&mut enc);
        let bytes = enc.into_bytes();
        let back = Mapping::decode_from(&mut pvr_engine::Decoder::new(&bytes, vec![])).unwrap();
        let p = DVec3::new(0.3, 1.7, 4.0);
        assert!((back.world_to_voxel(p) - m.world_to_voxel(p)).length() < 1e-9);
    }

    #[test]
    fn frustum_eso_covers_allocated_blocks_along_primary_rays() {
        use crate::render::camera::{Camera, Curve, Projection};
        let cam = Camera::new(
            Projection::Perspective { fov_degrees: 30.0, near: 2.0, far: 6.0 },
            Curve::constant(DVec3::new(0.0, 0.0, 10.0)),
            Curve::constant(glam::DQuat::IDENTITY),
            [64, 48],
            2,
        );
        let m =
            Mapping::frustum(&cam.screen_to_world_matrices(), cam.camera_to_world_matrices(), 2.0, 6.0, [64, 48, 40]);
        let mut buf = VoxelBuffer::sparse(m, 8);
        let mut rng = Rand48::new(4);
        for bk in 0..5 {
            for bj in 0..6 {
                for bi in 0..8 {
                    if rng.nextf() < 0.4 {
                        buf.set(bi * 8 + 3, bj * 8 + 3, bk * 8 + 3, [1.0; 3]);
                    }
                }
            }
        }
        for _ in 0..300 {
            let raster = DVec3::new(rng.nextf_range(0.0, 64.0), rng.nextf_range(0.0, 48.0), 1.0);
            let target = cam.raster_to_world(raster, 0.0);
            let ray = RayState::primary(cam.position_at(0.0), (target - cam.position_at(0.0)).normalize(), 0.0);
            let Some(full) = intersect(&buf, &ray, None) else { continue };
            let mut ivs = Vec::new();
            if !optimize_frustum(&buf, buf.blocks().unwrap(), &ray, full, &mut ivs) {
                continue;
            }
            for (t, b, alloc) in crossed(&buf, &ray, full.t0, full.t1) {
                if alloc {
                    assert!(
                        ivs.iter().any(|iv| t >= iv.t0 - 1e-6 && t <= iv.t1 + 1e-6),
                        "block {b:?} at {t} not in {ivs:?}"
                    );
                }
            }
        }
    }
}
