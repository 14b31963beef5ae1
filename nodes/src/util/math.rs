//! Imath-compatible scalar helpers. PVR leans on Imath's exact semantics (`lerpfactor`
//! is not clamped), so these follow Imath, not textbook definitions.

/// Imath `lerp(a, b, t) = a(1-t) + bt`.
#[inline]
pub fn lerp32(a: f32, b: f32, t: f32) -> f32 {
    a * (1.0 - t) + b * t
}

#[inline]
pub fn lerp64(a: f64, b: f64, t: f64) -> f64 {
    a * (1.0 - t) + b * t
}

/// Imath `lerpfactor(m, a, b)`: (m - a) / (b - a), guarded against division by zero,
/// and **not clamped**.
#[inline]
pub fn lerpfactor32(m: f32, a: f32, b: f32) -> f32 {
    let d = b - a;
    let n = m - a;
    if d.abs() > 1.0 || n.abs() < f32::MAX * d.abs() {
        n / d
    } else {
        0.0
    }
}

#[inline]
pub fn lerpfactor64(m: f64, a: f64, b: f64) -> f64 {
    let d = b - a;
    let n = m - a;
    if d.abs() > 1.0 || n.abs() < f64::MAX * d.abs() {
        n / d
    } else {
        0.0
    }
}

/// PVR `Math::fit` (unclamped): maps [old_min, old_max] onto [new_min, new_max].
#[inline]
pub fn fit32(v: f32, old_min: f32, old_max: f32, new_min: f32, new_max: f32) -> f32 {
    lerp32(new_min, new_max, lerpfactor32(v, old_min, old_max))
}

/// `Math::fit` in double precision (unclamped).
#[inline]
pub fn fit64(v: f64, old_min: f64, old_max: f64, new_min: f64, new_max: f64) -> f64 {
    lerp64(new_min, new_max, lerpfactor64(v, old_min, old_max))
}

/// PVR `Math::gamma`: sign(x)·|x|^(1/g). pow(a, 1) is exactly a (IEEE 754), so g = 1,
/// the default, skips the pow.
#[inline]
pub fn gamma64(x: f64, g: f64) -> f64 {
    let r = if g == 1.0 { x.abs() } else { x.abs().powf(1.0 / g) };
    if x < 0.0 {
        -r
    } else {
        r
    }
}

/// `pyroclastic(d, n, fw) = clamp(fit(d - n, -fw/2, fw/2, 1, 0), 0, 1)` (PVR 7.5.2).
#[inline]
pub fn pyroclastic(distance: f32, noise: f32, filter_width: f32) -> f32 {
    let width = filter_width * 0.5;
    fit32(distance - noise, -width, width, 1.0, 0.0).clamp(0.0, 1.0)
}

/// Maximum component.
#[inline]
pub fn max3(v: [f32; 3]) -> f32 {
    v[0].max(v[1]).max(v[2])
}

/// `max3(v) > 0.0`, the test of a sample that changes something, as three compares
/// without `max`'s NaN handling: `max` passes over a NaN component, and a NaN is not > 0.
#[inline(always)]
pub fn any_positive(v: [f32; 3]) -> bool {
    (v[0] > 0.0) | (v[1] > 0.0) | (v[2] > 0.0)
}

/// Average component (PVR `Math::avg`).
#[inline]
pub fn avg3(v: [f32; 3]) -> f32 {
    (v[0] + v[1] + v[2]) / 3.0
}

/// `x / d`, as a multiply where that gives the same bits: for `d` a power of two whose
/// reciprocal is normal, `x · (1/d)` and `x / d` are both the exact x / d rounded once.
/// The test is a few integer operations on `d`'s bits, against a division's latency.
#[inline(always)]
pub fn div_exact32(x: f32, d: f32) -> f32 {
    let (bits, exp) = (d.to_bits(), (d.to_bits() >> 23) & 0xff);
    // Mantissa zero, exponent normal (1..=253, so that 2^-(exp-127) is normal too).
    if bits & 0x007f_ffff == 0 && (1..=253).contains(&exp) {
        x * f32::from_bits((bits & 0x8000_0000) | ((254 - exp) << 23))
    } else {
        x / d
    }
}

