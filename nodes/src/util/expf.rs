//! `f32::exp` as glibc computes it on processors with FMA (`__expf_fma`, glibc ≥ 2.27;
//! the algorithm is ARM's optimized-routines `expf`), so that shadow-ray lanes can take
//! their exponentials four at a time with the same bits as the scalar calls.
//!
//! exp(x) = 2^(k/32) · 2^(r/32), with x · 32/ln 2 = k + r: 2^(k/32) from a table of 32
//! doubles with k's high bits added to the exponent, 2^(r/32) by a cubic. The fused
//! operations are the ones glibc's FMA build has (its disassembly): k by one fused
//! multiply-add with the rounding shift, r by one fused multiply-subtract, and the cubic
//! by three. |x| ≥ 88 and NaN take glibc's own special cases: the functions here answer
//! None there, and callers use `f32::exp`.

/// 2^(i/32) as bits, less i << 47 (`__exp2f_data.tab`).
const TAB: [u64; 32] = [
    0x3ff0000000000000,
    0x3fefd9b0d3158574,
    0x3fefb5586cf9890f,
    0x3fef9301d0125b51,
    0x3fef72b83c7d517b,
    0x3fef54873168b9aa,
    0x3fef387a6e756238,
    0x3fef1e9df51fdee1,
    0x3fef06fe0a31b715,
    0x3feef1a7373aa9cb,
    0x3feedea64c123422,
    0x3feece086061892d,
    0x3feebfdad5362a27,
    0x3feeb42b569d4f82,
    0x3feeab07dd485429,
    0x3feea47eb03a5585,
    0x3feea09e667f3bcd,
    0x3fee9f75e8ec5f74,
    0x3feea11473eb0187,
    0x3feea589994cce13,
    0x3feeace5422aa0db,
    0x3feeb737b0cdc5e5,
    0x3feec49182a3f090,
    0x3feed503b23e255d,
    0x3feee89f995ad3ad,
    0x3feeff76f2fb5e47,
    0x3fef199bdd85529c,
    0x3fef3720dcef9069,
    0x3fef5818dcfba487,
    0x3fef7c97337b9b5f,
    0x3fefa4afa2a490da,
    0x3fefd0765b6e4540,
];
/// 32 / ln 2.
const INV_LN2_N: u64 = 0x40471547652b82fe;
/// 1.5 · 2^52: adding it rounds to an integer, kept in the low bits.
const SHIFT: u64 = 0x4338000000000000;
/// The cubic for 2^(r/32), highest power first.
const POLY: [u64; 3] = [0x3ebc6af84b912394, 0x3f2ebfce50fac4f3, 0x3f962e42ff0c52d6];

/// The biased exponent's top bits of 88.0f32: |x| at or above it (or NaN) is glibc's
/// special path.
const TOP12_88: u32 = 0x42b;

#[inline(always)]
fn f(bits: u64) -> f64 {
    f64::from_bits(bits)
}

/// glibc's `expf(x)` where |x| < 88, None elsewhere (and for NaN). `mul_add` is fused
/// everywhere (a software fma where the processor has none), so this is also the one
/// answer on every machine.
#[inline]
pub fn expf_fma(x: f32) -> Option<f32> {
    if (x.to_bits() >> 20) & 0x7ff >= TOP12_88 {
        return None;
    }
    let xd = x as f64;
    let kd = f(INV_LN2_N).mul_add(xd, f(SHIFT));
    let ki = kd.to_bits();
    let kd = kd - f(SHIFT);
    let r = f(INV_LN2_N).mul_add(xd, -kd);
    let s = f(TAB[(ki % 32) as usize].wrapping_add(ki << 47));
    let z = f(POLY[0]).mul_add(r, f(POLY[1]));
    let r2 = r * r;
    let y = f(POLY[2]).mul_add(r, 1.0);
    let y = z.mul_add(r2, y);
    Some((y * s) as f32)
}

/// Whether this processor has AVX2 and FMA (detected once, then cached loads): what the
/// lanes need, and where glibc's `expf` is the FMA build that `expf_fma` follows.
#[cfg(target_arch = "x86_64")]
#[inline]
pub(crate) fn has_avx2_fma() -> bool {
    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
}

#[cfg(not(target_arch = "x86_64"))]
pub(crate) fn has_avx2_fma() -> bool {
    false
}

