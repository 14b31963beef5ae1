//! Grids ↔ voxel buffers, with VDB's and PVR's voxel conventions reconciled exactly.
//!
//! OpenVDB puts the *centre* of voxel ijk at index point ijk; PVR puts voxel i's centre at
//! voxel-space i + 0.5 (PVR 3.1.4). A buffer whose voxel 0 is VDB index `lo` therefore has
//! `index = vs - 0.5 + lo`, and its local→world matrix is
//! `index_to_world · translate(lo - 0.5) · scale(res)` (local = vs / res).
//!
//! Reading: the buffer spans every leaf and active tile (leaf-aligned, so with 8³ blocks
//! each VDB leaf is one block). Leaves and active tiles allocate blocks; inactive leaf
//! voxels keep their stored values; where no node is, voxels read the background (zero
//! for fog volumes; a nonzero background is filled into the buffer's bounds).
//!
//! Writing: voxel ijk is index ijk (lo = 0). Every allocated block (every 8³ region with a
//! nonzero voxel, for dense buffers) becomes leaves; a voxel is active when it differs
//! from the zero background. The buffer's exact resolution, storage and local→world
//! matrix ride along as `pvr_*` metadata, so ReadVDB rebuilds the identical buffer while
//! the metadata still agrees with the transform.

use glam::{DMat4, DVec3};
use rayon::prelude::*;

use super::format::*;
use crate::field::buffer::{Storage, V3f};
use crate::field::mapping::Kind;
use crate::field::{Mapping, VoxelBuffer};

pub const META_RES: &str = "pvr_resolution";
pub const META_BLOCK: &str = "pvr_block_size";
pub const META_L2W: &str = "pvr_local_to_world";

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Structure {
    /// As written by pvr-graph (from the `pvr_*` metadata), else sparse `block_size`.
    Auto,
    Dense,
    Sparse,
}

pub struct ReadOptions {
    pub structure: Structure,
    pub block_size: usize,
    pub scale: f32,
    /// Refuse buffers whose voxel data would exceed this many bytes.
    pub memory_limit: u64,
}

/// Where the buffer sits in index space and how it is stored.
struct Layout {
    lo: [i64; 3],
    res: [usize; 3],
    local_to_world: DMat4,
    /// 0: dense.
    block_size: usize,
}

fn vs_to_index(lo: [i64; 3]) -> DMat4 {
    DMat4::from_translation(DVec3::new(lo[0] as f64 - 0.5, lo[1] as f64 - 0.5, lo[2] as f64 - 0.5))
}

fn res_f(res: [usize; 3]) -> DVec3 {
    DVec3::new(res[0] as f64, res[1] as f64, res[2] as f64)
}

/// The layout pvr-graph wrote, if the metadata is present and still matches the transform.
fn pvr_layout(grid: &Grid) -> Option<Layout> {
    let (Some(Meta::Vec3i(r)), Some(Meta::Int(b)), Some(Meta::Mat4d(m))) =
        (grid.meta(META_RES), grid.meta(META_BLOCK), grid.meta(META_L2W))
    else {
        return None;
    };
    if r.iter().any(|&x| x < 1) || ![0, 8, 16, 32].contains(b) {
        return None;
    }
    let res = r.map(|x| x as usize);
    let l2w = DMat4::from_cols_array(m);
    let expect = grid.index_to_world * vs_to_index([0; 3]) * DMat4::from_scale(res_f(res));
    let (a, e) = (l2w.to_cols_array(), expect.to_cols_array());
    let tol = 1e-9 * e.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    a.iter().zip(e).all(|(x, y)| (x - y).abs() <= tol).then_some(Layout {
        lo: [0; 3],
        res,
        local_to_world: l2w,
        block_size: *b as usize,
    })
}

