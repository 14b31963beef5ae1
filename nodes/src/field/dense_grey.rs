//! Grey dense voxels prepared for a ray's trilinear lookups (`Storage::DenseGrey`, the
//! usual density buffer): strides and bounds found once per ray, and a shadow ray's
//! steps taken four at a time in AVX2 lanes (`dense_grey_avx2`): the lookups, the
//! extinctions and their exponentials, with the same bits as one at a time.

use glam::DVec3;

#[cfg(target_arch = "x86_64")]
pub use super::dense_grey_avx2::{LineLanes, StepsX4};
use super::grey_voxels::GreyVoxels;
use super::interp::{in_bounds_res, inner_hi, linear_dense_grey, Trilinear};
use crate::util::expf::{expf_fma, has_avx2_fma};

#[cfg(test)]
thread_local! {
    /// Set by tests to take the one-at-a-time path on a processor with lanes.
    pub(crate) static NO_LANES: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Whether a test turned the lanes off on this thread.
fn lanes_off() -> bool {
    #[cfg(test)]
    return NO_LANES.with(std::cell::Cell::get);
    #[cfg(not(test))]
    false
}

/// A grey line's extinction from a voxel value v: scattering · v + absorption · v, each
/// term 0 where that attribute is not wanted (the generic loop's sum).
#[derive(Clone, Copy, Debug)]
pub struct GreyExtinction {
    pub scattering: Option<f32>,
    pub absorption: Option<f32>,
}

impl GreyExtinction {
    #[inline(always)]
    pub fn of(&self, v: f32) -> f32 {
        self.scattering.map_or(0.0, |s| s * v) + self.absorption.map_or(0.0, |a| a * v)
    }
}

/// Four steps of a shadow ray: extinctions, and Beer-Lambert's exp(−σ · dt) (PVR 9.6)
/// in the lanes of `exact` (bit k for lane k); the caller takes `f32::exp` in the others.
#[derive(Clone, Copy, Debug)]
pub struct GreySteps {
    pub se: [f32; 4],
    pub e: [f32; 4],
    pub exact: u32,
}

/// Grey dense voxels prepared for many trilinear lookups (a ray's march): strides and
/// bounds found once. `at` gives `linear_dense_grey`'s bits.
pub struct DenseGrey<'a> {
    voxels: &'a GreyVoxels,
    pub(super) data: &'a [f32],
    pub(super) res: [usize; 3],
    pub(super) sy: usize,
    pub(super) sz: usize,
    /// res − 1 per axis: a lookup point p = vs − ½ with 0 ≤ p < res − 1 has all eight
    /// corners inside. Also `in_bounds_res`'s upper bound.
    pub(super) inner_hi: [f64; 3],
    /// Whether the AVX2 kernel may be used (`lanes`).
    lanes: bool,
}

impl<'a> DenseGrey<'a> {
    pub fn new(voxels: &'a GreyVoxels) -> Self {
        let (data, res, (sy, sz)) = (voxels.data(), voxels.res(), voxels.strides());
        let fits = res.iter().all(|&n| n >= 2) && data.len() <= i32::MAX as usize;
        DenseGrey { voxels, data, res, sy, sz, inner_hi: inner_hi(res), lanes: fits && has_avx2_fma() && !lanes_off() }
    }

    #[inline(always)]
    pub fn at(&self, vs: DVec3) -> f32 {
        self.inner_at(vs).unwrap_or_else(|| linear_dense_grey(self.voxels, vs))
    }

    /// `at`, where all eight corners lie inside the buffer (vs within [½, res − ½)
    /// per axis; note that PVR's in-bounds range ends at res − 1); None elsewhere.
    #[inline(always)]
    pub fn inner_at(&self, vs: DVec3) -> Option<f32> {
        let w = Trilinear::inner_at(vs, self.inner_hi)?;
        let c1 = w.c1;
        let (sy, sz) = (self.sy, self.sz);
        let base = c1[0] as usize + sy * c1[1] as usize + sz * c1[2] as usize;
        // One bounds check for the eight corners.
        let cell = &self.data[base..base + sz + sy + 2];
        Some(w.strided_grey(cell, 0, sy, sz))
    }

