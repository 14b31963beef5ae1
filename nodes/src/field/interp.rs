//! Voxel interpolation (PVR 3.5–3.6; Field3D `FieldInterp.h`, PVR `CubicInterp.h`,
//! `GaussianInterp.h`, `MitchellInterp.h`). Sample points sit at voxel centres, so every
//! scheme works on `p = vsP - 0.5`, and indices are clamped to the data window.

use glam::DVec3;

use super::buffer::{Blocks, Storage, V3f, VoxelBuffer};
use super::grey_voxels::GreyVoxels;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Interpolation {
    /// `value(floor(vsP))`.
    None,
    /// Field3D trilinear.
    Linear,
    /// Catmull-Rom over 4³ voxels (PVR `TriCubicFieldInterp`).
    Cubic,
    /// Field3D `CubicFieldInterp`: cubic Hermite with central-difference slopes, flat
    /// where neighbours are equal. Field3D stops there and still overshoots (e.g. on
    /// 0, 0.95, 1, 0); here slopes are also limited as Fritsch–Carlson prescribe, which
    /// changes nothing where Field3D is already monotone.
    MonotonicCubic,
    /// Normalised 4³ Gaussian, α = 2, width 2.
    Gaussian,
    /// Normalised 4³ Mitchell–Netravali, B = C = 1/3.
    Mitchell,
}

impl Interpolation {
    pub const NAMES: &'static [&'static str] = &["none", "linear", "cubic", "monotonic_cubic", "gaussian", "mitchell"];

    pub fn from_name(s: &str) -> Interpolation {
        match s {
            "none" => Interpolation::None,
            "cubic" => Interpolation::Cubic,
            "monotonic_cubic" => Interpolation::MonotonicCubic,
            "gaussian" => Interpolation::Gaussian,
            "mitchell" => Interpolation::Mitchell,
            _ => Interpolation::Linear,
        }
    }

    #[inline]
    /// How far from a voxel-space point the voxels it reads can lie, per axis: every
    /// voxel read has its cell within `reach` of the point (nearest 1, trilinear 1.5,
    /// the 4³ kernels 2.5). `Occupancy` tiles are sized from the largest.
    pub const fn reach(self) -> f64 {
        match self {
            Interpolation::None => 1.0,
            Interpolation::Linear => 1.5,
            _ => 2.5,
        }
    }

    pub fn sample(self, buf: &VoxelBuffer, vs: DVec3) -> V3f {
        match self {
            Interpolation::None => {
                let r = buf.res();
                let c = |v: f64, n: usize| (v.floor().max(0.0) as usize).min(n - 1);
                buf.value(c(vs.x, r[0]), c(vs.y, r[1]), c(vs.z, r[2]))
            }
            Interpolation::Linear => linear(buf, vs),
            Interpolation::Cubic => catmull_rom(buf, vs),
            Interpolation::MonotonicCubic => monotonic_cubic(buf, vs),
            Interpolation::Gaussian => filtered(buf, vs, gaussian),
            Interpolation::Mitchell => filtered(buf, vs, mitchell),
        }
    }
}

/// `x.floor() as i64`, without the libm call baseline x86-64 makes for `floor`: the
/// truncation, one less for negative non-integers; NaN, infinities and huge values
/// saturate exactly as the cast does.
#[inline]
pub fn floor_i64(x: f64) -> i64 {
    let i = x as i64;
    i.saturating_sub(((i as f64) > x) as i64)
}

#[inline]
fn clamp_idx(v: i64, n: usize) -> usize {
    v.clamp(0, n as i64 - 1) as usize
}

/// Trilinear interpolation at continuous voxel-space position `vs`.
#[inline]
pub fn linear(buf: &VoxelBuffer, vs: DVec3) -> V3f {
    // One storage dispatch per lookup, not per corner.
    match buf.storage() {
        Storage::Dense(d) => linear_dense(d, buf.res(), vs),
        Storage::DenseGrey(g) => [linear_dense_grey(g, vs); 3],
        Storage::Sparse(b) => linear_sparse(b, buf.res(), vs),
    }
}

