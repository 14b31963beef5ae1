//! EXR scanline blocks written through exr's block API, each ZIP block deflated at
//! level 1 (`zip_block`), and a block of zeros compressed once per size, not once per
//! block.
//!
//! exr's ZIP deflates at miniz's level 4: a render's 512×389 RGBA float image took
//! 12–25 ms, most of a small scene's writing. Level 1 (miniz's greedy parse) takes a
//! third to a quarter of that for files 3–7% larger, and any ZIP reader reads them: the
//! format fixes the block's layout and predictor, not the deflate's effort. Renders are
//! mostly empty space, and a block's compressed bytes depend on its bytes and size
//! alone, so every zero block of a size gets the first one's bytes. Everything else is
//! exr's own: the headers, each block's extraction, the chunk order and the offset table.

use exr::block::chunk::{Chunk, CompressedBlock, CompressedScanLineBlock};
use exr::block::{BlockIndex, UncompressedBlock};
use exr::compression::Compression;
use exr::image::write::layers::{LayersWriter, WritableLayers};
use exr::meta::header::Header;
use exr::meta::BlockDescription;
use exr::meta::Headers;
use rayon::prelude::*;

/// Writes `layers` (a layer whose headers are `headers`) as an EXR into `write`, the
/// blocks extracted and compressed on the rayon pool if `parallel`.
pub fn write<'l, L: WritableLayers<'l>>(
    write: impl std::io::Write + std::io::Seek,
    headers: Headers,
    layers: &'l L,
    parallel: bool,
) -> exr::error::UnitResult
where
    L::Writer: Sync,
{
    let writer = layers.create_writer(&headers);
    exr::block::write(write, headers, true, |meta, chunks| {
        use exr::block::writer::ChunksWriter;
        let blocks: Vec<(usize, BlockIndex)> = meta.enumerate_ordered_header_block_indices().collect();
        // None: a block of zeros, filled in below.
        let compress = |&(_, index): &(usize, BlockIndex)| -> exr::error::Result<Option<Chunk>> {
            let data = writer.extract_uncompressed_block(&meta.headers, index);
            if all_zero(&data) {
                return Ok(None);
            }
            compress_block(index, data, &meta.headers).map(Some)
        };
        let compressed: Vec<Option<Chunk>> = if parallel {
            blocks.par_iter().map(compress).collect::<exr::error::Result<_>>()?
        } else {
            blocks.iter().map(compress).collect::<exr::error::Result<_>>()?
        };
        let mut zeros = ZeroBlocks::default();
        for (&(i, index), chunk) in blocks.iter().zip(compressed) {
            let chunk = match chunk {
                Some(c) => c,
                None => zeros.chunk(index, &meta.headers)?,
            };
            chunks.write_chunk(i, chunk)?;
        }
        Ok(())
    })
}

/// The compressed block of zeros of each size met so far, with where it was.
#[derive(Default)]
struct ZeroBlocks {
    made: Vec<(BlockIndex, Chunk)>,
}

impl ZeroBlocks {
    /// The chunk of a zero block at `index`: compressed by exr for the first block of its
    /// size, the same bytes at this block's y for the others.
    fn chunk(&mut self, index: BlockIndex, headers: &[Header]) -> exr::error::Result<Chunk> {
        let same = |(i, _): &&(BlockIndex, Chunk)| i.pixel_size == index.pixel_size && i.layer == index.layer;
        if let Some((first, chunk)) = self.made.iter().find(same) {
            let mut chunk = chunk.clone();
            if let CompressedBlock::ScanLine(b) = &mut chunk.compressed_block {
                // y is the block's first row plus the layer's offset, as exr has it.
                b.y_coordinate += index.pixel_position.y() as i32 - first.pixel_position.y() as i32;
                return Ok(chunk);
            }
        }
        let bytes = index.pixel_size.area() * headers[index.layer].channels.bytes_per_pixel;
        let chunk = compress_block(index, vec![0; bytes], headers)?;
        self.made.push((index, chunk.clone()));
        Ok(chunk)
    }
}