/// Index-space bounds (inclusive) of every leaf and active tile.
fn node_bounds(grid: &Grid) -> Option<([i64; 3], [i64; 3])> {
    let leaves = grid.leaves.iter().map(|l| (l.origin, 8));
    let tiles = grid.tiles.iter().filter(|t| t.active).map(|t| (t.origin, t.size));
    leaves.chain(tiles).fold(None, |acc, (o, size)| {
        let (lo, hi) = (o.map(i64::from), o.map(|v| v as i64 + size as i64 - 1));
        Some(match acc {
            None => (lo, hi),
            Some((a, b)) => (std::array::from_fn(|i| a[i].min(lo[i])), std::array::from_fn(|i| b[i].max(hi[i]))),
        })
    })
}

fn layout(grid: &Grid, opts: &ReadOptions) -> Layout {
    let mut l = pvr_layout(grid).unwrap_or_else(|| {
        // An empty grid still gets a (one-leaf, empty) buffer at the index origin.
        let (lo, hi) = node_bounds(grid).unwrap_or(([0; 3], [7; 3]));
        let res = std::array::from_fn(|i| (hi[i] - lo[i] + 1) as usize);
        let l2w = grid.index_to_world * vs_to_index(lo) * DMat4::from_scale(res_f(res));
        Layout { lo, res, local_to_world: l2w, block_size: opts.block_size }
    });
    match opts.structure {
        Structure::Auto => {}
        Structure::Dense => l.block_size = 0,
        Structure::Sparse => l.block_size = opts.block_size,
    }
    l
}

/// Voxels the buffer will hold (dense: all; sparse: the blocks the nodes touch, bounded
/// by leaf and tile volumes) and whether that fits the memory limit.
fn check_memory(grid: &Grid, l: &Layout, limit: u64) -> Result<(), String> {
    let total: u128 = l.res.iter().map(|&r| r as u128).product();
    let touched: u128 = grid.leaves.len() as u128 * 512
        + grid.tiles.iter().filter(|t| t.active).map(|t| (t.size as u128).pow(3)).sum::<u128>();
    let bg_fill = grid.background != [0.0; 3];
    let voxels = if l.block_size == 0 || bg_fill { total } else { touched.min(total) };
    let blocks = if l.block_size == 0 { 0 } else { l.res.iter().map(|&r| r.div_ceil(l.block_size) as u128).product() };
    let bytes = voxels * 12 + blocks * 8;
    if bytes > limit as u128 {
        return Err(format!(
            "grid '{}' needs {:.1} GB as a {}x{}x{} buffer, over the memory limit of {:.1} GB",
            grid.name,
            bytes as f64 / 1e9,
            l.res[0],
            l.res[1],
            l.res[2],
            limit as f64 / 1e9
        ));
    }
    Ok(())
}

