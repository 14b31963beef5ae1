//! Fractional Brownian motion with fractional octaves (PVR `fBm`, `Noise.cpp`).

#[cfg(target_arch = "x86_64")]
use super::perlin::{has_avx2, Avx2};
use super::perlin::{Baseline, Kernel, NoiseKind};

/// A strict bound on |perlin3|, with margin: its maximum is about 1.018 (improved
/// noise's 1.036 × OSL's 0.982; `perlin_stays_inside_its_bound` samples it).
pub const PERLIN_BOUND: f32 = 1.1;

/// What `Fbm::eval_bounded` found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Bounded {
    Below,
    Above,
    Value(f32),
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fbm {
    pub noise: NoiseKind,
    pub scale: f32,
    pub octaves: f32,
    pub gain: f32,
    pub lacunarity: f32,
}

/// How an octave's noise enters the sum: times its amplitude, or for the fractional
/// last octave times its amplitude and then the fraction left.
#[derive(Clone, Copy)]
enum Weight {
    Full(f32),
    Last(f32, f32),
}

/// `$self.$generic::<K>(args)` with the fastest noise kernel this processor has: the
/// AVX2 one through `$avx2`, a `#[target_feature]` copy of the generic loop, or the
/// baseline one. All give the same bits.
macro_rules! with_kernel {
    ($self:ident.$generic:ident / $avx2:ident ($($arg:expr),*)) => {{
        #[cfg(target_arch = "x86_64")]
        if has_avx2() {
            // SAFETY: the processor has AVX2.
            return unsafe { $self.$avx2($($arg),*) };
        }
        $self.$generic::<Baseline>($($arg),*)
    }};
}

impl Fbm {
    /// `p /= scale`; full octaves while more than one remains, then the fractional rest.
    pub fn eval(&self, p: [f32; 3]) -> f32 {
        with_kernel!(self.eval_in / eval_avx2(p))
    }

    /// `eval`, stopping early once the result is certain to be below `below` or above
    /// `above`: before each octave the rest can add at most `PERLIN_BOUND` times its
    /// amplitude (at least 0 for absolute noise). When it does not stop, the value is
    /// `eval`'s, bit for bit (the same operations in the same order).
    pub fn eval_bounded(&self, p: [f32; 3], below: f32, above: f32) -> Bounded {
        BoundedFbm::new(*self).eval(|| p, below, above)
    }

