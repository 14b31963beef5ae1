//! Gradient noise exactly as PVR's `NoiseImpl.h` (Sony Imageworks' OSL noise): quintic
//! fade, gradients picked by Bob Jenkins' lookup3 hash of the lattice point, no
//! permutation table, all in float32 (pvr-reference-behaviour.md §2).

/// Signed Perlin noise in [-1, 1], or its absolute value in [0, 1].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NoiseKind {
    Perlin,
    AbsPerlin,
}

impl NoiseKind {
    #[inline(always)]
    pub fn eval(self, p: [f32; 3]) -> f32 {
        self.eval_with::<Baseline>(p)
    }
    /// `eval` through kernel `K`.
    #[inline(always)]
    pub(crate) fn eval_with<K: Kernel>(self, p: [f32; 3]) -> f32 {
        match self {
            NoiseKind::Perlin => perlin3_with::<K>(p),
            NoiseKind::AbsPerlin => perlin3_with::<K>(p).abs(),
        }
    }
    /// `eval_with` at eight points (`Kernel::perlin3_x8`, lane j for point j).
    #[inline(always)]
    pub(crate) fn eval8_with<K: Kernel>(self, ps: &[[f32; 3]; 8]) -> [f32; 8] {
        let n = K::perlin3_x8(ps);
        match self {
            NoiseKind::Perlin => n,
            NoiseKind::AbsPerlin => n.map(f32::abs),
        }
    }
    /// Nominal range of one octave.
    pub fn range(self) -> (f32, f32) {
        match self {
            NoiseKind::Perlin => (-1.0, 1.0),
            NoiseKind::AbsPerlin => (0.0, 1.0),
        }
    }
}

#[inline]
fn rot(x: u32, k: u32) -> u32 {
    x.rotate_left(k)
}

/// lookup3 `final` mix.
#[inline]
fn bjfinal(mut a: u32, mut b: u32, mut c: u32) -> u32 {
    c ^= b;
    c = c.wrapping_sub(rot(b, 14));
    a ^= c;
    a = a.wrapping_sub(rot(c, 11));
    b ^= a;
    b = b.wrapping_sub(rot(a, 25));
    c ^= b;
    c = c.wrapping_sub(rot(b, 16));
    a ^= c;
    a = a.wrapping_sub(rot(c, 4));
    b ^= a;
    b = b.wrapping_sub(rot(a, 14));
    c ^= b;
    c = c.wrapping_sub(rot(b, 24));
    let _ = a;
    c
}

/// OSL `inthash<3>`'s seed (`0xdeadbeef + (3 << 2) + 13`), shared with the SIMD kernels.
pub(super) const HASH_INIT: u32 = 0xdead_beefu32.wrapping_add(3 << 2).wrapping_add(13);

/// OSL `inthash<3>`.
#[inline]
pub fn hash3(x: i32, y: i32, z: i32) -> u32 {
    let c = HASH_INIT.wrapping_add(z as u32);
    let b = HASH_INIT.wrapping_add(y as u32);
    let a = HASH_INIT.wrapping_add(x as u32);
    bjfinal(a, b, c)
}

/// `quick_floor(x) = (int)x - (x < 0)`; the fraction is `x - floor`.
#[inline]
fn floorfrac(x: f32) -> (i32, f32) {
    let i = (x as i32) - (x < 0.0) as i32;
    (i, x - i as f32)
}

#[inline]
fn fade(t: f32) -> f32 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

#[inline]
fn lerp(t: f32, a: f32, b: f32) -> f32 {
    (1.0 - t) * a + t * b
}

#[inline]
fn grad(hash: u32, x: f32, y: f32, z: f32) -> f32 {
    let h = hash & 15;
    let u = if h < 8 { x } else { y };
    let v = if h < 4 {
        y
    } else if h == 12 || h == 14 {
        x
    } else {
        z
    };
    (if h & 1 != 0 { -u } else { u }) + (if h & 2 != 0 { -v } else { v })
}

/// The lattice cell holding `p`: integer corner, fractional position, fade weights.
#[inline]
pub(super) fn cell(p: [f32; 3]) -> ([i32; 3], [f32; 3], [f32; 3]) {
    let (xi, fx) = floorfrac(p[0]);
    let (yi, fy) = floorfrac(p[1]);
    let (zi, fz) = floorfrac(p[2]);
    ([xi, yi, zi], [fx, fy, fz], [fade(fx), fade(fy), fade(fz)])
}

