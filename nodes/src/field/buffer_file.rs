//! `WriteVoxelBuffer` / `ReadVoxelBuffer`: pvr-graph's own voxel buffer file, the same
//! encoding the disk cache uses, behind a versioned, checksummed header.
//!
//! ```text
//! magic "PVRGVOXB" | version u32 | payload length u64 | payload | blake3(payload) [32]
//! ```

use std::path::Path;
use std::sync::Arc;

use pvr_engine::{
    ComputeCtx, Data, Decoder, Encoder, FileRecord, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, PortSpec,
    Value,
};

use super::buffer::VoxelBuffer;
use crate::render::write_image::write_atomic;

const MAGIC: &[u8; 8] = b"PVRGVOXB";
const VERSION: u32 = 1;

pub fn encode_file(buf: &VoxelBuffer) -> Vec<u8> {
    let mut enc = Encoder::standalone();
    buf.encode_into(&mut enc);
    let payload = enc.into_bytes();
    let mut out = Vec::with_capacity(payload.len() + 52);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&payload);
    out.extend_from_slice(blake3::hash(&payload).as_bytes());
    out
}

pub fn decode_file(bytes: &[u8], path: &Path) -> Result<VoxelBuffer, String> {
    let bad = |m: &str| format!("{} is not a valid voxel buffer file: {m}", path.display());
    if bytes.len() < 8 || &bytes[..8] != MAGIC {
        return Err(bad("bad magic"));
    }
    if bytes.len() < 52 {
        return Err(bad("truncated header"));
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().map_err(|_| bad("header"))?);
    if version != VERSION {
        return Err(bad(&format!("version {version}, this build reads {VERSION}")));
    }
    let len = u64::from_le_bytes(bytes[12..20].try_into().map_err(|_| bad("header"))?) as usize;
    if len.checked_add(52) != Some(bytes.len()) {
        return Err(bad(&format!("truncated: {} bytes, header says {}", bytes.len(), len.saturating_add(52))));
    }
    let payload = &bytes[20..20 + len];
    if blake3::hash(payload).as_bytes() != &bytes[20 + len..] {
        return Err(bad("checksum mismatch"));
    }
    // The payload starts at offset 20; copy it to an aligned buffer for the bulk read.
    let aligned = payload.to_vec();
    let mut dec = Decoder::new(&aligned, vec![]);
    let buf = VoxelBuffer::decode_from(&mut dec).map_err(|m| bad(&m))?;
    dec.finish().map_err(|m| bad(&m))?;
    Ok(buf)
}

pub struct WriteVoxelBufferNode;

impl NodeType for WriteVoxelBufferNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "WriteVoxelBuffer",
            doc: "Writes a voxel buffer with its mapping to pvr-graph's checksummed buffer file.",
            version: 1,
            inputs: vec![PortSpec::one("buffer", "VoxelBuffer", "the buffer to write")],
            output: "File",
            params: vec![ParamSpec::required("path", ParamKind::OutputPath, "output file, relative to the graph file")],
            disk_cache: true,
            sink: true,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let buf: Arc<VoxelBuffer> = ctx.input("buffer")?;
        let path = ctx.params.path("path");
        ctx.detail(format!("Writing voxel buffer: {}", path.display()));
        let bytes = encode_file(&buf);
        write_atomic(&path, &bytes).map_err(|e| NodeError::msg(format!("cannot write {}: {e}", path.display())))?;
        let abs = std::path::absolute(&path).unwrap_or(path);
        Ok(Arc::new(FileRecord { files: vec![(abs, *blake3::hash(&bytes).as_bytes())] }))
    }
}

pub struct ReadVoxelBufferNode;

impl NodeType for ReadVoxelBufferNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "ReadVoxelBuffer",
            doc: "Reads a voxel buffer file written by WriteVoxelBuffer (keyed by the file's bytes).",
            version: 1,
            inputs: vec![],
            output: "VoxelBuffer",
            params: vec![ParamSpec::required("path", ParamKind::InputPath, "buffer file, relative to the graph file")],
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let path = ctx.params.path("path");
        ctx.detail(format!("Loading voxel buffer: {}", path.display()));
        let bytes = std::fs::read(&path).map_err(|e| NodeError::msg(format!("cannot read {}: {e}", path.display())))?;
        Ok(Arc::new(decode_file(&bytes, &path).map_err(NodeError::msg)?) as Arc<dyn Data>)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Mapping;
    use crate::util::bbox::BBox;
    use glam::DVec3;

    fn buffer() -> VoxelBuffer {
        let mut b = VoxelBuffer::dense(Mapping::from_bounds(
            &BBox { min: DVec3::splat(-1.0), max: DVec3::new(1.0, 2.0, 3.0) },
            [5, 6, 7],
        ));
        crate::field::buffer::fill(&mut b, |i| [i as f32 * 0.25, 1.0, 2.0]);
        b
    }

    #[test]
    fn buffer_file_round_trips_with_its_mapping() {
        let b = buffer();
        assert_eq!(decode_file(&encode_file(&b), Path::new("x")).unwrap(), b);
    }

    #[test]
    fn corrupt_or_truncated_files_are_refused() {
        let bytes = encode_file(&buffer());
        let e = decode_file(&bytes[..bytes.len() - 1], Path::new("b.pvrvox")).unwrap_err();
        assert!(e.contains("b.pvrvox") && e.contains("truncated"), "{e}");
        let mut flipped = bytes.clone();
        flipped[100] ^= 4;
        assert!(decode_file(&flipped, Path::new("b")).unwrap_err().contains("checksum mismatch"));
        assert!(decode_file(b"not a buffer at all, certainly not one that is long", Path::new("b"))
            .unwrap_err()
            .contains("bad magic"));
    }
}