/// `linear` over dense voxels `d` of resolution `r` (a caller that looks up many points
/// in one buffer resolves its storage once).
#[inline(always)]
pub fn linear_dense(d: &[V3f], r: [usize; 3], vs: DVec3) -> V3f {
    let Some(w) = Trilinear::inner_at(vs, inner_hi(r)) else {
        return Trilinear::at(vs).clamped(r, |i, j, k| d[i + r[0] * (j + r[1] * k)]);
    };
    let lo = w.c1;
    // All eight corners inside: no clamping, one base index and fixed strides.
    let (sy, sz) = (r[0], r[0] * r[1]);
    w.strided(d, lo[0] as usize + sy * lo[1] as usize + sz * lo[2] as usize, sy, sz)
}

/// `linear` over grey dense voxels `g` (each standing for three equal channels): the
/// value of every channel.
#[inline(always)]
pub fn linear_dense_grey(g: &GreyVoxels, vs: DVec3) -> f32 {
    let r = g.res();
    let Some(w) = Trilinear::inner_at(vs, inner_hi(r)) else {
        return Trilinear::at(vs).clamped(r, |i, j, k| [g.value(i, j, k); 3])[0];
    };
    let lo = w.c1;
    let (sy, sz) = g.strides();
    w.strided_grey(g.data(), lo[0] as usize + sy * lo[1] as usize + sz * lo[2] as usize, sy, sz)
}

/// `linear` over sparse blocks `b` of resolution `r`.
#[inline(always)]
pub fn linear_sparse(b: &Blocks, r: [usize; 3], vs: DVec3) -> V3f {
    let Some(w) = Trilinear::inner_at(vs, inner_hi(r)) else {
        return Trilinear::at(vs).clamped(r, |i, j, k| b.value(i, j, k));
    };
    let lo = w.c1;
    // Most lookups have all eight corners in one block: find it once.
    let (o, m) = (b.order, (1i64 << b.order) - 1);
    if !(0..3).all(|a| lo[a] & m != m) {
        return w.inside(|i, j, k| b.value(i, j, k));
    }
    let bi = (lo[0] >> o) as usize + b.bres[0] * ((lo[1] >> o) as usize + b.bres[1] * (lo[2] >> o) as usize);
    match &b.blocks[bi] {
        None => [0.0; 3],
        Some(block) => {
            let (sy, sz) = (1usize << o, 1usize << (2 * o));
            w.strided(block, (lo[0] & m) as usize + sy * (lo[1] & m) as usize + sz * (lo[2] & m) as usize, sy, sz)
        }
    }
}

/// res − 1 per axis, `Trilinear::inner_at`'s bounds: a lookup point p = vs − ½ with
/// 0 ≤ p < res − 1 has all eight corners inside. Through i64 (one instruction each).
#[inline(always)]
pub(super) fn inner_hi(r: [usize; 3]) -> [f64; 3] {
    r.map(|n| n as i64 as f64 - 1.0)
}

/// Field3D trilinear over any voxel source (lazily computed occlusion, for one).
#[inline]
pub fn linear_by(r: [usize; 3], vs: DVec3, v: impl Fn(usize, usize, usize) -> V3f) -> V3f {
    Trilinear::at(vs).clamped(r, v)
}

/// A trilinear lookup's lower corner and its weights (Field3D `LinearFieldInterp`).
pub(super) struct Trilinear {
    pub(super) c1: [i64; 3],
    /// Fractions toward the lower corner (f1) and the upper corner (f2), as Field3D has them.
    pub(super) f1: [f32; 3],
    pub(super) f2: [f32; 3],
}