    /// Whether `steps_x4_lanes` may be called: the processor has AVX2 and FMA, every
    /// axis has two voxels or more, and every index fits in 32 bits.
    #[inline(always)]
    pub fn lanes(&self) -> bool {
        self.lanes
    }

    /// The line `vs_o + vs_d · t` (a ray in voxel space) and the scales `ext` in lanes,
    /// for `steps_x4_lanes` and `steps_x4_run`.
    ///
    /// # Safety
    /// Only where `lanes()` holds.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub unsafe fn line_lanes(&self, line: (DVec3, DVec3), ext: GreyExtinction) -> LineLanes {
        // SAFETY: lanes() holds: the processor has AVX2 and FMA.
        unsafe { super::dense_grey_avx2::line_lanes(self, line, ext) }
    }

    /// Four steps along `l`'s line at `t_mid` and `dt` lane by lane, in AVX2 lanes:
    /// `steps_x4_scalar`'s bits.
    ///
    /// # Safety
    /// Only where `lanes()` holds, with `l` from this buffer's `line_lanes`. Called from
    /// a function compiled for AVX2 and FMA, the kernel inlines.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub unsafe fn steps_x4_lanes(&self, l: &LineLanes, t_mid: &[f64; 4], dt: &[f64; 4]) -> GreySteps {
        use std::arch::x86_64::_mm256_loadu_pd;
        // SAFETY: each array holds four f64; the rest is the caller's promise.
        unsafe {
            let x4 = super::dense_grey_avx2::steps_x4::<true>(
                self,
                l,
                _mm256_loadu_pd(t_mid.as_ptr()),
                _mm256_loadu_pd(dt.as_ptr()),
            );
            self.finish(l, &x4, t_mid, dt)
        }
    }

    /// The four steps from t[k] to t[k + 1] (a march's run) along `l`'s line, in lanes:
    /// t_mid and dt are (t[k] + t[k + 1]) · ½ and t[k + 1] − t[k], made in lanes. Lanes
    /// on the half-voxel edges are left to `finish_run`. Four t_mid in the line's inner
    /// span (most of a run through the buffer) take no bounds tests.
    ///
    /// # Safety
    /// As `steps_x4_lanes`.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub unsafe fn steps_x4_run(&self, l: &LineLanes, t: &[f64; 5]) -> StepsX4 {
        use std::arch::x86_64::*;
        // SAFETY: the caller's promise.
        unsafe {
            let (t0, t1) = (_mm256_setr_pd(t[0], t[1], t[2], t[3]), _mm256_setr_pd(t[1], t[2], t[3], t[4]));
            let t_mid = _mm256_mul_pd(_mm256_add_pd(t0, t1), _mm256_set1_pd(0.5));
            let dt = _mm256_sub_pd(t1, t0);
            // Without the bounds tests where they would pass.
            if super::dense_grey_avx2::in_inner_span(l, t_mid) {
                super::dense_grey_avx2::steps_x4::<false>(self, l, t_mid, dt)
            } else {
                super::dense_grey_avx2::steps_x4::<true>(self, l, t_mid, dt)
            }
        }
    }

    /// A run's steps (`steps_x4_run`) as arrays, its edge lanes taken one at a time.
    ///
    /// # Safety
    /// As `steps_x4_lanes`.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub unsafe fn finish_run(&self, l: &LineLanes, x4: &StepsX4, t: &[f64; 5]) -> GreySteps {
        let each = |f: fn(f64, f64) -> f64| std::array::from_fn(|k| f(t[k], t[k + 1]));
        // SAFETY: the caller's promise.
        unsafe { self.finish(l, x4, &each(|a, b| (a + b) * 0.5), &each(|a, b| b - a)) }
    }

    /// `x4` as arrays, its edge lanes (at `t_mid`, `dt` long) taken one at a time.
    ///
    /// # Safety
    /// As `steps_x4_lanes`.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn finish(&self, l: &LineLanes, x4: &StepsX4, t_mid: &[f64; 4], dt: &[f64; 4]) -> GreySteps {
        // SAFETY: the caller's promise.
        let mut steps = unsafe { x4.to_steps() };
        if x4.edge != 0 {
            self.edge_steps(&mut steps, x4.edge, l.line, l.ext, t_mid, dt);
        }
        steps
    }

    /// The extinctions of four steps, one at a time, and no exponentials (where there
    /// are no lanes).
    #[inline(always)]
    pub fn steps_x4_plain(&self, (vs_o, vs_d): (DVec3, DVec3), ext: GreyExtinction, t_mid: &[f64; 4]) -> GreySteps {
        let mut steps = GreySteps { se: [0.0; 4], e: [0.0; 4], exact: 0 };
        for (se, &t) in steps.se.iter_mut().zip(t_mid) {
            *se = self.extinction(vs_o + vs_d * t, ext);
        }
        steps
    }

    /// The extinction at `vs`: `ext.of(at(vs))` where `in_bounds_res` holds, 0 elsewhere.
    #[inline(always)]
    fn extinction(&self, vs: DVec3, ext: GreyExtinction) -> f32 {
        if in_bounds_res(self.res, vs) {
            ext.of(self.at(vs))
        } else {
            0.0
        }
    }

    /// The lanes of `edge`, inside the data window but not all eight corners (the half
    /// voxel below the first centres): clamped corners, one at a time.
    #[cold]
    #[inline(never)]
    fn edge_steps(
        &self,
        steps: &mut GreySteps,
        edge: u32,
        line: (DVec3, DVec3),
        ext: GreyExtinction,
        t_mid: &[f64; 4],
        dt: &[f64; 4],
    ) {
        let one = self.steps_x4_scalar(line, ext, t_mid, dt);
        for k in (0..4).filter(|k| edge >> k & 1 != 0) {
            (steps.se[k], steps.e[k]) = (one.se[k], one.e[k]);
            steps.exact = steps.exact & !(1 << k) | one.exact & 1 << k;
        }
    }

    /// Four steps one at a time, the lanes' definition: exponentials from `expf_fma`.
    pub fn steps_x4_scalar(
        &self,
        (vs_o, vs_d): (DVec3, DVec3),
        ext: GreyExtinction,
        t_mid: &[f64; 4],
        dt: &[f64; 4],
    ) -> GreySteps {
        let mut steps = self.steps_x4_plain((vs_o, vs_d), ext, t_mid);
        for k in 0..4 {
            if let Some(e) = expf_fma(-steps.se[k] * dt[k] as f32) {
                (steps.e[k], steps.exact) = (e, steps.exact | 1 << k);
            }
        }
        steps
    }
}

