//! Voxel buffers (PVR `VoxelBuffer`; Field3D `DenseField<V3f>` and `SparseField<V3f>`):
//! float32 RGB voxels over a mapping, stored densely or in blocks of 8³, 16³ or 32³ that
//! are allocated on first write (PVR's semantics: any write, even of zero, allocates, and
//! that decides empty-space runs). Unallocated blocks read as zero. Both storages return
//! identical values for the same writes.
//!
//! The buffer-file / disk-cache encoding is the voxel data LZ4-compressed in bulk (no
//! per-voxel serialisation); a buffer read from the cache keeps it packed until a voxel
//! is read (`packed.rs`).

use pvr_engine::{Data, Decoder, Encoder};
use rayon::prelude::*;

use super::grey_voxels::GreyVoxels;
use super::mapping::Mapping;
use super::packed::{read_table, Packed, Shape};
use crate::util::unpack_once::UnpackOnce;
use crate::util::zeroed::zeroed;

pub type V3f = [f32; 3];

/// Blocks of 2^order voxels per edge, allocated on first write.
#[derive(Clone, Debug, PartialEq)]
pub struct Blocks {
    pub order: u32,
    /// Blocks per axis.
    pub bres: [usize; 3],
    pub blocks: Vec<Option<Box<[V3f]>>>,
}

impl Blocks {
    pub(super) fn new(res: [usize; 3], order: u32) -> Blocks {
        let bs = 1usize << order;
        let bres = res.map(|r| r.div_ceil(bs));
        Blocks { order, bres, blocks: vec![None; bres.iter().product()] }
    }
    #[inline]
    pub fn block_size(&self) -> usize {
        1 << self.order
    }
    #[inline]
    fn locate(&self, i: usize, j: usize, k: usize) -> (usize, usize) {
        let (o, m) = (self.order, (1usize << self.order) - 1);
        let b = (i >> o) + self.bres[0] * ((j >> o) + self.bres[1] * (k >> o));
        let v = (i & m) + ((j & m) << o) + ((k & m) << (2 * o));
        (b, v)
    }
    /// The voxel's value; unallocated blocks read zero.
    #[inline]
    pub fn value(&self, i: usize, j: usize, k: usize) -> V3f {
        let (bi, vi) = self.locate(i, j, k);
        match &self.blocks[bi] {
            Some(block) => block[vi],
            None => [0.0; 3],
        }
    }
    #[inline]
    pub fn is_allocated(&self, bi: usize, bj: usize, bk: usize) -> bool {
        self.blocks[bi + self.bres[0] * (bj + self.bres[1] * bk)].is_some()
    }
    pub fn allocated(&self) -> usize {
        self.blocks.iter().filter(|b| b.is_some()).count()
    }
}

#[derive(Clone, Debug, PartialEq)]
pub enum Storage {
    /// x fastest, then y, then z.
    Dense(Vec<V3f>),
    /// Dense voxels whose three channels are equal, one float each (a third of the
    /// memory; made by [`VoxelBuffer::compact`]), planes padded ([`GreyVoxels`]). They
    /// read as `[v; 3]`; writing to them (`storage_mut`) first turns them back into `Dense`.
    DenseGrey(GreyVoxels),
    Sparse(Blocks),
}

pub struct VoxelBuffer {
    pub mapping: Mapping,
    /// The voxels; a buffer read from the disk cache unpacks them on first use
    /// ([`VoxelBuffer::decode_lazy`]).
    storage: UnpackOnce<Storage>,
    /// The packed voxels' shape, for the buffer's size and summary before (and while)
    /// unpacking.
    packed_shape: Option<Shape>,
}

