//! pvr-nodes: every PVR concept as a pvr-graph node type, and the volume math behind
//! them. Modules mirror the book: `geo` (geometry), `field` (voxel buffers), `noise`,
//! `model` (modeler and primitives), `render` (cameras, volumes, lights, occluders,
//! raymarchers, images).

// Colour math loops over channels index several arrays at once; iterators would obscure it.
#![allow(clippy::needless_range_loop)]

pub mod field;
pub mod geo;
pub mod model;
pub mod noise;
pub mod render;
#[doc(hidden)]
pub mod testing;
pub mod util;

use pvr_engine::Registry;

/// Every node type of this crate.
pub fn registry() -> Registry {
    let mut r = Registry::new();
    r.register(geo::particles::ParticlesNode);
    r.register(geo::inline::PolygonsNode);
    r.register(geo::inline::MeshesNode);
    r.register(geo::read_geometry::ReadGeometryNode);
    r.register(geo::read_geometry::MergeGeometryNode);
    r.register(model::pyroclastic_point::PyroclasticPointNode);
    r.register(model::point::PointNode);
    r.register(model::line::LineNode);
    r.register(model::pyroclastic_line::PyroclasticLineNode);
    r.register(model::inst::surface::SurfaceInstancerNode);
    r.register(model::inst::sphere::SphereInstancerNode);
    r.register(model::inst::line::LineInstancerNode);
    r.register(model::modeler::ModelerNode);
    r.register(field::buffer_file::WriteVoxelBufferNode);
    r.register(field::buffer_file::ReadVoxelBufferNode);
    r.register(field::vdb::nodes::ReadVdbNode);
    r.register(field::vdb::nodes::WriteVdbNode);
    r.register(render::voxel_volume::VoxelVolumeNode);
    r.register(render::constant_volume::ConstantVolumeNode);
    r.register(render::composite_volume::CompositeVolumeNode);
    r.register(render::fractal_cloud::FractalCloudNode);
    r.register(render::light::PointLightNode);
    r.register(render::light::SpotLightNode);
    r.register(render::light::DistantLightNode);
    r.register(render::camera_nodes::PerspectiveCameraNode);
    r.register(render::camera_nodes::SphericalCameraNode);
    r.register(render::transmittance_map::TransmittanceMapNode);
    r.register(render::transmittance_map::TransmittanceMapOccluderNode);
    r.register(render::transmittance_map::OtfTransmittanceMapOccluderNode);
    r.register(render::raymarch_occluder::RaymarchOccluderNode);
    r.register(render::voxel_occluder::VoxelOcclusionNode);
    r.register(render::voxel_occluder::VoxelOccluderNode);
    r.register(render::voxel_occluder::OtfVoxelOccluderNode);
    r.register(render::raymarcher::UniformRaymarcherNode);
    r.register(render::adaptive_raymarcher::AdaptiveRaymarcherNode);
    r.register(render::render_node::RenderNode);
    r.register(render::write_image::WriteImageNode);
    r
}
