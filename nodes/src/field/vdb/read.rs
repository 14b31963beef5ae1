//! The OpenVDB reader: header, grid descriptors, metadata, transform, the 5-4-3 tree's
//! topology and leaf buffers, with zip, blosc, active-mask and half-float compression
//! (OpenVDB `io::File`, `io::readCompressedValues`). Every read is bounds-checked and
//! every error names the byte where it was found.

use glam::{DMat4, DVec3};
use rayon::prelude::*;

use super::blosc;
use super::bytes::{Cursor, Result, VdbError};
use super::format::*;

/// A grid's entry in the file's table of grids.
#[derive(Clone, Debug)]
pub struct GridDesc {
    /// The grid name (OpenVDB's unique name with its `\x1e<index>` suffix stripped).
    pub name: String,
    pub unique_name: String,
    pub value_type: Option<ValueType>,
    pub type_name: String,
    pub half: bool,
    pub instance_parent: String,
    /// Where the grid's compression flags start.
    pub grid_pos: usize,
}

/// A parsed file header and grid table; grids are read on demand.
#[derive(Debug)]
pub struct VdbFile<'a> {
    bytes: &'a [u8],
    pub version: u32,
    pub library: (u32, u32),
    pub grids: Vec<GridDesc>,
}

/// What a node's value array needs to know about its grid.
struct TreeCtx {
    compression: u32,
    value_type: ValueType,
    half: bool,
    background: [f32; 3],
}

pub fn open(bytes: &[u8]) -> Result<VdbFile<'_>> {
    let mut c = Cursor::new(bytes);
    if bytes.len() < 8 || c.i64("magic")? != MAGIC {
        return Err(VdbError { offset: 0, msg: "not an OpenVDB file (bad magic number)".into() });
    }
    let version = c.u32("file version")?;
    if version < MIN_VERSION {
        return c.err(format!(
            "file format version {version} is older than {MIN_VERSION} (OpenVDB 3); re-save it with a newer OpenVDB"
        ));
    }
    if version > VERSION {
        return c.err(format!("file format version {version} is newer than this reader's {VERSION} (OpenVDB 6 to 11)"));
    }
    let library = (c.u32("library version")?, c.u32("library version")?);
    let has_offsets = c.u8("grid offsets flag")? != 0;
    let uuid = c.take(36, "file UUID")?;
    if !uuid.iter().all(|b| b.is_ascii_hexdigit() || *b == b'-') {
        return Err(VdbError { offset: c.pos() - 36, msg: "file UUID is not a UUID string".into() });
    }
    read_meta(&mut c)?; // file-level metadata: not used
    let count = c.count(36, "grid count")?;
    let mut grids = Vec::with_capacity(count);
    for _ in 0..count {
        let desc = read_desc(&mut c, version)?;
        let end = c.i64("grid end position")?;
        let grid_pos = c.pos();
        grids.push(desc(grid_pos));
        if has_offsets {
            if end < grid_pos as i64 {
                return c.err(format!("grid end position {end} is before the grid's start {grid_pos}"));
            }
            c.seek(end as u64, "grid end position")?;
        } else {
            // Streamed files have no offsets: walk the grid to find the next one.
            let end = grids.last().map(|g| skip_grid(bytes, g)).transpose()?.unwrap_or(grid_pos);
            c.seek(end as u64, "grid end")?;
        }
    }
    Ok(VdbFile { bytes, version, library, grids })
}

/// The descriptor's name, type and parent, then the grid and block positions; returns a
/// builder taking the grid's start (what follows the end position).
fn read_desc(c: &mut Cursor, version: u32) -> Result<impl FnOnce(usize) -> GridDesc> {
    let unique_name = c.string("grid name")?;
    let name = unique_name.split(UNIQUE_SUFFIX_SEP).next().unwrap_or_default().to_string();
    let mut type_name = c.string("grid type")?;
    let half = type_name.ends_with(HALF_SUFFIX);
    if half {
        type_name.truncate(type_name.len() - HALF_SUFFIX.len());
    }
    let instance_parent = if version >= 216 { c.string("instance parent")? } else { String::new() };
    let value_type =
        type_name.strip_prefix("Tree_").and_then(|t| t.strip_suffix("_5_4_3")).and_then(ValueType::from_name);
    c.i64("grid position")?;
    c.i64("block position")?;
    Ok(move |grid_pos| GridDesc { name, unique_name, value_type, type_name, half, instance_parent, grid_pos })
}

