//! `perlin3` and `perlin3_vec` in SSE2 (every x86-64 has it): the eight corners of a
//! lattice cell in two registers of four lanes, z = 0 (corners 0–3) and z = 1 (corners
//! 4–7), the lanes of each holding x = 0, 1, 0, 1 and y = 0, 0, 1, 1.
//!
//! Written out with intrinsics because the compiler's own vectorisation of the scalar
//! loop is fragile: small changes to `grad`, or `-C target-cpu=native`, turn it into
//! branches and make noise up to three times slower. Every step is the scalar
//! version's IEEE operation on the same operands in the same order (the sign is
//! flipped by its bit, as negation does), so the values are the same bit for bit;
//! `perlin::tests` checks that against the scalar version.

use std::arch::x86_64::*;

/// `perlin::HASH_INIT` as the signed lanes take it (the AVX2 kernel's too).
pub(super) const HASH_INIT: i32 = super::perlin::HASH_INIT as i32;

/// The cell's corner hashes and the offsets from each corner to the point.
struct Corners {
    /// lookup3 hashes of corners 0–3 and 4–7.
    hash: [__m128i; 2],
    /// Offsets from each corner to the point, per axis ([x, y, z][lane]).
    offset: [[__m128; 2]; 3],
}

/// Each 32-bit lane rotated left by `L` (`R` = 32 − `L`).
#[target_feature(enable = "sse2")]
#[inline]
fn rot<const L: i32, const R: i32>(x: __m128i) -> __m128i {
    _mm_or_si128(_mm_slli_epi32::<L>(x), _mm_srli_epi32::<R>(x))
}

/// lookup3 `final` mix, lane by lane; returns c.
#[target_feature(enable = "sse2")]
#[inline]
fn bjfinal(mut a: __m128i, mut b: __m128i, mut c: __m128i) -> __m128i {
    c = _mm_sub_epi32(_mm_xor_si128(c, b), rot::<14, 18>(b));
    a = _mm_sub_epi32(_mm_xor_si128(a, c), rot::<11, 21>(c));
    b = _mm_sub_epi32(_mm_xor_si128(b, a), rot::<25, 7>(a));
    c = _mm_sub_epi32(_mm_xor_si128(c, b), rot::<16, 16>(b));
    a = _mm_sub_epi32(_mm_xor_si128(a, c), rot::<4, 28>(c));
    b = _mm_sub_epi32(_mm_xor_si128(b, a), rot::<14, 18>(a));
    _mm_sub_epi32(_mm_xor_si128(c, b), rot::<24, 8>(b))
}

#[target_feature(enable = "sse2")]
#[inline]
fn corners(i: [i32; 3], f: [f32; 3]) -> Corners {
    // Lanes are listed from the highest down (`_mm_set_*` order): x 1, 0, 1, 0; y 1, 1, 0, 0.
    let x = _mm_add_epi32(_mm_set1_epi32(HASH_INIT.wrapping_add(i[0])), _mm_set_epi32(1, 0, 1, 0));
    let y = _mm_add_epi32(_mm_set1_epi32(HASH_INIT.wrapping_add(i[1])), _mm_set_epi32(1, 1, 0, 0));
    let z0 = _mm_set1_epi32(HASH_INIT.wrapping_add(i[2]));
    let z1 = _mm_set1_epi32(HASH_INIT.wrapping_add(i[2].wrapping_add(1)));
    let ox = _mm_set_ps(f[0] - 1.0, f[0], f[0] - 1.0, f[0]);
    let oy = _mm_set_ps(f[1] - 1.0, f[1] - 1.0, f[1], f[1]);
    Corners {
        hash: [bjfinal(x, y, z0), bjfinal(x, y, z1)],
        offset: [[ox; 2], [oy; 2], [_mm_set1_ps(f[2]), _mm_set1_ps(f[2] - 1.0)]],
    }
}

/// `(m & a) | (!m & b)`.
#[target_feature(enable = "sse2")]
#[inline]
fn select(m: __m128i, a: __m128, b: __m128) -> __m128 {
    let m = _mm_castsi128_ps(m);
    _mm_or_ps(_mm_and_ps(m, a), _mm_andnot_ps(m, b))
}

