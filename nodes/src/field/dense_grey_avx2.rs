//! Four steps of a shadow ray through grey dense voxels in AVX2 lanes:
//! `DenseGrey::steps_x4_lanes`'s kernel, for processors that have AVX2 and FMA (chosen per
//! ray, in `DenseGrey::new`).
//!
//! Lane k takes the point `vs_o + vs_d · t_mid[k]`. Positions, bounds and weights are
//! the scalar lookup's f64 operations in four f64 lanes; each lookup's eight corners come
//! from four 64-bit gathers, since corners x and x + 1 lie side by side; the blend is the
//! scalar's f32 operations in the same order: along z and y on the pairs as gathered
//! (each weight beside itself), then, the pairs taken apart, along x. The extinction
//! and its exponential (`expf_fma_x4`) follow, lane by lane. So every lane has
//! `DenseGrey::steps_x4_scalar`'s bits (`dense_grey::tests` checks it). A run's four
//! steps inside the line's inner span skip the bounds tests (`inner_span`).
//!
//! Every function here needs AVX2 and FMA: callers must have checked that the processor
//! has them.

use std::arch::x86_64::*;

use glam::DVec3;

use super::dense_grey::{DenseGrey, GreyExtinction, GreySteps};
use crate::util::expf::expf_fma_x4;

/// A line's constants in lanes, broadcast once per ray (`DenseGrey::line_lanes`): the
/// kernel reads them as memory operands, not building them again at every step. The
/// line and scales themselves serve the lanes taken one at a time.
#[derive(Clone, Copy)]
pub struct LineLanes {
    o: [__m256d; 3],
    d: [__m256d; 3],
    hi: [__m256d; 3],
    sy: __m128i,
    sz: __m128i,
    /// A scale, and all ones where it is wanted (0 and 0 where not).
    scattering: [__m128; 2],
    absorption: [__m128; 2],
    /// The ends of the t over which the line is inside the window with all eight
    /// corners (`inner_span`), in lanes: four steps there take no bounds tests
    /// (`steps_x4_run`).
    inner: [__m256d; 2],
    pub(super) line: (DVec3, DVec3),
    pub(super) ext: GreyExtinction,
}

impl LineLanes {
    /// The line's inner span (`inner_span`).
    #[cfg(test)]
    pub(super) fn inner_span(&self) -> (f64, f64) {
        // SAFETY: a LineLanes is made only where the processor has AVX (line_lanes).
        unsafe { (_mm256_cvtsd_f64(self.inner[0]), _mm256_cvtsd_f64(self.inner[1])) }
    }
}

/// `LineLanes` for the line `vs_o + vs_d · t` through `g`, with the scales `ext`.
///
/// # Safety
/// The processor must have AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
#[inline]
pub(super) unsafe fn line_lanes(g: &DenseGrey, (vs_o, vs_d): (DVec3, DVec3), ext: GreyExtinction) -> LineLanes {
    let splat = |v: DVec3| [v.x, v.y, v.z].map(|x| _mm256_set1_pd(x));
    let inner = inner_span((vs_o, vs_d), g.inner_hi);
    let scale =
        |s: Option<f32>| [_mm_set1_ps(s.unwrap_or(0.0)), _mm_castsi128_ps(_mm_set1_epi32(-(s.is_some() as i32)))];
    LineLanes {
        o: splat(vs_o),
        d: splat(vs_d),
        hi: g.inner_hi.map(|h| _mm256_set1_pd(h)),
        sy: _mm_set1_epi32(g.sy as i32),
        sz: _mm_set1_epi32(g.sz as i32),
        scattering: scale(ext.scattering),
        absorption: scale(ext.absorption),
        inner: [_mm256_set1_pd(inner.0), _mm256_set1_pd(inner.1)],
        line: (vs_o, vs_d),
        ext,
    }
}