/// Block `index`, its native-endian bytes `data`, compressed as its layer's header says:
/// by `zip_block` for ZIP on a little-endian machine (where exr's little-endian bytes
/// are `data` itself), else by exr.
fn compress_block(index: BlockIndex, data: Vec<u8>, headers: &[Header]) -> exr::error::Result<Chunk> {
    let header = &headers[index.layer];
    let zip = matches!(header.compression, Compression::ZIP1 | Compression::ZIP16);
    if !(zip && cfg!(target_endian = "little") && header.blocks == BlockDescription::ScanLines && !header.deep) {
        return UncompressedBlock { index, data }.compress_to_chunk(headers);
    }
    let bytes = header.channels.bytes_per_pixel * index.pixel_size.area();
    if data.len() != bytes {
        return Err(exr::error::Error::Invalid("block byte size".into()));
    }
    let compressed = zip_block(&data);
    // Stored raw where deflating did not make it smaller, as exr and OpenEXR do.
    let compressed_pixels_le = if compressed.len() < data.len() { compressed } else { data };
    let y = i32::try_from(index.pixel_position.y()).map_err(|_| exr::error::Error::Invalid("block position".into()))?;
    Ok(Chunk {
        layer_index: index.layer,
        compressed_block: CompressedBlock::ScanLine(CompressedScanLineBlock {
            compressed_pixels_le,
            y_coordinate: y + header.own_attributes.layer_position.y(),
        }),
    })
}

/// OpenEXR's ZIP of a block's little-endian bytes: the even bytes then the odd ones,
/// each byte replaced by its difference to the one before plus 128 (ImfZip.cpp), then
/// zlib at level 1.
fn zip_block(le: &[u8]) -> Vec<u8> {
    let half = le.len().div_ceil(2);
    let mut split = vec![0u8; le.len()];
    let (even, odd) = split.split_at_mut(half);
    for (i, pair) in le.chunks(2).enumerate() {
        even[i] = pair[0];
        if let Some(&b) = pair.get(1) {
            odd[i] = b;
        }
    }
    let mut prev = split.first().copied().unwrap_or(0);
    for b in split.iter_mut().skip(1) {
        let cur = *b;
        *b = cur.wrapping_sub(prev).wrapping_add(128);
        prev = cur;
    }
    miniz_oxide::deflate::compress_to_vec_zlib(&split, 1)
}

/// Whether `bytes` are all zero (-0.0 is not): words OR-ed together, which vectorises.
fn all_zero(bytes: &[u8]) -> bool {
    let (words, tail) = bytes.as_chunks::<8>();
    tail.iter().all(|&b| b == 0) && words.iter().fold(0, |a, w| a | u64::from_ne_bytes(*w)) == 0
}

#[cfg(test)]
mod tests {
    use exr::block::chunk::CompressedBlock;
    use exr::prelude::*;

