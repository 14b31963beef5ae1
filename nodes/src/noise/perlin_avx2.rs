//! Noise in AVX2, for processors that have it (chosen at run time, per fBm evaluation).
//! `perlin3` takes one point, with the eight corners of its lattice cell in the eight
//! lanes of one register, corner n in lane n (x = n & 1, y = n >> 1 & 1, z = n >> 2),
//! so the lookup3 hash and the gradients take half the instructions of the SSE2
//! kernel's two registers (a bounded fBm, octave by octave). `perlin3_x8` and
//! `perlin3_vec_x8` take eight points, one per lane (a full fBm's octaves). The same
//! IEEE operations on the same operands in the same order as the scalar version, so
//! the same bits (`perlin::tests` checks it).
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

/// Corner n's step from the cell's corner on each axis (0 or 1), in lane n: x = n & 1,
/// y = n >> 1 & 1, z = n >> 2.
#[target_feature(enable = "avx2")]
#[inline]
fn corner_steps() -> [__m256i; 3] {
    [
        _mm256_setr_epi32(0, 1, 0, 1, 0, 1, 0, 1),
        _mm256_setr_epi32(0, 0, 1, 1, 0, 0, 1, 1),
        _mm256_setr_epi32(0, 0, 0, 0, 1, 1, 1, 1),
    ]
}

/// The corner hashes and the offsets from each corner to the point (x, y, z).
#[target_feature(enable = "avx2")]
#[inline]
fn corners(i: [i32; 3], f: [f32; 3]) -> (__m256i, [__m256; 3]) {
    let lattice = |c: i32, d: __m256i| _mm256_add_epi32(_mm256_set1_epi32(HASH_INIT.wrapping_add(c)), d);
    let d = corner_steps();
    let (x, y, z) = (lattice(i[0], d[0]), lattice(i[1], d[1]), lattice(i[2], d[2]));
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

/// `perlin::perlin3_with` of one point: its cell found for the three axes in one register
/// (as `cells8` does for eight points, with the same fallback to the scalar `cell` past
/// the vector floor's range or for NaN), and the corners' lattice coordinates and offsets
/// made from it by broadcasts, not through the scalar arrays.
#[target_feature(enable = "avx2")]
#[inline]
pub fn perlin3_at(p: [f32; 3]) -> f32 {
    let x = _mm_setr_ps(p[0], p[1], p[2], 0.0);
    let abs = _mm_andnot_ps(_mm_set1_ps(-0.0), x);
    if _mm_movemask_ps(_mm_cmple_ps(abs, _mm_set1_ps(2147483520.0))) != 0b1111 {
        let (i, f, fade) = super::perlin::cell(p);
        return perlin3(i, f, fade);
    }
    // quick_floor: the truncation, one less below 0 (the mask is -1 there).
    let below = _mm_castps_si128(_mm_cmplt_ps(x, _mm_setzero_ps()));
    let i = _mm_add_epi32(_mm_cvttps_epi32(x), below);
    let f = _mm_sub_ps(x, _mm_cvtepi32_ps(i));
    // fade(t) = t·t·t·(t·(t·6 − 15) + 10), in the scalar version's order.
    let t3 = _mm_mul_ps(_mm_mul_ps(f, f), f);
    let inner = _mm_sub_ps(_mm_mul_ps(f, _mm_set1_ps(6.0)), _mm_set1_ps(15.0));
    let fade = _mm_mul_ps(t3, _mm_add_ps(_mm_mul_ps(f, inner), _mm_set1_ps(10.0)));
    let d = corner_steps();
    let (i8, f8) = (_mm256_castsi128_si256(i), _mm256_castps128_ps256(f));
    let lattice = |a: i32, d: __m256i| {
        let axis = _mm256_permutevar8x32_epi32(i8, _mm256_set1_epi32(a));
        _mm256_add_epi32(_mm256_add_epi32(_mm256_set1_epi32(HASH_INIT), axis), d)
    };
    // f − 0 is f, bit for bit (−0 included; NaN took the scalar path).
    let offset =
        |a: i32, d: __m256i| _mm256_sub_ps(_mm256_permutevar8x32_ps(f8, _mm256_set1_epi32(a)), _mm256_cvtepi32_ps(d));
    let h = bjfinal(lattice(0, d[0]), lattice(1, d[1]), lattice(2, d[2]));
    let o = [offset(0, d[0]), offset(1, d[1]), offset(2, d[2])];
    let mut w = [0.0f32; 4];
    // SAFETY: `w` has room for four floats; the store is unaligned.
    unsafe { _mm_storeu_ps(w.as_mut_ptr(), fade) };
    blend8(grad(h, o), [w[0], w[1], w[2]])
}

/// Eight points at once, one per lane (octaves of one fBm: independent evaluations,
/// which keeps eight hash chains in flight instead of one).
pub struct Cells8 {
    i: [__m256i; 3],
    f: [__m256; 3],
    fade: [__m256; 3],
}

/// `perlin::cell` for eight points, lane by lane. The floor is the vector truncation
/// where every coordinate is small enough for it to equal the scalar cast (and not NaN);
/// otherwise each lane takes the scalar `cell`.
#[target_feature(enable = "avx2")]
#[inline]
pub fn cells8(ps: &[[f32; 3]; 8]) -> Cells8 {
    // Set lane by lane (`lanes_ps`, through memory, is slower on this hot path).
    let axis =
        |a: usize| _mm256_setr_ps(ps[0][a], ps[1][a], ps[2][a], ps[3][a], ps[4][a], ps[5][a], ps[6][a], ps[7][a]);
    let p = [axis(0), axis(1), axis(2)];
    let limit = _mm256_set1_ps(2147483520.0); // the largest f32 below 2^31
    let small = |x: __m256| {
        let abs = _mm256_andnot_ps(_mm256_set1_ps(-0.0), x);
        _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(abs, limit)) == 0xff
    };
    let (i, f) = if small(p[0]) && small(p[1]) && small(p[2]) {
        // quick_floor: the truncation, one less below 0 (the mask is -1 there).
        let floor = |x: __m256| {
            let below = _mm256_castps_si256(_mm256_cmp_ps::<_CMP_LT_OQ>(x, _mm256_setzero_ps()));
            _mm256_add_epi32(_mm256_cvttps_epi32(x), below)
        };
        let i = p.map(floor);
        (i, [0, 1, 2].map(|a| _mm256_sub_ps(p[a], _mm256_cvtepi32_ps(i[a]))))
    } else {
        let cells = ps.map(super::perlin::cell);
        let ints = |a: usize| lanes_epi32(|j| cells[j].0[a]);
        let fracs = |a: usize| lanes_ps(|j| cells[j].1[a]);
        ([ints(0), ints(1), ints(2)], [fracs(0), fracs(1), fracs(2)])
    };
    // fade(t) = t·t·t·(t·(t·6 − 15) + 10), in the scalar version's order.
    let fade = f.map(|t| {
        let t3 = _mm256_mul_ps(_mm256_mul_ps(t, t), t);
        let inner = _mm256_sub_ps(_mm256_mul_ps(t, _mm256_set1_ps(6.0)), _mm256_set1_ps(15.0));
        _mm256_mul_ps(t3, _mm256_add_ps(_mm256_mul_ps(t, inner), _mm256_set1_ps(10.0)))
    });
    Cells8 { i, f, fade }
}

