//! Little-endian byte encoding for disk-cache payloads, with references to other cached
//! values (by key) so that a cheap wrapper (a volume around a buffer) need not copy the
//! data it wraps.

use std::borrow::Cow;

use crate::data::{value_addr, Value};
use crate::key::Key;

/// Bytes per independently compressed chunk of [`Encoder::compressed`]: LZ4's window,
/// so little ratio is lost, and small enough that empty space is whole chunks.
pub const CHUNK: usize = 1 << 16;

/// A compressed block's chunks, borrowed from the payload ([`Decoder::compressed`]) or,
/// after [`Compressed::into_owned`], held apart from it to decompress later.
pub struct Compressed<'a> {
    len: usize,
    chunks: Vec<Cow<'a, [u8]>>,
}

impl Compressed<'_> {
    /// Decompresses into `out`, which must be the block's size; chunks on all cores.
    pub fn decompress_into(&self, out: &mut [u8]) -> Result<(), String> {
        use rayon::prelude::*;
        self.pieces(out)?.into_par_iter().try_for_each(|(o, i)| decompress_piece(o, i))
    }

    /// `out` split into one piece per chunk, each with its compressed bytes, for callers
    /// that decompress them some other way (see [`decompress_piece`]).
    pub fn pieces<'o>(&self, out: &'o mut [u8]) -> Result<Vec<Piece<'o, '_>>, String> {
        if self.len != out.len() {
            return Err(format!("compressed data holds {} bytes, {} expected", self.len, out.len()));
        }
        Ok(out.chunks_mut(CHUNK).zip(self.chunks.iter().map(|c| &c[..])).collect())
    }

    /// The decompressed size, checked: LZ4 expands at most 255-fold and an empty chunk is
    /// one of zeros, so a larger size is damage, not an allocation to try.
    pub fn checked_len(&self) -> Result<usize, String> {
        let most: usize = self.chunks.iter().map(|c| if c.is_empty() { CHUNK } else { 255 * c.len() + 16 }).sum();
        if self.len > most {
            return Err(format!("implausible compressed size {}", self.len));
        }
        Ok(self.len)
    }

    /// Decompresses a block of any size; chunks on all cores.
    pub fn to_vec(&self) -> Result<Vec<u8>, String> {
        let mut out = vec![0u8; self.checked_len()?];
        self.decompress_into(&mut out)?;
        Ok(out)
    }

    /// The compressed size, in bytes.
    pub fn compressed_bytes(&self) -> usize {
        self.chunks.iter().map(|c| c.len()).sum()
    }

    /// Decompresses chunk `i` (bytes `i·CHUNK..` of the block) alone into `out`, which
    /// must be that chunk's size (`CHUNK`, the last one less), so that a reader can
    /// stream a block through a small buffer.
    pub fn decompress_chunk(&self, i: usize, out: &mut [u8]) -> Result<(), String> {
        let size = self.len.saturating_sub(i * CHUNK).min(CHUNK);
        match self.chunks.get(i) {
            Some(c) if out.len() == size => decompress_piece(out, c),
            Some(_) => Err(format!("chunk {i} holds {size} bytes, {} expected", out.len())),
            None => Err(format!("no chunk {i} in a block of {}", self.chunks.len())),
        }
    }

    /// The same chunks, copied out of the payload.
    pub fn into_owned(self) -> Compressed<'static> {
        Compressed { len: self.len, chunks: self.chunks.into_iter().map(|c| Cow::Owned(c.into_owned())).collect() }
    }
}

/// A piece of the output and the compressed chunk that fills it.
pub type Piece<'o, 'i> = (&'o mut [u8], &'i [u8]);

/// Decompresses one chunk of [`Compressed::pieces`] into its piece of the output.
pub fn decompress_piece(out: &mut [u8], input: &[u8]) -> Result<(), String> {
    if input.is_empty() {
        out.fill(0);
        return Ok(());
    }
    match lz4_flex::block::decompress_into(input, out) {
        Ok(m) if m == out.len() => Ok(()),
        Ok(m) => Err(format!("a compressed chunk holds {m} bytes, {} expected", out.len())),
        Err(e) => Err(format!("corrupt compressed chunk: {e}")),
    }
}