#[cfg(test)]
mod tests {
    use glam::DVec3;

    use super::*;
    use crate::field::buffer::Storage;
    use crate::field::{Mapping, VoxelBuffer};
    use crate::util::bbox::BBox;
    use crate::util::rand::Rand48;

    /// `DenseGrey` (a march's prepared lookups) gives `linear_dense_grey`'s bits
    /// everywhere: inside, on the half-voxel edges where `inner_at` hands over, outside,
    /// and at NaN; and `inner_at` answers exactly where all eight corners are inside.
    #[test]
    fn prepared_grey_lookups_give_linear_dense_grey_bits() {
        let res = [19, 11, 7];
        let m = Mapping::from_bounds(&BBox { min: DVec3::ZERO, max: DVec3::ONE }, res);
        let mut b = VoxelBuffer::dense(m);
        let mut rng = Rand48::new(9);
        for _ in 0..800 {
            let (i, j, k) =
                ((rng.nextf() * 19.0) as usize, (rng.nextf() * 11.0) as usize, (rng.nextf() * 7.0) as usize);
            b.add(i, j, k, [rng.nextf() as f32 * 3.0 - 1.0; 3]);
        }
        b.compact();
        let Storage::DenseGrey(g) = b.storage() else { panic!("grey voxels") };
        let prepared = DenseGrey::new(g);
        let edges = [-0.5, 0.0, 0.5, 0.5 + 1e-12, 1.0, 6.5 - 1e-12, 6.5, 7.0];
        let mut points: Vec<DVec3> = (0..5000)
            .map(|_| DVec3::new(rng.nextf_range(-1.0, 20.0), rng.nextf_range(-1.0, 12.0), rng.nextf_range(-1.0, 8.0)))
            .collect();
        points.extend(edges.iter().flat_map(|&z| edges.iter().map(move |&y| DVec3::new(y * 2.0, y, z))));
        points.push(DVec3::new(f64::NAN, 3.0, 3.0));
        let (mut inner, mut outer) = (0, 0);
        for p in points {
            let want = linear_dense_grey(g, p);
            assert_eq!(prepared.at(p).to_bits(), want.to_bits(), "at {p}");
            let q = p - DVec3::splat(0.5);
            let all_inside = (0..3).all(|a| q[a] >= 0.0 && q[a].floor() + 1.0 < res[a] as f64);
            match prepared.inner_at(p) {
                Some(v) => {
                    assert!(all_inside, "at {p}");
                    assert_eq!(v.to_bits(), want.to_bits(), "at {p}");
                    inner += 1;
                }
                None => {
                    assert!(!all_inside, "at {p}");
                    outer += 1;
                }
            }
        }
        assert!(inner > 1000 && outer > 1000, "{inner} inner, {outer} not");
    }