/// A mutable view of the voxels in its `k_range` and `j_range`, disjoint from other
/// slabs, so slabs can be written in parallel.
pub enum SlabMut<'a> {
    /// One z-slice.
    Dense { res: [usize; 3], k0: usize, data: &'a mut [V3f] },
    /// One row of blocks: those with block coordinates (·, j0 >> order, k0 >> order).
    Sparse { res: [usize; 3], j0: usize, k0: usize, order: u32, blocks: &'a mut [Option<Box<[V3f]>>] },
}

impl SlabMut<'_> {
    /// Adds to a voxel (allocating its block).
    #[inline]
    pub fn add(&mut self, i: usize, j: usize, k: usize, v: V3f) {
        let cell = match self {
            SlabMut::Dense { res, k0, data } => &mut data[i + res[0] * (j + res[1] * (k - *k0))],
            SlabMut::Sparse { j0, k0, order, blocks, .. } => {
                let (o, m) = (*order, (1usize << *order) - 1);
                debug_assert!(j >> o == *j0 >> o && k >> o == *k0 >> o, "({j}, {k}) outside the slab");
                let block = blocks[i >> o].get_or_insert_with(|| zeroed(1 << (3 * o)).into_boxed_slice());
                &mut block[(i & m) + ((j & m) << o) + ((k & m) << (2 * o))]
            }
        };
        for c in 0..3 {
            cell[c] += v[c];
        }
    }
    pub fn res(&self) -> [usize; 3] {
        match self {
            SlabMut::Dense { res, .. } | SlabMut::Sparse { res, .. } => *res,
        }
    }
    /// The slab's k range (inclusive), clipped to the buffer.
    pub fn k_range(&self) -> (usize, usize) {
        match self {
            SlabMut::Dense { k0, .. } => (*k0, *k0),
            SlabMut::Sparse { res, k0, order, .. } => (*k0, (*k0 + (1 << order) - 1).min(res[2] - 1)),
        }
    }
    /// The slab's j range (inclusive), clipped to the buffer.
    pub fn j_range(&self) -> (usize, usize) {
        match self {
            SlabMut::Dense { res, .. } => (0, res[1] - 1),
            SlabMut::Sparse { res, j0, order, .. } => (*j0, (*j0 + (1 << order) - 1).min(res[1] - 1)),
        }
    }
}

impl VoxelBuffer {
    fn from_storage(mapping: Mapping, storage: Storage) -> VoxelBuffer {
        VoxelBuffer { mapping, storage: UnpackOnce::ready(storage), packed_shape: None }
    }

    /// A zeroed dense buffer.
    pub fn dense(mapping: Mapping) -> VoxelBuffer {
        let n = mapping.res.iter().product();
        VoxelBuffer::from_storage(mapping, Storage::Dense(zeroed(n)))
    }

    /// An empty sparse buffer with blocks of `block_size`³ (8, 16 or 32).
    pub fn sparse(mapping: Mapping, block_size: usize) -> VoxelBuffer {
        let order = block_size.trailing_zeros();
        let blocks = Blocks::new(mapping.res, order);
        VoxelBuffer::from_storage(mapping, Storage::Sparse(blocks))
    }

    /// The voxels (unpacked first if the buffer was read from the cache packed).
    pub fn storage(&self) -> &Storage {
        self.storage.get()
    }

    /// The voxels for writing: grey voxels are first turned back into three channels.
    pub fn storage_mut(&mut self) -> &mut Storage {
        let storage = self.storage.get_mut();
        if let Storage::DenseGrey(g) = &*storage {
            *storage = Storage::Dense(g.to_rgb());
        }
        storage
    }

    /// Stores dense voxels as one float each where every voxel's three channels are
    /// bitwise equal (grey media, the usual case): a third of the memory and of the bytes
    /// each lookup fetches, and the same values. Other storage is left as it is.
    pub fn compact(&mut self) {
        let storage = self.storage.get_mut();
        let Storage::Dense(d) = storage else { return };
        let grey = |v: &V3f| v[0].to_bits() == v[1].to_bits() && v[1].to_bits() == v[2].to_bits();
        if !d.par_iter().with_min_len(1 << 14).all(grey) {
            return;
        }
        // In place, so that memory never holds both.
        *storage = Storage::DenseGrey(GreyVoxels::from_grey_rgb(std::mem::take(d), self.mapping.res));
    }

    fn shape(&self) -> Shape {
        match (self.storage.if_unpacked(), self.packed_shape) {
            (Some(s), _) => Shape::of(s),
            (None, Some(shape)) => shape,
            (None, None) => Shape::of(self.storage()),
        }
    }

    /// Bytes of voxel data for a dense resolution (for memory checks before allocating).
    pub fn dense_bytes(res: [usize; 3]) -> u128 {
        res.iter().map(|&r| r as u128).product::<u128>() * std::mem::size_of::<V3f>() as u128
    }