impl Trilinear {
    #[inline(always)]
    fn at(vs: DVec3) -> Self {
        let p = vs - DVec3::splat(0.5);
        let c1 = [floor_i64(p.x), floor_i64(p.y), floor_i64(p.z)];
        let f1 = [(c1[0] + 1) as f64 - p.x, (c1[1] + 1) as f64 - p.y, (c1[2] + 1) as f64 - p.z];
        let f1 = [f1[0] as f32, f1[1] as f32, f1[2] as f32];
        Trilinear { c1, f1, f2: [1.0 - f1[0], 1.0 - f1[1], 1.0 - f1[2]] }
    }

    /// `at`, where all eight corners lie inside a buffer whose `inner_hi` is `hi`:
    /// where 0 ≤ vs − ½ < res − 1 per axis (then the truncation is the floor, and fits).
    /// None elsewhere (and for NaN).
    #[inline(always)]
    pub(super) fn inner_at(vs: DVec3, hi: [f64; 3]) -> Option<Self> {
        let p = vs - DVec3::splat(0.5);
        if !(p.x >= 0.0 && p.y >= 0.0 && p.z >= 0.0 && p.x < hi[0] && p.y < hi[1] && p.z < hi[2]) {
            return None;
        }
        // SAFETY: 0 ≤ p < res − 1 < 2^63 on every axis (tested above, NaN failing): each
        // value fits an i64, so the conversion is the truncation `as` gives, without its
        // saturating fix-ups.
        let c1 =
            unsafe { [p.x.to_int_unchecked::<i64>(), p.y.to_int_unchecked::<i64>(), p.z.to_int_unchecked::<i64>()] };
        let f1 = [(c1[0] + 1) as f64 - p.x, (c1[1] + 1) as f64 - p.y, (c1[2] + 1) as f64 - p.z];
        let f1 = [f1[0] as f32, f1[1] as f32, f1[2] as f32];
        Some(Trilinear { c1, f1, f2: [1.0 - f1[0], 1.0 - f1[1], 1.0 - f1[2]] })
    }

    /// The blend of corners read from `v`, all eight inside (from `inner_at`).
    #[inline(always)]
    fn inside(&self, v: impl Fn(usize, usize, usize) -> V3f) -> V3f {
        let [x1, y1, z1] = self.c1.map(|c| c as usize);
        self.blend_at([x1, x1 + 1], [y1, y1 + 1], [z1, z1 + 1], v)
    }

    /// The blend of corners read from `v` with indices clamped to resolution `r`.
    #[inline(always)]
    fn clamped(&self, r: [usize; 3], v: impl Fn(usize, usize, usize) -> V3f) -> V3f {
        let axis = |a: usize| [clamp_idx(self.c1[a], r[a]), clamp_idx(self.c1[a] + 1, r[a])];
        self.blend_at(axis(0), axis(1), axis(2), v)
    }

    /// The blend of the corners at the lower and upper index of each axis, read from `v`.
    #[inline(always)]
    fn blend_at(
        &self,
        [x1, x2]: [usize; 2],
        [y1, y2]: [usize; 2],
        [z1, z2]: [usize; 2],
        v: impl Fn(usize, usize, usize) -> V3f,
    ) -> V3f {
        self.blend([
            v(x1, y1, z1),
            v(x1, y1, z2),
            v(x1, y2, z1),
            v(x1, y2, z2),
            v(x2, y1, z1),
            v(x2, y1, z2),
            v(x2, y2, z1),
            v(x2, y2, z2),
        ])
    }

    /// The blend of the corners at `base` in `data`, whose rows are `sy` and slices `sz`
    /// apart (all eight inside: no clamping).
    #[inline(always)]
    fn strided(&self, data: &[V3f], base: usize, sy: usize, sz: usize) -> V3f {
        // One bounds check for the eight corners.
        let cell = &data[base..base + sy + sz + 2];
        // SAFETY: every offset is at most 1 + sy + sz, below the cell's length.
        let v = |o: usize| unsafe { *cell.get_unchecked(o) };
        self.blend([v(0), v(sz), v(sy), v(sy + sz), v(1), v(1 + sz), v(1 + sy), v(1 + sy + sz)])
    }

