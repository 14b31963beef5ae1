//! Field mappings (PVR 3.4; Field3D `MatrixFieldMapping`). Voxel space is continuous:
//! voxel i covers [i, i+1) and its centre is i + 0.5. Local space is [0, 1]³ over the
//! buffer; world space is where primitives live.

use glam::{DMat4, DVec3};

use crate::util::bbox::BBox;

/// A uniform mapping: `localToWorld` is an affine matrix (the Modeler's
/// `scale(size) · translate(min)`, so local [0,1]³ is the bounding box).
#[derive(Clone, Debug, PartialEq)]
pub struct Mapping {
    pub local_to_world: DMat4,
    pub world_to_local: DMat4,
    pub res: [usize; 3],
    ws_voxel_size: DVec3,
}

impl Mapping {
    pub fn uniform(local_to_world: DMat4, res: [usize; 3]) -> Mapping {
        let mut m =
            Mapping { local_to_world, world_to_local: local_to_world.inverse(), res, ws_voxel_size: DVec3::ZERO };
        let o = m.voxel_to_world(DVec3::ZERO);
        m.ws_voxel_size = DVec3::new(
            (m.voxel_to_world(DVec3::X) - o).length(),
            (m.voxel_to_world(DVec3::Y) - o).length(),
            (m.voxel_to_world(DVec3::Z) - o).length(),
        );
        m
    }

    /// The Modeler's uniform mapping over a world-space box (PVR 6.2.2).
    pub fn from_bounds(b: &BBox, res: [usize; 3]) -> Mapping {
        let ltw = DMat4::from_translation(b.min) * DMat4::from_scale(b.size());
        Mapping::uniform(ltw, res)
    }

    fn res_f(&self) -> DVec3 {
        DVec3::new(self.res[0] as f64, self.res[1] as f64, self.res[2] as f64)
    }

    #[inline]
    pub fn voxel_to_local(&self, vs: DVec3) -> DVec3 {
        vs / self.res_f()
    }
    #[inline]
    pub fn local_to_voxel(&self, ls: DVec3) -> DVec3 {
        ls * self.res_f()
    }
    #[inline]
    pub fn world_to_local(&self, ws: DVec3) -> DVec3 {
        self.world_to_local.transform_point3(ws)
    }
    #[inline]
    pub fn local_to_world(&self, ls: DVec3) -> DVec3 {
        self.local_to_world.transform_point3(ls)
    }
    #[inline]
    pub fn world_to_voxel(&self, ws: DVec3) -> DVec3 {
        self.local_to_voxel(self.world_to_local(ws))
    }
    #[inline]
    pub fn voxel_to_world(&self, vs: DVec3) -> DVec3 {
        self.local_to_world(self.voxel_to_local(vs))
    }
    /// World-space size of one voxel along each axis (constant for uniform mappings).
    #[inline]
    pub fn ws_voxel_size(&self) -> DVec3 {
        self.ws_voxel_size
    }

    /// Voxel-space bounds of a world-space sphere (PVR `vsSphereBounds`).
    pub fn vs_sphere_bounds(&self, center: DVec3, radius: f64) -> BBox {
        let ws = BBox { min: center - DVec3::splat(radius), max: center + DVec3::splat(radius) };
        let mut vs = BBox::EMPTY;
        for c in ws.corners() {
            vs.extend(self.world_to_voxel(c));
        }
        vs
    }

    /// World-space bounding box of the buffer.
    pub fn ws_bounds(&self) -> BBox {
        let mut b = BBox::EMPTY;
        for c in (BBox { min: DVec3::ZERO, max: DVec3::ONE }).corners() {
            b.extend(self.local_to_world(c));
        }
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn voxel_centres_are_at_half_integers() {
        let b = BBox { min: DVec3::splat(-1.0), max: DVec3::splat(1.0) };
        let m = Mapping::from_bounds(&b, [4, 4, 4]);
        assert_eq!(m.voxel_to_world(DVec3::splat(0.5)), DVec3::splat(-0.75));
        assert_eq!(m.world_to_voxel(DVec3::ZERO), DVec3::splat(2.0));
        assert_eq!(m.ws_voxel_size(), DVec3::splat(0.5));
    }

    #[test]
    fn world_voxel_round_trip() {
        let b = BBox { min: DVec3::new(-2.0, 0.5, 3.0), max: DVec3::new(1.0, 4.0, 3.7) };
        let m = Mapping::from_bounds(&b, [30, 17, 9]);
        for p in [DVec3::new(0.1, 1.2, 3.3), DVec3::new(-1.9, 3.9, 3.69)] {
            let q = m.voxel_to_world(m.world_to_voxel(p));
            assert!((q - p).length() <= 1e-9 * p.length());
        }
    }
}