    #[inline]
    pub fn res(&self) -> [usize; 3] {
        self.mapping.res
    }

    #[inline]
    pub fn value(&self, i: usize, j: usize, k: usize) -> V3f {
        let r = self.mapping.res;
        match self.storage() {
            Storage::Dense(d) => d[i + r[0] * (j + r[1] * k)],
            Storage::DenseGrey(g) => [g.value(i, j, k); 3],
            Storage::Sparse(b) => b.value(i, j, k),
        }
    }

    /// Sets a voxel (allocating its block).
    pub fn set(&mut self, i: usize, j: usize, k: usize, v: V3f) {
        let r = self.mapping.res;
        match self.storage_mut() {
            Storage::Dense(d) => d[i + r[0] * (j + r[1] * k)] = v,
            Storage::DenseGrey(_) => unreachable!("storage_mut gives grey voxels three channels"),
            Storage::Sparse(b) => {
                let (bi, vi) = b.locate(i, j, k);
                let n = 1 << (3 * b.order);
                b.blocks[bi].get_or_insert_with(|| zeroed(n).into_boxed_slice())[vi] = v;
            }
        }
    }

    /// Adds to a voxel (allocating its block).
    pub fn add(&mut self, i: usize, j: usize, k: usize, v: V3f) {
        let old = self.value(i, j, k);
        self.set(i, j, k, [old[0] + v[0], old[1] + v[1], old[2] + v[2]]);
    }

