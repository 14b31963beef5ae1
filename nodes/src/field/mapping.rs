//! Field mappings (PVR 3.4, 5.2; Field3D `MatrixFieldMapping`, `FrustumFieldMapping`).
//! Voxel space is continuous: voxel i covers [i, i+1) and its centre is i + 0.5. Local
//! space is [0, 1]³ over the buffer; world space is where primitives live.
//!
//! * Uniform: `localToWorld` is an affine matrix (the Modeler's `scale(size) ·
//!   translate(min)`, so local [0,1]³ is the bounding box).
//! * Frustum: local x, y are the camera's NDC and local z its projective screen depth
//!   `f/(f-n)·(1 - n/z)` (Field3D's PerspectiveDistribution) between near and far planes
//!   fitted to the bounds. One local→world matrix per camera time sample; at a shutter
//!   time the matrices are lerped element-wise and inverted, so a moving camera gives a
//!   moving buffer. Voxel size depends on depth only, measured at the centre column.

use glam::{DMat4, DVec3};
use pvr_engine::{Decoder, Encoder};

use crate::util::bbox::BBox;

#[derive(Clone, Debug, PartialEq)]
pub enum Kind {
    Uniform {
        local_to_world: DMat4,
        world_to_local: DMat4,
    },
    Frustum {
        /// Local-perspective → world, one per time sample (t = i / (n - 1)).
        lps_to_ws: Vec<DMat4>,
        ws_to_lps: Vec<DMat4>,
        /// Camera → world per time sample (kept for completeness and encoding).
        cs_to_ws: Vec<DMat4>,
        near: f64,
        far: f64,
        /// Whether the samples differ (a moving camera).
        moving: bool,
    },
}

#[derive(Clone, Debug, PartialEq)]
pub struct Mapping {
    pub res: [usize; 3],
    pub kind: Kind,
    /// World-space voxel size: one entry for uniform mappings, one per z slice for
    /// frustum mappings.
    ws_voxel_size: Vec<DVec3>,
}

fn lerp_matrix(m: &[DMat4], t: f64) -> DMat4 {
    if m.len() == 1 {
        return m[0];
    }
    let pos = (t.clamp(0.0, 1.0) * (m.len() - 1) as f64).min((m.len() - 1) as f64);
    let i = (pos.floor() as usize).min(m.len() - 2);
    let f = pos - i as f64;
    let (a, b) = (m[i].to_cols_array(), m[i + 1].to_cols_array());
    let mut out = [0.0; 16];
    for k in 0..16 {
        out[k] = a[k] * (1.0 - f) + b[k] * f;
    }
    DMat4::from_cols_array(&out)
}

/// Local perspective space → screen space: x, y ↦ 2x - 1, 2y - 1 (scale, then translate).
fn lps_to_ss() -> DMat4 {
    DMat4::from_translation(DVec3::new(-1.0, -1.0, 0.0)) * DMat4::from_scale(DVec3::new(2.0, 2.0, 1.0))
}

impl Mapping {
    pub fn uniform(local_to_world: DMat4, res: [usize; 3]) -> Mapping {
        let kind = Kind::Uniform { local_to_world, world_to_local: local_to_world.inverse() };
        Mapping { res, kind, ws_voxel_size: vec![] }.with_res(res)
    }

    /// The Modeler's uniform mapping over a world-space box (PVR 6.2.2).
    pub fn from_bounds(b: &BBox, res: [usize; 3]) -> Mapping {
        Mapping::uniform(DMat4::from_translation(b.min) * DMat4::from_scale(b.size()), res)
    }

    /// A frustum mapping from per-time-sample screen→world and camera→world matrices
    /// (Field3D `FrustumFieldMapping::setTransforms`).
    pub fn frustum(ss_to_ws: &[DMat4], cs_to_ws: &[DMat4], near: f64, far: f64, res: [usize; 3]) -> Mapping {
        let lps_to_ws: Vec<DMat4> = ss_to_ws.iter().map(|m| *m * lps_to_ss()).collect();
        let ws_to_lps = lps_to_ws.iter().map(|m| m.inverse()).collect();
        let moving = lps_to_ws.windows(2).any(|w| w[0] != w[1]);
        let kind = Kind::Frustum { lps_to_ws, ws_to_lps, cs_to_ws: cs_to_ws.to_vec(), near, far, moving };
        Mapping { res, kind, ws_voxel_size: vec![] }.with_res(res)
    }