    /// Blocks of zeros (full and the last, shorter one), a block of -0.0, blocks of
    /// content and one of noise that deflating cannot shrink: exr reads back every
    /// pixel bit for bit, serial and parallel give the same file, and its headers are
    /// those exr's own writer gives.
    #[test]
    fn exr_reads_back_every_pixel_bit_for_bit() {
        let (w, h) = (40, 16 * 6 + 7);
        let noise = |x: usize, y: usize, c: u32| {
            let mut r = Lcg((x * 977 + y * 131 + c as usize) as u64);
            f32::from_bits((r.next() >> 32) as u32 & 0x7f7f_ffff)
        };
        let px = |x: usize, y: usize| -> (f32, f32, f32, f32) {
            match y / 16 {
                1 => (x as f32 * 0.25, y as f32, 0.5, 1.0),
                3 => (-0.0, 0.0, 0.0, 0.0),
                4 if x == 7 => (0.0, 0.0, 1e-30, 0.0),
                5 => (noise(x, y, 0), noise(x, y, 1), noise(x, y, 2), noise(x, y, 3)),
                _ => (0.0, 0.0, 0.0, 0.0),
            }
        };
        let encoding =
            Encoding { compression: Compression::ZIP16, blocks: Blocks::ScanLines, line_order: LineOrder::Increasing };
        let image =
            Image::from_encoded_channels((w, h), encoding, SpecificChannels::rgba(|Vec2(x, y): Vec2<usize>| px(x, y)));
        let mut exrs_own = Vec::new();
        image.write().non_parallel().to_buffered(std::io::Cursor::new(&mut exrs_own)).unwrap();
        let files: Vec<Vec<u8>> = [false, true]
            .into_iter()
            .map(|parallel| {
                let mut ours = Vec::new();
                super::write(
                    std::io::Cursor::new(&mut ours),
                    image.write().infer_meta_data(),
                    &image.layer_data,
                    parallel,
                )
                .unwrap();
                ours
            })
            .collect();
        assert!(files[0] == files[1], "serial and parallel write the same file");
        let (rw, rh, read) = crate::decode_exr(&files[0]).unwrap();
        assert_eq!((rw, rh), (w, h));
        for y in 0..h {
            for x in 0..w {
                let (r, g, b, a) = px(x, y);
                assert_eq!(read[x + y * w].map(f32::to_bits), [r, g, b, a].map(f32::to_bits), "pixel ({x}, {y})");
            }
        }
        // The same headers and offset table size: exr's header bytes come first in both.
        let meta = |f: &[u8]| exr::meta::MetaData::read_from_buffered(std::io::Cursor::new(f), true).unwrap();
        assert_eq!(meta(&files[0]).headers, meta(&exrs_own).headers);
        let mut zeros = super::ZeroBlocks::default();
        let headers = image.write().infer_meta_data();
        for (_, index) in exr::block::enumerate_ordered_header_block_indices(&headers) {
            match zeros.chunk(index, &headers).unwrap().compressed_block {
                CompressedBlock::ScanLine(b) => assert_eq!(b.y_coordinate as usize, index.pixel_position.y()),
                _ => panic!("a scanline image has scanline blocks"),
            }
        }
        assert_eq!(zeros.made.len(), 2, "one zero block compressed per size");
    }

    /// A block's ZIP inflates and undoes its predictor to the block (OpenEXR's
    /// reconstruction, written out here), odd lengths too; noise is stored raw.
    #[test]
    fn a_zip_block_is_openexrs_layout() {
        let mut r = Lcg(7);
        for len in [1usize, 2, 3, 64, 1001, 4096] {
            let block: Vec<u8> =
                (0..len).map(|i| if i % 5 == 0 { (r.next() >> 24) as u8 } else { (i / 7) as u8 }).collect();
            let mut split = miniz_oxide::inflate::decompress_to_vec_zlib(&super::zip_block(&block)).unwrap();
            for i in 1..split.len() {
                split[i] = split[i - 1].wrapping_add(split[i]).wrapping_sub(128);
            }
            let half = len.div_ceil(2);
            let back: Vec<u8> = (0..len).map(|i| if i % 2 == 0 { split[i / 2] } else { split[half + i / 2] }).collect();
            assert_eq!(back, block, "len {len}");
        }
        // A block of noise: deflated it grows, so it is stored as it is.
        let encoding =
            Encoding { compression: Compression::ZIP16, blocks: Blocks::ScanLines, line_order: LineOrder::Increasing };
        let image = Image::from_encoded_channels(
            (40, 16),
            encoding,
            SpecificChannels::rgba(|_: Vec2<usize>| (0.0f32, 0.0f32, 0.0f32, 0.0f32)),
        );
        let headers = image.write().infer_meta_data();
        let (_, index) = exr::block::enumerate_ordered_header_block_indices(&headers).next().unwrap();
        let noise: Vec<u8> = (0..16 * 40 * 16).map(|_| (r.next() >> 24) as u8).collect();
        match super::compress_block(index, noise.clone(), &headers).unwrap().compressed_block {
            CompressedBlock::ScanLine(b) => {
                assert_eq!(b.compressed_pixels_le, noise);
                assert_eq!(b.y_coordinate, 0);
            }
            _ => panic!("a scanline image has scanline blocks"),
        }
    }

    /// A 64-bit LCG (Knuth's MMIX constants), for test data.
    struct Lcg(u64);

    impl Lcg {
        fn next(&mut self) -> u64 {
            self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            self.0
        }
    }
}