    /// Disjoint slabs for parallel writing, in z then y order: single slices for dense
    /// storage, rows of blocks for sparse storage (a layer of blocks would leave a few
    /// big units, too few to share the work out evenly). Only slabs touching
    /// `j_lo..=j_hi` × `k_lo..=k_hi` are returned: a small primitive gets a few.
    pub fn slabs_mut(&mut self, (j_lo, j_hi): (usize, usize), (k_lo, k_hi): (usize, usize)) -> Vec<SlabMut<'_>> {
        let res = self.mapping.res;
        match self.storage_mut() {
            Storage::Dense(d) => {
                let slice = res[0] * res[1];
                d[k_lo * slice..(k_hi + 1) * slice]
                    .chunks_mut(slice)
                    .enumerate()
                    .map(|(dk, data)| SlabMut::Dense { res, k0: k_lo + dk, data })
                    .collect()
            }
            Storage::DenseGrey(_) => unreachable!("storage_mut gives grey voxels three channels"),
            Storage::Sparse(b) => {
                let (o, bres) = (b.order, b.bres);
                let layer = bres[0] * bres[1];
                let (b_lo, b_hi) = (k_lo >> o, k_hi >> o);
                let rows = (j_lo >> o)..=(j_hi >> o);
                b.blocks[b_lo * layer..(b_hi + 1) * layer]
                    .chunks_mut(bres[0])
                    .enumerate()
                    .map(|(row, blocks)| (row % bres[1], b_lo + row / bres[1], blocks))
                    .filter(|(bj, ..)| rows.contains(bj))
                    .map(|(bj, bk, blocks)| SlabMut::Sparse { res, j0: bj << o, k0: bk << o, order: o, blocks })
                    .collect()
            }
        }
    }

    /// Calls `f(i, j, k, value)` for every voxel, x fastest (unallocated blocks read 0).
    pub fn for_each(&self, mut f: impl FnMut(usize, usize, usize, V3f)) {
        let r = self.res();
        for k in 0..r[2] {
            for j in 0..r[1] {
                for i in 0..r[0] {
                    f(i, j, k, self.value(i, j, k));
                }
            }
        }
    }

    /// Allocated blocks as (block index (bi, bj, bk), voxels); dense storage is one block.
    pub fn blocks(&self) -> Option<&Blocks> {
        match self.storage() {
            Storage::Sparse(b) => Some(b),
            Storage::Dense(_) | Storage::DenseGrey(_) => None,
        }
    }

    pub fn is_sparse(&self) -> bool {
        matches!(self.shape(), Shape::Sparse { .. })
    }

    /// Whether the voxels are kept one channel each (`compact`).
    pub fn is_grey(&self) -> bool {
        self.shape() == Shape::DenseGrey
    }

    /// Bytes actually held: voxel data plus, for sparse buffers, the block table.
    pub fn memory_bytes(&self) -> usize {
        match self.shape() {
            Shape::Dense => self.mapping.res.iter().product::<usize>() * std::mem::size_of::<V3f>(),
            Shape::DenseGrey => GreyVoxels::memory_bytes(self.mapping.res),
            Shape::Sparse { order, allocated, blocks } => {
                let per_block = std::mem::size_of::<V3f>() << (3 * order);
                allocated * per_block + blocks * std::mem::size_of::<Option<Box<[V3f]>>>()
            }
        }
    }

    /// PVR's log line value: `Voxel buffer memory use: <MB>MB` (MiB, truncated).
    pub fn memory_mb(&self) -> usize {
        self.memory_bytes() / (1024 * 1024)
    }

    pub fn structure_text(&self) -> String {
        let r = self.res();
        match self.shape() {
            Shape::Dense => format!("dense {}x{}x{}", r[0], r[1], r[2]),
            Shape::DenseGrey => format!("dense {}x{}x{} (grey)", r[0], r[1], r[2]),
            Shape::Sparse { order, allocated, blocks } => {
                format!("sparse {}x{}x{} ({}³ blocks, {allocated} of {blocks} allocated)", r[0], r[1], r[2], 1 << order)
            }
        }
    }

    /// Layout 4: the voxels LZ4-compressed (a dense buffer in chunks, a sparse one block
    /// by block, each decompressed straight into its place); layout 5 added grey dense
    /// voxels, and layout 6 writes them with their planes padded ([`GreyVoxels`]), so a
    /// reader that predates them says so. Layout 5's grey voxels are padded as read, and
    /// layout 3 (raw) still reads.
    pub fn encode_into(&self, enc: &mut Encoder) {
        let storage = self.storage();
        enc.u32(if matches!(storage, Storage::DenseGrey(_)) { 6 } else { 4 }); // layout version
        self.mapping.encode_into(enc);
        match storage {
            Storage::Dense(d) => {
                enc.u8(0);
                enc.compressed(bytemuck::cast_slice(d));
            }
            Storage::DenseGrey(g) => {
                // Padded planes, as held (the padding is zeros).
                enc.u8(3);
                enc.compressed(bytemuck::cast_slice(g.data()));
            }
            Storage::Sparse(b) => {
                enc.u8(1);
                enc.u32(b.order);
                let present: Vec<u8> = b.blocks.iter().map(|x| x.is_some() as u8).collect();
                enc.raw_aligned(&present);
                for block in b.blocks.iter().flatten() {
                    enc.compressed(bytemuck::cast_slice(block));
                }
            }
        }
    }

    /// Reads a buffer, its voxels unpacked at once (a buffer file: damage is reported
    /// here, against the file).
    pub fn decode_from(dec: &mut Decoder) -> Result<VoxelBuffer, String> {
        let (mapping, voxels) = Self::read(dec)?;
        let storage = match voxels {
            Ok(storage) => storage,
            Err(packed) => packed.unpack(mapping.res)?,
        };
        Ok(VoxelBuffer::from_storage(mapping, storage))
    }

    /// Reads a buffer whose voxels stay packed until first read (a disk-cache entry,
    /// whose checksum has passed; see `packed.rs` and [`crate::util::unpack_once`]).
    pub fn decode_lazy(dec: &mut Decoder) -> Result<VoxelBuffer, String> {
        let (mapping, voxels) = Self::read(dec)?;
        Ok(match voxels {
            Ok(storage) => VoxelBuffer::from_storage(mapping, storage),
            Err(packed) => {
                let (res, shape, packed) = (mapping.res, packed.shape(), packed.into_owned());
                VoxelBuffer {
                    mapping,
                    storage: UnpackOnce::later(move || packed.unpack(res)),
                    packed_shape: Some(shape),
                }
            }
        })
    }

    /// The mapping, then the voxels: read (layout 3, raw) or packed (layout 4).
    fn read<'a>(dec: &mut Decoder<'a>) -> Result<(Mapping, Voxels<'a>), String> {
        let layout = dec.u32()?;
        if !(3..=6).contains(&layout) {
            return Err(format!("unknown buffer layout {layout}"));
        }
        let mapping = Mapping::decode_from(dec)?;
        let res = mapping.res;
        let n = res.iter().try_fold(1usize, |a, &r| a.checked_mul(r)).ok_or("resolution overflows")?;
        if layout >= 4 {
            return Ok((mapping, Err(Packed::read(dec, res)?)));
        }
        let storage = read_raw(dec, res, n)?;
        Ok((mapping, Ok(storage)))
    }
}