/// The span [lo, hi] of t over which the line's point `vs_o + vs_d · t`, as `lookups`
/// makes it, lies within [½, res − 1] on every axis: there it is inside the data window
/// (0 ≤ vs ≤ res − 1) and so are its eight corners (0 ≤ vs − ½ < res − 1), so both of
/// `lookups`' tests pass. Along each axis the point is monotonic in t (a product, then a
/// sum, each rounded monotonically), so the two ends, tested as `lookups` would, stand
/// for every t between them. An empty span (lo > hi) where they fail.
fn inner_span((vs_o, vs_d): (DVec3, DVec3), hi: [f64; 3]) -> (f64, f64) {
    const EMPTY: (f64, f64) = (f64::INFINITY, f64::NEG_INFINITY);
    let (o, d) = (vs_o.to_array(), vs_d.to_array());
    let (mut lo_t, mut hi_t) = (f64::NEG_INFINITY, f64::INFINITY);
    // An axis the line does not move along is tested at the ends.
    for a in (0..3).filter(|&a| d[a] != 0.0) {
        let (ta, tb) = ((0.5 - o[a]) / d[a], (hi[a] - o[a]) / d[a]);
        (lo_t, hi_t) = (lo_t.max(ta.min(tb)), hi_t.min(ta.max(tb)));
    }
    // A millionth of the span in from each end, past the divisions' rounding.
    let margin = (hi_t - lo_t) * 1e-6;
    let (lo_t, hi_t) = (lo_t + margin, hi_t - margin);
    let inner = |t: f64| {
        (0..3).all(|a| {
            let v = o[a] + d[a] * t;
            0.5 <= v && v <= hi[a]
        })
    };
    if lo_t <= hi_t && inner(lo_t) && inner(hi_t) {
        (lo_t, hi_t)
    } else {
        EMPTY
    }
}

/// Four steps in lanes: the extinctions, and Beer-Lambert's exp(−σ · dt) (PVR 9.6) where
/// `exact` has the lane's bit; `edge`, the lanes inside the data window (`in_bounds_res`)
/// without all eight corners inside it (`DenseGrey::inner_at`), whose steps are not the
/// lookup's and are taken one at a time.
#[derive(Clone, Copy)]
pub struct StepsX4 {
    pub se: __m128,
    pub e: __m128,
    pub exact: u32,
    pub edge: u32,
}

impl StepsX4 {
    /// T after the four steps in order, each multiplying it by its exponential where its
    /// extinction is positive (`grey_updates`' products, in registers), where every lane
    /// is the scalar step's; None elsewhere.
    ///
    /// # Safety
    /// The processor must have AVX2 (the caller is compiled for it, so that this inlines).
    #[inline(always)]
    pub unsafe fn transmit(&self, t_e: f32) -> Option<f32> {
        if self.exact != 0b1111 || self.edge != 0 {
            return None;
        }
        // SAFETY: the caller's promise.
        unsafe {
            let f = _mm_blendv_ps(_mm_set1_ps(1.0), self.e, _mm_cmpgt_ps(self.se, _mm_setzero_ps()));
            let t_e = t_e * _mm_cvtss_f32(f);
            let t_e = t_e * _mm_cvtss_f32(_mm_movehdup_ps(f));
            let t_e = t_e * _mm_cvtss_f32(_mm_movehl_ps(f, f));
            Some(t_e * _mm_cvtss_f32(_mm_shuffle_ps::<0b11>(f, f)))
        }
    }

    /// The steps as arrays (lanes not `exact` hold no exponential, `edge` lanes no value).
    ///
    /// # Safety
    /// As `transmit`.
    #[inline(always)]
    pub unsafe fn to_steps(&self) -> GreySteps {
        let mut steps = GreySteps { se: [0.0; 4], e: [0.0; 4], exact: self.exact };
        // SAFETY: each array holds four f32.
        unsafe { (_mm_storeu_ps(steps.se.as_mut_ptr(), self.se), _mm_storeu_ps(steps.e.as_mut_ptr(), self.e)) };
        steps
    }
}