impl<'a> VdbFile<'a> {
    pub fn names(&self) -> Vec<&str> {
        self.grids.iter().map(|g| g.name.as_str()).collect()
    }

    /// Reads the first grid called `name`.
    pub fn read_grid(&self, name: &str) -> Result<Grid> {
        let Some(desc) = self.grids.iter().find(|g| g.name == name) else {
            let names = self.names();
            let hint = pvr_engine::param::suggest(name, names.iter().copied())
                .map(|s| format!(" (did you mean '{s}'?)"))
                .unwrap_or_default();
            let list = if names.is_empty() { "no grids".to_string() } else { format!("grids {}", names.join(", ")) };
            return Err(VdbError { offset: 0, msg: format!("no grid named '{name}'{hint}; the file has {list}") });
        };
        self.read(desc)
    }

    fn read(&self, desc: &GridDesc) -> Result<Grid> {
        let mut c = Cursor::new(self.bytes);
        c.seek(desc.grid_pos as u64, "grid position")?;
        let Some(value_type) = desc.value_type else {
            return c.err(format!(
                "grid '{}' has type {}; pvr-graph reads float, double, vec3s and vec3d grids of 5-4-3 trees",
                desc.name, desc.type_name
            ));
        };
        let compression = c.u32("grid compression")?;
        let metadata = read_meta(&mut c)?;
        let (index_to_world, map_type) = read_transform(&mut c)?;
        let mut grid = Grid {
            name: desc.name.clone(),
            value_type,
            half: desc.half,
            background: [0.0; 3],
            index_to_world,
            map_type,
            metadata,
            leaves: vec![],
            tiles: vec![],
        };
        let mut ctx = TreeCtx { compression, value_type, half: desc.half, background: [0.0; 3] };
        if desc.instance_parent.is_empty() {
            read_tree(&mut c, &mut ctx, &mut grid)?;
        } else {
            // An instance shares its parent's tree: read the parent's, keep our own header.
            let parent = self
                .grids
                .iter()
                .find(|g| g.unique_name == desc.instance_parent && g.instance_parent.is_empty())
                .ok_or_else(|| VdbError {
                    offset: desc.grid_pos,
                    msg: format!("grid '{}' is an instance of missing grid '{}'", desc.name, desc.instance_parent),
                })?;
            let p = self.read(parent)?;
            (grid.background, grid.leaves, grid.tiles) = (p.background, p.leaves, p.tiles);
        }
        Ok(grid)
    }
}

/// Reads a grid only to find where it ends (files streamed without offsets).
fn skip_grid(bytes: &[u8], desc: &GridDesc) -> Result<usize> {
    let mut c = Cursor::new(bytes);
    c.seek(desc.grid_pos as u64, "grid position")?;
    let value_type = desc.value_type.ok_or_else(|| VdbError {
        offset: desc.grid_pos,
        msg: format!("streamed file holds a {} grid, which cannot be skipped", desc.type_name),
    })?;
    let compression = c.u32("grid compression")?;
    read_meta(&mut c)?;
    let (index_to_world, map_type) = read_transform(&mut c)?;
    if desc.instance_parent.is_empty() {
        let mut ctx = TreeCtx { compression, value_type, half: desc.half, background: [0.0; 3] };
        let mut g = Grid {
            name: String::new(),
            value_type,
            half: desc.half,
            background: [0.0; 3],
            index_to_world,
            map_type,
            metadata: vec![],
            leaves: vec![],
            tiles: vec![],
        };
        read_tree(&mut c, &mut ctx, &mut g)?;
    }
    Ok(c.pos())
}