/// A buffer's voxels as read: in place (layout 3), or still packed (layouts 4 to 6).
type Voxels<'a> = Result<Storage, Packed<'a>>;

/// Layout 3's voxels: one raw copy of a dense buffer, or of every allocated block in
/// block order.
fn read_raw(dec: &mut Decoder, res: [usize; 3], n: usize) -> Result<Storage, String> {
    let fill = |dec: &mut Decoder, out: &mut [V3f]| -> Result<(), String> {
        let out = bytemuck::cast_slice_mut::<V3f, u8>(out);
        let bytes = dec.raw_aligned()?;
        if bytes.len() != out.len() {
            return Err(format!("voxel data is {} bytes, {} expected", bytes.len(), out.len()));
        }
        out.copy_from_slice(bytes);
        Ok(())
    };
    match dec.u8()? {
        0 => {
            let mut data = zeroed(n);
            fill(dec, &mut data)?;
            Ok(Storage::Dense(data))
        }
        1 => {
            let (mut blocks, present) = read_table(dec, res)?;
            let per = 1usize << (3 * blocks.order);
            let mut all = vec![[0.0f32; 3]; present.iter().filter(|&&p| p == 1).count() * per];
            fill(dec, &mut all)?;
            for (slot, voxels) in blocks.blocks.iter_mut().flatten().zip(all.chunks_exact(per)) {
                *slot = Box::from(voxels);
            }
            Ok(Storage::Sparse(blocks))
        }
        s => Err(format!("unknown storage {s}")),
    }
}

impl Clone for VoxelBuffer {
    fn clone(&self) -> VoxelBuffer {
        VoxelBuffer::from_storage(self.mapping.clone(), self.storage().clone())
    }
}

impl PartialEq for VoxelBuffer {
    fn eq(&self, other: &VoxelBuffer) -> bool {
        self.mapping == other.mapping && self.storage() == other.storage()
    }
}

impl std::fmt::Debug for VoxelBuffer {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.debug_struct("VoxelBuffer").field("mapping", &self.mapping).field("storage", self.storage()).finish()
    }
}

/// The `block_size` param's check shared by the nodes that make sparse buffers: 8, 16
/// or 32.
pub fn check_block_size(p: &pvr_engine::Params, ctx: &pvr_engine::CheckCtx) -> Option<pvr_engine::Diagnostic> {
    let b = p.i64("block_size");
    (![8, 16, 32].contains(&b)).then(|| ctx.error("block_size", format!("block size {b} is not one of 8, 16, 32")))
}

/// Sets every voxel to `f(linear index)` (x fastest); for tests and procedural fills.
pub fn fill(buf: &mut VoxelBuffer, f: impl Fn(usize) -> V3f) {
    let r = buf.res();
    for k in 0..r[2] {
        for j in 0..r[1] {
            for i in 0..r[0] {
                buf.set(i, j, k, f(i + r[0] * (j + r[1] * k)));
            }
        }
    }
}