    /// The same mapping over another resolution (voxel sizes recomputed).
    pub fn with_res(mut self, res: [usize; 3]) -> Mapping {
        self.res = res;
        self.ws_voxel_size = match &self.kind {
            Kind::Uniform { .. } => {
                let o = self.voxel_to_world(DVec3::ZERO);
                vec![DVec3::new(
                    (self.voxel_to_world(DVec3::X) - o).length(),
                    (self.voxel_to_world(DVec3::Y) - o).length(),
                    (self.voxel_to_world(DVec3::Z) - o).length(),
                )]
            }
            Kind::Frustum { .. } => (0..res[2])
                .map(|k| {
                    // Field3D computeVoxelSize: neighbours of the centre column's voxel k.
                    let c = DVec3::new((res[0] / 2) as f64 + 0.5, (res[1] / 2) as f64 + 0.5, k as f64 + 0.5);
                    let p = self.voxel_to_world(c);
                    DVec3::new(
                        (self.voxel_to_world(c + DVec3::X) - p).length(),
                        (self.voxel_to_world(c + DVec3::Y) - p).length(),
                        (self.voxel_to_world(c + DVec3::Z) - p).length(),
                    )
                })
                .collect(),
        };
        self
    }

    pub fn is_frustum(&self) -> bool {
        matches!(self.kind, Kind::Frustum { .. })
    }

    /// The resolution as floats (through i64: the same values, sizes being far below
    /// 2^63, in one instruction each where usize → f64 takes several).
    #[inline]
    pub fn res_f(&self) -> DVec3 {
        DVec3::new(self.res[0] as i64 as f64, self.res[1] as i64 as f64, self.res[2] as i64 as f64)
    }

    #[inline]
    pub fn voxel_to_local(&self, vs: DVec3) -> DVec3 {
        vs / self.res_f()
    }
    #[inline]
    pub fn local_to_voxel(&self, ls: DVec3) -> DVec3 {
        ls * self.res_f()
    }

    /// World → local at shutter time 0.
    #[inline]
    pub fn world_to_local(&self, ws: DVec3) -> DVec3 {
        match &self.kind {
            Kind::Uniform { world_to_local, .. } => world_to_local.transform_point3(ws),
            Kind::Frustum { ws_to_lps, .. } => ws_to_lps[0].project_point3(ws),
        }
    }

    /// The world → local matrix at a shutter time, as `world_to_local_at` applies it
    /// (projectively for frustum mappings).
    pub fn world_to_local_matrix_at(&self, time: f64) -> DMat4 {
        match &self.kind {
            Kind::Uniform { world_to_local, .. } => *world_to_local,
            Kind::Frustum { lps_to_ws, moving: true, .. } => lerp_matrix(lps_to_ws, time).inverse(),
            Kind::Frustum { ws_to_lps, .. } => ws_to_lps[0],
        }
    }

    /// Whether the buffer moves over the shutter (a frustum buffer of a moving camera).
    pub fn moves(&self) -> bool {
        matches!(self.kind, Kind::Frustum { moving: true, .. })
    }

    /// World → local at a shutter time (frustum buffers move with their camera).
    #[inline]
    pub fn world_to_local_at(&self, ws: DVec3, time: f64) -> DVec3 {
        match &self.kind {
            Kind::Frustum { lps_to_ws, moving: true, .. } => lerp_matrix(lps_to_ws, time).inverse().project_point3(ws),
            _ => self.world_to_local(ws),
        }
    }

    #[inline]
    pub fn local_to_world(&self, ls: DVec3) -> DVec3 {
        match &self.kind {
            Kind::Uniform { local_to_world, .. } => local_to_world.transform_point3(ls),
            Kind::Frustum { lps_to_ws, .. } => lps_to_ws[0].project_point3(ls),
        }
    }

