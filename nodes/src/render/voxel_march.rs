//! Shadow rays through one voxel buffer, in a loop of their own.
//!
//! A transmittance-only secondary ray (a raymarched shadow, a transmittance-map pixel)
//! through a voxel volume without emission or holdouts needs only its extinction at each
//! step: no lights, no luminance, no holdout passes. This loop does just that, with the
//! buffer's storage and trilinear scheme resolved once per ray, and gives the generic
//! loop's values bit for bit: its luminance is zero throughout (the generic loop adds
//! 0 · T · dt at every step), while T stays finite. A ray whose T does not (negative or
//! NaN voxels) is marched again by the generic loop, where 0 · ∞ makes its luminance NaN.

use super::raymarcher::{attenuate, extinction, DeepCurves, Step, UniformRaymarcher};
use super::volume::{Interval, RayState};
use super::voxel_ray::{Lookup, VoxelRay};
use crate::field::interp::{linear_dense, linear_dense_grey, linear_sparse};
use crate::util::math::max3;

impl UniformRaymarcher {
    /// The transmittance of a shadow ray through `vr` (recording `deep`, whose luminance
    /// curve holds `lum` throughout), or None where the generic loop must march it: the
    /// buffer is not read trilinearly, or T left the finite numbers.
    pub(super) fn march_voxels(
        &self,
        ray: &RayState,
        (intervals, empty): (&[Interval], &[(f64, f64)]),
        vr: &VoxelRay,
        deep: &mut DeepCurves,
        lum: [f32; 3],
    ) -> Option<[f32; 3]> {
        let r = vr.res();
        match vr.lookup() {
            Lookup::LinearDense(d) => {
                let physical = |t| vr.sample_with(t, |vs| linear_dense(d, r, vs));
                self.march_extinction(ray, (intervals, empty), deep, lum, physical)
            }
            Lookup::LinearDenseGrey(g) => {
                let physical = |t| vr.sample_with(t, |vs| [linear_dense_grey(g, r, vs); 3]);
                self.march_extinction(ray, (intervals, empty), deep, lum, physical)
            }
            Lookup::LinearSparse(b) => {
                let physical = |t| vr.sample_with(t, |vs| linear_sparse(b, r, vs));
                self.march_extinction(ray, (intervals, empty), deep, lum, physical)
            }
            Lookup::Other => None,
        }
    }