    /// Vector fBm (`evalVec`), signed Perlin per channel.
    pub fn eval_vec(&self, p: [f32; 3]) -> [f32; 3] {
        with_kernel!(self.eval_vec_in / eval_vec_avx2(p))
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn eval_avx2(&self, p: [f32; 3]) -> f32 {
        self.eval_in::<Avx2>(p)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn eval_bounded_avx2(&self, p: [f32; 3], below: f32, above: f32, rest: f32) -> Bounded {
        self.eval_bounded_in::<Avx2>(p, below, above, rest)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn eval_vec_avx2(&self, p: [f32; 3]) -> [f32; 3] {
        self.eval_vec_in::<Avx2>(p)
    }

    /// The octaves eight at a time (`Kernel::perlin3_x8`: eight independent evaluations in
    /// flight), summed in octave order with the scalar loop's operations.
    #[inline(always)]
    fn eval_in<K: Kernel>(&self, p: [f32; 3]) -> f32 {
        let mut r = 0.0f32;
        self.octaves_by_eight(p, |ps, ws| {
            let n = self.noise.eval8_with::<K>(ps);
            for (&n, w) in n.iter().zip(ws) {
                r += match *w {
                    Weight::Full(amp) => n * amp,
                    Weight::Last(amp, o) => n * amp * o,
                };
            }
        });
        r
    }

    /// The octaves of `BoundedFbm::eval`, which has made the test before the first one
    /// (with nothing summed and `rest`, what all the octaves can add at most); the test
    /// before each later octave is made here, after the one before it.
    #[inline(always)]
    fn eval_bounded_in<K: Kernel>(&self, p: [f32; 3], below: f32, above: f32, mut rest: f32) -> Bounded {
        let mut p = [p[0] / self.scale, p[1] / self.scale, p[2] / self.scale];
        let signed = self.noise == NoiseKind::Perlin;
        let (mut r, mut amp, mut o) = (0.0f32, 1.0f32, self.octaves);
        while o > 1.0 {
            r += self.noise.eval_with::<K>(p) * amp;
            rest -= amp.abs() * PERLIN_BOUND;
            amp *= self.gain;
            p = [p[0] * self.lacunarity, p[1] * self.lacunarity, p[2] * self.lacunarity];
            o -= 1.0;
            // Another octave follows, full or the fractional last.
            if o > 0.0 {
                if let Some(d) = decided(signed, r, rest, below, above) {
                    return d;
                }
            }
        }
        if o > 0.0 {
            r += self.noise.eval_with::<K>(p) * amp * o;
        }
        Bounded::Value(r)
    }

    #[inline(always)]
    fn eval_vec_in<K: Kernel>(&self, p: [f32; 3]) -> [f32; 3] {
        let mut r = [0.0f32; 3];
        self.octaves_by_eight(p, |ps, ws| {
            let n = K::perlin3_vec_x8(ps);
            for (n, w) in n.iter().zip(ws) {
                let w = match *w {
                    Weight::Full(amp) => amp,
                    Weight::Last(amp, o) => amp * o,
                };
                for k in 0..3 {
                    r[k] += n[k] * w;
                }
            }
        });
        r
    }

    /// `f(positions, weights)` for the octaves at `p` in order, up to eight at a time
    /// (unused lanes are at the origin, with no weight): `p /= scale`, full octaves while
    /// more than one remains, then the fractional rest.
    #[inline(always)]
    fn octaves_by_eight(&self, p: [f32; 3], mut f: impl FnMut(&[[f32; 3]; 8], &[Weight])) {
        let mut p = [p[0] / self.scale, p[1] / self.scale, p[2] / self.scale];
        let (mut amp, mut o) = (1.0f32, self.octaves);
        // Written out, not as a closure that pushes: the closure, left out of line, kept
        // its lane count in memory and stalled every octave on it.
        let (mut ps, mut ws, mut m) = ([[0.0f32; 3]; 8], [Weight::Full(0.0); 8], 0);
        while o > 1.0 {
            (ps[m], ws[m]) = (p, Weight::Full(amp));
            m += 1;
            if m == 8 {
                f(&ps, &ws);
                m = 0;
            }
            amp *= self.gain;
            p = [p[0] * self.lacunarity, p[1] * self.lacunarity, p[2] * self.lacunarity];
            o -= 1.0;
        }
        if o > 0.0 {
            (ps[m], ws[m]) = (p, Weight::Last(amp, o));
            m += 1;
            if m == 8 {
                f(&ps, &ws);
                m = 0;
            }
        }
        if m > 0 {
            ps[m..].fill([0.0; 3]);
            f(&ps, &ws[..m]);
        }
    }

    /// Σ |octave amplitude|, the fractional last octave included.
    fn abs_amplitude_sum(&self) -> f32 {
        let (mut sum, mut amp, mut o) = (0.0f32, 1.0f32, self.octaves);
        while o > 1.0 {
            sum += amp.abs();
            amp *= self.gain;
            o -= 1.0;
        }
        if o > 0.0 {
            sum += (amp * o).abs();
        }
        sum
    }

    /// The same loop applied to the noise's nominal range (no lacunarity).
    pub fn range(&self) -> (f32, f32) {
        let (lo, hi) = self.noise.range();
        let (mut rl, mut rh, mut amp, mut o) = (0.0f32, 0.0f32, 1.0f32, self.octaves);
        while o > 1.0 {
            rl += lo * amp;
            rh += hi * amp;
            amp *= self.gain;
            o -= 1.0;
        }
        if o > 0.0 {
            rl += lo * amp * o;
            rh += hi * amp * o;
        }
        (rl, rh)
    }
}

/// Whether the sum `r` so far, with at most `rest` still to come, is certain to end below
/// `below` or above `above` (`signed`: the rest may also subtract).
#[inline(always)]
pub(super) fn decided(signed: bool, r: f32, rest: f32, below: f32, above: f32) -> Option<Bounded> {
    if r + rest < below {
        Some(Bounded::Below)
    } else if r - if signed { rest } else { 0.0 } > above {
        Some(Bounded::Above)
    } else {
        None
    }
}

/// An fBm for many bounded evaluations: the bound on what its octaves can add, which
/// `Fbm::eval_bounded` finds at every call, is found once.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoundedFbm {
    pub fbm: Fbm,
    /// Σ |octave amplitude| · `PERLIN_BOUND`.
    rest: f32,
}

impl BoundedFbm {
    pub fn new(fbm: Fbm) -> Self {
        BoundedFbm { fbm, rest: fbm.abs_amplitude_sum() * PERLIN_BOUND }
    }

    /// The most all the octaves can add (or, for signed noise, subtract): 1.1 × Σ |amplitude|.
    pub fn rest(&self) -> f32 {
        self.rest
    }

    /// `fbm.eval_bounded(p(), below, above)`, bit for bit. Where the bounds decide before
    /// the first octave (a voxel far outside a pyroclastic sphere, or deep inside it),
    /// `p` is not called: such a voxel needs no noise position.
    #[inline]
    pub fn eval(&self, p: impl FnOnce() -> [f32; 3], below: f32, above: f32) -> Bounded {
        let fbm = &self.fbm;
        // The test before the first octave, where there is one (`eval_bounded_in` makes the rest).
        if fbm.octaves > 0.0 {
            if let Some(d) = decided(fbm.noise == NoiseKind::Perlin, 0.0, self.rest, below, above) {
                return d;
            }
        }
        let (p, rest) = (p(), self.rest);
        with_kernel!(fbm.eval_bounded_in / eval_bounded_avx2(p, below, above, rest))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::reference::reference_or_skip;

    fn default_abs() -> Fbm {
        Fbm { noise: NoiseKind::AbsPerlin, scale: 1.0, octaves: 8.0, gain: 0.5, lacunarity: 1.92 }
    }

    #[test]
    fn perlin_stays_inside_its_bound() {
        let mut rng = crate::util::rand::Rand48::new(11);
        let mut worst = 0.0f32;
        for _ in 0..2_000_000 {
            let p = [0, 1, 2].map(|_| rng.nextf_range(-50.0, 50.0) as f32);
            worst = worst.max(super::super::perlin::perlin3(p).abs());
        }
        assert!(worst < 1.02 && worst > 0.8, "max |perlin3| = {worst}");
        assert!(PERLIN_BOUND > worst * 1.05);
    }

    #[test]
    fn bounded_fbm_decides_only_when_certain_and_is_exact_otherwise() {
        for noise in [NoiseKind::AbsPerlin, NoiseKind::Perlin] {
            let f = Fbm { noise, scale: 0.7, octaves: 6.5, gain: 0.55, lacunarity: 1.92 };
            let mut rng = crate::util::rand::Rand48::new(5);
            let (mut early, mut total) = (0, 0);
            for _ in 0..20_000 {
                let p = [0, 1, 2].map(|_| rng.nextf_range(-5.0, 5.0) as f32);
                let v = f.eval(p);
                let (lo, hi) = (rng.nextf_range(-1.5, 1.5) as f32, 0.0);
                let hi = hi + lo + rng.nextf_range(0.0, 1.0) as f32;
                total += 1;
                match f.eval_bounded(p, lo, hi) {
                    Bounded::Below => {
                        early += 1;
                        assert!(v < lo, "{v} not below {lo}")
                    }
                    Bounded::Above => {
                        early += 1;
                        assert!(v > hi, "{v} not above {hi}")
                    }
                    Bounded::Value(x) => assert_eq!(x.to_bits(), v.to_bits()),
                }
            }
            assert!(early > total / 10, "{noise:?}: {early} of {total} decided early");
        }
    }

    /// A bound that decides before the first octave asks for no noise position; one that
    /// does not asks once. Either way the answer is the full evaluation's.
    #[test]
    fn bounded_fbm_finds_the_noise_position_only_when_it_needs_it() {
        for noise in [NoiseKind::AbsPerlin, NoiseKind::Perlin] {
            for octaves in [0.0, 0.5, 1.0, 3.25, 8.0] {
                let fbm = Fbm { noise, octaves, ..default_abs() };
                let bounded = BoundedFbm::new(fbm);
                // What all the octaves can add: 1.1 × Σ |amplitude|.
                let rest = fbm.abs_amplitude_sum() * PERLIN_BOUND;
                let p = [0.3f32, -1.7, 2.1];
                let v = fbm.eval(p);
                for (lo, hi, decided) in [
                    (rest * 1.01, f32::INFINITY, octaves > 0.0),
                    (-rest * 1.01, f32::INFINITY, false),
                    (-f32::INFINITY, -rest * 1.01, octaves > 0.0),
                    (-f32::INFINITY, -1e-3, octaves > 0.0 && noise == NoiseKind::AbsPerlin),
                    (v - 1e-6, v + 1e-6, false),
                ] {
                    let calls = std::cell::Cell::new(0);
                    let got = bounded.eval(
                        || {
                            calls.set(calls.get() + 1);
                            p
                        },
                        lo,
                        hi,
                    );
                    assert_eq!(calls.get(), usize::from(!decided), "{noise:?} {octaves} [{lo}, {hi}]");
                    match got {
                        Bounded::Below => assert!(v < lo),
                        Bounded::Above => assert!(v > hi),
                        Bounded::Value(x) => assert_eq!(x.to_bits(), v.to_bits()),
                    }
                }
            }
        }
    }

    #[test]
    fn default_range_is_pvrs() {
        // 1 + 1/2 + ... + 1/128 = 1.9921875, the trivial scene's bounds padding.
        assert_eq!(default_abs().range(), (0.0, 1.9921875));
    }

    #[test]
    fn fractional_octave_weights_the_last_octave() {
        let f = Fbm { octaves: 1.5, ..default_abs() };
        let p = [0.3f32, 0.7, 0.1];
        let expect = NoiseKind::AbsPerlin.eval(p)
            + NoiseKind::AbsPerlin.eval([p[0] * 1.92, p[1] * 1.92, p[2] * 1.92]) * 0.5 * 0.5;
        assert!((f.eval(p) - expect).abs() < 1e-7);
    }

    #[test]
    fn fbm_matches_original_pvr_values() {
        let Some(dir) = reference_or_skip("fbm_matches_original_pvr_values") else {
            return;
        };
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("values/noise-values.json")).unwrap()).unwrap();
        let points = v["points"].as_array().unwrap();
        let configs = [
            (
                "fBm(Perlin, scale 1, octaves 8, gain 0.5, lacunarity 1.92)",
                Fbm { noise: NoiseKind::Perlin, ..default_abs() },
            ),
            ("fBm(AbsPerlin, scale 1, octaves 8, gain 0.5, lacunarity 1.92)", default_abs()),
            (
                "fBm(AbsPerlin, scale 1.5, octaves 5.5, gain 0.6, lacunarity 2.0)",
                Fbm { scale: 1.5, octaves: 5.5, gain: 0.6, lacunarity: 2.0, ..default_abs() },
            ),
            (
                "fBm(Perlin, scale 0.75, octaves 3.25, gain 0.75, lacunarity 1.75)",
                Fbm { noise: NoiseKind::Perlin, scale: 0.75, octaves: 3.25, gain: 0.75, lacunarity: 1.75 },
            ),
        ];
        for (name, f) in configs {
            let entry = &v["fBm"][name];
            let values = entry["values"].as_array().or_else(|| entry.as_array()).expect(name);
            for (p, e) in points.iter().zip(values) {
                let p: Vec<f32> = p.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect();
                let got = f.eval([p[0], p[1], p[2]]);
                let e = e.as_f64().unwrap() as f32;
                assert!((got - e).abs() <= 2e-6 * e.abs().max(1.0), "{name} at {p:?}: {got} vs {e}");
            }
            if let Some(r) = entry.get("range").and_then(|r| r.as_array()) {
                let (lo, hi) = f.range();
                assert!(
                    (lo as f64 - r[0].as_f64().unwrap()).abs() < 1e-6
                        && (hi as f64 - r[1].as_f64().unwrap()).abs() < 1e-6
                );
            }
        }
    }
}
