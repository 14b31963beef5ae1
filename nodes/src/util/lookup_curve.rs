//! A deep pixel laid out for lookups (the shadow lookups of PVR 15.7–15.8).
//!
//! One allocation holds the n positions contiguously (a 32-sample pixel's are two cache
//! lines) between −∞ and +∞, then the values: one per sample when every sample is grey
//! (the usual white scattering), three otherwise; then a guide table. The two infinities
//! make a hint's test two compares, t_{i−1} ≤ t < t_i, with no case for the ends.
//! `interpolate` returns exactly `ColorCurve::interpolate`'s value, bit for bit.
//!
//! The guide replaces the binary search (five dependent loads per lookup, the top cost
//! of a shadowed render) by one table load. The span [t₀, tₙ₋₁] is cut into G equal
//! buckets, `bucket(x) = min(⌊(x − t₀)·scale⌋, G − 1)`, and `guide[b]` is the first
//! sample whose bucket is ≥ b. `bucket` is monotone in x under IEEE rounding, so a
//! sample in a lower bucket than t lies below t, and one in a higher bucket above it:
//! the first sample past t lies in [guide[b], guide[b + 1]], which is searched.

use super::curve::{Color, ColorCurve, Fixed};
use super::math::{lerp32, lerpfactor32};

/// Largest sample count with a guide (its entries are bytes, up to n).
const MAX_GUIDED: usize = 255;

/// Segments a hinted lookup walks from its hint before it searches. The hints are a
/// thread's, so the next ray through a pixel mostly starts a few segments away from
/// where the last one left it: in the reference scenes about half of these jumps are of
/// one or two segments, and four in five of four or fewer.
const WALK: usize = 4;

#[derive(Clone, Debug, PartialEq)]
pub struct LookupCurve {
    /// −∞, the n positions, +∞, the values (n grey or 3n RGB), then, when guided, `scale`
    /// and the n + 1 guide bytes packed four to a word. At least the infinities, positions
    /// and values always (`from_parts` makes them; the default has the infinities alone),
    /// which `bounded`, `positions` and `values` rely on.
    data: Box<[f32]>,
    n: u32,
    grey: bool,
    guided: bool,
}

/// The empty curve (no samples): the infinities alone.
impl Default for LookupCurve {
    fn default() -> Self {
        LookupCurve { data: Box::new([f32::NEG_INFINITY, f32::INFINITY]), n: 0, grey: false, guided: false }
    }
}

/// Words of a curve's data before its values: −∞, the n positions and +∞.
#[inline(always)]
const fn before_values(n: usize) -> usize {
    n + 2
}

/// Words of a curve's values: one a sample when grey, three otherwise.
#[inline(always)]
const fn value_words(n: usize, grey: bool) -> usize {
    if grey {
        n
    } else {
        3 * n
    }
}

/// Words of −∞, the n positions, +∞ and the values: the layout before `scale` and the guide.
#[inline(always)]
const fn layout_words(n: usize, grey: bool) -> usize {
    before_values(n) + value_words(n, grey)
}

impl From<&ColorCurve> for LookupCurve {
    fn from(c: &ColorCurve) -> Self {
        let s = &c.samples;
        let (n, grey) = (s.len(), c.is_grey());
        let positions = s.iter().map(|x| x.0);
        if grey {
            LookupCurve::from_parts(positions, s.iter().map(|x| x.1[0]), n, grey)
        } else {
            LookupCurve::from_parts(positions, s.iter().flat_map(|x| x.1), n, grey)
        }
    }
}

impl LookupCurve {
    /// Room for exactly the words a guided curve of `n` samples holds (the infinities,
    /// positions, values, scale, guide): no regrowth and no shrinking copy in
    /// `into_boxed_slice`. Two cases still shrink once: a curve left unguided
    /// (`append_guide`), and a grey curve from `fixed_sample_of`, which lays out as RGB first.
    pub fn data_for(n: usize, grey: bool) -> Vec<f32> {
        Vec::with_capacity(layout_words(n, grey) + 1 + (n + 1).div_ceil(4))
    }