/// `MetaMap::readMeta`: a count, then name, type name and a sized value per entry.
fn read_meta(c: &mut Cursor) -> Result<Vec<(String, Meta)>> {
    let n = c.count(12, "metadata count")?;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let name = c.string("metadata name")?;
        let type_name = c.string("metadata type")?;
        let size = c.u32("metadata size")? as usize;
        let start = c.pos();
        let v = c.take(size, "metadata value")?;
        let bad = || VdbError { offset: start, msg: format!("metadata '{name}' of type {type_name} has {size} bytes") };
        let num = |k: usize| v.get(k * 8..k * 8 + 8).map(|b| f64::from_le_bytes(b.try_into().unwrap_or_default()));
        let int = |k: usize| v.get(k * 4..k * 4 + 4).map(|b| i32::from_le_bytes(b.try_into().unwrap_or_default()));
        let meta = match (type_name.as_str(), size) {
            ("string", _) => Meta::Str(String::from_utf8_lossy(v).into_owned()),
            ("bool", 1) => Meta::Bool(v[0] != 0),
            ("int32", 4) => Meta::Int(int(0).ok_or_else(bad)? as i64),
            ("int64", 8) => Meta::Int(i64::from_le_bytes(v.try_into().map_err(|_| bad())?)),
            ("float", 4) => Meta::Float(f32::from_le_bytes(v.try_into().map_err(|_| bad())?) as f64),
            ("double", 8) => Meta::Float(num(0).ok_or_else(bad)?),
            ("vec3i", 12) => Meta::Vec3i([int(0), int(1), int(2)].map(|x| x.unwrap_or(0))),
            ("mat4d", 128) => Meta::Mat4d(std::array::from_fn(|k| num(k).unwrap_or(0.0))),
            ("bool" | "int32" | "int64" | "float" | "double" | "vec3i" | "mat4d", _) => return Err(bad()),
            _ => Meta::Other(type_name.clone()),
        };
        out.push((name, meta));
    }
    Ok(out)
}

/// `Transform::read`: the map's type name, then its parameters.
fn read_transform(c: &mut Cursor) -> Result<(DMat4, String)> {
    let start = c.pos();
    let map_type = c.string("transform type")?;
    let m = match map_type.as_str() {
        "UniformScaleMap" | "ScaleMap" => {
            let s = read_scale_block(c)?;
            DMat4::from_scale(s)
        }
        "UniformScaleTranslateMap" | "ScaleTranslateMap" => {
            let t = DVec3::from(c.vec3d("map translation")?);
            let s = read_scale_block(c)?;
            DMat4::from_translation(t) * DMat4::from_scale(s)
        }
        "TranslationMap" => DMat4::from_translation(DVec3::from(c.vec3d("map translation")?)),
        "AffineMap" | "UnitaryMap" => {
            let mut m = [0.0; 16];
            for v in &mut m {
                *v = c.f64("map matrix")?;
            }
            // OpenVDB's row-vector matrix, row-major, read column-major: its transpose.
            DMat4::from_cols_array(&m)
        }
        "NonlinearFrustumMap" => {
            return Err(VdbError {
                offset: start,
                msg: "frustum transforms (NonlinearFrustumMap) are not supported".into(),
            })
        }
        other => return Err(VdbError { offset: start, msg: format!("unknown transform type '{other}'") }),
    };
    let ok = m.to_cols_array().iter().all(|v| v.is_finite()) && m.determinant().abs() > 1e-300;
    if !ok {
        return Err(VdbError { offset: start, msg: format!("{map_type} is not an invertible finite transform") });
    }
    Ok((m, map_type))
}

/// Scale maps store the scale, then four derived vectors (voxel size, inverses).
fn read_scale_block(c: &mut Cursor) -> Result<DVec3> {
    let s = DVec3::from(c.vec3d("map scale")?);
    for _ in 0..4 {
        c.vec3d("map scale terms")?;
    }
    Ok(s)
}

