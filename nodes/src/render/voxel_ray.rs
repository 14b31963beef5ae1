//! A voxel volume's physical sampler bound to one ray (`Volume::bind_ray`).
//!
//! Point by point, each step transforms its world point to voxel space (an affine
//! matrix, or for frustum buffers a projective one, whose moving form is interpolated
//! and inverted at the ray's time) and dispatches through `dyn Volume`. Along one ray
//! the world → voxel map is fixed, and a line stays a line: in homogeneous coordinates
//! `vs_h(t) = M·(o, 1) + t·M·(d, 0)`. So the ray is transformed once, and each step is
//! four multiply-adds (and, for frustum buffers, one divide) before the lookup. The
//! voxel position differs from the point-by-point one only in rounding (~1e-16
//! relative).

use glam::{DMat4, DVec3, DVec4};

use super::volume::{wanted_attrs, RayState};
use crate::field::buffer::{Blocks, Storage, V3f};
use crate::field::dense_grey::GreyExtinction;
use crate::field::grey_voxels::GreyVoxels;
use crate::field::interp::{in_bounds_res, linear_dense, linear_dense_grey, linear_sparse, Interpolation};
use crate::field::VoxelBuffer;

/// How a ray reads its buffer's voxels, resolved once per ray: trilinear over dense
/// (RGB or grey) or sparse storage (the usual cases: shadow rays march those in loops
/// of their own, `voxel_march.rs`), or any other scheme.
#[derive(Clone, Copy)]
pub enum Lookup<'a> {
    LinearDense(&'a [V3f]),
    LinearDenseGrey(&'a GreyVoxels),
    LinearSparse(&'a Blocks),
    Other,
}

/// What `VoxelRay::with_sample` runs: something generic over how a sample is taken
/// (absorption, emission and scattering at ray distance t).
pub trait SampleUser {
    type Out;
    fn run(self, sample: impl Fn(f64) -> [[f32; 3]; 3]) -> Self::Out;
}

pub struct VoxelRay<'a> {
    buffer: &'a VoxelBuffer,
    interp: Interpolation,
    /// The storage and scheme, resolved once for the ray's samples.
    lookup: Lookup<'a>,
    /// Absorption, emission and scattering scales, as `sample_physical` asks for them
    /// (`wanted`; the others are never read). Plain arrays and flags, not options: the
    /// step loop keeps them in registers.
    scales: [[f32; 3]; 3],
    wanted: [bool; 3],
    /// Homogeneous voxel-space origin and direction.
    vs_o: DVec4,
    vs_d: DVec4,
    projective: bool,
}

impl<'a> VoxelRay<'a> {
    pub fn new(
        buffer: &'a VoxelBuffer,
        interp: Interpolation,
        physical: &[Option<[f32; 3]>; 3],
        ray: &RayState,
        absorption: bool,
        emission: bool,
    ) -> Self {
        let m = &buffer.mapping;
        // World → local (PVR 3.3, 3.4), then local → voxel: a scale by the resolution.
        let ws_to_vs = DMat4::from_scale(m.res_f()) * m.world_to_local_matrix_at(ray.time);
        let wanted = wanted_attrs(physical, absorption, emission);
        VoxelRay {
            buffer,
            interp,
            lookup: Self::resolve(buffer, interp),
            scales: wanted.map(|s| s.unwrap_or_default()),
            wanted: wanted.map(|s| s.is_some()),
            vs_o: ws_to_vs * ray.origin.extend(1.0),
            vs_d: ws_to_vs * ray.dir.extend(0.0),
            projective: m.is_frustum(),
        }
    }

    /// The voxel-space point at ray distance `t`.
    #[inline]
    pub fn vs_at(&self, t: f64) -> DVec3 {
        let h = self.vs_o + self.vs_d * t;
        if self.projective {
            h.truncate() * h.w.recip()
        } else {
            h.truncate()
        }
    }

    /// Absorption, emission and scattering at ray distance `t` (`sample_physical`), the
    /// usual trilinear lookups without dispatching on the scheme and storage again.
    #[inline]
    pub fn sample(&self, t: f64) -> [[f32; 3]; 3] {
        /// One sample at t.
        struct At(f64);
        impl SampleUser for At {
            type Out = [[f32; 3]; 3];
            #[inline(always)]
            fn run(self, sample: impl Fn(f64) -> [[f32; 3]; 3]) -> Self::Out {
                sample(self.0)
            }
        }
        self.with_sample(At(t))
    }

    /// `user` given `sample` specialised to this ray's storage and scheme: the lookup is
    /// chosen once, and each kind's trilinear code is inlined into its own copy of
    /// what `user` runs (a march's loop), not reached through `sample`'s match.
    #[inline(always)]
    pub fn with_sample<U: SampleUser>(&self, user: U) -> U::Out {
        let r = self.res();
        match self.lookup {
            Lookup::LinearDense(d) => user.run(|t| self.sample_with(t, |vs| linear_dense(d, r, vs))),
            Lookup::LinearDenseGrey(g) => user.run(|t| self.sample_with(t, |vs| [linear_dense_grey(g, vs); 3])),
            Lookup::LinearSparse(b) => user.run(|t| self.sample_with(t, |vs| linear_sparse(b, r, vs))),
            Lookup::Other => {
                user.run(|t| physical_at(self.buffer, self.interp, self.vs_at(t), &self.scales, self.wanted))
            }
        }
    }

    /// The buffer's storage and scheme, for `sample_with`.
    pub fn lookup(&self) -> Lookup<'a> {
        self.lookup
    }

    /// `lookup` for a buffer read by `interp`.
    fn resolve(buffer: &'a VoxelBuffer, interp: Interpolation) -> Lookup<'a> {
        match (interp, buffer.storage()) {
            (Interpolation::Linear, Storage::Dense(d)) => Lookup::LinearDense(d),
            (Interpolation::Linear, Storage::DenseGrey(g)) => Lookup::LinearDenseGrey(g),
            (Interpolation::Linear, Storage::Sparse(b)) => Lookup::LinearSparse(b),
            _ => Lookup::Other,
        }
    }

    /// `sample` with the voxels interpolated by `interp` (what `lookup` resolved: the same
    /// trilinear code, so the same values).
    #[inline(always)]
    pub fn sample_with(&self, t: f64, interp: impl FnOnce(DVec3) -> V3f) -> [[f32; 3]; 3] {
        physical_by(self.res(), self.vs_at(t), &self.scales, self.wanted, interp)
    }

    /// Whether samples read emission.
    pub fn emits(&self) -> bool {
        self.wanted[1]
    }

    pub fn res(&self) -> [usize; 3] {
        self.buffer.res()
    }

    /// Grey voxels read trilinearly along an affine ray, with grey absorption and
    /// scattering scales: the voxels, the voxel-space line, and the two scales (None
    /// where not wanted). Every channel of such a ray's extinction is the same number.
    pub fn grey_line(&self) -> Option<GreyLine<'a>> {
        let (Lookup::LinearDenseGrey(voxels), false) = (self.lookup(), self.projective) else {
            return None;
        };
        let grey = |a: usize| {
            let s = self.scales[a];
            (s[0].to_bits() == s[1].to_bits() && s[1].to_bits() == s[2].to_bits()).then_some(s[0])
        };
        let (sa, ss) = (grey(0)?, grey(2)?);
        Some(GreyLine {
            voxels,
            vs_o: self.vs_o.truncate(),
            vs_d: self.vs_d.truncate(),
            ext: GreyExtinction { scattering: self.wanted[2].then_some(ss), absorption: self.wanted[0].then_some(sa) },
        })
    }
}