    /// `local_to_world` at (x, `ls_y`, `ls_z`) for each x of `ls_xs`, appended to `out`,
    /// bit for bit: the products with y and z, the same along the row, found once, and
    /// the sums in the matrix product's order.
    pub fn local_to_world_row(&self, ls_xs: &[f64], ls_y: f64, ls_z: f64, out: &mut Vec<DVec3>) {
        let (m, perspective) = match &self.kind {
            Kind::Uniform { local_to_world, .. } => (local_to_world, false),
            Kind::Frustum { lps_to_ws, .. } => (&lps_to_ws[0], true),
        };
        let (y, z, w) = (m.y_axis * ls_y, m.z_axis * ls_z, m.w_axis);
        // DMat4's product: ((x_axis·x + y_axis·y) + z_axis·z) + w_axis, each sum with the
        // new term first, as glam adds it.
        let h = |ls_x: f64| w + (z + (y + m.x_axis * ls_x));
        if perspective {
            // `project_point3`: the divide by w.
            out.extend(ls_xs.iter().map(|&ls_x| {
                let h = h(ls_x);
                DVec3::new(h.x / h.w, h.y / h.w, h.z / h.w)
            }));
        } else {
            out.extend(ls_xs.iter().map(|&ls_x| h(ls_x).truncate()));
        }
    }

    /// A frustum mapping's local-perspective → world matrix at `time` (a still
    /// camera's samples interpolated as a moving one's are); None for uniform mappings.
    pub fn lps_to_ws_at(&self, time: f64) -> Option<DMat4> {
        match &self.kind {
            Kind::Frustum { lps_to_ws, .. } => Some(lerp_matrix(lps_to_ws, time)),
            Kind::Uniform { .. } => None,
        }
    }

    #[inline]
    pub fn world_to_voxel(&self, ws: DVec3) -> DVec3 {
        self.local_to_voxel(self.world_to_local(ws))
    }
    #[inline]
    pub fn world_to_voxel_at(&self, ws: DVec3, time: f64) -> DVec3 {
        self.local_to_voxel(self.world_to_local_at(ws, time))
    }
    #[inline]
    pub fn voxel_to_world(&self, vs: DVec3) -> DVec3 {
        self.local_to_world(self.voxel_to_local(vs))
    }

    /// World-space size of voxel slice k (constant for uniform mappings).
    #[inline]
    pub fn ws_voxel_size(&self, k: usize) -> DVec3 {
        match self.ws_voxel_size.len() {
            0 => DVec3::ZERO,
            1 => self.ws_voxel_size[0],
            n => self.ws_voxel_size[k.min(n - 1)],
        }
    }

    /// Direction (vector) world → local for uniform mappings.
    pub fn world_to_local_dir(&self, d: DVec3) -> DVec3 {
        match &self.kind {
            Kind::Uniform { world_to_local, .. } => world_to_local.transform_vector3(d),
            Kind::Frustum { .. } => d,
        }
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

    /// World-space edge lengths between opposite face centres (PVR
    /// `computeBufferEdgeLengths`).
    pub fn edge_lengths(&self) -> DVec3 {
        let h = DVec3::splat(0.5);
        let edge = |a: DVec3, b: DVec3| (self.local_to_world(b) - self.local_to_world(a)).length();
        DVec3::new(
            edge(DVec3::new(0.0, h.y, h.z), DVec3::new(1.0, h.y, h.z)),
            edge(DVec3::new(h.x, 0.0, h.z), DVec3::new(h.x, 1.0, h.z)),
            edge(DVec3::new(h.x, h.y, 0.0), DVec3::new(h.x, h.y, 1.0)),
        )
    }

    pub fn describe(&self) -> &'static str {
        match self.kind {
            Kind::Uniform { .. } => "uniform",
            Kind::Frustum { .. } => "frustum",
        }
    }

    pub fn encode_into(&self, enc: &mut Encoder) {
        for r in self.res {
            enc.u64(r as u64);
        }
        match &self.kind {
            Kind::Uniform { local_to_world, .. } => {
                enc.u8(0);
                enc.f64s(&local_to_world.to_cols_array());
            }
            Kind::Frustum { lps_to_ws, cs_to_ws, near, far, .. } => {
                enc.u8(1);
                enc.f64s(&[*near, *far]);
                enc.u32(lps_to_ws.len() as u32);
                for (a, b) in lps_to_ws.iter().zip(cs_to_ws) {
                    enc.f64s(&a.to_cols_array());
                    enc.f64s(&b.to_cols_array());
                }
            }
        }
    }