/// Corner n's hashes and offsets for the eight cells.
#[target_feature(enable = "avx2")]
#[inline]
fn corner8(c: &Cells8, n: usize) -> (__m256i, [__m256; 3]) {
    let d = [(n & 1) as i32, ((n >> 1) & 1) as i32, (n >> 2) as i32];
    let h = [0, 1, 2].map(|a| _mm256_add_epi32(_mm256_set1_epi32(HASH_INIT.wrapping_add(d[a])), c.i[a]));
    let o = [0, 1, 2].map(|a| if d[a] == 1 { _mm256_sub_ps(c.f[a], _mm256_set1_ps(1.0)) } else { c.f[a] });
    (bjfinal(h[0], h[1], h[2]), o)
}

/// `perlin::blend8` lane by lane.
#[target_feature(enable = "avx2")]
#[inline]
fn blend8_lanes(g: [__m256; 8], [u, v, w]: [__m256; 3]) -> __m256 {
    let lerp = |t: __m256, a: __m256, b: __m256| {
        _mm256_add_ps(_mm256_mul_ps(_mm256_sub_ps(_mm256_set1_ps(1.0), t), a), _mm256_mul_ps(t, b))
    };
    let z0 = lerp(v, lerp(u, g[0], g[1]), lerp(u, g[2], g[3]));
    let z1 = lerp(v, lerp(u, g[4], g[5]), lerp(u, g[6], g[7]));
    _mm256_mul_ps(_mm256_set1_ps(0.9820), lerp(w, z0, z1))
}

/// `perlin3` at eight points.
#[target_feature(enable = "avx2")]
#[inline]
pub fn perlin3_x8(ps: &[[f32; 3]; 8]) -> [f32; 8] {
    let c = cells8(ps);
    // A loop, not `array::from_fn`, whose closure the compiler may leave out of line.
    let mut g = [_mm256_setzero_ps(); 8];
    for (n, g) in g.iter_mut().enumerate() {
        let (h, o) = corner8(&c, n);
        *g = grad(h, o);
    }
    to_array(blend8_lanes(g, c.fade))
}

/// `perlin3_vec` at eight points.
#[target_feature(enable = "avx2")]
#[inline]
pub fn perlin3_vec_x8(ps: &[[f32; 3]; 8]) -> [[f32; 3]; 8] {
    let c = cells8(ps);
    let mut g = [[_mm256_setzero_ps(); 8]; 3];
    for n in 0..8 {
        let (h, o) = corner8(&c, n);
        g[0][n] = grad(h, o);
        g[1][n] = grad(_mm256_srli_epi32::<8>(h), o);
        g[2][n] = grad(_mm256_srli_epi32::<16>(h), o);
    }
    let ch = g.map(|g| to_array(blend8_lanes(g, c.fade)));
    std::array::from_fn(|j| [ch[0][j], ch[1][j], ch[2][j]])
}

/// Eight float lanes, lane j holding `f(j)` (through memory: for rare paths).
#[target_feature(enable = "avx2")]
#[inline]
fn lanes_ps(f: impl Fn(usize) -> f32) -> __m256 {
    let v: [f32; 8] = std::array::from_fn(f);
    // SAFETY: `v` holds eight floats; the load is unaligned.
    unsafe { _mm256_loadu_ps(v.as_ptr()) }
}

/// Eight integer lanes, lane j holding `f(j)` (through memory: for rare paths).
#[target_feature(enable = "avx2")]
#[inline]
fn lanes_epi32(f: impl Fn(usize) -> i32) -> __m256i {
    let v: [i32; 8] = std::array::from_fn(f);
    // SAFETY: `v` holds eight 32-bit integers; the load is unaligned.
    unsafe { _mm256_loadu_si256(v.as_ptr().cast()) }
}

#[target_feature(enable = "avx2")]
#[inline]
fn to_array(v: __m256) -> [f32; 8] {
    let mut out = [0.0f32; 8];
    // SAFETY: `out` has room for eight floats; the store is unaligned.
    unsafe { _mm256_storeu_ps(out.as_mut_ptr(), v) };
    out
}