/// Builds the voxel buffer of a grid; returns it with a line describing what was read.
pub fn grid_to_buffer(grid: &Grid, opts: &ReadOptions) -> Result<(VoxelBuffer, String), String> {
    let l = layout(grid, opts);
    check_memory(grid, &l, opts.memory_limit)?;
    let mapping = Mapping::uniform(l.local_to_world, l.res);
    let mut buf =
        if l.block_size == 0 { VoxelBuffer::dense(mapping) } else { VoxelBuffer::sparse(mapping, l.block_size) };
    let s = opts.scale;
    let scaled = |v: [f32; 3]| [v[0] * s, v[1] * s, v[2] * s];
    let mut clipped = 0u64;
    let put = |buf: &mut VoxelBuffer, ijk: [i64; 3], v: V3f| {
        let p: [i64; 3] = std::array::from_fn(|a| ijk[a] - l.lo[a]);
        if (0..3).all(|a| p[a] >= 0 && (p[a] as usize) < l.res[a]) {
            buf.set(p[0] as usize, p[1] as usize, p[2] as usize, v);
            true
        } else {
            false
        }
    };
    if grid.background != [0.0; 3] {
        crate::field::buffer::fill(&mut buf, |_| scaled(grid.background));
    }
    let tiles = fill_whole_tiles(&mut buf, grid, &l, s);
    for t in tiles {
        let (o, v) = (t.origin.map(i64::from), scaled(t.value));
        let (lo, hi): ([i64; 3], [i64; 3]) = (
            std::array::from_fn(|a| o[a].max(l.lo[a])),
            std::array::from_fn(|a| (o[a] + t.size as i64).min(l.lo[a] + l.res[a] as i64)),
        );
        for z in lo[2]..hi[2] {
            for y in lo[1]..hi[1] {
                for x in lo[0]..hi[0] {
                    put(&mut buf, [x, y, z], v);
                }
            }
        }
    }
    let comps = grid.value_type.comps;
    let rest = copy_whole_leaves(&mut buf, grid, &l, s);
    for leaf in rest {
        let o = leaf.origin.map(i64::from);
        for n in 0..LEAF_VOXELS {
            let x = bit_xyz(n, LOG2_LEAF);
            let c = &leaf.values[n * comps..(n + 1) * comps];
            let v = if comps == 1 { [c[0]; 3] } else { [c[0], c[1], c[2]] };
            let ijk = [o[0] + x[0] as i64, o[1] + x[1] as i64, o[2] + x[2] as i64];
            if !put(&mut buf, ijk, scaled(v)) && bit_on(&leaf.mask, n) {
                clipped += 1;
            }
        }
    }
    let mut report = format!(
        "grid '{}' ({}{}, {}, {}, {} active voxels, {} leaves, {} active tiles) → {}",
        grid.name,
        grid.value_type.name(),
        if grid.half { ", half" } else { "" },
        grid.class(),
        grid.map_type,
        grid.active_voxel_count(),
        grid.leaves.len(),
        grid.tiles.iter().filter(|t| t.active).count(),
        buf.structure_text()
    );
    if grid.background != [0.0; 3] {
        report += &format!("; background {} filled inside the bounds", grid.background[0]);
    }
    if clipped > 0 {
        report += &format!("; {clipped} active voxels outside pvr_resolution dropped");
    }
    Ok((buf, report))
}

/// The index of the 8³ block at index-space `origin`, when the buffer has 8³ blocks and
/// an 8³ cube there lies wholly inside it on a block boundary.
fn whole_block(buf: &VoxelBuffer, l: &Layout, origin: [i64; 3]) -> Option<usize> {
    let Storage::Sparse(blocks) = buf.storage() else { return None };
    let p: [i64; 3] = std::array::from_fn(|a| origin[a] - l.lo[a]);
    let inside = (0..3).all(|a| p[a] >= 0 && p[a] % 8 == 0 && p[a] as usize + 8 <= l.res[a]);
    let b = blocks.bres;
    (blocks.order == LOG2_LEAF && inside)
        .then(|| (p[0] / 8) as usize + b[0] * ((p[1] / 8) as usize + b[1] * (p[2] / 8) as usize))
}

/// Active tiles that cover whole 8³ blocks become constant blocks directly; returns the
/// active tiles left for voxel-by-voxel filling.
fn fill_whole_tiles<'g>(buf: &mut VoxelBuffer, grid: &'g Grid, l: &Layout, scale: f32) -> Vec<&'g Tile> {
    let mut rest = Vec::new();
    let block_count = buf.blocks().map_or(0, |b| b.blocks.len()) as i64;
    for t in grid.tiles.iter().filter(|t| t.active) {
        let n = (t.size / 8).max(1) as i64;
        if n * n * n > block_count {
            rest.push(t); // larger than the buffer: filled clipped, voxel by voxel
            continue;
        }
        let o = t.origin.map(i64::from);
        let subs: Vec<[i64; 3]> =
            (0..n * n * n).map(|q| [o[0] + 8 * (q % n), o[1] + 8 * (q / n % n), o[2] + 8 * (q / (n * n))]).collect();
        let ids: Option<Vec<usize>> = if t.size % 8 == 0 && grid.background == [0.0; 3] {
            subs.iter().map(|&s| whole_block(buf, l, s)).collect()
        } else {
            None
        };
        match (ids, buf.storage_mut()) {
            (Some(ids), Storage::Sparse(blocks)) => {
                let v = t.value.map(|c| c * scale);
                for b in ids {
                    blocks.blocks[b] = Some(vec![v; LEAF_VOXELS].into_boxed_slice());
                }
            }
            _ => rest.push(t),
        }
    }
    rest
}

