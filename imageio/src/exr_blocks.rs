//! EXR scanline blocks written through exr's block API, so that a block of zeros is
//! compressed once per size, not once per block.
//!
//! exr's ZIP (miniz at level 4) deflates zeros at about 170 MB/s: a 512×389 RGBA float
//! image of nothing takes 19 ms, as long as one full of smoke. Renders are mostly empty
//! space, and a block's compressed bytes depend on its bytes and size alone, so every
//! zero block of a size gets the first one's bytes. Everything else is exr's own: the
//! headers, each block's extraction and compression, the chunk order and the offset
//! table, so the file is byte for byte the one `Image::write` gives.

use exr::block::chunk::{Chunk, CompressedBlock};
use exr::block::{BlockIndex, UncompressedBlock};
use exr::image::write::layers::{LayersWriter, WritableLayers};
use exr::meta::header::Header;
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
            UncompressedBlock { index, data }.compress_to_chunk(&meta.headers).map(Some)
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
        let chunk = UncompressedBlock { index, data: vec![0; bytes] }.compress_to_chunk(headers)?;
        self.made.push((index, chunk.clone()));
        Ok(chunk)
    }
}

/// Whether `bytes` are all zero (-0.0 is not): words OR-ed together, which vectorises.
fn all_zero(bytes: &[u8]) -> bool {
    let (words, tail) = bytes.as_chunks::<8>();
    tail.iter().all(|&b| b == 0) && words.iter().fold(0, |a, w| a | u64::from_ne_bytes(*w)) == 0
}

#[cfg(test)]
mod tests {
    use exr::prelude::*;

    /// Blocks of zeros (full and the last, shorter one), a block of -0.0 and blocks of
    /// content: the same file as exr's own writer gives, serial and parallel.
    #[test]
    fn the_file_is_exrs_own_byte_for_byte() {
        let (w, h) = (40, 16 * 5 + 7);
        let px = |x: usize, y: usize| -> (f32, f32, f32, f32) {
            match y / 16 {
                1 => (x as f32 * 0.25, y as f32, 0.5, 1.0),
                3 => (-0.0, 0.0, 0.0, 0.0),
                4 if x == 7 => (0.0, 0.0, 1e-30, 0.0),
                _ => (0.0, 0.0, 0.0, 0.0),
            }
        };
        let encoding =
            Encoding { compression: Compression::ZIP16, blocks: Blocks::ScanLines, line_order: LineOrder::Increasing };
        let image =
            Image::from_encoded_channels((w, h), encoding, SpecificChannels::rgba(|Vec2(x, y): Vec2<usize>| px(x, y)));
        let mut exrs_own = Vec::new();
        image.write().non_parallel().to_buffered(std::io::Cursor::new(&mut exrs_own)).unwrap();
        for parallel in [false, true] {
            let mut ours = Vec::new();
            super::write(std::io::Cursor::new(&mut ours), image.write().infer_meta_data(), &image.layer_data, parallel)
                .unwrap();
            assert!(ours == exrs_own, "parallel: {parallel}");
        }
        let mut zeros = super::ZeroBlocks::default();
        let headers = image.write().infer_meta_data();
        for (_, index) in exr::block::enumerate_ordered_header_block_indices(&headers) {
            zeros.chunk(index, &headers).unwrap();
        }
        assert_eq!(zeros.made.len(), 2, "one zero block compressed per size");
    }
}