/// `Tree::readTopology` then `Tree::readBuffers`.
fn read_tree(c: &mut Cursor, ctx: &mut TreeCtx, grid: &mut Grid) -> Result<()> {
    let buffers = c.i32("buffer count")?;
    if buffers != 1 {
        return c.err(format!("tree has {buffers} buffers; only single-buffer trees exist since OpenVDB 3"));
    }
    ctx.background = read_value(c, ctx.value_type, "background value")?;
    grid.background = ctx.background;
    let vsize = ctx.value_type.size();
    let tiles = c.count(12 + vsize + 1, "root tile count")?;
    let children = c.count(12, "root child count")?;
    for _ in 0..tiles {
        let origin = read_aligned_coord(c, ROOT_CHILD_SPAN, "root tile")?;
        let value = read_value(c, ctx.value_type, "root tile value")?;
        let active = c.u8("root tile state")? != 0;
        grid.tiles.push(Tile { origin, size: ROOT_CHILD_SPAN, value, active });
    }
    let mut roots: Vec<([i32; 3], Vec<Leaf>)> = Vec::with_capacity(children);
    for _ in 0..children {
        let origin = read_aligned_coord(c, ROOT_CHILD_SPAN, "root child")?;
        let mut leaves = Vec::new();
        read_internal(c, ctx, origin, LOG2_INTERNAL5, &mut leaves, &mut grid.tiles)?;
        roots.push((origin, leaves));
    }
    // Buffers follow the tree's order: root children sorted by coordinate.
    roots.sort_by_key(|(o, _)| *o);
    if roots.windows(2).any(|w| w[0].0 == w[1].0) {
        return c.err("two root children share an origin");
    }
    grid.leaves = roots.into_iter().flat_map(|(_, l)| l).collect();
    // Locate every leaf's values in one pass, then decompress them in parallel.
    let mut stored = Vec::with_capacity(grid.leaves.len());
    for leaf in &grid.leaves {
        c.take(64, "leaf buffer mask")?; // the topology's copy is the one used (seekable read)
        stored.push(scan_values(c, ctx, LEAF_VOXELS, &leaf.mask)?);
    }
    let ctx = &*ctx;
    let values: Vec<Result<Vec<f32>>> =
        grid.leaves.par_iter().zip(&stored).map(|(l, s)| s.decode(ctx, LEAF_VOXELS, &l.mask)).collect();
    for (leaf, v) in grid.leaves.iter_mut().zip(values) {
        leaf.values = v?;
    }
    Ok(())
}

fn read_aligned_coord(c: &mut Cursor, span: i32, what: &str) -> Result<[i32; 3]> {
    let origin = c.coord(what)?;
    if origin.iter().any(|v| v.rem_euclid(span) != 0) {
        return c.err(format!("{what} origin {origin:?} is not a multiple of {span}"));
    }
    Ok(origin)
}

fn read_mask(c: &mut Cursor, words: usize, what: &str) -> Result<Vec<u64>> {
    let b = c.take(words * 8, what)?;
    Ok(b.chunks_exact(8).map(|w| u64::from_le_bytes(w.try_into().unwrap_or_default())).collect())
}

/// `InternalNode::readTopology`: child and value masks, the tile values, then children.
fn read_internal(
    c: &mut Cursor,
    ctx: &TreeCtx,
    origin: [i32; 3],
    log2: u32,
    leaves: &mut Vec<Leaf>,
    tiles: &mut Vec<Tile>,
) -> Result<()> {
    let n = 1usize << (3 * log2);
    let child_log2 = if log2 == LOG2_INTERNAL5 { LOG2_INTERNAL4 + LOG2_LEAF } else { LOG2_LEAF };
    let child_mask = read_mask(c, n / 64, "child mask")?;
    let value_mask = read_mask(c, n / 64, "value mask")?;
    let values = read_compressed_values(c, ctx, n, &value_mask)?;
    let comps = ctx.value_type.comps;
    let at = |xyz: [i32; 3]| -> [i32; 3] { std::array::from_fn(|a| origin[a] + (xyz[a] << child_log2)) };
    for i in 0..n {
        if bit_on(&value_mask, i) && !bit_on(&child_mask, i) {
            let v = &values[i * comps..(i + 1) * comps];
            let value = if comps == 1 { [v[0]; 3] } else { [v[0], v[1], v[2]] };
            tiles.push(Tile { origin: at(bit_xyz(i, log2)), size: 1 << child_log2, value, active: true });
        }
    }
    for i in (0..n).filter(|&i| bit_on(&child_mask, i)) {
        let child = at(bit_xyz(i, log2));
        if log2 == LOG2_INTERNAL5 {
            read_internal(c, ctx, child, LOG2_INTERNAL4, leaves, tiles)?;
        } else {
            let m = read_mask(c, 8, "leaf value mask")?;
            let mask: [u64; 8] = std::array::from_fn(|w| m[w]);
            leaves.push(Leaf { origin: child, mask, values: vec![] });
        }
    }
    Ok(())
}