/// With 8³ blocks, a leaf lying wholly inside the buffer on a block boundary is one
/// block: those are built in parallel and moved in (the same values `set` would write).
/// Returns the leaves left for voxel-by-voxel copying.
fn copy_whole_leaves<'g>(buf: &mut VoxelBuffer, grid: &'g Grid, l: &Layout, scale: f32) -> Vec<&'g Leaf> {
    if grid.background != [0.0; 3] {
        return grid.leaves.iter().collect();
    }
    let block_of = |leaf: &Leaf| whole_block(buf, l, leaf.origin.map(i64::from));
    let (fast, rest): (Vec<_>, Vec<_>) =
        grid.leaves.iter().map(|leaf| (leaf, block_of(leaf))).partition(|x| x.1.is_some());
    let comps = grid.value_type.comps;
    let built: Vec<(usize, Box<[V3f]>)> = fast
        .par_iter()
        .map(|(leaf, b)| {
            let mut block = vec![[0.0f32; 3]; LEAF_VOXELS].into_boxed_slice();
            for n in 0..LEAF_VOXELS {
                let x = bit_xyz(n, LOG2_LEAF);
                let c = &leaf.values[n * comps..(n + 1) * comps];
                let v = if comps == 1 { [c[0]; 3] } else { [c[0], c[1], c[2]] };
                block[x[0] as usize + 8 * (x[1] as usize + 8 * x[2] as usize)] =
                    [v[0] * scale, v[1] * scale, v[2] * scale];
            }
            (b.unwrap_or(0), block)
        })
        .collect();
    if let Storage::Sparse(blocks) = buf.storage_mut() {
        for (b, block) in built {
            blocks.blocks[b] = Some(block);
        }
    }
    rest.into_iter().map(|(leaf, _)| leaf).collect()
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GridKind {
    /// A FloatGrid of the first channel.
    Float,
    Vec3,
}

impl GridKind {
    /// Float when every voxel is grey (r = g = b), else Vec3.
    pub fn auto(buf: &VoxelBuffer) -> GridKind {
        let grey = |v: &V3f| v[0] == v[1] && v[1] == v[2];
        let all_grey = match buf.storage() {
            Storage::Dense(d) => d.iter().all(grey),
            Storage::DenseGrey(_) => true,
            Storage::Sparse(b) => b.blocks.iter().flatten().all(|blk| blk.iter().all(grey)),
        };
        if all_grey {
            GridKind::Float
        } else {
            GridKind::Vec3
        }
    }
}

/// The grid of a uniform buffer, one leaf per 8³ of every allocated block.
pub fn buffer_to_grid(buf: &VoxelBuffer, name: &str, kind: GridKind) -> Result<Grid, String> {
    let Kind::Uniform { local_to_world, .. } = &buf.mapping.kind else {
        return Err("WriteVDB writes uniform buffers; this buffer has a frustum mapping".into());
    };
    let res = buf.res();
    // Index x is voxel-space x + 0.5, local (x + 0.5) / res.
    let index_to_world =
        *local_to_world * DMat4::from_scale(1.0 / res_f(res)) * DMat4::from_translation(DVec3::splat(0.5));
    let comps = if kind == GridKind::Float { 1 } else { 3 };
    let leaves: Vec<Leaf> = leaf_origins(buf).into_iter().filter_map(|o| make_leaf(buf, o, comps)).collect();
    let block = buf.blocks().map_or(0, |b| b.block_size());
    let metadata = vec![
        ("class".to_string(), Meta::Str("fog volume".into())),
        (META_RES.to_string(), Meta::Vec3i(res.map(|r| r as i32))),
        (META_BLOCK.to_string(), Meta::Int(block as i64)),
        (META_L2W.to_string(), Meta::Mat4d(local_to_world.to_cols_array())),
    ];
    Ok(Grid {
        name: name.to_string(),
        value_type: ValueType { comps, double: false },
        half: false,
        background: [0.0; 3],
        index_to_world,
        map_type: String::new(),
        metadata,
        leaves,
        tiles: vec![],
    })
}

