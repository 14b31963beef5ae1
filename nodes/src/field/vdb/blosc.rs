//! Blosc 1 decompression (the frame format of c-blosc 1.x, which OpenVDB's
//! `bloscToStream` writes): a 16-byte header, a table of block offsets, and per block
//! either one stream or `typesize` split streams, each LZ4 or zlib, then a byte
//! unshuffle. OpenVDB always compresses with LZ4 and the byte shuffle; zlib is read too.
//! BloscLZ, Snappy, Zstd and the bit shuffle are refused by name.
//!
//! ```text
//! version u8 | versionlz u8 | flags u8 | typesize u8 | nbytes u32 | blocksize u32 | cbytes u32
//! flags: 0x01 byte shuffle, 0x02 memcpy'd, 0x04 bit shuffle, 0x10 blocks not split,
//!        bits 5..7 codec (0 BloscLZ, 1 LZ4, 2 Snappy, 3 zlib, 4 Zstd)
//! ```

use std::io::Read;

const HEADER: usize = 16;
const SHUFFLE: u8 = 0x01;
const MEMCPYED: u8 = 0x02;
const BITSHUFFLE: u8 = 0x04;
const NOSPLIT: u8 = 0x10;

#[derive(Clone, Copy)]
enum Codec {
    Lz4,
    Zlib,
}

fn codec(flags: u8) -> Result<Codec, String> {
    match flags >> 5 {
        1 => Ok(Codec::Lz4),
        3 => Ok(Codec::Zlib),
        0 => Err("blosc codec BloscLZ is not supported (OpenVDB writes LZ4)".into()),
        2 => Err("blosc codec Snappy is not supported (OpenVDB writes LZ4)".into()),
        4 => Err("blosc codec Zstd is not supported (OpenVDB writes LZ4)".into()),
        c => Err(format!("unknown blosc codec {c}")),
    }
}

fn le32(b: &[u8], at: usize) -> Result<usize, String> {
    b.get(at..at + 4)
        .map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]) as usize)
        .ok_or_else(|| format!("blosc frame truncated at its byte {at}"))
}

/// Decompresses one blosc frame that must expand to exactly `expected` bytes.
pub fn decompress(frame: &[u8], expected: usize) -> Result<Vec<u8>, String> {
    if frame.len() < HEADER {
        return Err(format!("blosc frame of {} bytes is shorter than its header", frame.len()));
    }
    let (flags, typesize) = (frame[2], (frame[3] as usize).max(1));
    let (nbytes, blocksize, cbytes) = (le32(frame, 4)?, le32(frame, 8)?, le32(frame, 12)?);
    if nbytes != expected {
        return Err(format!("blosc frame holds {nbytes} bytes, the node needs {expected}"));
    }
    if cbytes > frame.len() {
        return Err(format!("blosc frame says {cbytes} compressed bytes, {} present", frame.len()));
    }
    if flags & MEMCPYED != 0 {
        return frame
            .get(HEADER..HEADER + nbytes)
            .map(<[u8]>::to_vec)
            .ok_or_else(|| "blosc copied frame is truncated".to_string());
    }
    if flags & BITSHUFFLE != 0 {
        return Err("blosc bit shuffle is not supported (OpenVDB uses the byte shuffle)".into());
    }
    if nbytes == 0 {
        return Ok(Vec::new());
    }
    if blocksize == 0 {
        return Err("blosc frame has block size 0".into());
    }
    let codec = codec(flags)?;
    let nblocks = nbytes.div_ceil(blocksize);
    if nblocks.saturating_mul(4) > frame.len() - HEADER {
        return Err(format!("blosc frame lists {nblocks} blocks, more than it can hold"));
    }
    let mut out = vec![0u8; nbytes];
    let mut tmp = vec![0u8; blocksize.min(nbytes)];
    for b in 0..nblocks {
        let start = le32(frame, HEADER + 4 * b)?;
        let dest = &mut out[b * blocksize..((b + 1) * blocksize).min(nbytes)];
        let leftover = dest.len() < blocksize;
        let splits = if flags & NOSPLIT == 0 && !leftover { typesize } else { 1 };
        let shuffled = flags & SHUFFLE != 0 && typesize > 1;
        let target = if shuffled { &mut tmp[..dest.len()] } else { &mut *dest };
        decode_block(frame, start, target, splits, codec).map_err(|m| format!("blosc block {b}: {m}"))?;
        if shuffled {
            unshuffle(typesize, &tmp[..dest.len()], dest);
        }
    }
    Ok(out)
}