    /// `strided` over grey voxels, one channel: the same blend of each channel, so the
    /// value of all three.
    #[inline(always)]
    pub(super) fn strided_grey(&self, data: &[f32], base: usize, sy: usize, sz: usize) -> f32 {
        let v = |o: usize| data[base + o];
        let [a, b, c, d, e, f, g, h] = [v(0), v(sz), v(sy), v(sy + sz), v(1), v(1 + sz), v(1 + sy), v(1 + sy + sz)];
        let (f1, f2) = (self.f1, self.f2);
        f1[0] * (f1[1] * (f1[2] * a + f2[2] * b) + f2[1] * (f1[2] * c + f2[2] * d))
            + f2[0] * (f1[1] * (f1[2] * e + f2[2] * f) + f2[1] * (f1[2] * g + f2[2] * h))
    }

    /// The corners in order (x, y, z from low to high, z fastest): x1y1z1, x1y1z2,
    /// x1y2z1, x1y2z2, then the same at x2.
    #[inline(always)]
    fn blend(&self, [a, b, c, d, e, f, g, h]: [V3f; 8]) -> V3f {
        let (f1, f2) = (self.f1, self.f2);
        let mut out = [0.0f32; 3];
        for ch in 0..3 {
            out[ch] = f1[0] * (f1[1] * (f1[2] * a[ch] + f2[2] * b[ch]) + f2[1] * (f1[2] * c[ch] + f2[2] * d[ch]))
                + f2[0] * (f1[1] * (f1[2] * e[ch] + f2[2] * f[ch]) + f2[1] * (f1[2] * g[ch] + f2[2] * h[ch]));
        }
        out
    }
}

/// The 4³ neighbourhood starting at `c` (clamped), indexed [x][y][z].
#[inline]
fn gather(buf: &VoxelBuffer, c: [i64; 3]) -> [[[V3f; 4]; 4]; 4] {
    let r = buf.res();
    let mut v = [[[[0.0f32; 3]; 4]; 4]; 4];
    for (ii, plane) in v.iter_mut().enumerate() {
        for (ji, row) in plane.iter_mut().enumerate() {
            for (ki, cell) in row.iter_mut().enumerate() {
                let (i, j, k) = (
                    clamp_idx(c[0] + ii as i64, r[0]),
                    clamp_idx(c[1] + ji as i64, r[1]),
                    clamp_idx(c[2] + ki as i64, r[2]),
                );
                *cell = buf.value(i, j, k);
            }
        }
    }
    v
}

/// One-dimensional Catmull-Rom (PVR `cubicInterp`).
#[inline]
fn cubic1(x: f32, p: [f32; 4]) -> f32 {
    p[1] + 0.5
        * x
        * (p[2] - p[0] + x * (2.0 * p[0] - 5.0 * p[1] + 4.0 * p[2] - p[3] + x * (3.0 * (p[1] - p[2]) + p[3] - p[0])))
}

/// Field3D `monotonicCubicInterpolant` (per channel) with the Fritsch–Carlson slope
/// limiter, so the result stays between f[1] and f[2].
#[inline]
fn monotonic1(t: f32, f: [f32; 4]) -> f32 {
    let (mut d_k, mut d_k1) = (0.5 * (f[2] - f[0]), 0.5 * (f[3] - f[1]));
    let delta = f[2] - f[1];
    if delta == 0.0 {
        d_k = 0.0;
        d_k1 = 0.0;
    } else {
        let (alpha, beta) = ((d_k / delta).max(0.0), (d_k1 / delta).max(0.0));
        let r2 = alpha * alpha + beta * beta;
        let tau = if r2 > 9.0 { 3.0 / r2.sqrt() } else { 1.0 };
        d_k = tau * alpha * delta;
        d_k1 = tau * beta * delta;
    }
    let (a0, a1) = (f[1], d_k);
    let a2 = 3.0 * delta - 2.0 * d_k - d_k1;
    let a3 = d_k + d_k1 - 2.0 * delta;
    let (t2, t3) = (t * t, t * t * t);
    a3 * t3 + a2 * t2 + a1 * t + a0
}