/// `div_exact32` for f64 (exponent 1..=2045).
#[inline(always)]
pub fn div_exact64(x: f64, d: f64) -> f64 {
    let (bits, exp) = (d.to_bits(), (d.to_bits() >> 52) & 0x7ff);
    if bits & 0x000f_ffff_ffff_ffff == 0 && (1..=2045).contains(&exp) {
        x * f64::from_bits((bits & (1 << 63)) | ((2046 - exp) << 52))
    } else {
        x / d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Exact for every divisor kind: powers of two (both signs, the extremes whose
    /// reciprocal is or is not normal), others, zero, subnormals, ∞ and NaN; against
    /// numerators of every magnitude.
    #[test]
    fn exact_divisions_equal_the_division_bit_for_bit() {
        let mut rng = crate::util::rand::Rand48::new(3);
        let mut ds32: Vec<f32> =
            vec![1.0, -1.0, 2.0, 0.5, -0.25, 1024.0, 2f32.powi(126), 2f32.powi(127), 2f32.powi(-126)];
        ds32.extend([2f32.powi(-127), 3.0, 0.1, 0.0, -0.0, f32::INFINITY, f32::NAN, f32::MIN_POSITIVE / 4.0]);
        let mut xs32: Vec<f32> = vec![0.0, -0.0, 1.0, f32::MAX, f32::MIN_POSITIVE, 1e-40, f32::INFINITY, f32::NAN];
        xs32.extend(
            (0..200).map(|_| rng.nextf_range(-1.0, 1.0) as f32 * 2f32.powi(rng.nextf_range(-140.0, 127.0) as i32)),
        );
        for &d in &ds32 {
            for &x in &xs32 {
                let (got, want) = (div_exact32(x, d), x / d);
                assert!(got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()), "{x} / {d}");
            }
        }
        let ds64 = [1.0, -2.0, 0.125, 2f64.powi(1022), 2f64.powi(1023), 2f64.powi(-1022), 2f64.powi(-1023), 3.0, 0.0];
        for d in ds64.into_iter().chain([f64::INFINITY, f64::NAN, 1e-310]) {
            for &x in &xs32 {
                let x = x as f64 * 1.000_000_1;
                for x in [x, x * 2f64.powi(900), x * 2f64.powi(-900)] {
                    let (got, want) = (div_exact64(x, d), x / d);
                    assert!(got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()), "{x} / {d}");
                }
            }
        }
    }

    /// Every triple of ±0, ±1, ±∞, NaN and the smallest subnormal: `any_positive` is
    /// `max3 > 0`.
    #[test]
    fn any_positive_is_max3_above_zero() {
        let vals = [0.0f32, -0.0, 1.0, -1.0, f32::INFINITY, f32::NEG_INFINITY, f32::NAN, 1e-45, -1e-45];
        for a in vals {
            for b in vals {
                for c in vals {
                    assert_eq!(any_positive([a, b, c]), max3([a, b, c]) > 0.0, "{a} {b} {c}");
                }
            }
        }
    }

    #[test]
    fn lerpfactor_is_unclamped_like_imath() {
        assert_eq!(lerpfactor32(3.0, 1.0, 2.0), 2.0);
        assert_eq!(lerpfactor32(0.0, 1.0, 1.0), 0.0);
        assert_eq!(fit32(0.5, 0.0, 1.0, 1.0, 0.0), 0.5);
        assert_eq!(fit32(2.0, 0.0, 1.0, 1.0, 0.0), -1.0);
    }

    #[test]
    fn pyroclastic_clamps_to_unit_range() {
        assert_eq!(pyroclastic(-1.0, 0.0, 0.1), 1.0);
        assert_eq!(pyroclastic(1.0, 0.0, 0.1), 0.0);
        assert!((pyroclastic(0.0, 0.0, 0.1) - 0.5).abs() < 1e-6);
    }

    #[test]
    fn gamma_one_is_the_identity_bit_for_bit() {
        for x in [0.0, -0.0, 0.3, -0.7, 1e-30, -5.5, 123.456] {
            assert_eq!(
                gamma64(x, 1.0).to_bits(),
                (if x < 0.0 { -x.abs().powf(1.0) } else { x.abs().powf(1.0) }).to_bits()
            );
        }
    }

    #[test]
    fn gamma_keeps_sign() {
        assert_eq!(gamma64(-4.0, 0.5), -16.0);
        assert_eq!(gamma64(0.25, 2.0), 0.5);
    }
}