/// Whether every lane's t lies in the line's inner span: where it does, a run's
/// steps may be `steps_x4::<false>`'s.
///
/// # Safety
/// The processor must have AVX2 (the caller is compiled for it, so that this inlines).
#[inline(always)]
pub(super) unsafe fn in_inner_span(l: &LineLanes, t_mid: __m256d) -> bool {
    // SAFETY: the caller's promise.
    unsafe {
        let [lo, hi] = l.inner;
        let within = _mm256_and_pd(_mm256_cmp_pd::<_CMP_LE_OQ>(lo, t_mid), _mm256_cmp_pd::<_CMP_LE_OQ>(t_mid, hi));
        _mm256_movemask_pd(within) == 0b1111
    }
}

/// The four steps at `t_mid`, `dt` long, along `l`'s line; with the bounds tests
/// (`TESTED`), or without them where every lane's t lies in the line's inner span
/// (`inner_span`), where they would pass: the same bits.
///
/// # Safety
/// The processor must have AVX2 and FMA, every axis of `g` two voxels or more, and every
/// index into `g.data` must fit in an i32 (what `DenseGrey::new` checks); without
/// `TESTED`, every lane's t in the line's inner span (`in_inner_span`).
#[target_feature(enable = "avx2,fma")]
#[inline]
pub(super) unsafe fn steps_x4<const TESTED: bool>(
    g: &DenseGrey,
    l: &LineLanes,
    t_mid: __m256d,
    dt: __m256d,
) -> StepsX4 {
    // SAFETY: the contract is this function's.
    let (v, inside, inner) = unsafe { lookups::<TESTED>(g, l, t_mid) };
    // ext.of(v): each term a product, or +0 where not wanted; +0 outside the window.
    let term = |[scale, on]: [__m128; 2]| _mm_and_ps(_mm_mul_ps(scale, v), on);
    let se = _mm_and_ps(_mm_add_ps(term(l.scattering), term(l.absorption)), inside);
    // exp(−se · dt), dt in f32.
    let dt = _mm256_cvtpd_ps(dt);
    let (e, exact) = expf_fma_x4(_mm_mul_ps(_mm_xor_ps(se, _mm_set1_ps(-0.0)), dt));
    let (inside, inner) = (_mm_movemask_ps(inside) as u32, _mm_movemask_ps(inner) as u32);
    StepsX4 { se, e, exact: exact as u32, edge: inside & !inner }
}

