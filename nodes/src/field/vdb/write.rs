//! The OpenVDB writer: one file of fog-volume grids in format 224, the layout OpenVDB 6
//! to 11 write, with zip and active-mask compression. Grids are written leaf by leaf (no
//! tiles); leaf value arrays are compressed in parallel and concatenated in tree order,
//! so the bytes do not depend on the thread count.

use std::collections::BTreeMap;

use glam::DMat4;
use rayon::prelude::*;

use super::format::*;

struct Out(Vec<u8>);

impl Out {
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn i32(&mut self, v: i32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn i64(&mut self, v: i64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64s(&mut self, v: &[f64]) {
        v.iter().for_each(|x| self.0.extend_from_slice(&x.to_le_bytes()));
    }
    fn f32s(&mut self, v: &[f32]) {
        v.iter().for_each(|x| self.0.extend_from_slice(&x.to_le_bytes()));
    }
    fn string(&mut self, s: &str) {
        self.u32(s.len() as u32);
        self.0.extend_from_slice(s.as_bytes());
    }
    fn mask(&mut self, words: &[u64]) {
        words.iter().for_each(|w| self.0.extend_from_slice(&w.to_le_bytes()));
    }
    fn pos(&self) -> usize {
        self.0.len()
    }
    fn patch_i64(&mut self, at: usize, v: i64) {
        self.0[at..at + 8].copy_from_slice(&v.to_le_bytes());
    }
}

/// A deterministic UUID string from the file's content.
fn uuid(grids: &[Grid]) -> String {
    let mut h = blake3::Hasher::new();
    for g in grids {
        h.update(g.name.as_bytes());
        for l in &g.leaves {
            h.update(bytemuck::cast_slice(&l.values));
        }
    }
    let b = h.finalize();
    let x: String = b.as_bytes()[..16].iter().map(|v| format!("{v:02x}")).collect();
    format!("{}-{}-{}-{}-{}", &x[..8], &x[8..12], &x[12..16], &x[16..20], &x[20..32])
}

/// The bytes of a .vdb file holding `grids`.
pub fn write_file(grids: &[Grid]) -> Vec<u8> {
    let mut o = Out(Vec::new());
    o.i64(MAGIC);
    o.u32(VERSION);
    o.u32(10); // library version written: the format of OpenVDB 10.0
    o.u32(0);
    o.u8(1); // grid offsets present
    o.0.extend_from_slice(uuid(grids).as_bytes());
    write_meta(&mut o, &[("creator".into(), Meta::Str(format!("pvr-graph {}", env!("CARGO_PKG_VERSION"))))]);
    o.u32(grids.len() as u32);
    for g in grids {
        write_grid(&mut o, g);
    }
    o.0
}

fn write_grid(o: &mut Out, g: &Grid) {
    o.string(&g.name);
    o.string(&format!("Tree_{}_5_4_3", g.value_type.name()));
    o.string(""); // not an instance
    let offsets = o.pos();
    o.i64(0);
    o.i64(0);
    o.i64(0);
    let grid_pos = o.pos();
    o.u32(COMPRESS_ZIP | COMPRESS_ACTIVE_MASK);
    write_meta(o, &grid_metadata(g));
    write_transform(o, &g.index_to_world);
    let mut leaves: Vec<&Leaf> = g.leaves.iter().collect();
    leaves.sort_by_key(|l| tree_order(l.origin));
    write_topology(o, g, &leaves);
    let block_pos = o.pos();
    let leaf_bytes: Vec<Vec<u8>> = leaves.par_iter().map(|l| leaf_buffer(l, g.value_type.comps)).collect();
    leaf_bytes.iter().for_each(|b| o.0.extend_from_slice(b));
    let end = o.pos();
    for (k, v) in [grid_pos, block_pos, end].into_iter().enumerate() {
        o.patch_i64(offsets + 8 * k, v as i64);
    }
}

/// The grid's own metadata plus the statistics OpenVDB adds on write.
fn grid_metadata(g: &Grid) -> Vec<(String, Meta)> {
    let mut m: Vec<(String, Meta)> = g.metadata.clone();
    m.retain(|(n, _)| !n.starts_with("file_") && n != "name");
    let (lo, hi) = active_bounds(g);
    m.push(("file_bbox_min".into(), Meta::Vec3i(lo)));
    m.push(("file_bbox_max".into(), Meta::Vec3i(hi)));
    m.push(("file_compression".into(), Meta::Str("zip + active values".into())));
    m.push(("file_voxel_count".into(), Meta::Int(g.active_voxel_count() as i64)));
    m.push(("name".into(), Meta::Str(g.name.clone())));
    m.sort_by(|a, b| a.0.cmp(&b.0));
    m
}

/// Inclusive index bounds of the active voxels (OpenVDB's empty box is max < min).
pub fn active_bounds(g: &Grid) -> ([i32; 3], [i32; 3]) {
    let (mut lo, mut hi) = ([i32::MAX; 3], [i32::MIN; 3]);
    for l in &g.leaves {
        for n in (0..LEAF_VOXELS).filter(|&n| bit_on(&l.mask, n)) {
            let x = bit_xyz(n, LOG2_LEAF);
            for a in 0..3 {
                lo[a] = lo[a].min(l.origin[a] + x[a]);
                hi[a] = hi[a].max(l.origin[a] + x[a]);
            }
        }
    }
    (lo, hi)
}

fn write_meta(o: &mut Out, meta: &[(String, Meta)]) {
    o.u32(meta.len() as u32);
    for (name, m) in meta {
        o.string(name);
        let mut v = Out(Vec::new());
        let type_name = match m {
            Meta::Str(s) => {
                v.0.extend_from_slice(s.as_bytes());
                "string"
            }
            Meta::Bool(b) => {
                v.u8(*b as u8);
                "bool"
            }
            Meta::Int(i) if i32::try_from(*i).is_ok() && !name.starts_with("file_") => {
                v.i32(*i as i32);
                "int32"
            }
            Meta::Int(i) => {
                v.i64(*i);
                "int64"
            }
            Meta::Float(f) => {
                v.f64s(&[*f]);
                "double"
            }
            Meta::Vec3i(c) => {
                c.iter().for_each(|x| v.i32(*x));
                "vec3i"
            }
            Meta::Mat4d(m) => {
                v.f64s(m);
                "mat4d"
            }
            Meta::Other(_) => continue,
        };
        o.string(type_name);
        o.u32(v.0.len() as u32);
        o.0.extend_from_slice(&v.0);
    }
}

/// A scale-and-translate transform as OpenVDB's `ScaleTranslateMap`, anything else as an
/// `AffineMap` (row-vector convention: our column-major array is its row-major one).
fn write_transform(o: &mut Out, m: &DMat4) {
    let a = m.to_cols_array();
    let diagonal = [1, 2, 3, 4, 6, 7, 8, 9, 11].iter().all(|&i| a[i] == 0.0) && a[15] == 1.0;
    if diagonal {
        let (s, t) = ([a[0], a[5], a[10]], [a[12], a[13], a[14]]);
        o.string("ScaleTranslateMap");
        o.f64s(&t);
        o.f64s(&s);
        o.f64s(&s.map(f64::abs)); // voxel size
        o.f64s(&s.map(|v| 1.0 / v));
        o.f64s(&s.map(|v| 1.0 / (v * v)));
        o.f64s(&s.map(|v| 0.5 / v));
    } else {
        o.string("AffineMap");
        o.f64s(&a);
    }
}

/// Root, internal and leaf topology: masks and (empty) tile value arrays.
fn write_topology(o: &mut Out, g: &Grid, leaves: &[&Leaf]) {
    o.i32(1); // buffer count
    o.f32s(&g.background[..g.value_type.comps]);
    // Leaves grouped by root child, then internal-4 child, in tree order.
    let mut tree: BTreeMap<[i32; 3], BTreeMap<usize, Vec<&Leaf>>> = BTreeMap::new();
    for &l in leaves {
        let root = l.origin.map(|v| v.div_euclid(ROOT_CHILD_SPAN) * ROOT_CHILD_SPAN);
        tree.entry(root).or_default().entry(child_index(l.origin, 7, 5)).or_default().push(l);
    }
    o.u32(0); // root tiles
    o.u32(tree.len() as u32);
    for (root, internals) in &tree {
        root.iter().for_each(|v| o.i32(*v));
        let mut mask5 = vec![0u64; 512];
        internals.keys().for_each(|&i| mask5[i >> 6] |= 1 << (i & 63));
        write_internal_header(o, &mask5);
        for leaves in internals.values() {
            let mut mask4 = vec![0u64; 64];
            leaves.iter().for_each(|l| {
                let i = child_index(l.origin, 3, 4);
                mask4[i >> 6] |= 1 << (i & 63)
            });
            write_internal_header(o, &mask4);
            leaves.iter().for_each(|l| o.mask(&l.mask));
        }
    }
}

/// Index of the child holding `o` in its parent node (child edge 2^shift, node 2^log2 children).
fn child_index(o: [i32; 3], shift: u32, log2: u32) -> usize {
    let c = o.map(|v| ((v.rem_euclid(ROOT_CHILD_SPAN) >> shift) & ((1 << log2) - 1)) as usize);
    (c[0] << (2 * log2)) + (c[1] << log2) + c[2]
}

/// An internal node with children only: child mask, empty value mask, and its value
/// array, which with no active tiles and background-valued inactive entries stores nothing.
fn write_internal_header(o: &mut Out, child_mask: &[u64]) {
    o.mask(child_mask);
    o.mask(&vec![0u64; child_mask.len()]);
    o.u8(mask_meta::NO_MASK_OR_INACTIVE_VALS);
    o.i64(0); // zip chunk of zero bytes
}

/// A leaf's buffer: its mask, then its active values (inactive ones are all background).
fn leaf_buffer(l: &Leaf, comps: usize) -> Vec<u8> {
    let mut o = Out(Vec::with_capacity(64 + 9 + LEAF_VOXELS * 4 * comps));
    o.mask(&l.mask);
    o.u8(mask_meta::NO_MASK_OR_INACTIVE_VALS);
    let mut raw = Vec::with_capacity(LEAF_VOXELS * 4 * comps);
    for n in (0..LEAF_VOXELS).filter(|&n| bit_on(&l.mask, n)) {
        l.values[n * comps..(n + 1) * comps].iter().for_each(|v| raw.extend_from_slice(&v.to_le_bytes()));
    }
    zip_to(&mut o, &raw);
    o.0
}

/// OpenVDB `zipToStream`: the zlib stream when it is smaller, else the raw bytes with a
/// negated size.
fn zip_to(o: &mut Out, raw: &[u8]) {
    use std::io::Write;
    let mut z = flate2::write::ZlibEncoder::new(Vec::with_capacity(raw.len() / 2), flate2::Compression::default());
    let zipped = z.write_all(raw).and_then(|_| z.finish()).unwrap_or_default();
    if !zipped.is_empty() && zipped.len() < raw.len() {
        o.i64(zipped.len() as i64);
        o.0.extend_from_slice(&zipped);
    } else {
        o.i64(-(raw.len() as i64));
        o.0.extend_from_slice(raw);
    }
}