/// Corner n of the cell sits at offset (n & 1, n >> 1 & 1, n >> 2): its hash and the
/// offset from it to `p`. Hashing all eight corners in one loop lets the compiler use
/// SIMD lanes.
#[inline]
fn corner(i: [i32; 3], f: [f32; 3], n: usize) -> (u32, [f32; 3]) {
    let d = [(n & 1) as i32, ((n >> 1) & 1) as i32, (n >> 2) as i32];
    let h = hash3(i[0] + d[0], i[1] + d[1], i[2] + d[2]);
    (h, [f[0] - d[0] as f32, f[1] - d[1] as f32, f[2] - d[2] as f32])
}

/// Trilinear blend of the eight corner values, nested z (outer), y, x (inner).
#[inline]
fn blend8(g: [f32; 8], [u, v, w]: [f32; 3]) -> f32 {
    let r =
        lerp(w, lerp(v, lerp(u, g[0], g[1]), lerp(u, g[2], g[3])), lerp(v, lerp(u, g[4], g[5]), lerp(u, g[6], g[7])));
    0.9820 * r
}

/// Signed 3D noise (OSL `snoise`).
#[inline(always)]
pub fn perlin3(p: [f32; 3]) -> f32 {
    perlin3_with::<Baseline>(p)
}

/// Vector noise: one hash per corner split into three bytes, one per channel, each
/// blended like `perlin3`.
#[inline]
pub fn perlin3_vec(p: [f32; 3]) -> [f32; 3] {
    let (i, f, fade) = cell(p);
    #[cfg(target_arch = "x86_64")]
    return super::perlin_sse2::perlin3_vec(i, f, fade);
    #[cfg(not(target_arch = "x86_64"))]
    perlin3_vec_portable(i, f, fade)
}

/// `perlin3` through kernel `K`.
#[inline(always)]
pub(crate) fn perlin3_with<K: Kernel>(p: [f32; 3]) -> f32 {
    K::perlin3_at(p)
}

/// How a cell's noise is computed from its corner `i`, fraction `f` and fade weights.
/// Every kernel gives the same bits; they differ only in speed.
/// Vector noise is only asked for eight points at a time (a vector fBm's octaves).
pub(crate) trait Kernel: Sized {
    fn perlin3(i: [i32; 3], f: [f32; 3], fade: [f32; 3]) -> f32;
    /// `perlin3` of the cell holding `p`.
    #[inline(always)]
    fn perlin3_at(p: [f32; 3]) -> f32 {
        let (i, f, fade) = cell(p);
        Self::perlin3(i, f, fade)
    }
    /// `perlin3` at eight points (lane j for point j).
    #[inline(always)]
    fn perlin3_x8(ps: &[[f32; 3]; 8]) -> [f32; 8] {
        ps.map(perlin3_with::<Self>)
    }
    /// `perlin3_vec` at eight points.
    fn perlin3_vec_x8(ps: &[[f32; 3]; 8]) -> [[f32; 3]; 8];
}

/// What every processor of the target has: SSE2 on x86-64, plain Rust elsewhere.
pub(crate) struct Baseline;

impl Kernel for Baseline {
    #[inline(always)]
    fn perlin3(i: [i32; 3], f: [f32; 3], fade: [f32; 3]) -> f32 {
        #[cfg(target_arch = "x86_64")]
        return super::perlin_sse2::perlin3(i, f, fade);
        #[cfg(not(target_arch = "x86_64"))]
        perlin3_portable(i, f, fade)
    }
    #[inline(always)]
    fn perlin3_vec_x8(ps: &[[f32; 3]; 8]) -> [[f32; 3]; 8] {
        ps.map(perlin3_vec)
    }
}

/// The AVX2 kernel. Only code that has checked `has_avx2()` may use it: it is how the
/// `#[target_feature(enable = "avx2")]` entry points in `fbm` evaluate noise.
#[cfg(target_arch = "x86_64")]
pub(crate) struct Avx2;

#[cfg(target_arch = "x86_64")]
impl Kernel for Avx2 {
    #[inline(always)]
    fn perlin3(i: [i32; 3], f: [f32; 3], fade: [f32; 3]) -> f32 {
        // SAFETY: `Avx2` is only used where the processor has AVX2 (see the type).
        unsafe { super::perlin_avx2::perlin3(i, f, fade) }
    }
    #[inline(always)]
    fn perlin3_at(p: [f32; 3]) -> f32 {
        // SAFETY: as above.
        unsafe { super::perlin_avx2::perlin3_at(p) }
    }
    #[inline(always)]
    fn perlin3_x8(ps: &[[f32; 3]; 8]) -> [f32; 8] {
        // SAFETY: as above.
        unsafe { super::perlin_avx2::perlin3_x8(ps) }
    }
    #[inline(always)]
    fn perlin3_vec_x8(ps: &[[f32; 3]; 8]) -> [[f32; 3]; 8] {
        // SAFETY: as above.
        unsafe { super::perlin_avx2::perlin3_vec_x8(ps) }
    }
}

