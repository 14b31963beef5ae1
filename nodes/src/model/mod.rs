//! Modeling (PVR chapters 5–7): primitives and the Modeler.

pub mod inst;
pub mod line;
pub mod modeler;
pub mod point;
pub mod primitive;
pub mod pyroclastic_line;
pub mod pyroclastic_point;
pub mod raster;
pub mod splat;