/// One full-precision value (backgrounds, root tiles, inactive values).
fn read_value(c: &mut Cursor, vt: ValueType, what: &str) -> Result<[f32; 3]> {
    let mut v = [0.0f32; 3];
    for x in v.iter_mut().take(vt.comps) {
        *x = if vt.double {
            c.f64(what)? as f32
        } else {
            f32::from_le_bytes(c.take(4, what)?.try_into().unwrap_or_default())
        };
    }
    if vt.comps == 1 {
        v = [v[0]; 3];
    }
    Ok(v)
}

/// `io::readCompressedValues`: the mask-compression flag, up to two inactive values and
/// a selection mask, then the (active or all) values, expanded to `count` values.
fn read_compressed_values(c: &mut Cursor, ctx: &TreeCtx, count: usize, value_mask: &[u64]) -> Result<Vec<f32>> {
    scan_values(c, ctx, count, value_mask)?.decode(ctx, count, value_mask)
}

/// A node's value array located in the file but not yet decompressed, so that leaves can
/// be found in one cheap sequential pass and decoded in parallel.
struct StoredValues<'a> {
    inactive: [[f32; 3]; 2],
    selection: Vec<u64>,
    /// Values stored: the active ones under mask compression, else all.
    stored: usize,
    chunk: Chunk<'a>,
}

enum Chunk<'a> {
    Raw(&'a [u8]),
    Zip { data: &'a [u8], at: usize },
    Blosc { data: &'a [u8], at: usize },
}

fn scan_values<'a>(c: &mut Cursor<'a>, ctx: &TreeCtx, count: usize, value_mask: &[u64]) -> Result<StoredValues<'a>> {
    use mask_meta::*;
    let flag_at = c.pos();
    let meta = c.u8("value compression flag")?;
    if meta > NO_MASK_AND_ALL_VALS {
        return Err(VdbError { offset: flag_at, msg: format!("unknown value compression flag {meta}") });
    }
    let bg = ctx.background;
    let mut inactive = [if meta == NO_MASK_OR_INACTIVE_VALS { bg } else { bg.map(|v| -v) }, bg];
    if matches!(meta, NO_MASK_AND_ONE_INACTIVE_VAL | MASK_AND_ONE_INACTIVE_VAL | MASK_AND_TWO_INACTIVE_VALS) {
        inactive[0] = read_value(c, ctx.value_type, "inactive value")?;
        if meta == MASK_AND_TWO_INACTIVE_VALS {
            inactive[1] = read_value(c, ctx.value_type, "inactive value")?;
        }
    }
    let selection =
        if matches!(meta, MASK_AND_NO_INACTIVE_VALS | MASK_AND_ONE_INACTIVE_VAL | MASK_AND_TWO_INACTIVE_VALS) {
            read_mask(c, count / 64, "selection mask")?
        } else {
            vec![]
        };
    let masked = ctx.compression & COMPRESS_ACTIVE_MASK != 0 && meta != NO_MASK_AND_ALL_VALS;
    let stored = if masked { count_on(value_mask) } else { count };
    // OpenVDB's HalfReader reads nothing at all, not even a size, for zero values.
    let chunk = if ctx.half && stored == 0 {
        Chunk::Raw(&[])
    } else {
        scan_data(c, ctx.compression, stored * ctx.value_type.comps * scalar_bytes(ctx))?
    };
    Ok(StoredValues { inactive, selection, stored, chunk })
}

fn scalar_bytes(ctx: &TreeCtx) -> usize {
    if ctx.half {
        2
    } else if ctx.value_type.double {
        8
    } else {
        4
    }
}

impl StoredValues<'_> {
    fn decode(&self, ctx: &TreeCtx, count: usize, value_mask: &[u64]) -> Result<Vec<f32>> {
        let comps = ctx.value_type.comps;
        let bytes = self.stored * comps * scalar_bytes(ctx);
        let data: std::borrow::Cow<[u8]> = match self.chunk {
            Chunk::Raw(d) => d.into(),
            Chunk::Zip { data, at } => unzip(data, bytes).map_err(|msg| VdbError { offset: at, msg })?.into(),
            Chunk::Blosc { data, at } => {
                blosc::decompress(data, bytes).map_err(|msg| VdbError { offset: at, msg })?.into()
            }
        };
        let decoded = decode_scalars(&data, scalar_bytes(ctx));
        if self.stored == count {
            return Ok(decoded);
        }
        let mut out = Vec::with_capacity(count * comps);
        let mut next = decoded.chunks_exact(comps);
        for i in 0..count {
            if bit_on(value_mask, i) {
                out.extend_from_slice(next.next().unwrap_or(&[0.0; 3][..comps]));
            } else {
                let pick = !self.selection.is_empty() && bit_on(&self.selection, i);
                out.extend_from_slice(&self.inactive[pick as usize][..comps]);
            }
        }
        Ok(out)
    }
}