/// Separable 4×4×4 interpolation: z, then y, then x.
#[inline]
fn tri(v: &[[[V3f; 4]; 4]; 4], t: [f32; 3], f: impl Fn(f32, [f32; 4]) -> f32) -> V3f {
    let mut out = [0.0f32; 3];
    for ch in 0..3 {
        let mut xs = [0.0f32; 4];
        for (ii, x) in xs.iter_mut().enumerate() {
            let mut ys = [0.0f32; 4];
            for (ji, y) in ys.iter_mut().enumerate() {
                let c = &v[ii][ji];
                *y = f(t[2], [c[0][ch], c[1][ch], c[2][ch], c[3][ch]]);
            }
            *x = f(t[1], ys);
        }
        out[ch] = f(t[0], xs);
    }
    out
}

fn catmull_rom(buf: &VoxelBuffer, vs: DVec3) -> V3f {
    let p = vs - DVec3::splat(0.5);
    let c = [p.x.floor() as i64 - 1, p.y.floor() as i64 - 1, p.z.floor() as i64 - 1];
    let t = [(p.x - p.x.floor()) as f32, (p.y - p.y.floor()) as f32, (p.z - p.z.floor()) as f32];
    tri(&gather(buf, c), t, cubic1)
}

fn monotonic_cubic(buf: &VoxelBuffer, vs: DVec3) -> V3f {
    let p = vs - DVec3::splat(0.5);
    let f = p.floor();
    let c = [f.x as i64 - 1, f.y as i64 - 1, f.z as i64 - 1];
    let t = [(p.x - f.x) as f32, (p.y - f.y) as f32, (p.z - f.z) as f32];
    tri(&gather(buf, c), t, monotonic1)
}

#[inline]
fn gaussian(x: f32) -> f32 {
    const ALPHA: f32 = 2.0;
    let edge = (-ALPHA * 2.0 * 2.0).exp();
    ((-ALPHA * x * x).exp() - edge).max(0.0)
}

#[inline]
fn mitchell(x: f32) -> f32 {
    const B: f32 = 1.0 / 3.0;
    const C: f32 = 1.0 / 3.0;
    let ax = x.abs();
    if ax < 1.0 {
        ((12.0 - 9.0 * B - 6.0 * C) * ax * ax * ax + (-18.0 + 12.0 * B + 6.0 * C) * ax * ax + (6.0 - 2.0 * B)) / 6.0
    } else if ax < 2.0 {
        ((-B - 6.0 * C) * ax * ax * ax
            + (6.0 * B + 30.0 * C) * ax * ax
            + (-12.0 * B - 48.0 * C) * ax
            + (8.0 * B + 24.0 * C))
            / 6.0
    } else {
        0.0
    }
}

/// Normalised 4³ filter around `vs` (PVR `GaussianFieldInterp`, `MitchellFieldInterp`):
/// the position is clamped to ≥ 0.5, weights use voxel centres, indices are clamped.
fn filtered(buf: &VoxelBuffer, vs: DVec3, kernel: fn(f32) -> f32) -> V3f {
    let cv = vs.max(DVec3::splat(0.5));
    let p = cv - DVec3::splat(0.5);
    let c = [p.x.floor() as i64 - 1, p.y.floor() as i64 - 1, p.z.floor() as i64 - 1];
    let v = gather(buf, c);
    let w = |a: usize, i: i64, x: f64| kernel((i + a as i64) as f32 + 0.5 - x as f32);
    let (wx, wy, wz) = (
        [0, 1, 2, 3].map(|a| w(a, c[0], cv.x)),
        [0, 1, 2, 3].map(|a| w(a, c[1], cv.y)),
        [0, 1, 2, 3].map(|a| w(a, c[2], cv.z)),
    );
    let (mut out, mut norm) = ([0.0f32; 3], 0.0f32);
    for k in 0..4 {
        for j in 0..4 {
            for i in 0..4 {
                let weight = wx[i] * wy[j] * wz[k];
                for ch in 0..3 {
                    out[ch] += weight * v[i][j][k][ch];
                }
                norm += weight;
            }
        }
    }
    out.map(|x| x / norm)
}