/// One block: `splits` streams, each a u32 compressed size and data (stored raw when the
/// size equals the stream's length).
fn decode_block(frame: &[u8], mut at: usize, out: &mut [u8], splits: usize, codec: Codec) -> Result<(), String> {
    if !out.len().is_multiple_of(splits) {
        return Err(format!("{} bytes do not split into {splits} streams", out.len()));
    }
    let part = out.len() / splits;
    for chunk in out.chunks_mut(part.max(1)) {
        let csize = le32(frame, at)?;
        at += 4;
        let src = frame.get(at..at.saturating_add(csize)).ok_or("stream runs past the frame")?;
        at += csize;
        if csize == chunk.len() {
            chunk.copy_from_slice(src);
            continue;
        }
        let n = match codec {
            Codec::Lz4 => lz4_flex::block::decompress_into(src, chunk).map_err(|e| format!("LZ4: {e}"))?,
            Codec::Zlib => read_full(flate2::read::ZlibDecoder::new(src), chunk)?,
        };
        if n != chunk.len() {
            return Err(format!("stream expanded to {n} bytes, expected {}", chunk.len()));
        }
    }
    Ok(())
}

fn read_full(mut r: impl Read, out: &mut [u8]) -> Result<usize, String> {
    let mut n = 0;
    while n < out.len() {
        match r.read(&mut out[n..]).map_err(|e| format!("zlib: {e}"))? {
            0 => break,
            k => n += k,
        }
    }
    Ok(n)
}

/// Blosc's byte unshuffle: byte b of element e was stored at `b * count + e`; a tail
/// shorter than one element is stored as is.
fn unshuffle(typesize: usize, src: &[u8], dest: &mut [u8]) {
    let count = src.len() / typesize;
    for e in 0..count {
        for b in 0..typesize {
            dest[e * typesize + b] = src[b * count + e];
        }
    }
    let tail = count * typesize;
    dest[tail..].copy_from_slice(&src[tail..]);
}

/// The inverse of [`decompress`] with LZ4 and the byte shuffle, one block, split into
/// `typesize` streams: what OpenVDB writes. Used by tests to make frames.
#[cfg(test)]
pub fn compress_lz4(data: &[u8], typesize: usize) -> Vec<u8> {
    let count = data.len() / typesize;
    let mut shuffled = data.to_vec();
    for e in 0..count {
        for b in 0..typesize {
            shuffled[b * count + e] = data[e * typesize + b];
        }
    }
    let mut body = Vec::new();
    for part in shuffled.chunks(count.max(1)) {
        let c = lz4_flex::block::compress(part);
        let c = if c.len() >= part.len() { part.to_vec() } else { c };
        body.extend_from_slice(&(c.len() as u32).to_le_bytes());
        body.extend_from_slice(&c);
    }
    let mut f = vec![2, 1, SHUFFLE | (1 << 5), typesize as u8];
    let cbytes = HEADER + 4 + body.len();
    for v in [data.len(), data.len(), cbytes] {
        f.extend_from_slice(&(v as u32).to_le_bytes());
    }
    f.extend_from_slice(&((HEADER + 4) as u32).to_le_bytes());
    f.extend_from_slice(&body);
    f
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(n: usize) -> Vec<u8> {
        (0..n as u32).flat_map(|i| ((i / 7) as f32 * 0.25).to_le_bytes()).collect()
    }

    #[test]
    fn lz4_shuffled_frames_round_trip() {
        let data = ramp(512);
        let frame = compress_lz4(&data, 4);
        assert!(frame.len() < data.len() / 2, "ramp should compress: {}", frame.len());
        assert_eq!(decompress(&frame, data.len()).unwrap(), data);
    }

    #[test]
    fn unshuffle_restores_elements_and_keeps_the_tail() {
        // Elements (1,2), (3,4), (5,6) stored byte-plane by byte-plane, then a 1-byte tail.
        let src = [1, 3, 5, 2, 4, 6, 9];
        let mut dest = [0; 7];
        unshuffle(2, &src, &mut dest);
        assert_eq!(dest, [1, 2, 3, 4, 5, 6, 9]);
    }

    #[test]
    fn bad_frames_are_refused_with_reasons() {
        let data = ramp(64);
        let frame = compress_lz4(&data, 4);
        assert!(decompress(&frame[..10], 256).unwrap_err().contains("shorter than its header"));
        assert!(decompress(&frame, 100).unwrap_err().contains("the node needs 100"));
        let mut zstd = frame.clone();
        zstd[2] = (zstd[2] & 0x1f) | (4 << 5);
        assert!(decompress(&zstd, 256).unwrap_err().contains("Zstd is not supported"));
        let mut cut = frame.clone();
        cut.truncate(frame.len() - 5);
        assert!(decompress(&cut, 256).is_err());
        let mut bits = frame;
        bits[2] |= BITSHUFFLE;
        assert!(decompress(&bits, 256).unwrap_err().contains("bit shuffle"));
    }
}