/// `perlin::grad` for four corners: `h` is the hash (only its low four bits are read).
#[target_feature(enable = "sse2")]
#[inline]
fn grad(h: __m128i, x: __m128, y: __m128, z: __m128) -> __m128 {
    let h = _mm_and_si128(h, _mm_set1_epi32(15));
    let u = select(_mm_cmplt_epi32(h, _mm_set1_epi32(8)), x, y);
    let xz = select(_mm_or_si128(_mm_cmpeq_epi32(h, _mm_set1_epi32(12)), _mm_cmpeq_epi32(h, _mm_set1_epi32(14))), x, z);
    let v = select(_mm_cmplt_epi32(h, _mm_set1_epi32(4)), y, xz);
    let sign_u = _mm_slli_epi32::<31>(_mm_and_si128(h, _mm_set1_epi32(1)));
    let sign_v = _mm_slli_epi32::<30>(_mm_and_si128(h, _mm_set1_epi32(2)));
    let u = _mm_xor_ps(u, _mm_castsi128_ps(sign_u));
    let v = _mm_xor_ps(v, _mm_castsi128_ps(sign_v));
    _mm_add_ps(u, v)
}

/// `perlin::blend8`: x lerps four at a time, then y two at a time, then z.
#[target_feature(enable = "sse2")]
#[inline]
fn blend8([g0, g1]: [__m128; 2], [u, v, w]: [f32; 3]) -> f32 {
    let lerp =
        |t: f32, a: __m128, b: __m128| _mm_add_ps(_mm_mul_ps(_mm_set1_ps(1.0 - t), a), _mm_mul_ps(_mm_set1_ps(t), b));
    // Corners 0, 2, 4, 6 (x = 0) against 1, 3, 5, 7 (x = 1).
    let x0 = _mm_shuffle_ps::<0b10_00_10_00>(g0, g1);
    let x1 = _mm_shuffle_ps::<0b11_01_11_01>(g0, g1);
    let by_x = lerp(u, x0, x1); // y0z0, y1z0, y0z1, y1z1
    let y0 = _mm_shuffle_ps::<0b00_00_10_00>(by_x, by_x); // y0z0, y0z1
    let y1 = _mm_shuffle_ps::<0b00_00_11_01>(by_x, by_x); // y1z0, y1z1
    let by_y = lerp(v, y0, y1);
    let z0 = _mm_cvtss_f32(by_y);
    let z1 = _mm_cvtss_f32(_mm_shuffle_ps::<0b00_00_00_01>(by_y, by_y));
    0.9820 * ((1.0 - w) * z0 + w * z1)
}

/// Signed 3D noise from the cell (corner `i`, fraction `f`, fade weights `fade`).
#[inline(always)]
pub fn perlin3(i: [i32; 3], f: [f32; 3], fade: [f32; 3]) -> f32 {
    // SAFETY: SSE2 is part of the x86-64 baseline; every x86-64 processor has it.
    unsafe { perlin3_sse2(i, f, fade) }
}

/// Vector noise: channel k reads byte k of each corner's hash.
#[inline(always)]
pub fn perlin3_vec(i: [i32; 3], f: [f32; 3], fade: [f32; 3]) -> [f32; 3] {
    // SAFETY: as for `perlin3`.
    unsafe { perlin3_vec_sse2(i, f, fade) }
}

#[target_feature(enable = "sse2")]
#[inline]
fn perlin3_sse2(i: [i32; 3], f: [f32; 3], fade: [f32; 3]) -> f32 {
    let c = corners(i, f);
    let [ox, oy, oz] = c.offset;
    let g = [0, 1].map(|l| grad(c.hash[l], ox[l], oy[l], oz[l]));
    blend8(g, fade)
}

#[target_feature(enable = "sse2")]
#[inline]
fn perlin3_vec_sse2(i: [i32; 3], f: [f32; 3], fade: [f32; 3]) -> [f32; 3] {
    let c = corners(i, f);
    let [ox, oy, oz] = c.offset;
    let channel = |shift: i32| {
        let g = [0, 1].map(|l| grad(_mm_srl_epi32(c.hash[l], _mm_cvtsi32_si128(shift)), ox[l], oy[l], oz[l]));
        blend8(g, fade)
    };
    [channel(0), channel(8), channel(16)]
}
