//! EXR and PNG encoding and decoding for pvr-graph, kept in its own crate so the heavy
//! codec dependencies compile once. Images are passed top row first.

pub mod compare;
mod exr_blocks;

use std::io::Cursor;

#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    #[error("EXR: {0}")]
    Exr(String),
    #[error("PNG: {0}")]
    Png(String),
}

/// Encodes linear float RGBA as a ZIP-compressed EXR, pixel (x, y) (y = 0 the top row)
/// being `pixel(x, y)`, so that callers need not copy their pixels into that order. With
/// `parallel`, the blocks are compressed on the rayon pool (the bytes are the same
/// either way). Blocks of zeros share one compression (see `exr_blocks`).
pub fn encode_exr(
    width: usize,
    height: usize,
    pixel: impl Fn(usize, usize) -> [f32; 4] + Sync,
    parallel: bool,
) -> Result<Vec<u8>, ImageError> {
    use exr::prelude::*;
    let channels = SpecificChannels::rgba(|Vec2(x, y): Vec2<usize>| {
        let p = pixel(x, y);
        (p[0], p[1], p[2], p[3])
    });
    let encoding =
        Encoding { compression: Compression::ZIP16, blocks: Blocks::ScanLines, line_order: LineOrder::Increasing };
    let image = Image::from_encoded_channels((width, height), encoding, channels);
    let headers = image.write().infer_meta_data();
    let mut bytes = Vec::new();
    exr_blocks::write(Cursor::new(&mut bytes), headers, &image.layer_data, parallel)
        .map_err(|e| ImageError::Exr(e.to_string()))?;
    Ok(bytes)
}

/// Decodes the first RGBA layer of an EXR (top row first).
pub fn decode_exr(bytes: &[u8]) -> Result<(usize, usize, Vec<[f32; 4]>), ImageError> {
    use exr::prelude::*;
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .rgba_channels(
            |size, _| (size.width(), vec![[0.0f32; 4]; size.width() * size.height()]),
            |(w, px): &mut (usize, Vec<[f32; 4]>), pos, (r, g, b, a): (f32, f32, f32, f32)| {
                px[pos.x() + pos.y() * *w] = [r, g, b, a]
            },
        )
        .first_valid_layer()
        .all_attributes()
        .from_buffered(Cursor::new(bytes))
        .map_err(|e| ImageError::Exr(e.to_string()))?;
    let size = image.layer_data.size;
    let (_, px) = image.layer_data.channel_data.pixels;
    Ok((size.width(), size.height(), px))
}

/// Encodes 8-bit RGBA (top row first) as PNG.
pub fn encode_png(width: usize, height: usize, rgba8: Vec<u8>) -> Result<Vec<u8>, ImageError> {
    let img = image::RgbaImage::from_raw(width as u32, height as u32, rgba8)
        .ok_or_else(|| ImageError::Png("pixel count does not match the size".into()))?;
    let mut bytes = Vec::new();
    img.write_to(&mut Cursor::new(&mut bytes), image::ImageFormat::Png).map_err(|e| ImageError::Png(e.to_string()))?;
    Ok(bytes)
}

/// Decodes a PNG to 8-bit RGBA (top row first).
pub fn decode_png(bytes: &[u8]) -> Result<(usize, usize, Vec<u8>), ImageError> {
    let img = image::load_from_memory_with_format(bytes, image::ImageFormat::Png)
        .map_err(|e| ImageError::Png(e.to_string()))?;
    let rgba = img.to_rgba8();
    Ok((rgba.width() as usize, rgba.height() as usize, rgba.into_raw()))
}

/// OpenImageIO's `linear_to_sRGB`, in float.
#[inline]
pub fn linear_to_srgb(x: f32) -> f32 {
    if x <= 0.0031308 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    }
}

/// Float to 8 bits as OpenImageIO converts: clamp, scale by 255, round.
#[inline]
pub fn quantize8(x: f32) -> u8 {
    (x.clamp(0.0, 1.0) * 255.0 + 0.5) as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exr_round_trips() {
        let px: Vec<[f32; 4]> = (0..12).map(|i| [i as f32, 0.5, -1.0, 0.25]).collect();
        let b = encode_exr(4, 3, |x, y| px[x + 4 * y], false).unwrap();
        let (w, h, back) = decode_exr(&b).unwrap();
        assert_eq!((w, h), (4, 3));
        assert_eq!(back, px);
    }

    /// Parallel compression writes the same file, block for block (7 blocks of 16 rows).
    #[test]
    fn parallel_exr_has_the_same_bytes() {
        let (w, h) = (64, 100);
        let px: Vec<[f32; 4]> = (0..w * h).map(|i| [(i % 97) as f32 * 0.1, (i / w) as f32, 0.5, 1.0]).collect();
        let at = |x: usize, y: usize| px[x + w * y];
        assert_eq!(encode_exr(w, h, at, true).unwrap(), encode_exr(w, h, at, false).unwrap());
    }

    #[test]
    fn png_round_trips() {
        let px: Vec<u8> = (0..24).map(|i| (i * 10) as u8).collect();
        let b = encode_png(3, 2, px.clone()).unwrap();
        assert_eq!(decode_png(&b).unwrap(), (3, 2, px));
    }

    #[test]
    fn srgb_curve_matches_oiio() {
        assert_eq!(linear_to_srgb(0.0), 0.0);
        assert!((linear_to_srgb(1.0) - 1.0).abs() < 1e-6);
        assert!((linear_to_srgb(0.18) - 0.461_356).abs() < 1e-5);
        assert_eq!(quantize8(0.5), 128);
        assert_eq!(quantize8(2.0), 255);
    }
}