/// A ray through grey dense voxels with grey scales (`VoxelRay::grey_line`).
pub struct GreyLine<'a> {
    pub voxels: &'a GreyVoxels,
    /// Voxel-space origin and direction (the homogeneous ones' xyz: w is 1 and 0).
    pub vs_o: DVec3,
    pub vs_d: DVec3,
    /// The two scales, None where not wanted.
    pub ext: GreyExtinction,
}

/// The buffer's value at voxel-space `vs` scaled for each wanted attribute (absorption,
/// emission, scattering); 0 outside the data window or for attributes not wanted. What
/// `VoxelVolume::sample_physical` and a bound ray both return.
#[inline]
pub fn physical_at(
    buffer: &VoxelBuffer,
    interp: Interpolation,
    vs: DVec3,
    scales: &[[f32; 3]; 3],
    wanted: [bool; 3],
) -> [[f32; 3]; 3] {
    physical_by(buffer.res(), vs, scales, wanted, |vs| interp.sample(buffer, vs))
}

/// `physical_at` with the voxels interpolated by `interp` (a buffer of resolution `r`).
#[inline(always)]
fn physical_by(
    r: [usize; 3],
    vs: DVec3,
    scales: &[[f32; 3]; 3],
    wanted: [bool; 3],
    interp: impl FnOnce(DVec3) -> V3f,
) -> [[f32; 3]; 3] {
    let mut out = [[0.0f32; 3]; 3];
    if !in_bounds_res(r, vs) {
        return out;
    }
    let v = interp(vs);
    for a in 0..3 {
        if wanted[a] {
            let s = scales[a];
            out[a] = [s[0] * v[0], s[1] * v[1], s[2] * v[2]];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::{Mapping, VoxelBuffer};
    use crate::util::bbox::BBox;

    /// A buffer whose value at voxel (i, j, k) is i + 10 j + 100 k.
    fn ramp(mapping: Mapping) -> VoxelBuffer {
        let mut b = VoxelBuffer::dense(mapping);
        let r = b.res();
        for k in 0..r[2] {
            for j in 0..r[1] {
                for i in 0..r[0] {
                    b.set(i, j, k, [(i + 10 * j + 100 * k) as f32; 3]);
                }
            }
        }
        b
    }

    fn agrees_point_by_point(b: &VoxelBuffer, ray: &RayState, dt: f64) {
        let physical = [Some([2.0; 3]), None, Some([1.0; 3])];
        let vr = VoxelRay::new(b, Interpolation::Linear, &physical, ray, true, false);
        let mut inside = 0;
        for s in 0..200 {
            let t = s as f64 * dt;
            let vs = b.mapping.world_to_voxel_at(ray.at(t), ray.time);
            assert!((vr.vs_at(t) - vs).abs().max_element() < 1e-9, "t {t}: {} vs {vs}", vr.vs_at(t));
            let v = vr.sample(t);
            if in_bounds_res(b.res(), vs) {
                let want = Interpolation::Linear.sample(b, vs)[0];
                assert!((v[2][0] - want).abs() <= 1e-3, "t {t}: {} vs {want}", v[2][0]);
                assert_eq!(v[0][0], 2.0 * v[2][0]);
                inside += 1;
            }
            assert_eq!(v[1], [0.0; 3], "emission is not asked for");
        }
        assert!(inside > 20, "the ray crosses the buffer");
    }

    #[test]
    fn uniform_ray_matches_the_point_by_point_transform() {
        let m = Mapping::from_bounds(
            &BBox { min: DVec3::new(-1.0, -2.0, -1.0), max: DVec3::new(3.0, 2.0, 1.0) },
            [8, 6, 4],
        );
        let b = ramp(m);
        let ray = RayState::primary(DVec3::new(-2.0, -1.5, -3.0), DVec3::new(0.6, 0.3, 0.7).normalize(), 0.0);
        agrees_point_by_point(&b, &ray, 0.05);
        // Voxel (2, 3, 1) has its centre at vs (2.5, 3.5, 1.5): the ramp's value there.
        let ws_c = b.mapping.voxel_to_world(DVec3::new(2.5, 3.5, 1.5));
        let hit = RayState::primary(ws_c - DVec3::X, DVec3::X, 0.0);
        let vr = VoxelRay::new(&b, Interpolation::Linear, &[None, None, Some([1.0; 3])], &hit, false, false);
        assert!((vr.sample(1.0)[2][0] - 132.0).abs() < 1e-4);
    }

    #[test]
    fn frustum_ray_matches_the_projective_transform() {
        // A camera at the origin looking down -z, near 0.1, far 5.
        let ss_to_ws = DMat4::perspective_rh(0.7, 4.0 / 3.0, 0.1, 5.0).inverse();
        let m = Mapping::frustum(&[ss_to_ws], &[DMat4::IDENTITY], 0.1, 5.0, [16, 12, 10]);
        let b = ramp(m);
        let ray = RayState::primary(DVec3::new(0.02, -0.01, -0.12), DVec3::new(0.05, 0.02, -1.0).normalize(), 0.0);
        agrees_point_by_point(&b, &ray, 0.002);
    }

    /// A grey line needs grey voxels, grey wanted scales and an affine ray.
    #[test]
    fn grey_lines_are_grey_voxels_and_grey_scales_along_affine_rays() {
        let m = Mapping::from_bounds(&BBox { min: DVec3::splat(-1.0), max: DVec3::ONE }, [4, 4, 4]);
        let mut grey = VoxelBuffer::dense(m.clone());
        grey.set(1, 2, 3, [0.5; 3]);
        let rgb = grey.clone();
        grey.compact();
        let ray = RayState::primary(DVec3::new(0.0, 0.0, 3.0), -DVec3::Z, 0.0);
        let line = |b: &VoxelBuffer, physical: [Option<[f32; 3]>; 3], absorption: bool| {
            VoxelRay::new(b, Interpolation::Linear, &physical, &ray, absorption, false)
                .grey_line()
                .map(|l| (l.ext.absorption, l.ext.scattering))
        };
        let s = Some([2.0; 3]);
        assert_eq!(line(&grey, [Some([0.5; 3]), None, s], true), Some((Some(0.5), Some(2.0))));
        assert_eq!(line(&grey, [Some([0.5; 3]), None, s], false), Some((None, Some(2.0))), "absorption not asked");
        assert_eq!(line(&grey, [None, None, Some([2.0, 2.0, 1.0])], true), None, "coloured scattering");
        assert_eq!(line(&rgb, [None, None, s], true), None, "three-channel voxels");
        let ss_to_ws = DMat4::perspective_rh(0.7, 1.0, 0.1, 5.0).inverse();
        let mut frustum = VoxelBuffer::dense(Mapping::frustum(&[ss_to_ws], &[DMat4::IDENTITY], 0.1, 5.0, [4, 4, 4]));
        frustum.compact();
        assert_eq!(line(&frustum, [None, None, s], true), None, "projective ray");
    }
}