/// PVR `Math::isInBounds`: continuous vsP within [0, res - 1] (so the upper half-voxel
/// reads as outside).
#[inline]
pub fn in_bounds(buf: &VoxelBuffer, vs: DVec3) -> bool {
    in_bounds_res(buf.res(), vs)
}

#[inline]
pub fn in_bounds_res(r: [usize; 3], vs: DVec3) -> bool {
    // Through i64: the same value (sizes are far below 2^63), in one instruction, where
    // usize → f64 takes several.
    let hi = |n: usize| (n - 1) as i64 as f64;
    vs.x >= 0.0 && vs.y >= 0.0 && vs.z >= 0.0 && vs.x <= hi(r[0]) && vs.y <= hi(r[1]) && vs.z <= hi(r[2])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floor_i64_is_the_floor_cast() {
        let mut rng = Rand48::new(8);
        let special = [0.0, -0.0, 0.5, -0.5, -1.0, 1.0, 2.9999999, -2.0000001, 1e19, -1e19, f64::NAN, f64::INFINITY];
        for x in special.into_iter().chain((0..100_000).map(|_| rng.nextf_range(-300.0, 300.0))) {
            assert_eq!(floor_i64(x), x.floor() as i64, "{x}");
        }
        assert_eq!(floor_i64(f64::NEG_INFINITY), f64::NEG_INFINITY.floor() as i64);
    }
    use crate::field::mapping::Mapping;
    use crate::util::bbox::BBox;
    use crate::util::rand::Rand48;

    fn filled(res: [usize; 3], f: impl Fn(usize, usize, usize) -> f32) -> VoxelBuffer {
        let mut b = VoxelBuffer::dense(Mapping::from_bounds(&BBox { min: DVec3::ZERO, max: DVec3::ONE }, res));
        for k in 0..res[2] {
            for j in 0..res[1] {
                for i in 0..res[0] {
                    b.set(i, j, k, [f(i, j, k); 3]);
                }
            }
        }
        b
    }

    #[test]
    fn trilinear_reproduces_a_linear_field() {
        let f = |p: DVec3| (1.0 + 2.0 * p.x - 0.5 * p.y + 0.25 * p.z) as f32;
        let b = filled([6, 5, 4], |i, j, k| f(DVec3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5)));
        let mut rng = Rand48::new(3);
        for _ in 0..100 {
            let p = DVec3::new(rng.nextf_range(0.5, 5.5), rng.nextf_range(0.5, 4.5), rng.nextf_range(0.5, 3.5));
            assert!((linear(&b, p)[0] - f(p)).abs() < 2e-5, "{p}");
        }
    }

    #[test]
    fn voxel_centre_convention_and_last_half_voxel_cut_off() {
        let b = filled([4, 4, 4], |i, _, _| i as f32);
        // At a voxel centre every scheme returns that voxel's value.
        for interp in [Interpolation::None, Interpolation::Linear, Interpolation::Cubic, Interpolation::MonotonicCubic]
        {
            assert!((interp.sample(&b, DVec3::new(2.5, 1.5, 1.5))[0] - 2.0).abs() < 1e-6, "{interp:?}");
        }
        assert_eq!(linear(&b, DVec3::new(2.0, 1.5, 1.5))[0], 1.5, "halfway between centres 1.5 and 2.5");
        assert!(in_bounds(&b, DVec3::new(3.0, 3.0, 3.0)));
        assert!(!in_bounds(&b, DVec3::new(3.01, 1.0, 1.0)), "the last half-voxel is outside");
        assert!(!in_bounds(&b, DVec3::new(-0.01, 1.0, 1.0)));
    }

    #[test]
    fn monotonic_cubic_never_overshoots_on_random_step_data() {
        let mut rng = Rand48::new(11);
        let b = filled([9, 9, 9], |_, _, _| if rng_bit() { 1.0 } else { 0.0 });
        fn rng_bit() -> bool {
            thread_local!(static R: std::cell::RefCell<Rand48> = std::cell::RefCell::new(Rand48::new(5)));
            R.with(|r| r.borrow_mut().nextf() < 0.5)
        }
        for _ in 0..2000 {
            let p = DVec3::new(rng.nextf_range(0.0, 9.0), rng.nextf_range(0.0, 9.0), rng.nextf_range(0.0, 9.0));
            let v = Interpolation::MonotonicCubic.sample(&b, p)[0];
            assert!((-1e-6..=1.0 + 1e-6).contains(&v), "{v} at {p}");
        }
    }

    #[test]
    fn filters_are_normalised_and_smooth() {
        let b = filled([6, 6, 6], |_, _, _| 3.0);
        for interp in [Interpolation::Gaussian, Interpolation::Mitchell, Interpolation::Cubic] {
            assert!((interp.sample(&b, DVec3::new(2.7, 3.1, 0.2))[0] - 3.0).abs() < 1e-5, "{interp:?}");
        }
        assert!((mitchell(0.0) - 8.0 / 9.0).abs() < 1e-6);
        assert_eq!(gaussian(2.0), 0.0);
    }
}