    /// The curve of its n `positions` and its `values` (n grey, or 3n RGB interleaved),
    /// laid out in one pass between the infinities. Grey curves must have equal channels
    /// in every sample, as `From<&ColorCurve>` finds them.
    pub fn from_parts(
        positions: impl IntoIterator<Item = f32>,
        values: impl IntoIterator<Item = f32>,
        n: usize,
        grey: bool,
    ) -> Self {
        let mut data = LookupCurve::data_for(n, grey);
        data.push(f32::NEG_INFINITY);
        data.extend(positions);
        // The layout given (real checks: once a curve).
        assert_eq!(data.len(), 1 + n, "a curve has n positions");
        data.push(f32::INFINITY);
        data.extend(values);
        assert_eq!(data.len(), layout_words(n, grey), "a curve has a value for each position");
        LookupCurve::from_bounded(data, n, grey)
    }

    /// The curve whose `data` holds −∞, its n positions, +∞, then its values.
    fn from_bounded(mut data: Vec<f32>, n: usize, grey: bool) -> Self {
        debug_assert_eq!(data.len(), layout_words(n, grey));
        debug_assert!(data[0] == f32::NEG_INFINITY && data[n + 1] == f32::INFINITY);
        let guided = append_guide(&mut data, n);
        LookupCurve { data: data.into_boxed_slice(), n: n as u32, grey, guided }
    }

    /// `LookupCurve::from(&c.fixed_sample(n))`, bit for bit (`Err` as there), without the
    /// curve between them: the resampled samples go straight into the layout.
    pub fn fixed_sample_of(c: &ColorCurve, n: usize) -> Result<LookupCurve, LookupCurve> {
        let n = n.max(2);
        // −∞, positions, +∞, then values as RGB until all are known to be grey.
        let mut data = LookupCurve::data_for(n, false);
        data.resize(layout_words(n, false), 0.0);
        (data[0], data[n + 1]) = (f32::NEG_INFINITY, f32::INFINITY);
        let (ts, vs) = data[1..].split_at_mut(n + 1);
        let mut grey = true;
        let fixed = c.fixed_sample_each(n, |i, t, v| {
            ts[i] = t;
            vs[3 * i..3 * i + 3].copy_from_slice(&v);
            grey &= v[0] == v[1] && v[1] == v[2];
        });
        let monotonic = match fixed {
            Fixed::Resampled => true,
            Fixed::Constant { value, monotonic } => {
                // n copies of (0, value): the positions are 0 already.
                vs.chunks_exact_mut(3).for_each(|v| v.copy_from_slice(&value));
                grey = value[0] == value[1] && value[1] == value[2];
                monotonic
            }
        };
        if grey {
            // One value per sample (forward: sample j's moves down from v0 + 3j).
            let v0 = before_values(n);
            for j in 0..n {
                data[v0 + j] = data[v0 + 3 * j];
            }
            data.truncate(layout_words(n, true));
        }
        let curve = LookupCurve::from_bounded(data, n, grey);
        if monotonic {
            Ok(curve)
        } else {
            Err(curve)
        }
    }
}

/// The bucket of position `x` (the one formula both building and lookups use):
/// ⌊(x − t₀)·scale⌋ clamped to [0, G − 1], NaN 0. Through i64, whose conversion is one
/// instruction (the unsigned one takes a dozen), with the same value.
#[inline(always)]
fn bucket(x: f32, t0: f32, scale: f32, buckets: usize) -> usize {
    (((x - t0) * scale) as i64).clamp(0, buckets as i64 - 1) as usize
}

