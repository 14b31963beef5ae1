//! A voxel buffer's voxels as the disk cache stores them (layouts 4 to 6: LZ4-compressed,
//! a dense buffer in chunks, a sparse one block by block), read but not yet unpacked.
//!
//! A buffer read from the cache keeps its voxels packed until something reads one
//! ([`super::VoxelBuffer::decode_lazy`], [`crate::util::unpack_once`]): a light's
//! intensity edit never decompresses, or faults in the memory of, voxels it does not use.

use pvr_engine::{Compressed, Decoder};

use super::buffer::{Blocks, Storage, V3f};
use super::grey_voxels::GreyVoxels;
use crate::util::unpack_once::{decompress_on_threads, on_threads};
use crate::util::zeroed::zeroed;

pub enum Packed<'a> {
    Dense(Compressed<'a>),
    /// Grey voxels, planes padded (layout 6) or not (layout 5).
    DenseGrey {
        padded: bool,
        voxels: Compressed<'a>,
    },
    /// The block table (each allocated block an empty placeholder) and each allocated
    /// block's voxels, in block order.
    Sparse {
        table: Blocks,
        blocks: Vec<Compressed<'a>>,
    },
}

/// What a storage is, without its voxels: enough for a buffer's size and summary.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    Dense,
    DenseGrey,
    Sparse { order: u32, allocated: usize, blocks: usize },
}

impl Shape {
    pub fn of(storage: &Storage) -> Shape {
        match storage {
            Storage::Dense(_) => Shape::Dense,
            Storage::DenseGrey(_) => Shape::DenseGrey,
            Storage::Sparse(b) => Shape::Sparse { order: b.order, allocated: b.allocated(), blocks: b.blocks.len() },
        }
    }
}

impl<'a> Packed<'a> {
    /// Reads the storage `VoxelBuffer::encode_into` writes after the mapping (layouts 4
    /// to 6) for a buffer of resolution `res`.
    pub fn read(dec: &mut Decoder<'a>, res: [usize; 3]) -> Result<Packed<'a>, String> {
        match dec.u8()? {
            0 => Ok(Packed::Dense(dec.compressed()?)),
            2 => Ok(Packed::DenseGrey { padded: false, voxels: dec.compressed()? }),
            3 => Ok(Packed::DenseGrey { padded: true, voxels: dec.compressed()? }),
            1 => {
                let (table, present) = read_table(dec, res)?;
                let blocks = present.iter().filter(|&&p| p == 1).map(|_| dec.compressed()).collect::<Result<_, _>>()?;
                Ok(Packed::Sparse { table, blocks })
            }
            s => Err(format!("unknown storage {s}")),
        }
    }

    pub fn shape(&self) -> Shape {
        match self {
            Packed::Dense(_) => Shape::Dense,
            Packed::DenseGrey { .. } => Shape::DenseGrey,
            Packed::Sparse { table, blocks } => {
                Shape::Sparse { order: table.order, allocated: blocks.len(), blocks: table.blocks.len() }
            }
        }
    }

    /// The same, with the compressed bytes copied out of the payload.
    pub fn into_owned(self) -> Packed<'static> {
        match self {
            Packed::Dense(c) => Packed::Dense(c.into_owned()),
            Packed::DenseGrey { padded, voxels } => Packed::DenseGrey { padded, voxels: voxels.into_owned() },
            Packed::Sparse { table, blocks } => {
                Packed::Sparse { table, blocks: blocks.into_iter().map(Compressed::into_owned).collect() }
            }
        }
    }

    /// Decompresses the voxels of a buffer of resolution `res` on every core.
    pub fn unpack(self, res: [usize; 3]) -> Result<Storage, String> {
        let n = res.iter().product();
        match self {
            Packed::Dense(c) => {
                let mut data = zeroed::<V3f>(n);
                decompress_on_threads(&c, bytemuck::cast_slice_mut(&mut data))?;
                Ok(Storage::Dense(data))
            }
            Packed::DenseGrey { padded, voxels } => {
                // Layout 5's plain voxels fill the front of the padded size.
                let mut data = zeroed::<f32>(GreyVoxels::len_for(res));
                let plain = if padded { &mut data[..] } else { &mut data[..n] };
                decompress_on_threads(&voxels, bytemuck::cast_slice_mut(plain))?;
                let grey =
                    if padded { GreyVoxels::from_padded(data, res) } else { GreyVoxels::from_unpadded(data, res) };
                Ok(Storage::DenseGrey(grey.ok_or("grey voxels do not match the resolution")?))
            }
            Packed::Sparse { mut table, blocks } => {
                let per = 1usize << (3 * table.order);
                let slots = table.blocks.iter_mut().filter(|b| b.is_some()).zip(&blocks).collect();
                on_threads(slots, |(slot, c)| {
                    let mut block = zeroed::<V3f>(per).into_boxed_slice();
                    // A block (at most 384 KB) is one chunk: decompressed on this thread.
                    decompress_on_threads(c, bytemuck::cast_slice_mut(&mut block))?;
                    *slot = Some(block);
                    Ok(())
                })?;
                Ok(Storage::Sparse(table))
            }
        }
    }
}

/// A sparse storage's block order and table: the blocks marked present hold an empty
/// placeholder until unpacked. Returns the table and the presence bytes.
pub fn read_table<'a>(dec: &mut Decoder<'a>, res: [usize; 3]) -> Result<(Blocks, &'a [u8]), String> {
    let order = dec.u32()?;
    if !(3..=5).contains(&order) {
        return Err(format!("bad block order {order}"));
    }
    let mut table = Blocks::new(res, order);
    let present = dec.raw_aligned()?;
    if present.len() != table.blocks.len() {
        return Err("block table does not match the resolution".into());
    }
    for (slot, _) in table.blocks.iter_mut().zip(present).filter(|(_, &p)| p == 1) {
        *slot = Some(Box::default());
    }
    Ok((table, present))
}