fn decode_scalars(data: &[u8], scalar: usize) -> Vec<f32> {
    match scalar {
        2 => data.chunks_exact(2).map(|b| half::f16::from_le_bytes([b[0], b[1]]).to_f32()).collect(),
        8 => data.chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().unwrap_or_default()) as f32).collect(),
        _ => data.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect(),
    }
}

/// `io::readData`: `bytes` bytes, raw, zip- or blosc-compressed (a signed size prefix;
/// zero or negative means stored raw), located but not decompressed.
fn scan_data<'a>(c: &mut Cursor<'a>, compression: u32, bytes: usize) -> Result<Chunk<'a>> {
    if compression & (COMPRESS_BLOSC | COMPRESS_ZIP) == 0 {
        return Ok(Chunk::Raw(c.take(bytes, "voxel values")?));
    }
    let size_at = c.pos();
    let n = c.i64("compressed size")?;
    if n <= 0 {
        if n.unsigned_abs() != bytes as u64 {
            return Err(VdbError {
                offset: size_at,
                msg: format!("raw chunk of {} bytes, expected {bytes}", n.unsigned_abs()),
            });
        }
        return Ok(Chunk::Raw(c.take(bytes, "voxel values")?));
    }
    let at = c.pos();
    let data = c.take(usize::try_from(n).unwrap_or(usize::MAX), "compressed voxel values")?;
    Ok(if compression & COMPRESS_BLOSC != 0 { Chunk::Blosc { data, at } } else { Chunk::Zip { data, at } })
}

