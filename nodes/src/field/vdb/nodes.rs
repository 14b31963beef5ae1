//! `ReadVDB` and `WriteVDB` nodes.
//!
//! ReadVDB
//!
//! | param | type | default | meaning |
//! |---|---|---|---|
//! | `path` | path | — | .vdb file (keyed by its bytes) |
//! | `grid` | string | `density` | grid name |
//! | `scale` | float | 1 | multiplies every value (a density scale) |
//! | `structure` | auto\|dense\|sparse | auto | auto: as written by pvr-graph, else sparse |
//! | `block_size` | 8\|16\|32 | 8 | sparse block edge (8: one block per VDB leaf) |
//!
//! WriteVDB
//!
//! | param | type | default | meaning |
//! |---|---|---|---|
//! | `path` | path | — | .vdb file to write |
//! | `grid` | string | `density` | grid name |
//! | `type` | auto\|float\|vec3 | auto | FloatGrid (first channel) or Vec3SGrid; auto: float when every voxel is grey |

use std::path::Path;
use std::sync::Arc;

use pvr_engine::{
    CheckCtx, ComputeCtx, Data, Diagnostic, FileRecord, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, Params,
    PortSpec, Value,
};
use serde_json::json;

use super::convert::{buffer_to_grid, grid_to_buffer, GridKind, ReadOptions, Structure};
use super::{read, write};
use crate::field::VoxelBuffer;
use crate::render::write_image::write_atomic;

/// Reads grid `name` of a .vdb file's bytes into a buffer (the whole pipeline the node
/// and the fuzz target run); errors name the file.
pub fn read_vdb(bytes: &[u8], path: &Path, name: &str, opts: &ReadOptions) -> Result<(VoxelBuffer, String), String> {
    let at = |e: String| format!("{}: {e}", path.display());
    let file = read::open(bytes).map_err(|e| at(e.to_string()))?;
    let grid = file.read_grid(name).map_err(|e| at(e.to_string()))?;
    let (buf, report) = grid_to_buffer(&grid, opts).map_err(at)?;
    let (major, minor) = file.library;
    Ok((buf, format!("{report}; file format {}, written by OpenVDB {major}.{minor}", file.version)))
}

pub struct ReadVdbNode;

impl NodeType for ReadVdbNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "ReadVDB",
            doc: "Reads a float or vec3 grid of an OpenVDB file into a voxel buffer with the grid's transform.",
            version: 1,
            inputs: vec![],
            output: "VoxelBuffer",
            params: vec![
                ParamSpec::required("path", ParamKind::InputPath, ".vdb file, relative to the graph file"),
                ParamSpec::new("grid", ParamKind::Str, json!("density"), "grid name"),
                ParamSpec::new(
                    "scale",
                    ParamKind::Float { min: f64::NEG_INFINITY, max: f64::INFINITY },
                    json!(1.0),
                    "multiplies every value",
                ),
                ParamSpec::new(
                    "structure",
                    ParamKind::Enum(&["auto", "dense", "sparse"]),
                    json!("auto"),
                    "auto: as written by pvr-graph, else sparse",
                ),
                ParamSpec::new(
                    "block_size",
                    ParamKind::Int { min: 8, max: 32 },
                    json!(8),
                    "sparse block edge: 8, 16 or 32 voxels",
                ),
            ],
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }

    fn check(&self, p: &Params, ctx: &CheckCtx) -> Vec<Diagnostic> {
        crate::field::buffer::check_block_size(p, ctx).into_iter().collect()
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let path = ctx.params.path("path");
        ctx.detail(format!("Loading OpenVDB file: {}", path.display()));
        let bytes = std::fs::read(&path).map_err(|e| NodeError::msg(format!("cannot read {}: {e}", path.display())))?;
        let structure = match ctx.params.str("structure") {
            "dense" => Structure::Dense,
            "sparse" => Structure::Sparse,
            _ => Structure::Auto,
        };
        let opts = ReadOptions {
            structure,
            block_size: ctx.params.i64("block_size") as usize,
            scale: ctx.params.f32("scale"),
            memory_limit: ctx.memory_limit,
        };
        let (buf, report) = read_vdb(&bytes, &path, ctx.params.str("grid"), &opts).map_err(NodeError::msg)?;
        ctx.detail(report);
        Ok(Arc::new(buf) as Arc<dyn Data>)
    }
}

pub struct WriteVdbNode;

impl NodeType for WriteVdbNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "WriteVDB",
            doc: "Writes a uniform voxel buffer as an OpenVDB fog volume (FloatGrid or Vec3SGrid).",
            version: 1,
            inputs: vec![PortSpec::one("buffer", "VoxelBuffer", "the buffer to write")],
            output: "File",
            params: vec![
                ParamSpec::required("path", ParamKind::OutputPath, ".vdb file, relative to the graph file"),
                ParamSpec::new("grid", ParamKind::Str, json!("density"), "grid name"),
                ParamSpec::new(
                    "type",
                    ParamKind::Enum(&["auto", "float", "vec3"]),
                    json!("auto"),
                    "float (first channel), vec3, or auto: float when every voxel is grey",
                ),
            ],
            disk_cache: true,
            sink: true,
            globals: &[],
        }
    }

    fn check(&self, p: &Params, ctx: &CheckCtx) -> Vec<Diagnostic> {
        if p.str("grid").is_empty() {
            return vec![ctx.error("grid", "grid name is empty")];
        }
        vec![]
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let buf: Arc<VoxelBuffer> = ctx.input("buffer")?;
        let path = ctx.params.path("path");
        let kind = match ctx.params.str("type") {
            "float" => GridKind::Float,
            "vec3" => GridKind::Vec3,
            _ => GridKind::auto(&buf),
        };
        let grid = buffer_to_grid(&buf, ctx.params.str("grid"), kind).map_err(NodeError::msg)?;
        ctx.detail(format!(
            "Writing OpenVDB {} grid '{}' ({} active voxels, {} leaves): {}",
            grid.value_type.name(),
            grid.name,
            grid.active_voxel_count(),
            grid.leaves.len(),
            path.display()
        ));
        let bytes = write::write_file(&[grid]);
        write_atomic(&path, &bytes).map_err(|e| NodeError::msg(format!("cannot write {}: {e}", path.display())))?;
        let abs = std::path::absolute(&path).unwrap_or(path);
        Ok(Arc::new(FileRecord { files: vec![(abs, *blake3::hash(&bytes).as_bytes())] }))
    }
}
