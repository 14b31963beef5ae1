//! `WriteImage` (PVR `Image::write`): `.exr` gets linear float RGBA with real alpha;
//! `.png` gets 8-bit sRGB-encoded RGB with alpha 1. Rows are flipped because raster
//! y = 0 is the bottom. Files are written to a temporary file and renamed, so a
//! cancelled or failed run never leaves a half-written image.

use std::path::Path;
use std::sync::Arc;

use pvr_engine::{
    CheckCtx, ComputeCtx, Diagnostic, FileRecord, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, Params,
    PortSpec, Value,
};
use pvr_imageio::{encode_exr, encode_png, linear_to_srgb, quantize8};
use rayon::prelude::*;

use super::render_node::Image;

pub struct WriteImageNode;

pub fn encode(img: &Image, path: &Path) -> Result<Vec<u8>, String> {
    // Raster row y is file row height - 1 - y (PVR flips rows on write); read in place.
    let top_down = |x: usize, y: usize| img.rgba[x + (img.height - 1 - y) * img.width];
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_lowercase);
    match ext.as_deref() {
        // Compressed in parallel unless the evaluation was held to one thread (--threads 1).
        Some("exr") => {
            encode_exr(img.width, img.height, top_down, rayon::current_num_threads() > 1).map_err(|e| e.to_string())
        }
        Some("png") => {
            // sRGB-encoded row by row on every core (a powf per channel).
            let mut bytes = vec![0u8; img.width * img.height * 4];
            bytes.par_chunks_mut((img.width * 4).max(1)).enumerate().for_each(|(y, row)| {
                for (x, px) in row.chunks_exact_mut(4).enumerate() {
                    let p = top_down(x, y);
                    px.copy_from_slice(&[
                        quantize8(linear_to_srgb(p[0])),
                        quantize8(linear_to_srgb(p[1])),
                        quantize8(linear_to_srgb(p[2])),
                        255,
                    ]);
                }
            });
            encode_png(img.width, img.height, bytes).map_err(|e| e.to_string())
        }
        _ => Err(format!("{}: the extension must be .exr or .png", path.display())),
    }
}

/// Writes bytes atomically: a temporary file beside the target, then rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir)?;
    let mut tmp = tempfile::NamedTempFile::new_in(dir)?;
    tmp.write_all(bytes)?;
    // Temporary files are private (0600); outputs are for other tools and people too.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        tmp.as_file().set_permissions(std::fs::Permissions::from_mode(0o644))?;
    }
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

impl NodeType for WriteImageNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "WriteImage",
            doc: "Writes an image: .exr linear RGBA, .png sRGB with alpha 1, rows flipped as PVR does.",
            version: 1,
            inputs: vec![PortSpec::one("image", "Image", "the image to write")],
            output: "File",
            params: vec![ParamSpec::required(
                "path",
                ParamKind::OutputPath,
                "output file (.exr or .png), relative to the graph file",
            )],
            disk_cache: true,
            sink: true,
            globals: &[],
        }
    }

    fn check(&self, p: &Params, ctx: &CheckCtx) -> Vec<Diagnostic> {
        let path = p.path("path");
        match path.extension().and_then(|e| e.to_str()).map(str::to_lowercase).as_deref() {
            Some("exr") | Some("png") => vec![],
            _ => {
                vec![ctx.error("path", format!("cannot write '{}': the extension must be .exr or .png", p.str("path")))]
            }
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let img: Arc<Image> = ctx.input("image")?;
        let path = ctx.params.path("path");
        let bytes = encode(&img, &path).map_err(NodeError::msg)?;
        ctx.check_cancel()?;
        ctx.detail(format!("Writing image: {}", path.display()));
        write_atomic(&path, &bytes).map_err(|e| NodeError::msg(format!("cannot write {}: {e}", path.display())))?;
        let abs = std::path::absolute(&path).unwrap_or(path);
        Ok(Arc::new(FileRecord { files: vec![(abs, *blake3::hash(&bytes).as_bytes())] }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(unix)]
    #[test]
    fn outputs_are_world_readable_and_replace_atomically() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub/out.bin");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert_eq!(std::fs::metadata(&p).unwrap().permissions().mode() & 0o777, 0o644);
        assert_eq!(std::fs::read_dir(p.parent().unwrap()).unwrap().count(), 1, "no temporary file is left");
    }

    #[test]
    fn png_is_flipped_srgb_with_opaque_alpha() {
        // Raster row 0 (bottom) is black, row 1 (top) is linear 0.18 with alpha 0.5.
        let img =
            Image { width: 1, height: 2, rgba: vec![[0.0; 4], [0.18, 0.18, 0.18, 0.5]], deep_t: None, deep_l: None };
        let bytes = encode(&img, Path::new("x.png")).unwrap();
        let (_, _, px) = pvr_imageio::decode_png(&bytes).unwrap();
        assert_eq!(&px[0..4], &[118, 118, 118, 255]); // top row first: 0.18 → sRGB 0.4614 → 118
        assert_eq!(&px[4..8], &[0, 0, 0, 255]);
    }

    #[test]
    fn exr_keeps_linear_values_and_alpha() {
        let img = Image { width: 1, height: 2, rgba: vec![[1.0, 2.0, 3.0, 0.5], [0.0; 4]], deep_t: None, deep_l: None };
        let (_, _, px) = pvr_imageio::decode_exr(&encode(&img, Path::new("x.exr")).unwrap()).unwrap();
        assert_eq!(px, vec![[0.0; 4], [1.0, 2.0, 3.0, 0.5]]);
    }
}