/// Whether `bytes` are all zero: words OR-ed together without an early exit, which
/// vectorises.
fn all_zero(bytes: &[u8]) -> bool {
    let (words, tail) = bytes.as_chunks::<8>();
    tail.iter().all(|&b| b == 0) && words.iter().fold(0, |a, w| a | u64::from_ne_bytes(*w)) == 0
}

/// Writes a payload. Bulk data goes through [`Encoder::raw`] as one copy, or through
/// [`Encoder::compressed`].
pub struct Encoder<'a> {
    pub(crate) bytes: Vec<u8>,
    pub(crate) refs: Vec<Key>,
    inputs: &'a [(usize, Key)],
    pub(crate) failed: bool,
}

impl<'a> Encoder<'a> {
    /// An encoder whose buffer starts with room for `capacity` bytes: a value that
    /// knows its size is encoded without the buffer doubling (and briefly tripling the
    /// value's memory) as it grows.
    pub(crate) fn new(inputs: &'a [(usize, Key)], capacity: usize) -> Self {
        Encoder { bytes: Vec::with_capacity(capacity), refs: Vec::new(), inputs, failed: false }
    }
    /// A standalone encoder with no references (for file formats and tests).
    pub fn standalone() -> Encoder<'static> {
        Encoder { bytes: Vec::new(), refs: Vec::new(), inputs: &[], failed: false }
    }
    pub fn into_bytes(self) -> Vec<u8> {
        self.bytes
    }
    pub fn u8(&mut self, v: u8) {
        self.bytes.push(v);
    }
    pub fn u32(&mut self, v: u32) {
        self.bytes.extend_from_slice(&v.to_le_bytes());
    }
    pub fn u64(&mut self, v: u64) {
        self.bytes.extend_from_slice(&v.to_le_bytes());
    }
    pub fn f32(&mut self, v: f32) {
        self.bytes.extend_from_slice(&v.to_le_bytes());
    }
    pub fn f64(&mut self, v: f64) {
        self.bytes.extend_from_slice(&v.to_le_bytes());
    }
    pub fn f64s(&mut self, v: &[f64]) {
        for x in v {
            self.f64(*x);
        }
    }
    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32);
        self.bytes.extend_from_slice(s.as_bytes());
    }
    /// Appends raw bytes, first padding to an 8-byte boundary so bulk float data can be
    /// read back with one aligned copy.
    pub fn raw_aligned(&mut self, data: &[u8]) {
        self.u64(data.len() as u64);
        while !self.bytes.len().is_multiple_of(8) {
            self.bytes.push(0);
        }
        self.bytes.extend_from_slice(data);
    }
    pub fn raw(&mut self, data: &[u8]) {
        self.bytes.extend_from_slice(data);
    }
    /// Appends bulk data LZ4-compressed, in chunks of [`CHUNK`] compressed on all cores;
    /// a chunk of zeros is written as no bytes at all. Voxel buffers and images are mostly
    /// empty space: a sixteenth of the bytes to hash and read back, and zeros filled in
    /// rather than decompressed (LZ4 copies a run of zeros byte by byte). Read back with
    /// [`Decoder::compressed_into`].
    pub fn compressed(&mut self, data: &[u8]) {
        use rayon::prelude::*;
        let chunks: Vec<Vec<u8>> = data
            .par_chunks(CHUNK)
            .map(|c| if all_zero(c) { Vec::new() } else { lz4_flex::block::compress(c) })
            .collect();
        self.u64(data.len() as u64);
        for c in &chunks {
            self.u64(c.len() as u64);
        }
        for c in &chunks {
            self.raw(c);
        }
    }
    /// Writes a reference to `value`, which must be one of the node's inputs.
    pub fn put_ref(&mut self, value: &Value) {
        let addr = value_addr(value);
        match self.inputs.iter().find(|(a, _)| *a == addr) {
            Some((_, key)) => {
                self.u32(self.refs.len() as u32);
                self.refs.push(*key);
            }
            None => self.failed = true,
        }
    }
}

