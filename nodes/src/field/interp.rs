//! Voxel interpolation (PVR 3.6; Field3D `LinearFieldInterp`): sample points sit at
//! voxel centres, so `p = vsP - 0.5`; indices are clamped to the data window.

use glam::DVec3;

use super::buffer::{V3f, VoxelBuffer};

/// Trilinear interpolation at continuous voxel-space position `vs`.
#[inline]
pub fn linear(buf: &VoxelBuffer, vs: DVec3) -> V3f {
    let r = buf.res();
    let p = vs - DVec3::splat(0.5);
    let c1 = [p.x.floor() as i64, p.y.floor() as i64, p.z.floor() as i64];
    // Fractions toward the lower corner (f1) and the upper corner (f2), as Field3D does.
    let f1 = [(c1[0] + 1) as f64 - p.x, (c1[1] + 1) as f64 - p.y, (c1[2] + 1) as f64 - p.z];
    let f1 = [f1[0] as f32, f1[1] as f32, f1[2] as f32];
    let f2 = [1.0 - f1[0], 1.0 - f1[1], 1.0 - f1[2]];
    let clamp = |v: i64, n: usize| v.clamp(0, n as i64 - 1) as usize;
    let (x1, x2) = (clamp(c1[0], r[0]), clamp(c1[0] + 1, r[0]));
    let (y1, y2) = (clamp(c1[1], r[1]), clamp(c1[1] + 1, r[1]));
    let (z1, z2) = (clamp(c1[2], r[2]), clamp(c1[2] + 1, r[2]));
    let v = |i, j, k| buf.value(i, j, k);
    let mut out = [0.0f32; 3];
    let (a, b, c, d) = (v(x1, y1, z1), v(x1, y1, z2), v(x1, y2, z1), v(x1, y2, z2));
    let (e, f, g, h) = (v(x2, y1, z1), v(x2, y1, z2), v(x2, y2, z1), v(x2, y2, z2));
    for ch in 0..3 {
        out[ch] = f1[0] * (f1[1] * (f1[2] * a[ch] + f2[2] * b[ch]) + f2[1] * (f1[2] * c[ch] + f2[2] * d[ch]))
            + f2[0] * (f1[1] * (f1[2] * e[ch] + f2[2] * f[ch]) + f2[1] * (f1[2] * g[ch] + f2[2] * h[ch]));
    }
    out
}

/// PVR `Math::isInBounds`: continuous vsP within [0, res - 1] (so the upper half-voxel
/// reads as outside).
#[inline]
pub fn in_bounds(buf: &VoxelBuffer, vs: DVec3) -> bool {
    let r = buf.res();
    vs.x >= 0.0
        && vs.y >= 0.0
        && vs.z >= 0.0
        && vs.x <= (r[0] - 1) as f64
        && vs.y <= (r[1] - 1) as f64
        && vs.z <= (r[2] - 1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::mapping::Mapping;
    use crate::util::bbox::BBox;

    #[test]
    fn trilinear_reproduces_a_linear_field() {
        let m = Mapping::from_bounds(&BBox { min: DVec3::ZERO, max: DVec3::ONE }, [6, 5, 4]);
        let mut b = VoxelBuffer::dense(m);
        let f = |p: DVec3| (1.0 + 2.0 * p.x - 0.5 * p.y + 0.25 * p.z) as f32;
        for k in 0..4 {
            for j in 0..5 {
                for i in 0..6 {
                    let idx = b.index(i, j, k);
                    b.data[idx] = [f(DVec3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5)); 3];
                }
            }
        }
        for p in [DVec3::new(0.7, 1.3, 2.2), DVec3::new(3.9, 2.5, 0.6), DVec3::new(5.5, 4.5, 3.5)] {
            assert!((linear(&b, p)[0] - f(p)).abs() < 1e-5, "{p}");
        }
        assert!(in_bounds(&b, DVec3::new(5.0, 4.0, 3.0)));
        assert!(!in_bounds(&b, DVec3::new(5.2, 1.0, 1.0)), "last half-voxel is cut off");
    }
}