/// Appends `scale` and the guide of the positions `data[1..n + 1]` when they allow one:
/// sorted, finite, a positive span and at most `MAX_GUIDED` samples.
fn append_guide(data: &mut Vec<f32>, n: usize) -> bool {
    let ts = &data[1..n + 1];
    // Sorted by `<=` (which NaN fails) between finite ends: finite throughout.
    let sorted = || ts.windows(2).fold(true, |ok, w| ok & (w[0] <= w[1]));
    if !((2..=MAX_GUIDED).contains(&n) && ts[0].is_finite() && ts[n - 1].is_finite() && sorted()) {
        return false;
    }
    let span = ts[n - 1] - ts[0];
    let scale = n as f32 / span;
    if !(span > 0.0 && scale.is_finite()) {
        return false;
    }
    // guide[b] for b ≤ n, the first sample whose bucket is ≥ b: as the buckets rise with
    // the positions, the count of samples in the buckets below b (n for b = n, past the
    // last: no bucket is n). Each bucket counted one byte up, then summed along; bytes
    // past n stay 0. Counts and sums are at most n ≤ 255.
    let mut guide = [0u8; (MAX_GUIDED + 1).div_ceil(4) * 4];
    let counts = &mut guide[..=n];
    for &t in ts {
        counts[bucket(t, ts[0], scale, n) + 1] += 1;
    }
    let mut sum = 0;
    for g in counts {
        sum += *g;
        *g = sum;
    }
    data.push(scale);
    // Four to a word, byte b at bits 8 · (b % 4); the last word's unused bytes 0 (the
    // array has room for them past n).
    let words = guide[..(n + 1).div_ceil(4) * 4].chunks_exact(4);
    data.extend(words.map(|w| f32::from_bits(u32::from_le_bytes([w[0], w[1], w[2], w[3]]))));
    true
}

