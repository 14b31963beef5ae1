//! Rendering (PVR chapters 9–15): cameras, volumes, phase functions, lights,
//! occluders, raymarchers, images.

pub mod adaptive_raymarcher;
pub mod camera;
pub mod camera_nodes;
pub mod composite_volume;
pub mod constant_volume;
pub mod deep_curves;
pub mod deep_image;
pub mod fractal_cloud;
pub mod intervals;
pub mod light;
mod light_images;
pub mod lum_sink;
pub mod march_steps;
pub mod otf_tiles;
pub mod phase;
pub mod raymarch_occluder;
pub mod raymarcher;
pub mod render_node;
pub mod transform;
pub mod transmittance_map;
pub mod volume;
pub mod voxel_intersect;
pub mod voxel_march;
pub mod voxel_occluder;
pub mod voxel_ray;
pub mod voxel_volume;
pub mod write_image;