/// Reads a payload written by [`Encoder`]. Every read is bounds-checked.
pub struct Decoder<'a> {
    data: &'a [u8],
    pos: usize,
    refs: Vec<Value>,
}

impl<'a> Decoder<'a> {
    pub fn new(data: &'a [u8], refs: Vec<Value>) -> Self {
        Decoder { data, pos: 0, refs }
    }
    pub fn bytes(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self.pos.checked_add(n).filter(|e| *e <= self.data.len());
        match end {
            Some(end) => {
                let s = &self.data[self.pos..end];
                self.pos = end;
                Ok(s)
            }
            None => Err(format!("truncated payload: wanted {n} bytes at offset {}", self.pos)),
        }
    }
    fn array<const N: usize>(&mut self) -> Result<[u8; N], String> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.bytes(N)?);
        Ok(a)
    }
    pub fn u8(&mut self) -> Result<u8, String> {
        Ok(self.bytes(1)?[0])
    }
    pub fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.array()?))
    }
    pub fn u64(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.array()?))
    }
    pub fn f32(&mut self) -> Result<f32, String> {
        Ok(f32::from_le_bytes(self.array()?))
    }
    pub fn f64(&mut self) -> Result<f64, String> {
        Ok(f64::from_le_bytes(self.array()?))
    }
    pub fn f64s<const N: usize>(&mut self) -> Result<[f64; N], String> {
        let mut out = [0.0; N];
        for v in out.iter_mut() {
            *v = self.f64()?;
        }
        Ok(out)
    }
    pub fn string(&mut self) -> Result<String, String> {
        let n = self.u32()? as usize;
        String::from_utf8(self.bytes(n)?.to_vec()).map_err(|_| "invalid UTF-8 string".to_string())
    }
    /// Reads a block written by [`Encoder::raw_aligned`].
    pub fn raw_aligned(&mut self) -> Result<&'a [u8], String> {
        let n = self.u64()? as usize;
        while !self.pos.is_multiple_of(8) {
            self.bytes(1)?;
        }
        self.bytes(n)
    }
    /// Reads a block written by [`Encoder::compressed`] into `out`, which must be its
    /// size; chunks are decompressed on all cores.
    pub fn compressed_into(&mut self, out: &mut [u8]) -> Result<(), String> {
        self.compressed()?.decompress_into(out)
    }

    /// A block written by [`Encoder::compressed`], read but not yet decompressed (so that
    /// several can be decompressed at once).
    pub fn compressed(&mut self) -> Result<Compressed<'a>, String> {
        let len = self.u64()? as usize;
        let n = len.div_ceil(CHUNK);
        // Each chunk has an 8-byte length: more chunks than that is damage.
        if n > (self.data.len() - self.pos) / 8 {
            return Err(format!("truncated payload: {n} compressed chunks at offset {}", self.pos));
        }
        let lens: Vec<usize> = (0..n).map(|_| self.u64().map(|l| l as usize)).collect::<Result<_, _>>()?;
        let chunks = lens.iter().map(|&l| self.bytes(l).map(Cow::Borrowed)).collect::<Result<_, _>>()?;
        Ok(Compressed { len, chunks })
    }
    pub fn get_ref(&mut self) -> Result<Value, String> {
        let i = self.u32()? as usize;
        self.refs.get(i).cloned().ok_or_else(|| format!("reference {i} out of range"))
    }
    pub fn finish(&self) -> Result<(), String> {
        if self.pos == self.data.len() {
            Ok(())
        } else {
            Err(format!("{} trailing bytes in payload", self.data.len() - self.pos))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Several chunks (the last a partial one) read back exactly; a wrong size and a
    /// truncated block are errors, and a damaged chunk does not panic (the entry's
    /// checksum is what catches damage).
    #[test]
    fn compressed_blocks_round_trip_and_reject_damage() {
        let data: Vec<u8> = (0..(2 * CHUNK + 12345)).map(|i| if i % 7 == 0 { (i % 251) as u8 } else { 0 }).collect();
        let mut enc = Encoder::standalone();
        enc.compressed(&data);
        enc.u32(7);
        let bytes = enc.into_bytes();
        assert!(bytes.len() < data.len() / 2);
        let mut out = vec![1u8; data.len()];
        let mut dec = Decoder::new(&bytes, vec![]);
        dec.compressed_into(&mut out).unwrap();
        assert_eq!(dec.u32().unwrap(), 7);
        assert!(out == data);
        assert!(Decoder::new(&bytes, vec![]).compressed_into(&mut vec![0u8; data.len() - 1]).is_err());
        assert!(Decoder::new(&bytes[..bytes.len() / 2], vec![]).compressed_into(&mut out).is_err());
        let mut damaged = bytes.clone();
        let at = 8 + 3 * 8 + 5;
        damaged[at] ^= 0xff;
        let _ = Decoder::new(&damaged, vec![]).compressed_into(&mut out);
        // A damaged size asks for more chunks than the payload could hold: an error, not
        // an allocation attempt.
        let mut huge = Encoder::standalone();
        huge.u64(1 << 60);
        huge.u64(3);
        let huge = huge.into_bytes();
        assert!(Decoder::new(&huge, vec![]).compressed().is_err());
        assert!(Decoder::new(&huge, vec![]).compressed().and_then(|c| c.to_vec()).is_err());
    }

    /// Chunk by chunk, a block reads back as the whole does; a wrong size or a chunk past
    /// the end is an error.
    #[test]
    fn chunks_decompress_one_at_a_time() {
        let data: Vec<u8> = (0..(2 * CHUNK + 999)).map(|i| (i % 13 * (i % 3)) as u8).collect();
        let mut enc = Encoder::standalone();
        enc.compressed(&data);
        let bytes = enc.into_bytes();
        let block = Decoder::new(&bytes, vec![]).compressed().unwrap().into_owned();
        assert_eq!(block.chunks.len(), 3);
        let mut out = Vec::new();
        for i in 0..3 {
            let mut chunk = vec![0u8; if i < 2 { CHUNK } else { 999 }];
            block.decompress_chunk(i, &mut chunk).unwrap();
            out.extend(chunk);
        }
        assert!(out == data);
        assert!(block.decompress_chunk(2, &mut vec![0u8; CHUNK]).is_err());
        assert!(block.decompress_chunk(0, &mut vec![0u8; 999]).is_err());
        assert!(block.decompress_chunk(3, &mut []).is_err());
    }

    /// A chunk of zeros is stored as no bytes and read back as zeros over whatever the
    /// output held; a block of zeros alone is plausible at any size.
    #[test]
    fn chunks_of_zeros_take_no_bytes() {
        let mut data = vec![0u8; 3 * CHUNK + 7];
        data[5] = 1;
        data[2 * CHUNK + 3] = 9;
        let mut enc = Encoder::standalone();
        enc.compressed(&data);
        let bytes = enc.into_bytes();
        let block = Decoder::new(&bytes, vec![]).compressed().unwrap();
        let empty: Vec<bool> = (0..4).map(|i| block.chunks[i].is_empty()).collect();
        assert_eq!(empty, [false, true, false, true]);
        let mut out = vec![1u8; data.len()];
        block.decompress_into(&mut out).unwrap();
        assert!(out == data);
        let mut zeros = Encoder::standalone();
        zeros.compressed(&vec![0u8; 64 * CHUNK]);
        let zeros = zeros.into_bytes();
        assert!(zeros.len() < 64 * 8 + 16);
        assert_eq!(Decoder::new(&zeros, vec![]).compressed().unwrap().to_vec().unwrap(), vec![0u8; 64 * CHUNK]);
        assert!(all_zero(&[0; 17]) && !all_zero(&[0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1]));
        assert!(!all_zero(&[0, 0, 0, 0, 0, 0, 0, 0, 2, 0]) && all_zero(&[]));
    }
}