    /// The generic loop's transmittance updates (PVR updateTransmittance), for a secondary
    /// ray with no holdout, from the extinction alone (`physical(t)` gives a sample's
    /// absorption, emission and scattering).
    #[inline(always)]
    fn march_extinction(
        &self,
        ray: &RayState,
        (intervals, empty): (&[Interval], &[(f64, f64)]),
        deep: &mut DeepCurves,
        lum: [f32; 3],
        physical: impl Fn(f64) -> [[f32; 3]; 3],
    ) -> Option<[f32; 3]> {
        let mut t_e = [1.0f32; 3];
        let mut finite = true;
        self.walk(ray, intervals, empty, |step| {
            let (t_mid, dt, t1) = match step {
                Step::Empty { t1 } => {
                    deep.push(t1, t_e, lum);
                    return false;
                }
                Step::Sample { t_mid, dt, t1 } => (t_mid, dt, t1),
            };
            let [sa, _, ss] = physical(t_mid);
            let se = extinction(sa, ss);
            if max3(se) > 0.0 {
                t_e = attenuate(t_e, se, dt);
                // A sum of finite values ≤ 3 · f32::MAX may overflow; that only sends the
                // ray to the generic loop, which gives the same T.
                if !(t_e[0] + t_e[1] + t_e[2]).is_finite() {
                    finite = false;
                    return true;
                }
            }
            let terminate = self.terminates(t_e);
            if terminate {
                t_e = [0.0; 3];
            }
            deep.push(t1, t_e, lum);
            terminate
        });
        finite.then_some(t_e)
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use glam::DVec3;
    use pvr_engine::Params;
    use serde_json::{json, Map};

    use crate::field::buffer::Storage;
    use crate::field::{Mapping, VoxelBuffer};
    use crate::render::raymarcher::{Scratch, UniformRaymarcher};
    use crate::render::volume::{RayState, Volume};
    use crate::render::voxel_volume::VoxelVolume;
    use crate::testing::Plain;
    use crate::util::bbox::BBox;
    use crate::util::rand::Rand48;

    /// A ball of `density(d)` (d up to 4.8 at the centre) in a 24 × 20 × 16 buffer over
    /// [-1, 1]³, dense or in 8³ blocks, grey voxels compacted.
    fn buffer(sparse: bool, density: impl Fn(f32) -> [f32; 3]) -> VoxelBuffer {
        let m = Mapping::from_bounds(&BBox { min: DVec3::splat(-1.0), max: DVec3::ONE }, [24, 20, 16]);
        let mut b = if sparse { VoxelBuffer::sparse(m, 8) } else { VoxelBuffer::dense(m) };
        for k in 0..16 {
            for j in 0..20 {
                for i in 0..24 {
                    let p = DVec3::new(i as f64 / 12.0 - 1.0, j as f64 / 10.0 - 1.0, k as f64 / 8.0 - 1.0);
                    let d = 0.8 - p.length() as f32;
                    if d > 0.0 {
                        b.set(i, j, k, density(d * 6.0));
                    }
                }
            }
        }
        b.compact();
        b
    }

    fn volume(b: VoxelBuffer) -> Arc<dyn Volume> {
        let mut p = Map::new();
        p.insert("attributes".into(), json!({"scattering": [1.0, 0.5, 2.0], "absorption": 0.25}));
        Arc::new(VoxelVolume::new(Arc::new(b), &Params::new(p, ".".into())))
    }

    /// Shadow rays through each volume: this loop (the volume's own) and the generic one
    /// (through `Plain`, which binds nothing) give the same bits, deep curves included.
    #[test]
    fn shadow_rays_match_the_generic_loop_bit_for_bit() {
        let grey = buffer(false, |d| [d; 3]);
        assert!(matches!(grey.storage(), Storage::DenseGrey(_)));
        let volumes = [
            volume(grey),
            volume(buffer(false, |d| [d, d * 0.5, 0.1])),
            volume(buffer(true, |d| [d; 3])),
            // Strongly negative in red: T goes to infinity there, and the generic loop
            // (whose luminance becomes 0 · ∞ = NaN) takes the ray over.
            volume(buffer(false, |d| [d - 200.0, d, d])),
        ];
        let mut rng = Rand48::new(3);
        let mut scratch = Scratch::default();
        let (mut shadowed, mut nan) = (0, 0);
        for v in &volumes {
            let plain = Plain(v.clone());
            for early_termination in [true, false] {
                let rm = UniformRaymarcher { early_termination, ..Default::default() };
                for i in 0..300 {
                    let dir = DVec3::new(rng.nextf() - 0.5, rng.nextf() - 0.5, rng.nextf() - 0.5).normalize();
                    let target = DVec3::new(rng.nextf() - 0.5, rng.nextf() - 0.5, rng.nextf() - 0.5);
                    let mut ray = RayState::primary(target - dir * 3.0, dir, 0.0);
                    (ray.depth, ray.transmittance_only, ray.deep_transmittance) = (1, true, i % 2 == 0);
                    let a = rm.integrate(&ray, v.as_ref(), &[], &mut scratch);
                    let b = rm.integrate(&ray, &plain, &[], &mut scratch);
                    assert_eq!(a.transmittance.map(f32::to_bits), b.transmittance.map(f32::to_bits), "ray {i}");
                    assert_eq!(a.luminance.map(f32::to_bits), b.luminance.map(f32::to_bits), "ray {i}");
                    assert_eq!(format!("{:?}", a.deep_t), format!("{:?}", b.deep_t), "ray {i}");
                    shadowed += (a.transmittance[2] < 0.5) as usize;
                    nan += a.luminance[0].is_nan() as usize;
                }
            }
        }
        // Not vacuous: shadows fall, and the negative volume's rays went to the generic loop.
        assert!(shadowed > 500 && nan > 50, "{shadowed} shadowed, {nan} NaN");
    }
}