    pub fn decode_from(dec: &mut Decoder) -> Result<Mapping, String> {
        let mut res = [0usize; 3];
        for r in res.iter_mut() {
            *r = dec.u64()? as usize;
        }
        if res.contains(&0) {
            return Err("zero resolution".into());
        }
        match dec.u8()? {
            0 => Ok(Mapping::uniform(DMat4::from_cols_array(&dec.f64s::<16>()?), res)),
            1 => {
                let [near, far] = dec.f64s::<2>()?;
                let n = dec.u32()? as usize;
                if n == 0 || n > 64 {
                    return Err(format!("bad frustum sample count {n}"));
                }
                let (mut lps, mut cs) = (Vec::new(), Vec::new());
                for _ in 0..n {
                    lps.push(DMat4::from_cols_array(&dec.f64s::<16>()?));
                    cs.push(DMat4::from_cols_array(&dec.f64s::<16>()?));
                }
                let ss_to_ws: Vec<DMat4> = lps.iter().map(|m| *m * lps_to_ss().inverse()).collect();
                Ok(Mapping::frustum(&ss_to_ws, &cs, near, far, res))
            }
            k => Err(format!("unknown mapping kind {k}")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A row's points are `local_to_world`'s, bit for bit, for uniform and frustum
    /// mappings (a perspective camera's, skewed), and with NaN and ±∞ among the x's.
    #[test]
    fn a_row_maps_as_each_point_does() {
        let cam = DMat4::perspective_rh(0.7, 1.3, 0.5, 40.0).inverse()
            * DMat4::from_euler(glam::EulerRot::XYZ, 0.3, -0.7, 1.1)
            * DMat4::from_translation(DVec3::new(0.2, -1.0, 3.0));
        let mut rng = crate::util::rand::Rand48::new(3);
        // A dense affine matrix: every product counts in every sum.
        let mut col = || {
            glam::DVec4::new(rng.nextf_range(-2.0, 2.0), rng.nextf_range(-2.0, 2.0), rng.nextf_range(-2.0, 2.0), 0.0)
        };
        let (cx, cy, cz, mut cw) = (col(), col(), col(), col());
        cw.w = 1.0;
        let uniform = Mapping::uniform(DMat4::from_cols(cx, cy, cz, cw), [30, 17, 9]);
        let frustum = Mapping::frustum(&[cam], &[DMat4::IDENTITY], 0.5, 40.0, [16, 12, 10]);
        let mut xs: Vec<f64> = (0..200).map(|_| rng.nextf_range(-0.2, 1.2)).collect();
        xs.extend([f64::NAN, f64::INFINITY, -0.0, 1e-300]);
        for m in [uniform, frustum] {
            for _ in 0..50 {
                let (y, z) = (rng.nextf(), rng.nextf());
                let mut row = Vec::new();
                m.local_to_world_row(&xs, y, z, &mut row);
                for (&x, p) in xs.iter().zip(&row) {
                    let want = m.local_to_world(DVec3::new(x, y, z));
                    assert_eq!(p.to_array().map(f64::to_bits), want.to_array().map(f64::to_bits), "x {x}");
                }
            }
        }
    }

    #[test]
    fn voxel_centres_are_at_half_integers() {
        let b = BBox { min: DVec3::splat(-1.0), max: DVec3::splat(1.0) };
        let m = Mapping::from_bounds(&b, [4, 4, 4]);
        assert_eq!(m.voxel_to_world(DVec3::splat(0.5)), DVec3::splat(-0.75));
        assert_eq!(m.world_to_voxel(DVec3::ZERO), DVec3::splat(2.0));
        assert_eq!(m.ws_voxel_size(0), DVec3::splat(0.5));
    }

    #[test]
    fn uniform_world_voxel_round_trip() {
        let b = BBox { min: DVec3::new(-2.0, 0.5, 3.0), max: DVec3::new(1.0, 4.0, 3.7) };
        let m = Mapping::from_bounds(&b, [30, 17, 9]);
        for p in [DVec3::new(0.1, 1.2, 3.3), DVec3::new(-1.9, 3.9, 3.69)] {
            let q = m.voxel_to_world(m.world_to_voxel(p));
            assert!((q - p).length() <= 1e-9 * p.length());
        }
    }
}
