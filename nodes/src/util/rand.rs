//! Imath's random streams, bit for bit (pvr-reference-behaviour.md §2).

/// Imath `Rand32`: a 32-bit linear congruential generator.
pub struct Rand32 {
    state: u64,
}

impl Rand32 {
    pub fn new(seed: u64) -> Self {
        Rand32 { state: seed.wrapping_mul(0xa5a5_73a5) ^ 0x5a5a_5a5a }
    }
    fn next(&mut self) {
        self.state = 1_664_525u64.wrapping_mul(self.state).wrapping_add(1_013_904_223);
    }
    /// Uniform in [0, 1): the low 23 bits become a float mantissa.
    pub fn nextf(&mut self) -> f32 {
        self.next();
        f32::from_bits(0x3f80_0000 | (self.state as u32 & 0x7f_ffff)) - 1.0
    }
    pub fn nextf_range(&mut self, a: f32, b: f32) -> f32 {
        let f = self.nextf();
        a * (1.0 - f) + b * f
    }
}

/// Imath `Rand48`: `erand48`, a 48-bit linear congruential generator.
pub struct Rand48 {
    state: u64,
}

impl Rand48 {
    pub fn new(seed: u64) -> Self {
        let s = seed.wrapping_mul(0xa5a5_73a5) ^ 0x5a5a_5a5a;
        let (lo, mid, hi) = (s & 0xffff, (s >> 16) & 0xffff, s & 0xffff);
        Rand48 { state: lo | (mid << 16) | (hi << 32) }
    }
    /// Uniform double in [0, 1).
    pub fn nextf(&mut self) -> f64 {
        self.state = (0x5_DEEC_E66Du64.wrapping_mul(self.state).wrapping_add(0xB)) & ((1u64 << 48) - 1);
        self.state as f64 / (1u64 << 48) as f64
    }
    pub fn nextf_range(&mut self, a: f64, b: f64) -> f64 {
        let f = self.nextf();
        a * (1.0 - f) + b * f
    }
}

/// PVR `Math::offsetVector<double>(seed)`: three `Rand32(seed).nextf(-100, 100)`.
pub fn offset_vector(seed: i64) -> [f64; 3] {
    let mut rng = Rand32::new(seed as u64);
    let x = rng.nextf_range(-100.0, 100.0) as f64;
    let y = rng.nextf_range(-100.0, 100.0) as f64;
    let z = rng.nextf_range(-100.0, 100.0) as f64;
    [x, y, z]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rand32_matches_hand_computation() {
        // seed 1: state = (1 * 0xa5a573a5) ^ 0x5a5a5a5a = 0xffff29ff;
        // next = 1664525 * 0xffff29ff + 1013904223 (mod 2^64; low 23 bits matter).
        let s0: u64 = 0xa5a5_73a5 ^ 0x5a5a_5a5a;
        let s1 = 1_664_525u64.wrapping_mul(s0).wrapping_add(1_013_904_223);
        let expect = f32::from_bits(0x3f80_0000 | (s1 as u32 & 0x7f_ffff)) - 1.0;
        let mut r = Rand32::new(1);
        assert_eq!(r.nextf(), expect);
        assert!((0.0..1.0).contains(&expect));
    }

    #[test]
    fn rand48_seed_zero_first_values() {
        // seed 0: s = 0x5a5a5a5a; state = 0x5a5a_5a5a_5a5a; X1 = (a·X0 + c) mod 2^48.
        let x0: u64 = 0x5a5a_5a5a_5a5a;
        let x1 = (0x5_DEEC_E66Du64.wrapping_mul(x0) + 0xB) & ((1 << 48) - 1);
        let mut r = Rand48::new(0);
        assert_eq!(r.nextf(), x1 as f64 / 2f64.powi(48));
    }
}

impl Rand48 {
    /// Advances the stream by `n` draws in O(log n) (composition of the LCG's affine
    /// map), so parallel rows can start where a sequential renderer would be.
    pub fn skip(&mut self, mut n: u64) {
        const MASK: u64 = (1u64 << 48) - 1;
        let (mut a, mut c) = (0x5_DEEC_E66Du64, 0xBu64);
        let (mut acc_a, mut acc_c) = (1u64, 0u64);
        while n > 0 {
            if n & 1 == 1 {
                acc_a = acc_a.wrapping_mul(a) & MASK;
                acc_c = (acc_c.wrapping_mul(a).wrapping_add(c)) & MASK;
            }
            c = (c.wrapping_mul(a).wrapping_add(c)) & MASK;
            a = a.wrapping_mul(a) & MASK;
            n >>= 1;
        }
        self.state = (acc_a.wrapping_mul(self.state).wrapping_add(acc_c)) & MASK;
    }
}

#[cfg(test)]
mod skip_tests {
    use super::*;

    #[test]
    fn skip_equals_drawing() {
        for n in [0u64, 1, 2, 7, 1000, 76_801] {
            let mut a = Rand48::new(0);
            let mut b = Rand48::new(0);
            for _ in 0..n {
                a.nextf();
            }
            b.skip(n);
            assert_eq!(a.nextf(), b.nextf(), "n = {n}");
        }
    }
}
