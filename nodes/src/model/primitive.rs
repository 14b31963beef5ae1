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

/// An instantiation primitive (PVR `InstantiationPrim`): it turns its input into a point
/// cloud, which the Modeler rasterizes with a default `Point` into the same buffer.
/// Instances in order, a chunk at a time.
pub type Chunks<'a> = Box<dyn Iterator<Item = Result<Geometry, NodeError>> + 'a>;

pub trait Instancer: Send + Sync {
    fn type_name(&self) -> &'static str;
    fn ws_bounds(&self, geo: &Geometry, dt: f64) -> BBox;
    fn instantiate(&self, geo: &Geometry, ctx: &ComputeCtx) -> Result<Geometry, NodeError>;
    /// The total instance count and the instances in order, in chunks the Modeler splats
    /// one by one (so it never holds them all). One chunk unless an instancer splits.
    fn instantiate_chunks<'a>(
        &'a self,
        geo: &'a Geometry,
        ctx: &'a ComputeCtx,
    ) -> Result<(usize, Chunks<'a>), NodeError> {
        let g = self.instantiate(geo, ctx)?;
        Ok((g.num_points(), Box::new(std::iter::once(Ok(g)))))
    }
    /// PVR's log line, e.g. `Surface processing 6 input meshes`.
    fn describe(&self, geo: &Geometry) -> String;
}

#[derive(Clone)]
pub enum Kind {
    Raster(Arc<dyn Rasterizer>),
    Instancer(Arc<dyn Instancer>),
}

pub struct Primitive {
    pub geometry: Arc<Geometry>,
    pub kind: Kind,
}

impl Primitive {
    pub fn raster(geometry: Arc<Geometry>, r: Arc<dyn Rasterizer>) -> Primitive {
        Primitive { geometry, kind: Kind::Raster(r) }
    }
    pub fn instancer(geometry: Arc<Geometry>, i: Arc<dyn Instancer>) -> Primitive {
        Primitive { geometry, kind: Kind::Instancer(i) }
    }
    pub fn type_name(&self) -> &'static str {
        match &self.kind {
            Kind::Raster(r) => r.type_name(),
            Kind::Instancer(i) => i.type_name(),
        }
    }
    pub fn ws_bounds(&self, dt: f64) -> BBox {
        match &self.kind {
            Kind::Raster(r) => r.ws_bounds(&self.geometry, dt),
            Kind::Instancer(i) => i.ws_bounds(&self.geometry, dt),
        }
    }
}

impl Data for Primitive {
    fn summary(&self) -> String {
        format!("{} on {}", self.type_name(), self.geometry.summary())
    }
    fn size_bytes(&self) -> usize {
        256
    }
}