    /// `steps_x4_lanes` (or `_plain` where the processor has no lanes) gives four scalar steps'
    /// bits: lines through the buffer, along its faces and the half voxel under its first
    /// centres, from outside it, through NaN, with huge extinctions; every mix of wanted
    /// scales; and buffers whose axes have one voxel.
    #[test]
    fn four_steps_along_a_line_give_the_scalar_bits() {
        let mut rng = Rand48::new(11);
        let exts = [(Some(2.5), Some(0.75)), (Some(1.5), None), (None, Some(3.0)), (None, None), (Some(1e30), None)]
            .map(|(scattering, absorption)| GreyExtinction { scattering, absorption });
        for res in [[19, 11, 7], [2, 2, 2], [1, 5, 4], [33, 1, 2]] {
            let m = Mapping::from_bounds(&BBox { min: DVec3::ZERO, max: DVec3::ONE }, res);
            let mut b = VoxelBuffer::dense(m);
            for _ in 0..800 {
                let ijk = res.map(|n| (rng.nextf() * n as f64) as usize);
                b.add(ijk[0], ijk[1], ijk[2], [rng.nextf() as f32 * 3.0 - 1.0; 3]);
            }
            b.compact();
            let Storage::DenseGrey(g) = b.storage() else { panic!("grey voxels") };
            let voxels = DenseGrey::new(g);
            assert_eq!(voxels.lanes, has_avx2_fma() && !res.contains(&1), "{res:?}");
            let hi = res.map(|n| n as f64);
            let point = |rng: &mut Rand48| {
                DVec3::from(std::array::from_fn::<f64, 3, _>(|a| rng.nextf_range(-0.5, hi[a] - 0.5)))
            };
            let (mut counted, mut lit) = (0, 0);
            for i in 0..3000 {
                let (mut vs_o, mut vs_d) = (point(&mut rng), point(&mut rng) - point(&mut rng));
                if i % 7 == 0 {
                    vs_d[i % 3] = 0.0;
                }
                if i % 5 == 0 {
                    vs_o[i % 3] = [0.0, 0.5, 0.25][i % 3];
                }
                let t = [0.0, 0.25, 0.5, 1.0].map(|t: f64| t + rng.nextf());
                let t = if i == 0 { [f64::NAN, 0.0, f64::INFINITY, -0.0] } else { t };
                let dt = [0.1, 0.2, 0.05, 0.3].map(|d: f64| d * rng.nextf());
                let ext = exts[i % exts.len()];
                let got = if voxels.lanes() {
                    // SAFETY: lanes() holds.
                    unsafe { voxels.steps_x4_lanes(&voxels.line_lanes((vs_o, vs_d), ext), &t, &dt) }
                } else {
                    voxels.steps_x4_plain((vs_o, vs_d), ext, &t)
                };
                let want = voxels.steps_x4_scalar((vs_o, vs_d), ext, &t, &dt);
                let at = || format!("{res:?} {vs_o} {vs_d} {t:?} {ext:?}");
                assert_eq!(got.se.map(f32::to_bits), want.se.map(f32::to_bits), "{}", at());
                if voxels.lanes {
                    assert_eq!(got.exact, want.exact, "{}", at());
                    for k in (0..4).filter(|k| want.exact >> k & 1 != 0) {
                        assert_eq!(got.e[k].to_bits(), want.e[k].to_bits(), "{}", at());
                    }
                }
                counted += 4;
                lit += want.se.iter().filter(|&&s| s > 0.0).count();
            }
            assert!(lit > counted / 20 || res.contains(&1), "{res:?}: {lit} of {counted} lit");
        }
    }

