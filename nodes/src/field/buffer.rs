//! Voxel buffers (PVR `VoxelBuffer`, Field3D `DenseField<V3f>`): float32 RGB voxels over
//! a mapping, with the buffer-file encoding the disk cache uses (one bulk copy, no
//! per-voxel serialisation).

use glam::DMat4;
use pvr_engine::{Data, Decoder, Encoder};

use super::mapping::Mapping;

pub type V3f = [f32; 3];

#[derive(Clone, Debug, PartialEq)]
pub struct VoxelBuffer {
    pub mapping: Mapping,
    /// x fastest, then y, then z.
    pub data: Vec<V3f>,
}

impl VoxelBuffer {
    /// A zeroed dense buffer.
    pub fn dense(mapping: Mapping) -> VoxelBuffer {
        let n = mapping.res.iter().product();
        VoxelBuffer { mapping, data: vec![[0.0; 3]; n] }
    }

    /// Bytes of voxel data for a resolution (for memory checks before allocating).
    pub fn dense_bytes(res: [usize; 3]) -> u128 {
        res.iter().map(|&r| r as u128).product::<u128>() * std::mem::size_of::<V3f>() as u128
    }

    #[inline]
    pub fn res(&self) -> [usize; 3] {
        self.mapping.res
    }

    #[inline]
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        let r = self.mapping.res;
        i + r[0] * (j + r[1] * k)
    }

    #[inline]
    pub fn value(&self, i: usize, j: usize, k: usize) -> V3f {
        self.data[self.index(i, j, k)]
    }

    pub fn memory_bytes(&self) -> usize {
        self.data.len() * std::mem::size_of::<V3f>()
    }

    /// PVR's log line value: `Voxel buffer memory use: <MB>MB` (MiB, truncated).
    pub fn memory_mb(&self) -> usize {
        self.memory_bytes() / (1024 * 1024)
    }

    pub fn encode_into(&self, enc: &mut Encoder) {
        enc.u32(1); // layout version: dense uniform
        for r in self.mapping.res {
            enc.u64(r as u64);
        }
        enc.f64s(&self.mapping.local_to_world.to_cols_array());
        enc.raw_aligned(bytemuck::cast_slice(&self.data));
    }

    pub fn decode_from(dec: &mut Decoder) -> Result<VoxelBuffer, String> {
        let layout = dec.u32()?;
        if layout != 1 {
            return Err(format!("unknown buffer layout {layout}"));
        }
        let mut res = [0usize; 3];
        for r in res.iter_mut() {
            *r = dec.u64()? as usize;
        }
        let ltw = DMat4::from_cols_array(&dec.f64s::<16>()?);
        let bytes = dec.raw_aligned()?;
        let n = res.iter().try_fold(1usize, |a, &r| a.checked_mul(r)).ok_or("resolution overflows")?;
        if bytes.len() != n * std::mem::size_of::<V3f>() {
            return Err(format!("voxel data is {} bytes, resolution needs {}", bytes.len(), n * 12));
        }
        let mut data = vec![[0.0f32; 3]; n];
        bytemuck::cast_slice_mut::<V3f, u8>(&mut data).copy_from_slice(bytes);
        Ok(VoxelBuffer { mapping: Mapping::uniform(ltw, res), data })
    }
}

impl Data for VoxelBuffer {
    fn summary(&self) -> String {
        let r = self.res();
        format!("dense {}x{}x{}, {:.1} MB", r[0], r[1], r[2], self.memory_bytes() as f64 / 1e6)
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
    use glam::DVec3;

    #[test]
    fn encoding_round_trips_exactly() {
        let m = Mapping::from_bounds(&BBox { min: DVec3::splat(-1.5), max: DVec3::new(2.0, 1.0, 0.3) }, [3, 4, 5]);
        let mut b = VoxelBuffer::dense(m);
        for (i, v) in b.data.iter_mut().enumerate() {
            *v = [i as f32, 0.5, -(i as f32) * 1e-3];
        }
        let mut enc = Encoder::standalone();
        b.encode_into(&mut enc);
        let bytes = enc.into_bytes();
        let back = VoxelBuffer::decode_from(&mut Decoder::new(&bytes, vec![])).unwrap();
        assert_eq!(back, b);
        assert!(VoxelBuffer::decode_from(&mut Decoder::new(&bytes[..bytes.len() - 4], vec![])).is_err());
    }
}