/// Whether this processor has AVX2 (detected once, then a cached load).
#[cfg(target_arch = "x86_64")]
#[inline]
pub(crate) fn has_avx2() -> bool {
    std::is_x86_feature_detected!("avx2")
}

/// `perlin3` in plain Rust (other targets; the SSE2 version's reference).
#[cfg_attr(target_arch = "x86_64", allow(dead_code))]
#[inline(always)]
fn perlin3_portable(i: [i32; 3], f: [f32; 3], fade: [f32; 3]) -> f32 {
    let mut g = [0.0f32; 8];
    for (n, g) in g.iter_mut().enumerate() {
        let (h, o) = corner(i, f, n);
        *g = grad(h, o[0], o[1], o[2]);
    }
    blend8(g, fade)
}

/// `perlin3_vec` in plain Rust.
#[cfg_attr(target_arch = "x86_64", allow(dead_code))]
#[inline]
fn perlin3_vec_portable(i: [i32; 3], f: [f32; 3], fade: [f32; 3]) -> [f32; 3] {
    let mut g = [[0.0f32; 8]; 3];
    for n in 0..8 {
        let (h, o) = corner(i, f, n);
        for (k, shift) in [0u32, 8, 16].into_iter().enumerate() {
            g[k][n] = grad((h >> shift) & 0xff, o[0], o[1], o[2]);
        }
    }
    [blend8(g[0], fade), blend8(g[1], fade), blend8(g[2], fade)]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::reference::reference_or_skip;

    /// OSL's noise written out corner by corner, as the reference for the SIMD-friendly
    /// version above.
    fn blend_by_hand(h: impl Fn(i32, i32, i32) -> u32, p: [f32; 3]) -> f32 {
        let (xi, fx) = floorfrac(p[0]);
        let (yi, fy) = floorfrac(p[1]);
        let (zi, fz) = floorfrac(p[2]);
        let (u, v, w) = (fade(fx), fade(fy), fade(fz));
        let g = |dx: i32, dy: i32, dz: i32| {
            grad(h(xi + dx, yi + dy, zi + dz), fx - dx as f32, fy - dy as f32, fz - dz as f32)
        };
        let r = lerp(
            w,
            lerp(v, lerp(u, g(0, 0, 0), g(1, 0, 0)), lerp(u, g(0, 1, 0), g(1, 1, 0))),
            lerp(v, lerp(u, g(0, 0, 1), g(1, 0, 1)), lerp(u, g(0, 1, 1), g(1, 1, 1))),
        );
        0.9820 * r
    }

    /// Scalar and vector noise equal the corner-by-corner blends, bit for bit.
    #[test]
    fn noise_equals_the_corner_by_corner_blend() {
        let mut rng = crate::util::rand::Rand48::new(7);
        for _ in 0..10_000 {
            let p = [0, 1, 2].map(|_| (rng.nextf() * 200.0 - 100.0) as f32);
            assert_eq!(perlin3(p).to_bits(), blend_by_hand(hash3, p).to_bits(), "{p:?}");
            let by_channel = [0u32, 8, 16].map(|s| blend_by_hand(|x, y, z| (hash3(x, y, z) >> s) & 0xff, p));
            assert_eq!(perlin3_vec(p).map(f32::to_bits), by_channel.map(f32::to_bits), "{p:?}");
        }
    }

    /// The kernels (SSE2, and AVX2 where the processor has it) equal the plain noise bit
    /// for bit at 200,000 random points, negative and large coordinates included.
    #[test]
    fn kernels_equal_the_portable_noise() {
        let mut rng = crate::util::rand::Rand48::new(19);
        for n in 0..200_000 {
            let span = if n % 2 == 0 { 20.0 } else { 2.0e6 };
            let p = [0, 1, 2].map(|_| ((rng.nextf() * 2.0 - 1.0) * span) as f32);
            let (i, f, fade) = cell(p);
            assert_eq!(perlin3(p).to_bits(), perlin3_portable(i, f, fade).to_bits(), "{p:?}");
            let (v, w) = (perlin3_vec(p), perlin3_vec_portable(i, f, fade));
            assert_eq!(v.map(f32::to_bits), w.map(f32::to_bits), "{p:?}");
            #[cfg(target_arch = "x86_64")]
            if has_avx2() {
                assert_eq!(perlin3_with::<Avx2>(p).to_bits(), perlin3_portable(i, f, fade).to_bits(), "{p:?}");
                let v8 = Avx2::perlin3_vec_x8(&[p; 8]);
                assert!(v8.iter().all(|v| v.map(f32::to_bits) == w.map(f32::to_bits)), "{p:?}");
            }
        }
        // Past the vector floor's range, NaN and −0: the one-point AVX2 kernel takes the
        // scalar cell there (a NaN result only has to be NaN).
        #[cfg(target_arch = "x86_64")]
        if has_avx2() {
            let bits = |x: f32| if x.is_nan() { u32::MAX } else { x.to_bits() };
            for p in [[-0.0, 0.5, 0.25], [2.5e9, 1.0, -3.0e9], [f32::NAN, 0.1, 0.2], [0.3, f32::INFINITY, -0.0]] {
                assert_eq!(bits(perlin3_with::<Avx2>(p)), bits(perlin3(p)), "{p:?}");
            }
        }
    }

    /// Eight points at once equal one at a time, bit for bit: spans small and large, a
    /// lane past the vector floor's range (it takes the scalar cell), NaN and -0. A NaN
    /// result only has to be NaN: Rust leaves the sign and payload of NaNs unspecified.
    #[test]
    fn eight_lane_kernels_equal_one_point_at_a_time() {
        let bits = |x: f32| if x.is_nan() { u32::MAX } else { x.to_bits() };
        let mut rng = crate::util::rand::Rand48::new(23);
        for n in 0..20_000 {
            let span = [3.0, 300.0, 3.0e9][n % 3];
            let mut ps: [[f32; 3]; 8] =
                std::array::from_fn(|_| [0, 1, 2].map(|_| ((rng.nextf() * 2.0 - 1.0) * span) as f32));
            if n % 7 == 0 {
                ps[n % 8] = [-0.0, f32::NAN, 2.5e9];
            }
            let one: [u32; 8] = ps.map(|p| bits(perlin3(p)));
            let one_vec: [[u32; 3]; 8] = ps.map(|p| perlin3_vec(p).map(bits));
            assert_eq!(Baseline::perlin3_x8(&ps).map(bits), one, "{ps:?}");
            #[cfg(target_arch = "x86_64")]
            if has_avx2() {
                assert_eq!(Avx2::perlin3_x8(&ps).map(bits), one, "{ps:?}");
                assert_eq!(Avx2::perlin3_vec_x8(&ps).map(|v| v.map(bits)), one_vec, "{ps:?}");
            }
        }
    }

    #[test]
    fn noise_is_zero_on_lattice_points() {
        assert_eq!(perlin3([0.0, 0.0, 0.0]), 0.0);
        assert_eq!(perlin3([3.0, -2.0, 7.0]), 0.0);
    }

    #[test]
    fn noise_at_half_matches_hand_computation() {
        // At (0.5, 0.5, 0.5) every fade weight is 0.5, so the value is 0.982 times the
        // mean of the eight corner gradients, each dotted with its offset vector.
        let mut sum = 0.0f32;
        for (dx, dy, dz) in (0..8).map(|i| (i & 1, (i >> 1) & 1, (i >> 2) & 1)) {
            sum += grad(hash3(dx, dy, dz), 0.5 - dx as f32, 0.5 - dy as f32, 0.5 - dz as f32);
        }
        let expect = 0.982 * sum / 8.0;
        assert!((perlin3([0.5, 0.5, 0.5]) - expect).abs() < 1e-6);
    }

    #[test]
    fn noise_matches_original_pvr_values() {
        let Some(dir) = reference_or_skip("noise_matches_original_pvr_values") else {
            return;
        };
        let text = std::fs::read_to_string(dir.join("values/noise-values.json")).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        let points = v["points"].as_array().unwrap();
        for (kind, name) in [(NoiseKind::Perlin, "PerlinNoise"), (NoiseKind::AbsPerlin, "AbsPerlinNoise")] {
            let expect = v[name].as_array().unwrap();
            for (p, e) in points.iter().zip(expect) {
                let p: Vec<f32> = p.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect();
                let got = kind.eval([p[0], p[1], p[2]]);
                let e = e.as_f64().unwrap() as f32;
                assert!((got - e).abs() <= 1e-6 * e.abs().max(1.0), "{name} at {p:?}: {got} vs {e}");
            }
        }
    }
}
