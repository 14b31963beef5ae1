//! `perlin3` and `perlin3_vec` in AVX2, for processors that have it (chosen at run
//! time, per fBm evaluation): the eight corners of a lattice cell in the eight lanes of
//! one register, corner n in lane n (x = n & 1, y = n >> 1 & 1, z = n >> 2), so the
//! lookup3 hash and the gradients take half the instructions of the SSE2 kernel's two
//! registers. The same IEEE operations on the same operands in the same order as the
//! scalar version, so the same bits (`perlin::tests` checks it).
//!
//! Every function here needs AVX2: callers must have checked that the processor has it.

use std::arch::x86_64::*;

use super::perlin_sse2::HASH_INIT;

/// Each 32-bit lane rotated left by `L` (`R` = 32 − `L`).
#[target_feature(enable = "avx2")]
#[inline]
fn rot<const L: i32, const R: i32>(x: __m256i) -> __m256i {
    _mm256_or_si256(_mm256_slli_epi32::<L>(x), _mm256_srli_epi32::<R>(x))
}

/// lookup3 `final` mix, lane by lane; returns c.
#[target_feature(enable = "avx2")]
#[inline]
fn bjfinal(mut a: __m256i, mut b: __m256i, mut c: __m256i) -> __m256i {
    c = _mm256_sub_epi32(_mm256_xor_si256(c, b), rot::<14, 18>(b));
    a = _mm256_sub_epi32(_mm256_xor_si256(a, c), rot::<11, 21>(c));
    b = _mm256_sub_epi32(_mm256_xor_si256(b, a), rot::<25, 7>(a));
    c = _mm256_sub_epi32(_mm256_xor_si256(c, b), rot::<16, 16>(b));
    a = _mm256_sub_epi32(_mm256_xor_si256(a, c), rot::<4, 28>(c));
    b = _mm256_sub_epi32(_mm256_xor_si256(b, a), rot::<14, 18>(a));
    _mm256_sub_epi32(_mm256_xor_si256(c, b), rot::<24, 8>(b))
}

/// The corner hashes and the offsets from each corner to the point (x, y, z).
#[target_feature(enable = "avx2")]
#[inline]
fn corners(i: [i32; 3], f: [f32; 3]) -> (__m256i, [__m256; 3]) {
    let lattice = |c: i32, d: __m256i| _mm256_add_epi32(_mm256_set1_epi32(HASH_INIT.wrapping_add(c)), d);
    let x = lattice(i[0], _mm256_setr_epi32(0, 1, 0, 1, 0, 1, 0, 1));
    let y = lattice(i[1], _mm256_setr_epi32(0, 0, 1, 1, 0, 0, 1, 1));
    let z = lattice(i[2], _mm256_setr_epi32(0, 0, 0, 0, 1, 1, 1, 1));
    let (x1, y1, z1) = (f[0] - 1.0, f[1] - 1.0, f[2] - 1.0);
    let ox = _mm256_setr_ps(f[0], x1, f[0], x1, f[0], x1, f[0], x1);
    let oy = _mm256_setr_ps(f[1], f[1], y1, y1, f[1], f[1], y1, y1);
    let oz = _mm256_setr_ps(f[2], f[2], f[2], f[2], z1, z1, z1, z1);
    (bjfinal(x, y, z), [ox, oy, oz])
}

/// `perlin::grad` for the eight corners (only the low four bits of `h` are read).
#[target_feature(enable = "avx2")]
#[inline]
fn grad(h: __m256i, [x, y, z]: [__m256; 3]) -> __m256 {
    let h = _mm256_and_si256(h, _mm256_set1_epi32(15));
    // `blendv` takes its second operand where the mask is set.
    let select = |m: __m256i, a: __m256, b: __m256| _mm256_blendv_ps(b, a, _mm256_castsi256_ps(m));
    let u = select(_mm256_cmpgt_epi32(_mm256_set1_epi32(8), h), x, y);
    let x_or_z = select(
        _mm256_or_si256(_mm256_cmpeq_epi32(h, _mm256_set1_epi32(12)), _mm256_cmpeq_epi32(h, _mm256_set1_epi32(14))),
        x,
        z,
    );
    let v = select(_mm256_cmpgt_epi32(_mm256_set1_epi32(4), h), y, x_or_z);
    let sign_u = _mm256_slli_epi32::<31>(_mm256_and_si256(h, _mm256_set1_epi32(1)));
    let sign_v = _mm256_slli_epi32::<30>(_mm256_and_si256(h, _mm256_set1_epi32(2)));
    _mm256_add_ps(_mm256_xor_ps(u, _mm256_castsi256_ps(sign_u)), _mm256_xor_ps(v, _mm256_castsi256_ps(sign_v)))
}

/// `perlin::blend8`: x lerps four at a time, then y two at a time, then z.
#[target_feature(enable = "avx2")]
#[inline]
fn blend8(g: __m256, [u, v, w]: [f32; 3]) -> f32 {
    // Corners 0, 2 | 4, 6 (x = 0) against 1, 3 | 5, 7 (x = 1), in each half.
    let x0 = _mm256_shuffle_ps::<0b10_00_10_00>(g, g);
    let x1 = _mm256_shuffle_ps::<0b11_01_11_01>(g, g);
    let by_x = _mm256_add_ps(_mm256_mul_ps(_mm256_set1_ps(1.0 - u), x0), _mm256_mul_ps(_mm256_set1_ps(u), x1));
    // (y0z0, y1z0) in the low half, (y0z1, y1z1) in the high: interleaved to
    // y0z0, y0z1, y1z0, y1z1.
    let zs = _mm_unpacklo_ps(_mm256_castps256_ps128(by_x), _mm256_extractf128_ps::<1>(by_x));
    let (y0, y1) = (zs, _mm_movehl_ps(zs, zs));
    let by_y = _mm_add_ps(_mm_mul_ps(_mm_set1_ps(1.0 - v), y0), _mm_mul_ps(_mm_set1_ps(v), y1));
    let z0 = _mm_cvtss_f32(by_y);
    let z1 = _mm_cvtss_f32(_mm_shuffle_ps::<0b00_00_00_01>(by_y, by_y));
    0.9820 * ((1.0 - w) * z0 + w * z1)
}

/// Signed 3D noise from the cell (corner `i`, fraction `f`, fade weights `fade`).
#[target_feature(enable = "avx2")]
#[inline]
pub fn perlin3(i: [i32; 3], f: [f32; 3], fade: [f32; 3]) -> f32 {
    let (h, o) = corners(i, f);
    blend8(grad(h, o), fade)
}

/// Vector noise: channel k reads byte k of each corner's hash.
#[target_feature(enable = "avx2")]
#[inline]
pub fn perlin3_vec(i: [i32; 3], f: [f32; 3], fade: [f32; 3]) -> [f32; 3] {
    let (h, o) = corners(i, f);
    [
        blend8(grad(h, o), fade),
        blend8(grad(_mm256_srli_epi32::<8>(h), o), fade),
        blend8(grad(_mm256_srli_epi32::<16>(h), o), fade),
    ]
}