    /// Runs of four (`steps_x4_run`, then `finish_run`) give four scalar steps' bits,
    /// with and without the bounds tests: lines that enter and leave the buffer, whose
    /// runs lie inside their inner span, across its ends and outside it. Within the span
    /// every point is inside the window with its eight corners.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn runs_give_the_scalar_bits_inside_the_inner_span_and_out() {
        if !has_avx2_fma() {
            eprintln!("skipped: the processor has no AVX2 and FMA");
            return;
        }
        let mut rng = Rand48::new(12);
        let ext = GreyExtinction { scattering: Some(2.5), absorption: Some(0.5) };
        let (mut within, mut across) = (0, 0);
        for res in [[19, 11, 7], [2, 2, 2], [40, 3, 33]] {
            let m = Mapping::from_bounds(&BBox { min: DVec3::ZERO, max: DVec3::ONE }, res);
            let mut b = VoxelBuffer::dense(m);
            crate::field::buffer::fill(&mut b, |i| [0.1 + (i * 37 % 101) as f32 / 50.0; 3]);
            b.compact();
            let Storage::DenseGrey(g) = b.storage() else { panic!("grey voxels") };
            let voxels = DenseGrey::new(g);
            let hi = res.map(|n| n as f64);
            for i in 0..2000 {
                // From beyond one side of the buffer to beyond the other, t in [0, 1].
                let mut ends = [0, 1].map(|_| DVec3::from(std::array::from_fn(|a| rng.nextf_range(-1.0, hi[a]))));
                if i % 4 == 0 {
                    ends[1][i % 3] = ends[0][i % 3];
                }
                let (vs_o, vs_d) = (ends[0], ends[1] - ends[0]);
                // SAFETY: lanes() holds (AVX2 and FMA, no axis of one voxel).
                let l = unsafe { voxels.line_lanes((vs_o, vs_d), ext) };
                let (lo, up) = l.inner_span();
                if lo <= up {
                    for k in 0..20 {
                        let t = lo + (up - lo) * k as f64 / 19.0;
                        let vs = vs_o + vs_d * t;
                        assert!((0..3).all(|a| vs[a] >= 0.5 && vs[a] <= hi[a] - 1.0), "{vs} at {t}");
                    }
                }
                let dt = 0.01 + 0.05 * rng.nextf();
                let mut t0 = -0.1;
                while t0 < 1.1 {
                    let t: [f64; 5] = std::array::from_fn(|k| t0 + dt * k as f64);
                    let each = |f: fn(f64, f64) -> f64| std::array::from_fn(|k| f(t[k], t[k + 1]));
                    let (t_mid, dts) = (each(|a, b| (a + b) * 0.5), each(|a, b| b - a));
                    let inside = t_mid.iter().filter(|&&t| lo <= t && t <= up).count();
                    (within, across) = (within + (inside == 4) as usize, across + (inside % 4 != 0) as usize);
                    // SAFETY: as above.
                    let got = unsafe { voxels.finish_run(&l, &voxels.steps_x4_run(&l, &t), &t) };
                    let want = voxels.steps_x4_scalar((vs_o, vs_d), ext, &t_mid, &dts);
                    let at = || format!("{res:?} {vs_o} {vs_d} {t:?}");
                    assert_eq!(got.se.map(f32::to_bits), want.se.map(f32::to_bits), "{}", at());
                    assert_eq!(got.exact, want.exact, "{}", at());
                    assert_eq!(got.e.map(f32::to_bits), want.e.map(f32::to_bits), "{}", at());
                    t0 += 4.0 * dt;
                }
            }
        }
        assert!(within > 10_000 && across > 1000, "{within} runs within the span, {across} across its ends");
    }
}