impl Data for VoxelBuffer {
    fn summary(&self) -> String {
        format!("{}, {:.1} MB", self.structure_text(), self.memory_bytes() as f64 / 1e6)
    }
    fn size_bytes(&self) -> usize {
        self.memory_bytes()
    }
    fn encode(&self, enc: &mut Encoder) -> bool {
        self.encode_into(enc);
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::bbox::BBox;
    use crate::util::rand::Rand48;
    use glam::DVec3;

    fn mapping(res: [usize; 3]) -> Mapping {
        Mapping::from_bounds(&BBox { min: DVec3::splat(-1.5), max: DVec3::new(2.0, 1.0, 0.3) }, res)
    }

    fn random_writes(b: &mut VoxelBuffer, seed: u64) {
        let r = b.res();
        let mut rng = Rand48::new(seed);
        for _ in 0..500 {
            let (i, j, k) = (
                (rng.nextf() * r[0] as f64) as usize,
                (rng.nextf() * r[1] as f64) as usize,
                (rng.nextf() * r[2] as f64) as usize,
            );
            b.add(i, j, k, [rng.nextf() as f32, 0.5, -1.0]);
        }
    }

    /// A buffer (dense, or sparse with `block`³ blocks) after random writes.
    fn written(res: [usize; 3], block: Option<usize>, seed: u64) -> VoxelBuffer {
        let mut b = match block {
            None => VoxelBuffer::dense(mapping(res)),
            Some(bs) => VoxelBuffer::sparse(mapping(res), bs),
        };
        random_writes(&mut b, seed);
        b
    }

    /// `written`'s buffer and its encoding.
    fn encoded(res: [usize; 3], block: Option<usize>, seed: u64) -> (VoxelBuffer, Vec<u8>) {
        let b = written(res, block, seed);
        let mut enc = Encoder::standalone();
        b.encode_into(&mut enc);
        (b, enc.into_bytes())
    }

    /// A dense buffer of grey voxels after random writes (zeros and -0.0 among them).
    fn grey_written(res: [usize; 3], seed: u64) -> VoxelBuffer {
        let mut b = VoxelBuffer::dense(mapping(res));
        let mut rng = Rand48::new(seed);
        let r = b.res();
        for n in 0..500 {
            let (i, j, k) = (n * 7 % r[0], n * 3 % r[1], n % r[2]);
            let v = if n % 50 == 0 { -0.0 } else { rng.nextf() as f32 - 0.25 };
            b.set(i, j, k, [v; 3]);
        }
        b
    }

    fn bits(b: &VoxelBuffer) -> Vec<[u32; 3]> {
        let mut out = Vec::new();
        b.for_each(|_, _, _, v| out.push(v.map(f32::to_bits)));
        out
    }

    #[test]
    fn grey_dense_voxels_keep_one_channel_and_their_bits() {
        let rgb = grey_written([19, 24, 5], 4);
        let mut grey = rgb.clone();
        grey.compact();
        assert!(matches!(grey.storage(), Storage::DenseGrey(_)));
        assert_eq!(bits(&grey), bits(&rgb));
        assert_eq!(grey.memory_bytes() * 3, rgb.memory_bytes());
        assert_eq!(grey.structure_text(), "dense 19x24x5 (grey)");
        // Planes of 64 KB or more are padded (`GreyVoxels`): 2 of 16 K floats gain 144 each.
        let mut padded = grey_written([128, 128, 3], 4);
        let rgb_bytes = padded.memory_bytes();
        let padded_rgb = padded.clone();
        padded.compact();
        assert!(matches!(padded.storage(), Storage::DenseGrey(_)));
        assert_eq!(padded.memory_bytes() * 3, rgb_bytes + 3 * 4 * 2 * 144);
        assert_eq!(bits(&padded), bits(&padded_rgb));
        padded.storage_mut();
        assert_eq!(padded, padded_rgb);
        // Writing gives the voxels three channels again, and writes.
        let mut written = grey.clone();
        written.set(3, 4, 2, [1.0, 2.0, 3.0]);
        assert!(matches!(written.storage(), Storage::Dense(_)));
        assert_eq!(written.value(3, 4, 2), [1.0, 2.0, 3.0]);
        assert_eq!(written.value(0, 0, 0), rgb.value(0, 0, 0));
    }

    #[test]
    fn only_bitwise_grey_dense_voxels_are_compacted() {
        let mut b = grey_written([9, 8, 7], 5);
        // Equal as numbers, not as bits: kept as it is.
        b.set(1, 2, 3, [0.0, -0.0, 0.0]);
        let before = b.clone();
        b.compact();
        assert!(matches!(b.storage(), Storage::Dense(_)));
        assert_eq!(b, before);
        let mut sparse = written([9, 8, 7], Some(8), 6);
        let before = sparse.clone();
        sparse.compact();
        assert_eq!(sparse, before);
    }

    /// Grey buffers write layout 6 (padded planes) and read back the same, at once or
    /// lazily; layout 5's unpadded grey voxels still read, padded as they are.
    #[test]
    fn grey_encoding_round_trips_in_layout_6_and_reads_layout_5() {
        for res in [[19, 24, 5], [130, 127, 3]] {
            let mut b = grey_written(res, 7);
            b.compact();
            let mut enc = Encoder::standalone();
            b.encode_into(&mut enc);
            let bytes = enc.into_bytes();
            assert_eq!(u32::from_le_bytes(bytes[..4].try_into().unwrap()), 6);
            assert_eq!(VoxelBuffer::decode_from(&mut Decoder::new(&bytes, vec![])).unwrap(), b);
            let lazy = VoxelBuffer::decode_lazy(&mut Decoder::new(&bytes, vec![])).unwrap();
            assert_eq!((lazy.summary(), lazy.memory_bytes()), (b.summary(), b.memory_bytes()));
            assert_eq!(lazy, b);
            // Layout 5: the same voxels, x, y, z without padding.
            let plain: Vec<f32> = (0..res.iter().product())
                .map(|v| {
                    let (i, j, k) = (v % res[0], v / res[0] % res[1], v / (res[0] * res[1]));
                    b.value(i, j, k)[0]
                })
                .collect();
            let mut old = Encoder::standalone();
            old.u32(5);
            b.mapping.encode_into(&mut old);
            old.u8(2);
            old.compressed(bytemuck::cast_slice(&plain));
            let old = old.into_bytes();
            assert_eq!(VoxelBuffer::decode_from(&mut Decoder::new(&old, vec![])).unwrap(), b);
            assert_eq!(VoxelBuffer::decode_lazy(&mut Decoder::new(&old, vec![])).unwrap(), b);
        }
        // Three-channel buffers still write layout 4.
        let (_, rgb) = encoded([4, 4, 4], None, 1);
        assert_eq!(u32::from_le_bytes(rgb[..4].try_into().unwrap()), 4);
    }

    #[test]
    fn encoding_round_trips_exactly() {
        for sparse in [None, Some(8), Some(16)] {
            let (b, bytes) = encoded([19, 24, 5], sparse, 1);
            assert_eq!(VoxelBuffer::decode_from(&mut Decoder::new(&bytes, vec![])).unwrap(), b);
            assert!(VoxelBuffer::decode_from(&mut Decoder::new(&bytes[..bytes.len() - 4], vec![])).is_err());
        }
    }

    /// A buffer read lazily has the original's size and summary before any voxel is read
    /// (nothing is unpacked for them), and the original's voxels once read, also when
    /// many rayon tasks read it first at once (unpacking must not re-enter itself).
    #[test]
    fn lazily_read_buffers_unpack_on_first_read_to_the_same_voxels() {
        use rayon::prelude::*;
        for sparse in [None, Some(8), Some(16)] {
            let (b, bytes) = encoded([57, 31, 40], sparse, 4);
            let lazy = VoxelBuffer::decode_lazy(&mut Decoder::new(&bytes, vec![])).unwrap();
            assert_eq!(
                (lazy.summary(), lazy.memory_bytes(), lazy.is_sparse()),
                (b.summary(), b.memory_bytes(), b.is_sparse())
            );
            assert!(lazy.storage.if_unpacked().is_none(), "unpacked for its summary");
            let r = b.res();
            let at = |n: usize| (n % r[0], n / r[0] % r[1], n / (r[0] * r[1]));
            let read: Vec<V3f> = (0..r.iter().product())
                .into_par_iter()
                .map(|n| {
                    let (i, j, k) = at(n);
                    lazy.value(i, j, k)
                })
                .collect();
            let want: Vec<V3f> = (0..r.iter().product())
                .map(|n| {
                    let (i, j, k) = at(n);
                    b.value(i, j, k)
                })
                .collect();
            assert_eq!(read, want, "{sparse:?}");
            assert_eq!(lazy, b);
        }
    }

    /// Buffers written before compression (layout 3: raw voxels, a sparse buffer's blocks
    /// in one run) still read, in cache entries and buffer files alike.
    #[test]
    fn raw_layout_3_still_decodes() {
        for sparse in [None, Some(8)] {
            let b = written([19, 24, 5], sparse, 2);
            let mut enc = Encoder::standalone();
            enc.u32(3);
            b.mapping.encode_into(&mut enc);
            match b.storage() {
                Storage::Dense(d) => {
                    enc.u8(0);
                    enc.raw_aligned(bytemuck::cast_slice(d));
                }
                Storage::DenseGrey(_) => unreachable!("written buffers keep three channels"),
                Storage::Sparse(s) => {
                    enc.u8(1);
                    enc.u32(s.order);
                    enc.raw_aligned(&s.blocks.iter().map(|x| x.is_some() as u8).collect::<Vec<u8>>());
                    let all: Vec<V3f> = s.blocks.iter().flatten().flat_map(|x| x.iter().copied()).collect();
                    enc.raw_aligned(bytemuck::cast_slice(&all));
                }
            }
            let bytes = enc.into_bytes();
            assert_eq!(VoxelBuffer::decode_from(&mut Decoder::new(&bytes, vec![])).unwrap(), b);
        }
    }

    /// Empty space compresses: a mostly empty dense buffer takes a small fraction of its
    /// size.
    #[test]
    fn empty_space_compresses() {
        let (b, bytes) = encoded([64, 64, 64], None, 3);
        assert!(bytes.len() < 64 * 64 * 64 * 12 / 20, "{} bytes", bytes.len());
        assert_eq!(VoxelBuffer::decode_from(&mut Decoder::new(&bytes, vec![])).unwrap(), b);
    }

    #[test]
    fn dense_and_sparse_hold_identical_values_for_the_same_writes() {
        for bs in [8, 16, 32] {
            let mut d = VoxelBuffer::dense(mapping([40, 33, 17]));
            let mut s = VoxelBuffer::sparse(mapping([40, 33, 17]), bs);
            random_writes(&mut d, 9);
            random_writes(&mut s, 9);
            let mut dv = Vec::new();
            d.for_each(|_, _, _, v| dv.push(v));
            let mut sv = Vec::new();
            s.for_each(|_, _, _, v| sv.push(v));
            assert_eq!(dv, sv, "block size {bs}");
        }
    }

    #[test]
    fn blocks_are_allocated_on_first_write_even_of_zero() {
        let mut s = VoxelBuffer::sparse(mapping([40, 40, 40]), 16);
        assert_eq!(s.blocks().unwrap().allocated(), 0);
        s.add(17, 0, 33, [0.0; 3]);
        let b = s.blocks().unwrap();
        assert_eq!(b.allocated(), 1);
        assert!(b.is_allocated(1, 0, 2));
        assert_eq!(b.bres, [3, 3, 3]);
        assert_eq!(s.memory_bytes(), 16 * 16 * 16 * 12 + 27 * std::mem::size_of::<Option<Box<[V3f]>>>());
    }

    #[test]
    fn slabs_write_the_same_voxels_as_direct_writes() {
        for bs in [None, Some(8)] {
            let m = mapping([20, 12, 30]);
            let mut b = match bs {
                None => VoxelBuffer::dense(m),
                Some(bs) => VoxelBuffer::sparse(m, bs),
            };
            for mut slab in b.slabs_mut((0, 11), (3, 25)) {
                let ((k0, k1), (j0, j1)) = (slab.k_range(), slab.j_range());
                for k in k0.max(3)..=k1.min(25) {
                    for j in j0..=j1 {
                        slab.add(5, j, k, [(k * 100 + j) as f32; 3]);
                    }
                }
            }
            for k in 0..30 {
                for j in 0..12 {
                    let expect = if (3..=25).contains(&k) { (k * 100 + j) as f32 } else { 0.0 };
                    assert_eq!(b.value(5, j, k)[0], expect, "({j}, {k})");
                }
            }
            // A narrow request gets only the slabs it touches: the dense slices 3..=25, or
            // the block row holding j 9..=10 in each of the four block layers.
            let slabs = b.slabs_mut((9, 10), (3, 25));
            assert!(slabs.iter().all(|s| s.j_range().0 <= 10 && s.j_range().1 >= 9));
            assert_eq!(slabs.len(), if bs.is_some() { 4 } else { 23 });
        }
    }
}
