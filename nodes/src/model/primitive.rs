//! The Primitive value: a volume primitive bound to its input geometry (PVR
//! `ModelerInput`), ready for the Modeler.

use std::sync::Arc;

use pvr_engine::{ComputeCtx, Data, NodeError};

use crate::field::VoxelBuffer;
use crate::geo::Geometry;
use crate::util::bbox::BBox;

/// A rasterization primitive (PVR `RasterizationPrim`).
pub trait Rasterizer: Send + Sync {
    fn type_name(&self) -> &'static str;
    /// World-space bounds of everything the primitive writes, given the motion-blur dt.
    fn ws_bounds(&self, geo: &Geometry, dt: f64) -> BBox;
    /// Writes (adds) the primitive into the buffer.
    fn rasterize(&self, geo: &Geometry, buf: &mut VoxelBuffer, dt: f64, ctx: &ComputeCtx) -> Result<(), NodeError>;
    /// PVR's log line, e.g. `Pyroclastic point primitive processing 1 input points`.
    fn describe(&self, geo: &Geometry) -> String;
}

pub struct Primitive {
    pub geometry: Arc<Geometry>,
    pub raster: Arc<dyn Rasterizer>,
}

impl Data for Primitive {
    fn summary(&self) -> String {
        format!("{} on {} points", self.raster.type_name(), self.geometry.num_points())
    }
    fn size_bytes(&self) -> usize {
        256
    }
}