#[cfg(test)]
mod storage_tests {
    use super::*;
    use crate::field::mapping::Mapping;
    use crate::util::bbox::BBox;
    use crate::util::rand::Rand48;

    #[test]
    fn dense_and_sparse_interpolate_identically_for_every_scheme() {
        let m = Mapping::from_bounds(&BBox { min: DVec3::ZERO, max: DVec3::ONE }, [37, 21, 18]);
        let (mut dense, mut sparse) = (VoxelBuffer::dense(m.clone()), VoxelBuffer::sparse(m, 8));
        let mut rng = Rand48::new(42);
        for _ in 0..3000 {
            let (i, j, k) =
                ((rng.nextf() * 37.0) as usize, (rng.nextf() * 21.0) as usize, (rng.nextf() * 18.0) as usize);
            let v = [rng.nextf() as f32, rng.nextf() as f32 * 2.0, 0.5];
            dense.add(i, j, k, v);
            sparse.add(i, j, k, v);
        }
        for name in Interpolation::NAMES {
            let interp = Interpolation::from_name(name);
            for _ in 0..500 {
                let p =
                    DVec3::new(rng.nextf_range(-1.0, 38.0), rng.nextf_range(-1.0, 22.0), rng.nextf_range(-1.0, 19.0));
                assert_eq!(interp.sample(&dense, p), interp.sample(&sparse, p), "{name} at {p}");
            }
        }
    }