/// Leaf origins of the allocated blocks (every 8³ of a dense buffer); the writer puts
/// them in tree order.
fn leaf_origins(buf: &VoxelBuffer) -> Vec<[i32; 3]> {
    let res = buf.res();
    let mut out = Vec::new();
    match buf.blocks() {
        Some(b) => {
            let bs = b.block_size();
            for bk in 0..b.bres[2] {
                for bj in 0..b.bres[1] {
                    for bi in 0..b.bres[0] {
                        if !b.is_allocated(bi, bj, bk) {
                            continue;
                        }
                        for dz in (0..bs).step_by(8) {
                            for dy in (0..bs).step_by(8) {
                                for dx in (0..bs).step_by(8) {
                                    let o = [bi * bs + dx, bj * bs + dy, bk * bs + dz];
                                    if (0..3).all(|a| o[a] < res[a]) {
                                        out.push(o.map(|v| v as i32));
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
        None => {
            for z in (0..res[2]).step_by(8) {
                for y in (0..res[1]).step_by(8) {
                    for x in (0..res[0]).step_by(8) {
                        out.push([x as i32, y as i32, z as i32]);
                    }
                }
            }
        }
    }
    out
}

/// A leaf of the buffer's voxels at `o`; for dense buffers only where a voxel is nonzero.
fn make_leaf(buf: &VoxelBuffer, o: [i32; 3], comps: usize) -> Option<Leaf> {
    let res = buf.res();
    let mut leaf = Leaf { origin: o, mask: [0; 8], values: vec![0.0; LEAF_VOXELS * comps] };
    for n in 0..LEAF_VOXELS {
        let x = bit_xyz(n, LOG2_LEAF);
        let p: [usize; 3] = std::array::from_fn(|a| (o[a] + x[a]) as usize);
        if (0..3).any(|a| p[a] >= res[a]) {
            continue;
        }
        let v = buf.value(p[0], p[1], p[2]);
        let active = if comps == 1 { v[0] != 0.0 } else { v != [0.0; 3] };
        if active {
            leaf.mask[n >> 6] |= 1 << (n & 63);
            leaf.values[n * comps..(n + 1) * comps].copy_from_slice(&v[..comps]);
        }
    }
    (buf.is_sparse() || leaf.mask != [0; 8]).then_some(leaf)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::vdb::{read, write};
    use crate::util::bbox::BBox;

    fn opts() -> ReadOptions {
        ReadOptions { structure: Structure::Auto, block_size: 8, scale: 1.0, memory_limit: 1 << 30 }
    }

    fn round_trip(b: &VoxelBuffer, kind: GridKind) -> (Grid, VoxelBuffer) {
        let bytes = write::write_file(&[buffer_to_grid(b, "density", kind).unwrap()]);
        let grid = read::open(&bytes).unwrap().read_grid("density").unwrap();
        let back = grid_to_buffer(&grid, &opts()).unwrap().0;
        (grid, back)
    }

    fn sparse(res: [usize; 3], block: usize) -> VoxelBuffer {
        let m = Mapping::from_bounds(&BBox { min: DVec3::new(-1.0, 0.5, 2.0), max: DVec3::new(3.0, 2.0, 4.5) }, res);
        let mut b = VoxelBuffer::sparse(m, block);
        b.set(0, 0, 0, [0.0; 3]); // allocated but empty: the block survives
        b.set(17, 3, 40, [2.5; 3]);
        b.set(33, 12, 1, [0.125; 3]);
        b
    }

    #[test]
    fn sparse_buffers_round_trip_with_their_blocks_and_mapping() {
        for block in [8, 16, 32] {
            let b = sparse([35, 13, 41], block);
            let (grid, back) = round_trip(&b, GridKind::auto(&b));
            assert_eq!(grid.value_type.comps, 1);
            assert_eq!(grid.active_voxel_count(), 2);
            assert_eq!(back, b, "block size {block}");
            assert_eq!(back.blocks().unwrap().allocated(), b.blocks().unwrap().allocated());
        }
    }

    #[test]
    fn dense_and_vec3_buffers_round_trip() {
        let m =
            Mapping::uniform(DMat4::from_rotation_y(0.3) * DMat4::from_scale(DVec3::new(2.0, 1.0, 3.0)), [10, 9, 12]);
        let mut b = VoxelBuffer::dense(m);
        crate::field::buffer::fill(&mut b, |i| if i % 7 == 0 { [i as f32, 0.5, -1.0] } else { [0.0; 3] });
        let (grid, back) = round_trip(&b, GridKind::auto(&b));
        assert_eq!(grid.value_type.comps, 3);
        assert_eq!(back, b);
    }

    #[test]
    fn index_space_centres_map_to_pvr_voxel_centres() {
        // VDB index point ijk is voxel ijk's centre; PVR's centre is i + 0.5.
        let b = sparse([35, 13, 41], 8);
        let grid = buffer_to_grid(&b, "density", GridKind::Float).unwrap();
        for ijk in [[0, 0, 0], [17, 3, 40], [34, 12, 40]] {
            let vs = DVec3::new(ijk[0] as f64 + 0.5, ijk[1] as f64 + 0.5, ijk[2] as f64 + 0.5);
            let ws = grid.index_to_world.transform_point3(DVec3::new(ijk[0] as f64, ijk[1] as f64, ijk[2] as f64));
            assert!((ws - b.mapping.voxel_to_world(vs)).length() < 1e-12);
        }
        // Without the pvr metadata the buffer starts at the first leaf and keeps positions.
        let mut g = grid.clone();
        g.metadata.retain(|(n, _)| !n.starts_with("pvr_"));
        g.leaves.retain(|l| l.origin != [0, 0, 0]);
        let (buf, _) = grid_to_buffer(&g, &opts()).unwrap();
        assert_eq!(buf.res(), [24, 16, 48]);
        let ws = b.mapping.voxel_to_world(DVec3::new(17.5, 3.5, 40.5));
        let vs = buf.mapping.world_to_voxel(ws);
        assert!((vs - DVec3::new(17.5 - 16.0, 3.5, 40.5)).length() < 1e-9, "{vs}");
        assert_eq!(buf.value(1, 3, 40), [2.5; 3]);
    }

    #[test]
    fn background_scale_and_memory_limit() {
        let b = sparse([35, 13, 41], 8);
        let mut g = buffer_to_grid(&b, "density", GridKind::Float).unwrap();
        let mut o = opts();
        o.scale = 2.0;
        assert_eq!(grid_to_buffer(&g, &o).unwrap().0.value(17, 3, 40), [5.0; 3]);
        g.background = [0.25; 3];
        let (buf, report) = grid_to_buffer(&g, &opts()).unwrap();
        assert_eq!(buf.value(30, 1, 30), [0.25; 3], "outside every leaf reads the background");
        assert!(report.contains("background 0.25"), "{report}");
        o.memory_limit = 1000;
        assert!(grid_to_buffer(&g, &o).unwrap_err().contains("over the memory limit"));
    }

    #[test]
    fn a_tile_larger_than_the_buffer_is_clipped_to_it() {
        let b = sparse([35, 13, 41], 8);
        let mut g = buffer_to_grid(&b, "density", GridKind::Float).unwrap();
        g.tiles.push(Tile { origin: [0; 3], size: ROOT_CHILD_SPAN, value: [0.5; 3], active: true });
        g.leaves.clear();
        let (buf, _) = grid_to_buffer(&g, &opts()).unwrap();
        assert_eq!(buf.res(), [35, 13, 41], "the pvr layout keeps the buffer's size");
        assert_eq!((buf.value(0, 0, 0), buf.value(34, 12, 40)), ([0.5; 3], [0.5; 3]));
    }

    #[test]
    fn frustum_buffers_are_refused() {
        let m = Mapping::frustum(&[DMat4::IDENTITY], &[DMat4::IDENTITY], 1.0, 10.0, [8, 8, 8]);
        let e = buffer_to_grid(&VoxelBuffer::dense(m), "density", GridKind::Float).unwrap_err();
        assert!(e.contains("frustum"), "{e}");
    }
}