/// The four lookups' values, the lanes inside the data window and the lanes whose eight
/// corners all lie inside it, as 32-bit lane masks. A value is the lookup's only in a
/// lane that is both. Without `TESTED`, every lane is both (the caller's promise: its t
/// lies in the inner span) and the masks are all ones, untested.
///
/// # Safety
/// As `steps_x4`.
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn lookups<const TESTED: bool>(g: &DenseGrey, l: &LineLanes, t: __m256d) -> (__m128, __m128, __m128) {
    // o + d · t, as DVec3's mul then add.
    let along = |a: usize| _mm256_add_pd(l.o[a], _mm256_mul_pd(l.d[a], t));
    let vs = [along(0), along(1), along(2)];
    let zero = _mm256_setzero_pd();
    let half = _mm256_set1_pd(0.5);
    let all = _mm256_castsi256_pd(_mm256_set1_epi64x(-1));
    let (mut inside, mut inner) = (all, all);
    let mut p = [zero; 3];
    for a in 0..3 {
        // inner_at's p = vs − ½.
        p[a] = _mm256_sub_pd(vs[a], half);
        if !TESTED {
            continue;
        }
        let hi = l.hi[a];
        // in_bounds_res: 0 ≤ vs ≤ res − 1 (ordered: NaN is outside).
        let ok = _mm256_and_pd(_mm256_cmp_pd::<_CMP_GE_OQ>(vs[a], zero), _mm256_cmp_pd::<_CMP_LE_OQ>(vs[a], hi));
        inside = _mm256_and_pd(inside, ok);
        // inner_at: 0 ≤ p < res − 1.
        let ok = _mm256_and_pd(_mm256_cmp_pd::<_CMP_GE_OQ>(p[a], zero), _mm256_cmp_pd::<_CMP_LT_OQ>(p[a], hi));
        inner = _mm256_and_pd(inner, ok);
    }
    // Lanes not inner load nothing (the gathers' mask): their indices and weights may be
    // anything, and so their values, which no caller reads. The indices do not wait for
    // the bounds tests.
    // 0 ≤ p < 2^31: truncation is the floor, as the scalar's `as i64`.
    let c = p.map(|p| _mm256_cvttpd_epi32(p));
    // Weights toward the lower corner, (c + 1) − p in f64, then f32; and 1 − f1.
    let f1 = std::array::from_fn::<_, 3, _>(|a| {
        let c1 = _mm256_cvtepi32_pd(_mm_add_epi32(c[a], _mm_set1_epi32(1)));
        _mm256_cvtpd_ps(_mm256_sub_pd(c1, p[a]))
    });
    let f2 = f1.map(|f| _mm_sub_ps(_mm_set1_ps(1.0), f));
    let base = _mm_add_epi32(c[0], _mm_add_epi32(_mm_mullo_epi32(c[1], l.sy), _mm_mullo_epi32(c[2], l.sz)));
    // Corners (x, x + 1) at base + o, side by side: [x1 x2] per lane.
    let data = g.data.as_ptr().cast::<i64>();
    let pair = |at: __m128i| {
        // SAFETY: at + 1 < data.len() in every lane not masked off (the contract).
        let (zero, mask) = (_mm256_setzero_si256(), _mm256_castpd_si256(inner));
        _mm256_castsi256_ps(unsafe { _mm256_mask_i32gather_epi64::<4>(zero, data, at, mask) })
    };
    let (base_y, base_z) = (_mm_add_epi32(base, l.sy), _mm_add_epi32(base, l.sz));
    let (a, b, c, d) = (pair(base), pair(base_z), pair(base_y), pair(_mm_add_epi32(base_y, l.sz)));
    // Each lane's weight beside itself, for both corners of its pair.
    let twice =
        |f: __m128| _mm256_permutevar8x32_ps(_mm256_castps128_ps256(f), _mm256_setr_epi32(0, 0, 1, 1, 2, 2, 3, 3));
    let (f1z, f2z, f1y, f2y) = (twice(f1[2]), twice(f2[2]), twice(f1[1]), twice(f2[1]));
    // f1z·a + f2z·b, f1z·c + f2z·d, then f1y·(…) + f2y·(…): strided_grey's order.
    let y1 = _mm256_add_ps(_mm256_mul_ps(f1z, a), _mm256_mul_ps(f2z, b));
    let y2 = _mm256_add_ps(_mm256_mul_ps(f1z, c), _mm256_mul_ps(f2z, d));
    // The pairs apart: [x1 lanes | x2 lanes].
    let deinterleave = _mm256_setr_epi32(0, 2, 4, 6, 1, 3, 5, 7);
    let x = _mm256_permutevar8x32_ps(_mm256_add_ps(_mm256_mul_ps(f1y, y1), _mm256_mul_ps(f2y, y2)), deinterleave);
    let (x1, x2) = (_mm256_castps256_ps128(x), _mm256_extractf128_ps::<1>(x));
    let v = _mm_add_ps(_mm_mul_ps(f1[0], x1), _mm_mul_ps(f2[0], x2));
    // 64-bit lane masks to 32-bit ones.
    let narrow = |m: __m256d| _mm256_castps256_ps128(_mm256_permutevar8x32_ps(_mm256_castpd_ps(m), deinterleave));
    (v, narrow(inside), narrow(inner))
}