    /// Trilinear lookups on every storage give the clamped blend of `buf.value`'s corners
    /// (Field3D's formula, taken for every point) bit for bit: inside, across blocks, on
    /// the edges where the fast paths end (vs − ½ at 0 and res − 1), outside and at NaN.
    #[test]
    fn trilinear_fast_paths_are_the_clamped_blend() {
        let m = Mapping::from_bounds(&BBox { min: DVec3::ZERO, max: DVec3::ONE }, [37, 21, 18]);
        let mut dense = VoxelBuffer::dense(m.clone());
        let mut rng = Rand48::new(8);
        for k in 0..18 {
            for j in 0..21 {
                for i in 0..37 {
                    if rng.nextf() < 0.7 {
                        dense.set(i, j, k, [rng.nextf() as f32, rng.nextf() as f32, 0.25]);
                    }
                }
            }
        }
        let mut sparse = VoxelBuffer::sparse(m, 8);
        let mut grey = VoxelBuffer::dense(dense.mapping.clone());
        for k in 0..18 {
            for j in 0..21 {
                for i in 0..37 {
                    let v = dense.value(i, j, k);
                    // Blocks left empty (read 0) where the voxels are.
                    if v != [0.0; 3] && (i / 8 + j / 8 + k / 8) % 4 != 0 {
                        sparse.set(i, j, k, v);
                    }
                    grey.set(i, j, k, [v[0]; 3]);
                }
            }
        }
        grey.compact();
        assert!(matches!(grey.storage(), Storage::DenseGrey(_)));
        let edges = [0.5, 0.5 + 1e-12, 0.49999999, 7.5, 8.0, 8.5, 15.9, 16.5, 17.5, 17.49999999, 20.5, 35.5, 36.5];
        let mut points: Vec<DVec3> = (0..4000)
            .map(|_| DVec3::new(rng.nextf_range(-1.0, 38.0), rng.nextf_range(-1.0, 22.0), rng.nextf_range(-1.0, 19.0)))
            .collect();
        for &a in &edges {
            for &b in &edges {
                points.push(DVec3::new(a, b.min(20.6), (a + b).min(18.2)));
                points.push(DVec3::new(b, 10.3, a.min(17.6)));
            }
        }
        // Each fast path's last cell on one axis (vs − ½ = res − 1, where the upper corner's
        // weight is 0 and its voxel past the data at the far corner).
        points.extend([DVec3::new(36.5, 20.4, 17.4), DVec3::new(36.4, 20.5, 17.4), DVec3::new(36.4, 20.4, 17.5)]);
        points.extend([DVec3::NAN, DVec3::new(f64::NAN, 3.0, 3.0), DVec3::splat(1e300), DVec3::splat(-1e300)]);
        let mut straddles = 0;
        for buf in [&dense, &sparse, &grey] {
            for &p in &points {
                let want = Trilinear::at(p).clamped(buf.res(), |i, j, k| buf.value(i, j, k));
                assert_eq!(linear(buf, p).map(f32::to_bits), want.map(f32::to_bits), "at {p}");
                let c = Trilinear::at(p).c1;
                straddles += usize::from((0..3).any(|a| c[a] & 7 == 7));
            }
        }
        assert!(straddles > 1000, "{straddles} lookups across blocks");
    }

    /// Grey voxels kept one channel each give every scheme the same bits as the same
    /// voxels in three channels, inside the buffer and clamped outside it.
    #[test]
    fn grey_voxels_interpolate_exactly_as_three_channels() {
        let m = Mapping::from_bounds(&BBox { min: DVec3::ZERO, max: DVec3::ONE }, [23, 17, 12]);
        let mut rgb = VoxelBuffer::dense(m);
        let mut rng = Rand48::new(5);
        for _ in 0..2000 {
            let (i, j, k) =
                ((rng.nextf() * 23.0) as usize, (rng.nextf() * 17.0) as usize, (rng.nextf() * 12.0) as usize);
            rgb.add(i, j, k, [rng.nextf() as f32 - 0.2; 3]);
        }
        let mut grey = rgb.clone();
        grey.compact();
        assert!(matches!(grey.storage(), Storage::DenseGrey(_)));
        for name in Interpolation::NAMES {
            let interp = Interpolation::from_name(name);
            for _ in 0..2000 {
                let p =
                    DVec3::new(rng.nextf_range(-2.0, 25.0), rng.nextf_range(-2.0, 19.0), rng.nextf_range(-2.0, 14.0));
                let (a, b) = (interp.sample(&rgb, p), interp.sample(&grey, p));
                assert_eq!(a.map(f32::to_bits), b.map(f32::to_bits), "{name} at {p}");
            }
        }
    }
}