fn unzip(chunk: &[u8], bytes: usize) -> std::result::Result<Vec<u8>, String> {
    use std::io::Read;
    let mut out = Vec::with_capacity(bytes.min(chunk.len().saturating_mul(1032)));
    flate2::read::ZlibDecoder::new(chunk)
        .take(bytes as u64 + 1)
        .read_to_end(&mut out)
        .map_err(|e| format!("zip chunk: {e}"))?;
    if out.len() != bytes {
        return Err(format!("zip chunk expanded to {} bytes, expected {bytes}", out.len()));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::vdb::convert::{buffer_to_grid, GridKind};
    use crate::field::vdb::write::write_file;
    use crate::field::{Mapping, VoxelBuffer};
    use crate::util::bbox::BBox;

    fn ctx(compression: u32, comps: usize, half: bool) -> TreeCtx {
        TreeCtx { compression, value_type: ValueType { comps, double: false }, half, background: [0.5; 3] }
    }

    fn f32s(v: &[f32]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    /// A 64-value node with values 0..3 active (bits 0, 1, 2), the rest inactive.
    fn mask() -> Vec<u64> {
        vec![0b111]
    }

    #[test]
    fn mask_compressed_values_restore_inactive_values() {
        use mask_meta::*;
        let active = f32s(&[1.0, 2.0, 3.0]);
        // Flag 0: inactive = +background; raw values follow uncompressed.
        let mut b = vec![NO_MASK_OR_INACTIVE_VALS];
        b.extend_from_slice(&active);
        let v =
            read_compressed_values(&mut Cursor::new(&b), &ctx(COMPRESS_ACTIVE_MASK, 1, false), 64, &mask()).unwrap();
        assert_eq!(&v[..4], &[1.0, 2.0, 3.0, 0.5]);
        // Flag 1: -background.
        b[0] = NO_MASK_AND_MINUS_BG;
        let v =
            read_compressed_values(&mut Cursor::new(&b), &ctx(COMPRESS_ACTIVE_MASK, 1, false), 64, &mask()).unwrap();
        assert_eq!(v[63], -0.5);
        // Flag 5: two inactive values chosen by a selection mask (bit 3 selects the second).
        let mut b = vec![MASK_AND_TWO_INACTIVE_VALS];
        b.extend_from_slice(&f32s(&[7.0, 9.0]));
        b.extend_from_slice(&(1u64 << 3).to_le_bytes());
        b.extend_from_slice(&active);
        let v =
            read_compressed_values(&mut Cursor::new(&b), &ctx(COMPRESS_ACTIVE_MASK, 1, false), 64, &mask()).unwrap();
        assert_eq!(&v[..5], &[1.0, 2.0, 3.0, 9.0, 7.0]);
        // Flag 6: all 64 values stored, zip-compressed.
        let all: Vec<f32> = (0..64).map(|i| i as f32).collect();
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        std::io::Write::write_all(&mut z, &f32s(&all)).unwrap();
        let zipped = z.finish().unwrap();
        let mut b = vec![NO_MASK_AND_ALL_VALS];
        b.extend_from_slice(&(zipped.len() as i64).to_le_bytes());
        b.extend_from_slice(&zipped);
        let c = ctx(COMPRESS_ACTIVE_MASK | COMPRESS_ZIP, 1, false);
        assert_eq!(read_compressed_values(&mut Cursor::new(&b), &c, 64, &mask()).unwrap(), all);
    }

    #[test]
    fn blosc_and_half_values_decode() {
        // Three active vec3 values as half floats in a blosc frame.
        let halves: Vec<u8> = [1.0f32, 2.0, 3.0, 0.25, 0.5, 0.75, -1.0, 4.0, 8.0]
            .iter()
            .flat_map(|v| half::f16::from_f32(*v).to_le_bytes())
            .collect();
        let frame = blosc::compress_lz4(&halves, 2);
        let mut b = vec![mask_meta::NO_MASK_OR_INACTIVE_VALS];
        b.extend_from_slice(&(frame.len() as i64).to_le_bytes());
        b.extend_from_slice(&frame);
        let c = ctx(COMPRESS_ACTIVE_MASK | COMPRESS_BLOSC, 3, true);
        let v = read_compressed_values(&mut Cursor::new(&b), &c, 64, &mask()).unwrap();
        assert_eq!(&v[..12], &[1.0, 2.0, 3.0, 0.25, 0.5, 0.75, -1.0, 4.0, 8.0, 0.5, 0.5, 0.5]);
    }

    fn sample_file() -> Vec<u8> {
        let m = Mapping::from_bounds(&BBox { min: glam::DVec3::splat(-1.0), max: glam::DVec3::ONE }, [20, 20, 20]);
        let mut b = VoxelBuffer::sparse(m, 8);
        b.set(3, 4, 5, [1.5; 3]);
        b.set(19, 0, 9, [0.25; 3]);
        write_file(&[buffer_to_grid(&b, "density", GridKind::Float).unwrap()])
    }

    #[test]
    fn every_truncation_is_refused_without_panicking() {
        let bytes = sample_file();
        assert!(open(&bytes).unwrap().read_grid("density").is_ok());
        for n in 0..bytes.len() {
            let r = open(&bytes[..n]).and_then(|f| f.read_grid("density"));
            assert!(r.is_err(), "prefix of {n} bytes was accepted");
        }
    }

    #[test]
    fn bad_headers_and_names_give_clear_errors() {
        let bytes = sample_file();
        assert!(open(b"#!/bin/sh\necho").unwrap_err().msg.contains("not an OpenVDB file"));
        let mut old = bytes.clone();
        old[8..12].copy_from_slice(&220u32.to_le_bytes());
        assert!(open(&old).unwrap_err().msg.contains("older than 222"));
        let e = open(&bytes).unwrap().read_grid("densty").unwrap_err();
        assert!(e.msg.contains("did you mean 'density'") && e.msg.contains("grids density"), "{e}");
        // An unsupported grid type names itself.
        let mut int_grid = bytes.clone();
        let at = int_grid.windows(16).position(|w| w == b"Tree_float_5_4_3").unwrap();
        int_grid[at + 5..at + 10].copy_from_slice(b"int32");
        let e = open(&int_grid).unwrap().read_grid("density").unwrap_err();
        assert!(e.msg.contains("type Tree_int32_5_4_3"), "{e}");
    }

    #[test]
    fn flipped_bytes_never_panic() {
        let bytes = sample_file();
        for i in 0..bytes.len() {
            for bit in [0, 3, 7] {
                let mut b = bytes.clone();
                b[i] ^= 1 << bit;
                let _ = open(&b).and_then(|f| f.read_grid("density"));
            }
        }
    }
}