impl LookupCurve {
    /// The number of samples.
    pub fn len(&self) -> usize {
        self.n as usize
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Whether every sample is grey (stored once, not three times).
    pub fn is_grey(&self) -> bool {
        self.grey
    }

    /// Sample i as (position, value).
    #[inline]
    pub fn sample(&self, i: usize) -> (f32, Color) {
        (self.positions()[i], self.value(i))
    }

    /// Heap bytes held.
    pub fn bytes(&self) -> usize {
        self.data.len() * 4
    }

    /// The n positions. Without the bounds check of `&data[1..n + 1]`, which every curve
    /// read paid (with `values`', 29 instructions of a map lookup's 600).
    #[inline(always)]
    fn positions(&self) -> &[f32] {
        // SAFETY: `data` holds −∞, the n positions and +∞ (the field's invariant).
        unsafe { self.data.get_unchecked(1..self.n as usize + 1) }
    }

    /// The positions between −∞ and +∞ (n + 2 words): position i − 1 at index i.
    #[inline(always)]
    fn bounded(&self) -> &[f32] {
        // SAFETY: as `positions`.
        unsafe { self.data.get_unchecked(..before_values(self.n as usize)) }
    }

    /// The values: n for a grey curve, 3n (RGB interleaved) otherwise.
    #[inline(always)]
    fn values(&self) -> &[f32] {
        let v0 = before_values(self.n as usize);
        let len = value_words(self.n as usize, self.grey);
        // SAFETY: `data` holds −∞, the positions, +∞ and then these values (the invariant).
        unsafe { self.data.get_unchecked(v0..v0 + len) }
    }

    /// `scale`'s index (guided curves): after the values.
    #[inline(always)]
    fn scale_at(&self) -> usize {
        layout_words(self.n as usize, self.grey)
    }

    #[inline(always)]
    fn value(&self, i: usize) -> Color {
        let vs = self.values();
        if self.grey {
            [vs[i]; 3]
        } else {
            [vs[3 * i], vs[3 * i + 1], vs[3 * i + 2]]
        }
    }

    #[inline(always)]
    fn guide(&self, b: usize) -> usize {
        let base = self.scale_at() + 1;
        (self.data[base + b / 4].to_bits() >> (8 * (b % 4)) & 0xff) as usize
    }

    /// The first sample with position > t (`partition_point(|x| x <= t)`).
    #[inline(always)]
    fn first_after(&self, t: f32) -> usize {
        let n = self.n as usize;
        let ts = self.positions();
        if !self.guided {
            return ts.partition_point(|&x| x <= t);
        }
        // Sorted positions: below the first (or NaN) is 0, at or past the last is n.
        if t < ts[0] || t.is_nan() {
            return 0;
        }
        if t >= ts[n - 1] {
            return n;
        }
        let scale = self.data[self.scale_at()];
        let b = bucket(t, ts[0], scale, n);
        let (lo, hi) = (self.guide(b), self.guide(b + 1));
        lo + ts[lo..hi].partition_point(|&x| x <= t)
    }

    /// Value at t: 0 for an empty curve, constant beyond the ends.
    #[inline]
    pub fn interpolate(&self, t: f32) -> Color {
        if self.n == 0 {
            return [0.0; 3];
        }
        self.value_before(self.first_after(t), t)
    }

    /// `interpolate`, trying first the segment the last lookup found, then up to `WALK`
    /// segments from it toward t, and keeping the one found. `hint` is 1 + the index of the first
    /// sample past the last lookup's t (0 for none); indices 0 and n stand for before
    /// the first and past the last sample. Along a ray the depth moves little from one
    /// lookup to the next, so the search is seldom made.
    #[inline]
    pub fn interpolate_hinted(&self, t: f32, hint: &mut u16) -> Color {
        // Guided curves have n ≥ 2 and sorted positions, which the tests below need. No
        // hint (0) is index usize::MAX, which the tests fail as any index past n.
        if self.guided {
            let h = (*hint as usize).wrapping_sub(1);
            // The positions as slices of their own: the tests need no bounds checks.
            let (ts, bounded) = (self.positions(), self.bounded());
            if first_after_is(bounded, h, t) {
                return self.value_in_segment(h, t);
            }
            // Toward t, a segment at a time: forward where t is at or past sample h (no
            // segment below h holds it then), else back.
            let forward = h < ts.len() && ts[h] <= t;
            for k in 1..=WALK {
                let i = if forward { h + k } else { h.wrapping_sub(k) };
                if first_after_is(bounded, i, t) {
                    *hint = (i + 1) as u16;
                    return self.value_in_segment(i, t);
                }
            }
        }
        self.interpolate_searched(t, hint)
    }

    /// `interpolate_hinted` where the hint is not there or its segments do not hold t.
    #[inline(never)]
    fn interpolate_searched(&self, t: f32, hint: &mut u16) -> Color {
        if self.n == 0 {
            return [0.0; 3];
        }
        let i = self.first_after(t);
        *hint = u16::try_from(i + 1).unwrap_or(0);
        self.value_before(i, t)
    }

    /// The value at t, given `i`, the first sample past t.
    #[inline(always)]
    fn value_before(&self, i: usize, t: f32) -> Color {
        self.value_with(i, |a, b| lerpfactor32(t, a, b))
    }

    /// `value_before` for a guided curve, where t lies in [t_{i-1}, t_i): there
    /// `lerpfactor32`'s guard always passes (0 ≤ t − t_{i-1} ≤ t_i − t_{i-1}, which is
    /// positive), so the factor is the division alone.
    #[inline(always)]
    fn value_in_segment(&self, i: usize, t: f32) -> Color {
        debug_assert!(self.guided && first_after_is(self.bounded(), i, t));
        self.value_with(i, |a, b| (t - a) / (b - a))
    }

    /// Sample i - 1's value lerped toward sample i's by `factor(t_{i-1}, t_i)`, or the end
    /// sample's value for i = 0 or n.
    #[inline(always)]
    fn value_with(&self, i: usize, factor: impl FnOnce(f32, f32) -> f32) -> Color {
        let n = self.n as usize;
        let (ts, rest) = (self.positions(), self.values());
        if self.grey {
            let vs = rest;
            return match i {
                0 => [vs[0]; 3],
                _ if i >= n => [vs[n - 1]; 3],
                _ => [lerp32(vs[i - 1], vs[i], factor(ts[i - 1], ts[i])); 3],
            };
        }
        let vs: &[[f32; 3]] = bytemuck::cast_slice(&rest[..3 * n]);
        match i {
            0 => vs[0],
            _ if i >= n => vs[n - 1],
            _ => {
                let (a, b, f) = (vs[i - 1], vs[i], factor(ts[i - 1], ts[i]));
                [lerp32(a[0], b[0], f), lerp32(a[1], b[1], f), lerp32(a[2], b[2], f)]
            }
        }
    }
}

/// Whether i is `first_after(t)` in sorted positions (guided curves have them), given as
/// `bounded` (−∞, the positions, +∞: t_{i−1} at index i): t lies in [t_{i−1}, t_i), with
/// t_{−1} = −∞ and t_n = +∞, as two compares. NaN never does, nor does +∞ (whose i is n:
/// the search finds it).
#[inline(always)]
fn first_after_is(bounded: &[f32], i: usize, t: f32) -> bool {
    i < bounded.len() - 1 && bounded[i] <= t && t < bounded[i + 1]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::rand::Rand48;

    fn check(c: &ColorCurve, queries: impl Iterator<Item = f32>) {
        let l = LookupCurve::from(c);
        assert_eq!(l.len(), c.samples.len());
        for (i, s) in c.samples.iter().enumerate() {
            assert_eq!(l.sample(i), *s);
        }
        let queries: Vec<f32> = queries.collect();
        let mut hint = 0;
        for &x in &queries {
            let want = c.interpolate(x).map(f32::to_bits);
            assert_eq!(l.interpolate(x).map(f32::to_bits), want, "at {x} of {c:?}");
            // A hint kept across the queries, whatever they jump to...
            assert_eq!(l.interpolate_hinted(x, &mut hint).map(f32::to_bits), want, "hinted at {x} of {c:?}");
        }
        // ...and across a sweep, as along a ray, where it is mostly right.
        let mut sorted = queries;
        sorted.sort_by(f32::total_cmp);
        for &x in &sorted {
            let want = c.interpolate(x).map(f32::to_bits);
            assert_eq!(l.interpolate_hinted(x, &mut hint).map(f32::to_bits), want, "swept at {x} of {c:?}");
        }
    }

    /// `bucket` through i64 is the unsigned saturating formula it replaced, for every
    /// kind of input: inside, at and past both ends, NaN and the infinities.
    #[test]
    fn buckets_are_the_saturating_floor() {
        let unsigned = |x: f32, t0: f32, scale: f32, g: usize| (((x - t0) * scale) as usize).min(g - 1);
        let mut rng = Rand48::new(9);
        let specials = [0.0, -0.0, 1e-40, 0.5, 31.999, 32.0, 1e20, -1e20, f32::NAN, f32::INFINITY, f32::NEG_INFINITY];
        for g in [2, 32, 255] {
            for (t0, scale) in [(0.0f32, 1.0f32), (-3.5, 7.25), (100.0, 1e-3), (1e-3, 3e38)] {
                let xs = specials.into_iter().chain((0..5000).map(|_| rng.nextf_range(-50.0, 400.0) as f32));
                for x in xs {
                    assert_eq!(bucket(x, t0, scale, g), unsigned(x, t0, scale, g), "x {x} t0 {t0} scale {scale} g {g}");
                }
            }
        }
    }

    /// Guide byte b is the first sample whose bucket is b or more (n past the last), for
    /// curves of 2 to 255 samples with repeats, clusters and long gaps.
    #[test]
    fn guides_point_at_each_buckets_first_sample() {
        let mut rng = Rand48::new(21);
        for n in (2..=MAX_GUIDED).step_by(7).chain([MAX_GUIDED]) {
            let mut t = rng.nextf_range(-5.0, 5.0) as f32;
            let samples: Vec<(f32, [f32; 3])> = (0..n)
                .map(|i| {
                    // A positive span (the last step at least 1), as a guide needs.
                    t += [0.0, 1e-3, 1.0, 40.0][(rng.nextf() * 4.0) as usize] + if i == n - 1 { 1.0 } else { 0.0 };
                    (t, [1.0 - i as f32 / n as f32; 3])
                })
                .collect();
            let l = LookupCurve::from(&ColorCurve { samples });
            assert!(l.guided, "{n} samples");
            let ts = l.positions();
            let scale = l.data[l.scale_at()];
            for b in 0..=n {
                let want = (0..n).position(|i| bucket(ts[i], ts[0], scale, n) >= b).unwrap_or(n);
                assert_eq!(l.guide(b), want, "byte {b} of {n}");
            }
            // The last word's bytes past n are 0.
            for b in n + 1..(n + 1).div_ceil(4) * 4 {
                assert_eq!(l.guide(b), 0, "byte {b} of {n}");
            }
        }
    }

    #[test]
    fn hint_keeps_the_ends_and_steps_to_neighbours() {
        let mut c = ColorCurve::default();
        for (t, v) in [(1.0, 1.0), (2.0, 0.5), (3.0, 0.25), (4.0, 0.125)] {
            c.add(t, [v; 3]);
        }
        let l = LookupCurve::from(&c);
        let mut hint = 0;
        // Before the first sample: index 0, kept as hint 1.
        assert_eq!(l.interpolate_hinted(0.5, &mut hint), [1.0; 3]);
        assert_eq!(hint, 1);
        // One segment on, then one back: the neighbours of the hint.
        assert_eq!(l.interpolate_hinted(1.5, &mut hint), [0.75; 3]);
        assert_eq!(hint, 2);
        assert_eq!(l.interpolate_hinted(2.5, &mut hint), [0.375; 3]);
        assert_eq!(hint, 3);
        assert_eq!(l.interpolate_hinted(1.25, &mut hint), [0.875; 3]);
        assert_eq!(hint, 2);
        // Past the last sample: index n, hint n + 1; NaN is searched and reads sample 0.
        assert_eq!(l.interpolate_hinted(9.0, &mut hint), [0.125; 3]);
        assert_eq!(hint, 5);
        assert_eq!(l.interpolate_hinted(f32::NAN, &mut hint), [1.0; 3]);
        assert_eq!(hint, 1);
    }

    /// From a hint at every segment to every other, near (walked) and far (searched), and
    /// to both ends: the curve's value and the new segment as the hint.
    #[test]
    fn hints_walk_toward_the_depth_or_search() {
        let mut c = ColorCurve::default();
        for i in 0..32 {
            c.add(1.0 + i as f32 * 0.25 + (i * i) as f32 * 0.01, [1.0 - i as f32 / 40.0, 0.5, 0.25]);
        }
        let l = LookupCurve::from(&c);
        let n = l.len();
        for from in 0..=n {
            for to in 0..=n {
                // A depth inside segment `to` (before the first sample for 0, past the last for n).
                let t = match to {
                    0 => 0.5,
                    _ if to == n => 99.0,
                    _ => (l.sample(to - 1).0 + l.sample(to).0) / 2.0,
                };
                let mut hint = (from + 1) as u16;
                let got = l.interpolate_hinted(t, &mut hint);
                assert_eq!(got.map(f32::to_bits), c.interpolate(t).map(f32::to_bits), "from {from} to {to}");
                assert_eq!(hint as usize, to + 1, "from {from} to {to}");
            }
        }
    }

    fn random_curve(rng: &mut Rand48, n: usize, grey: bool, clustered: bool) -> ColorCurve {
        let mut c = ColorCurve::default();
        let mut t = rng.nextf_range(-3.0, 3.0) as f32;
        for i in 0..n {
            // Clustered: most samples a hair apart, a few far, so buckets hold many.
            t += if clustered && i % 7 != 0 { 1e-6 } else { rng.nextf_range(0.0, 0.5) as f32 };
            let v = rng.nextf() as f32;
            c.add(t, if grey { [v; 3] } else { [v, rng.nextf() as f32, 0.25] });
        }
        c
    }

    #[test]
    fn interpolates_exactly_like_the_curve() {
        let mut rng = Rand48::new(12);
        for n in [0, 1, 2, 3, 32, 33, 254, 255, 256, 300] {
            for (grey, clustered) in [(false, false), (true, false), (false, true), (true, true)] {
                let c = random_curve(&mut rng, n, grey, clustered);
                let (lo, hi) = (c.samples.first().map_or(0.0, |s| s.0), c.samples.last().map_or(1.0, |s| s.0));
                let mut q: Vec<f32> =
                    (0..2000).map(|_| rng.nextf_range(lo as f64 - 1.0, hi as f64 + 1.0) as f32).collect();
                // Every position exactly, and its neighbours one ulp either side.
                for s in &c.samples {
                    q.extend([s.0, f32::from_bits(s.0.to_bits() + 1), f32::from_bits(s.0.to_bits().wrapping_sub(1))]);
                }
                q.extend([f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -0.0, 0.0]);
                check(&c, q.into_iter());
            }
        }
    }

    #[test]
    fn duplicate_and_unsorted_positions_fall_back_exactly() {
        // A fixed-sample constant: every position 0 (no span, no guide).
        let flat = ColorCurve { samples: vec![(0.0, [0.5; 3]); 32] };
        check(&flat, [-1.0, 0.0, 1.0].into_iter());
        // Repeated positions inside a span.
        let steps = ColorCurve { samples: vec![(0.0, [1.0; 3]), (1.0, [0.5; 3]), (1.0, [0.25; 3]), (2.0, [0.0; 3])] };
        check(&steps, [0.5, 1.0, 1.5, 2.0].into_iter());
        // Out of order (no guide): partition_point's answer, whatever it is.
        let unsorted = ColorCurve { samples: vec![(0.0, [1.0; 3]), (2.0, [0.5; 3]), (1.0, [0.0; 3])] };
        check(&unsorted, [0.5, 1.5, 2.5].into_iter());
        assert_eq!(LookupCurve::default().interpolate(1.0), ColorCurve::default().interpolate(1.0));
    }

    #[test]
    fn grey_pixels_take_half_the_memory() {
        let mut rng = Rand48::new(3);
        let grey = LookupCurve::from(&random_curve(&mut rng, 32, true, false));
        let rgb = LookupCurve::from(&random_curve(&mut rng, 32, false, false));
        // ±∞ + positions + values + scale + 33 guide bytes in 9 words.
        assert_eq!(grey.bytes(), (2 + 32 + 32 + 1 + 9) * 4);
        assert_eq!(rgb.bytes(), (2 + 32 + 96 + 1 + 9) * 4);
    }
    /// `fixed_sample_of` builds `From<&ColorCurve>`'s curve of `fixed_sample`, word for
    /// word: falling curves grey and coloured (all of them through the RGB layout that
    /// grey ones are compacted from), with flat stretches and NaN, rising ones (the
    /// warning's 0), constants, one sample and none.
    #[test]
    fn fixed_samples_go_straight_into_the_layout() {
        let mut rng = Rand48::new(31);
        let words = |c: &LookupCurve| (c.data.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), c.n, c.grey, c.guided);
        let mut kinds = [0usize; 3];
        for case in 0..2000 {
            let len = (rng.nextf() * 90.0) as usize;
            let (mut t, mut v) = (rng.nextf_range(-1.0, 1.0) as f32, [1.0f32, 0.9, 0.8]);
            let mut c = ColorCurve::default();
            for _ in 0..len {
                c.samples.push((t, if case % 2 == 0 { [v[0]; 3] } else { v }));
                t += [0.0, 0.01, rng.nextf() as f32][(rng.nextf() * 3.0) as usize];
                let f = [1.0, rng.nextf() as f32, 0.5][(rng.nextf() * 3.0) as usize];
                v = if case % 7 == 0 { v.map(|x| x / f.max(0.3)) } else { v.map(|x| x * f) };
            }
            match case % 53 {
                1 if len > 0 => c.samples[len / 2].1[2] = f32::NAN,
                2 => c.samples.iter_mut().for_each(|s| s.1 = [0.5; 3]),
                _ => {}
            }
            for n in [0, 2, 5, 32] {
                let (want, got) = (c.fixed_sample(n), LookupCurve::fixed_sample_of(&c, n));
                assert_eq!(want.is_ok(), got.is_ok(), "case {case}, n {n}");
                let (want, got) = (want.unwrap_or_else(|e| e), got.unwrap_or_else(|e| e));
                let want = LookupCurve::from(&want);
                assert_eq!(words(&got), words(&want), "case {case}, n {n}");
                kinds[usize::from(want.guided) + usize::from(want.grey && want.guided)] += 1;
            }
        }
        // Unguided (constants, the 0s), guided RGB and guided grey curves, all many times.
        assert!(kinds.iter().all(|&k| k > 500), "{kinds:?}");
    }
}