/// `x.map(f32::exp)`, in one call of `expf_fma_x4` where the processor has AVX2 and FMA
/// (there glibc's `expf` is `expf_fma`): the same bits for a third of the calls.
#[inline]
pub fn exp3(x: [f32; 3]) -> [f32; 3] {
    #[cfg(target_arch = "x86_64")]
    if has_avx2_fma() {
        // SAFETY: the processor has AVX2 and FMA.
        return unsafe { exp3_lanes(x) };
    }
    x.map(f32::exp)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn exp3_lanes(x: [f32; 3]) -> [f32; 3] {
    use std::arch::x86_64::*;
    // SAFETY: the caller's target features are this function's.
    let (e, exact) = unsafe { expf_fma_x4(_mm_setr_ps(x[0], x[1], x[2], 0.0)) };
    let mut out = [0.0f32; 4];
    // SAFETY: `out` holds four f32.
    unsafe { _mm_storeu_ps(out.as_mut_ptr(), e) };
    if exact & 0b111 != 0b111 {
        return x.map(f32::exp);
    }
    [out[0], out[1], out[2]]
}

/// `expf_fma` in four lanes: the values, and the lanes (bit k for lane k) where it
/// answers; the others hold no value.
///
/// # Safety
/// The processor must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
pub(crate) unsafe fn expf_fma_x4(x: std::arch::x86_64::__m128) -> (std::arch::x86_64::__m128, i32) {
    use std::arch::x86_64::*;
    let top = _mm_and_si128(_mm_srli_epi32::<20>(_mm_castps_si128(x)), _mm_set1_epi32(0x7ff));
    let ok = _mm_cmplt_epi32(top, _mm_set1_epi32(TOP12_88 as i32));
    let xd = _mm256_cvtps_pd(x);
    let (inv, shift) = (_mm256_set1_pd(f(INV_LN2_N)), _mm256_set1_pd(f(SHIFT)));
    let kd = _mm256_fmadd_pd(inv, xd, shift);
    let ki = _mm256_castpd_si256(kd);
    let kd = _mm256_sub_pd(kd, shift);
    let r = _mm256_fmsub_pd(inv, xd, kd);
    let i = _mm256_and_si256(ki, _mm256_set1_epi64x(31));
    // SAFETY: every index is below 32.
    let t = unsafe { _mm256_i64gather_epi64::<8>(TAB.as_ptr().cast(), i) };
    let s = _mm256_castsi256_pd(_mm256_add_epi64(t, _mm256_slli_epi64::<47>(ki)));
    let z = _mm256_fmadd_pd(_mm256_set1_pd(f(POLY[0])), r, _mm256_set1_pd(f(POLY[1])));
    let r2 = _mm256_mul_pd(r, r);
    let y = _mm256_fmadd_pd(_mm256_set1_pd(f(POLY[2])), r, _mm256_set1_pd(1.0));
    let y = _mm256_fmadd_pd(z, r2, y);
    (_mm256_cvtpd_ps(_mm256_mul_pd(y, s)), _mm_movemask_ps(_mm_castsi128_ps(ok)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::rand::Rand48;

    /// Whether glibc's `expf` here is its FMA build, the one `expf_fma` follows.
    fn glibc_takes_fma() -> bool {
        has_avx2_fma()
    }

    /// The inputs: every float in [-1, -0] whose low 8 bits are 0, random ones over
    /// (-88, 88), the edges of the special path, zeros, infinities, NaN.
    fn inputs() -> Vec<f32> {
        let mut rng = Rand48::new(21);
        let mut xs: Vec<f32> = (0x8000_0000u32..=0xbf80_0000).step_by(256).map(f32::from_bits).collect();
        xs.extend((0..200_000).map(|_| rng.nextf_range(-88.0, 88.0) as f32));
        xs.extend((0..20_000).map(|_| -(rng.nextf() as f32) * 1e-3));
        let edge = f32::from_bits(TOP12_88 << 20);
        for e in [edge, -edge, f32::from_bits(edge.to_bits() - 1), -f32::from_bits(edge.to_bits() - 1)] {
            xs.push(e);
        }
        xs.extend([0.0, -0.0, 1e-30, -1e-30, f32::MIN_POSITIVE, f32::INFINITY, f32::NEG_INFINITY, f32::NAN]);
        xs.extend([-100.0, -103.5, -104.0, 89.0]);
        xs
    }

    #[test]
    fn the_fused_expf_is_glibcs_where_it_answers() {
        let mut answered = 0;
        for x in inputs() {
            let Some(e) = expf_fma(x) else {
                assert!(x.is_nan() || x.abs() >= 88.0, "{x}");
                continue;
            };
            assert!(x.abs() < 88.0, "{x}");
            answered += 1;
            if glibc_takes_fma() {
                assert_eq!(e.to_bits(), x.exp().to_bits(), "exp({x:e})");
            } else {
                assert!((e - x.exp()).abs() <= 2.0 * f32::EPSILON * e, "exp({x:e})");
            }
        }
        assert!(answered > 250_000, "{answered}");
    }

    #[test]
    fn three_at_once_are_three_calls() {
        let xs = inputs();
        for x in xs.chunks_exact(3) {
            let x = [x[0], x[1], x[2]];
            assert_eq!(exp3(x).map(f32::to_bits), x.map(|v| v.exp().to_bits()), "{x:?}");
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn four_lanes_give_the_scalar_bits() {
        use std::arch::x86_64::*;
        if !glibc_takes_fma() {
            eprintln!("skipped: this processor has no AVX2 and FMA");
            return;
        }
        for xs in inputs().chunks_exact(4) {
            let mut got = [0.0f32; 4];
            // SAFETY: the processor has AVX2 and FMA (checked above); `got` holds four.
            let mask = unsafe {
                let (v, mask) = expf_fma_x4(_mm_loadu_ps(xs.as_ptr()));
                _mm_storeu_ps(got.as_mut_ptr(), v);
                mask
            };
            for k in 0..4 {
                let want = expf_fma(xs[k]);
                assert_eq!(mask >> k & 1 != 0, want.is_some(), "{}", xs[k]);
                if let Some(w) = want {
                    assert_eq!(got[k].to_bits(), w.to_bits(), "exp({:e})", xs[k]);
                }
            }
        }
    }
}
