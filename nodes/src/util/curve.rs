//! PVR's `Curve<Color>` (deep pixel functions): samples `(t: f32, value)` sorted by t,
//! linear interpolation with constant extrapolation, and the fixed-sample resampling of
//! `DeepImage::makeFixedSample` (PVR 15.6).

use glam::Vec4;

use super::math::{avg3, lerp32, lerpfactor32};

pub type Color = [f32; 3];

#[derive(Clone, Debug, Default, PartialEq)]
pub struct ColorCurve {
    pub samples: Vec<(f32, Color)>,
}

#[inline]
fn lerp_color(a: Color, b: Color, t: f32) -> Color {
    [lerp32(a[0], b[0], t), lerp32(a[1], b[1], t), lerp32(a[2], b[2], t)]
}

/// The lerp from sample i − 1 to sample i of a curve (`ColorCurve::add_to`), with what
/// `lerpfactor32` finds per segment found once.
struct Segment {
    t0: f32,
    d: f32,
    /// `lerpfactor32`'s guard: |d| > 1, or |t − t0| below this.
    always: bool,
    limit: f32,
    v0: Color,
    v1: Color,
}

impl Segment {
    #[inline]
    fn new(a: (f32, Color), b: (f32, Color)) -> Segment {
        let d = b.0 - a.0;
        Segment { t0: a.0, d, always: d.abs() > 1.0, limit: f32::MAX * d.abs(), v0: a.1, v1: b.1 }
    }

    /// `lerpfactor32(t, t0, t1)`, the same operations.
    #[inline(always)]
    fn factor(&self, t: f32) -> f32 {
        let n = t - self.t0;
        if self.always || n.abs() < self.limit {
            n / self.d
        } else {
            0.0
        }
    }

    /// `factor` at four positions, lane by lane the same operations.
    #[inline(always)]
    fn factors(&self, t: Vec4) -> Vec4 {
        let n = t - Vec4::splat(self.t0);
        let q = n / Vec4::splat(self.d);
        if self.always {
            q
        } else {
            Vec4::select(n.abs().cmplt(Vec4::splat(self.limit)), q, Vec4::ZERO)
        }
    }

    /// Adds channel k of `lerp32`'s value at each of `ts` to `sums[k]` (as long), four
    /// positions a vector step, each lane's operations those of `v0 · (1 − f) + v1 · f`
    /// at its position.
    #[inline(always)]
    fn add_lerps<const C: usize>(&self, ts: &[f32], sums: [&mut [f32]; C]) {
        let whole = ts.len() / 4 * 4;
        let (v0, v1) = (self.v0.map(Vec4::splat), self.v1.map(Vec4::splat));
        let mut i = 0;
        while i < whole {
            let f = self.factors(Vec4::from_slice(&ts[i..i + 4]));
            let g = Vec4::ONE - f;
            for k in 0..C {
                let a = &mut sums[k][i..i + 4];
                (Vec4::from_slice(a) + (v0[k] * g + v1[k] * f)).write_to_slice(a);
            }
            i += 4;
        }
        for i in whole..ts.len() {
            let f = self.factor(ts[i]);
            for k in 0..C {
                sums[k][i] += self.v0[k] * (1.0 - f) + self.v1[k] * f;
            }
        }
    }
}

impl ColorCurve {
    pub fn constant(v: Color) -> Self {
        ColorCurve { samples: vec![(0.0, v)] }
    }

    /// Inserts after any samples at the same t (PVR `addSample`).
    pub fn add(&mut self, t: f32, v: Color) {
        match self.samples.last() {
            Some(&(last, _)) if last > t => {
                let i = self.samples.iter().position(|s| s.0 > t).unwrap_or(self.samples.len());
                self.samples.insert(i, (t, v));
            }
            _ => self.samples.push((t, v)),
        }
    }

    /// Value at t: 0 for an empty curve, constant beyond the ends.
    pub fn interpolate(&self, t: f32) -> Color {
        let s = &self.samples;
        if s.is_empty() {
            return [0.0; 3];
        }
        // First sample with position > t.
        let i = s.partition_point(|x| x.0 <= t);
        if i == s.len() {
            return s[s.len() - 1].1;
        }
        if i == 0 {
            return s[0].1;
        }
        let (lo, hi) = (s[i - 1], s[i]);
        lerp_color(lo.1, hi.1, lerpfactor32(t, lo.0, hi.0))
    }

    /// Drops interior samples equal to both neighbours (PVR `removeDuplicates`), in place.
    pub fn remove_duplicates(&mut self) {
        let s = &mut self.samples;
        let n = s.len();
        if n <= 1 {
            return;
        }
        let (keep_first, keep_last) = (s[0] != s[1], s[n - 1] != s[n - 2]);
        // Each interior sample is judged against its original neighbours: the one before
        // is kept aside, since compaction may already have written over its slot.
        let (mut prev, mut w) = (s[0], keep_first as usize);
        for i in 1..n - 1 {
            let cur = s[i];
            if cur.1 != prev.1 || cur.1 != s[i + 1].1 {
                s[w] = cur;
                w += 1;
            }
            prev = cur;
        }
        if keep_last {
            s[w] = s[n - 1];
            w += 1;
        }
        s.truncate(w);
    }

    /// The mean of several curves, sampled at the union of their sample positions.
    pub fn average(curves: &[ColorCurve]) -> ColorCurve {
        ColorCurve::average_copies(curves, |_| 1)
    }

    /// `average` of the list in which curve i appears `copies(i)` times in a row, bit for
    /// bit, without the copies: their positions add nothing to the union, and a curve's
    /// values are interpolated once and then added once per copy (a still scene's map
    /// pixel marches one ray for its N² times). Every count is at least 1.
    pub fn average_copies(curves: &[ColorCurve], copies: impl Fn(usize) -> usize) -> ColorCurve {
        debug_assert!((0..curves.len()).all(|i| copies(i) > 0), "a curve averaged is there at least once");
        let n: usize = (0..curves.len()).map(&copies).sum();
        match (curves.len(), n) {
            (0, _) => ColorCurve::default(),
            (1, 1) => curves[0].clone(),
            _ => {
                let positions = union_of_positions(curves);
                let ts = &positions.ts;
                // Curve by curve, each adding its value at every t to that t's sums: per t
                // the same additions in the same order (curve 0 first) as summing across
                // the curves. Grey curves (the usual white scattering) take channel 0's
                // sum for all three, as summing one channel would, and sum only it.
                let nf = n as f32;
                let samples = if curves.iter().all(ColorCurve::is_grey) {
                    let [r] = sums_at::<1>(curves, &copies, &positions);
                    ts.iter().zip(r).map(|(&t, r)| (t, [r / nf; 3])).collect()
                } else {
                    let [r, g, b] = sums_at::<3>(curves, &copies, &positions);
                    ts.iter().zip(r).zip(g).zip(b).map(|(((&t, r), g), b)| (t, [r / nf, g / nf, b / nf])).collect()
                };
                ColorCurve { samples }
            }
        }
    }

    /// Whether every sample has equal channels.
    pub fn is_grey(&self) -> bool {
        self.samples.iter().all(|(_, v)| v[0] == v[1] && v[1] == v[2])
    }

    /// Adds channel k of `interpolate(t)` at each of the sorted positions `ts` to
    /// `sums[k]`, for the first C channels (C = 1: the grey curves' channel 0). One
    /// forward sweep: a cursor (the first sample past t) only moves on, and each stretch
    /// of t it stays on is one loop over `Segment::add_lerps`.
    fn add_to<const C: usize>(&self, ts: &[f32], sums: &mut [Vec<f32>; C]) {
        let s = &self.samples;
        let (mut cursor, mut u) = (0, 0);
        while u < ts.len() {
            while cursor < s.len() && s[cursor].0 <= ts[u] {
                cursor += 1;
            }
            // The t's that would not move the cursor on: to the end past the last sample.
            let next = s.get(cursor).map_or(f32::NAN, |x| x.0);
            // `!(next <= t)`: NaN compares unordered, so a NaN sample stops the cursor.
            let stays = |t: f32| next.partial_cmp(&t).is_none_or(|o| o.is_gt());
            let end = u + ts[u..].iter().take_while(|&&t| stays(t)).count();
            debug_assert!(end > u);
            if cursor == 0 || cursor == s.len() {
                // Constant beyond the ends; an empty curve reads 0, added like any value
                // (so −0 sums become +0).
                add_constant(sums, s.get(cursor.saturating_sub(1)).map_or([0.0; 3], |x| x.1), u..end);
            } else {
                let stretch = sums.each_mut().map(|v| &mut v[u..end]);
                Segment::new(s[cursor - 1], s[cursor]).add_lerps::<C>(&ts[u..end], stretch);
            }
            u = end;
        }
    }

    /// `add_to` from the ranks of this curve's samples in the union `ts` (`Positions`),
    /// for positions in order by `<=` and none NaN. The cursor at t then counts the
    /// samples ranked at or below t's index, so each segment's stretch runs from its
    /// first sample's rank to its second's, with no search.
    fn add_ranked<const C: usize>(&self, ts: &[f32], ranks: &[u32], sums: &mut [Vec<f32>; C]) {
        let s = &self.samples;
        let (Some(first), Some(last)) = (s.first(), s.last()) else {
            // An empty curve reads 0, added like any value (so −0 sums become +0).
            return add_constant(sums, [0.0; 3], 0..ts.len());
        };
        let rank = |j: usize| ranks[j] as usize;
        add_constant(sums, first.1, 0..rank(0));
        for j in 1..s.len() {
            let (a, b) = (rank(j - 1), rank(j));
            if a < b {
                let stretch = sums.each_mut().map(|v| &mut v[a..b]);
                Segment::new(s[j - 1], s[j]).add_lerps::<C>(&ts[a..b], stretch);
            }
        }
        add_constant(sums, last.1, rank(s.len() - 1)..ts.len());
    }

    /// Resamples into `n` samples evenly spaced in transmittance (`makeFixedSample`).
    /// An empty curve gives 0; a single sample or a constant curve gives a constant
    /// (PVR indexes `samples[-1]` for a constant curve: that bug is not copied); a
    /// non-monotonic curve gives 0 with a warning (returned as `Err`).
    pub fn fixed_sample(&self, n: usize) -> Result<ColorCurve, ColorCurve> {
        let mut out = Vec::with_capacity(n.max(2));
        let monotonic = match self.fixed_sample_each(n, |_, t, v| out.push((t, v))) {
            Fixed::Resampled => true,
            Fixed::Constant { value, monotonic } => {
                out.resize(n.max(2), (0.0, value));
                monotonic
            }
        };
        let c = ColorCurve { samples: out };
        if monotonic {
            Ok(c)
        } else {
            Err(c)
        }
    }

    /// `fixed_sample`'s resampling, its samples i = 0, 1, .. max(n, 2) − 1 handed to
    /// `out` in order as (i, position, value), or what constant it gives.
    #[inline(always)]
    pub fn fixed_sample_each(&self, n: usize, mut out: impl FnMut(usize, f32, Color)) -> Fixed {
        let s = &self.samples;
        let n = n.max(2);
        let (Some(&(_, first)), Some(&(_, last))) = (s.first(), s.last()) else {
            return Fixed::Constant { value: [0.0; 3], monotonic: true };
        };
        let sign = if first[0] >= last[0] { 1.0f32 } else { -1.0 };
        // A constant curve (mostly found out at its second sample), then one with a
        // value above sign · first (not monotonic).
        if s[1..].iter().all(|&(_, v)| v == first) {
            return Fixed::Constant { value: first, monotonic: true };
        }
        if !below_or_at(&s[1..], first.map(|b| sign * b)) {
            return Fixed::Constant { value: [0.0; 3], monotonic: false };
        }
        out(0, s[0].0, s[0].1);
        // The scan's sample p and its average, and the one before it (p − 1, or 0 while p
        // is 0): each average found once, as p moves on.
        let (mut p, mut avg_p) = (0usize, avg3(first));
        let mut avg_prev = avg_p;
        for i in 1..n {
            let t = i as f32 / (n - 1) as f32;
            let value = lerp_color(first, last, t);
            let avg_value = avg3(value);
            while p < s.len() - 1 && avg_p > avg_value * sign {
                p += 1;
                (avg_prev, avg_p) = (avg_p, avg3(s[p].1));
            }
            let p_prev = p.saturating_sub(1);
            let factor = lerpfactor32(avg_value, avg_prev, avg_p);
            out(i, lerp32(s[p_prev].0, s[p].0, factor), lerp_color(s[p_prev].1, s[p].1, factor));
        }
        Fixed::Resampled
    }
}

/// What `fixed_sample` makes of a curve: its n resampled samples, or n copies of
/// (0, `value`), where `monotonic` is false for the 0 of a non-monotonic curve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fixed {
    Resampled,
    Constant { value: Color, monotonic: bool },
}

/// Whether no sample's value is above `bound` in any channel (NaN is not above):
/// `!any(v[k] > bound[k])` as one branch-free pass of maxima, each kept as `maxss`
/// keeps it (a NaN value is passed over, as `>` passes it).
#[inline]
fn below_or_at(s: &[(f32, Color)], bound: Color) -> bool {
    let mut top = [f32::NEG_INFINITY; 3];
    for (_, v) in s {
        for k in 0..3 {
            top[k] = if v[k] > top[k] { v[k] } else { top[k] };
        }
    }
    !(top[0] > bound[0] || top[1] > bound[1] || top[2] > bound[2])
}

/// Adds channel k of the constant `v` to `sums[k][at]`, for the first C channels (a
/// curve beyond its ends).
#[inline(always)]
fn add_constant<const C: usize>(sums: &mut [Vec<f32>; C], v: Color, at: std::ops::Range<usize>) {
    for (sum, v) in sums.iter_mut().zip(v) {
        sum[at.clone()].iter_mut().for_each(|a| *a += v);
    }
}

/// Per position of the union, the sums of the curves' first C channels there, one array
/// a channel, curve by curve, curve i `copies(i)` times: from each sample's rank where
/// the positions allow it (`add_ranked`), else by sweeping the union (`add_to`).
fn sums_at<const C: usize>(
    curves: &[ColorCurve],
    copies: impl Fn(usize) -> usize,
    positions: &Positions,
) -> [Vec<f32>; C] {
    let ts = &positions.ts;
    let mut sums = std::array::from_fn(|_| vec![0.0; ts.len()]);
    // Ranks say where the cursor stands when no position is NaN and each curve's are
    // in order by `<=` (which NaN fails).
    let ordered = curves.iter().all(|c| {
        let s = &c.samples;
        s.windows(2).all(|w| w[0].0 <= w[1].0) && s.first().is_none_or(|x| !x.0.is_nan())
    });
    let add = |c: &ColorCurve, ranks: &[u32], sums: &mut [Vec<f32>; C]| {
        if ordered {
            c.add_ranked(ts, ranks, sums);
        } else {
            c.add_to(ts, sums);
        }
    };
    // A copied curve's values, interpolated once (added to 0, as the first copy would be).
    let mut values: Option<[Vec<f32>; C]> = None;
    let mut ranks = &positions.ranks[..];
    for (i, c) in curves.iter().enumerate() {
        let (mine, rest) = ranks.split_at(c.samples.len());
        match copies(i) {
            1 => add(c, mine, &mut sums),
            k => {
                let v = values.get_or_insert_with(|| std::array::from_fn(|_| vec![0.0; ts.len()]));
                v.iter_mut().for_each(|v| v.fill(0.0));
                add(c, mine, v);
                // Adding `0 + x` is adding `x`: they differ only for x = −0, and a sum
                // begun at +0 is never −0 (round to nearest), so either leaves it alike.
                for _ in 0..k {
                    for (sum, v) in sums.iter_mut().zip(v.iter()) {
                        sum.iter_mut().zip(v).for_each(|(a, x)| *a += x);
                    }
                }
            }
        }
        ranks = rest;
    }
    sums
}

/// The union of curves' sample positions and where each sample's lies in it.
struct Positions {
    /// Sorted by `f32::total_cmp`, deduplicated by `==`.
    ts: Vec<f32>,
    /// For each sample, curve by curve: the index in `ts` of the position it equals.
    ranks: Vec<u32>,
}

/// Every curve's sample positions, sorted by `f32::total_cmp` and deduplicated by `==`,
/// with each sample's rank. Each curve's positions are already sorted (almost always:
/// ±0 compare equal), so they are merged as sorted runs, two by two. A position is
/// keyed by its bits made to order as `total_cmp` does, above the sample's index.
fn union_of_positions(curves: &[ColorCurve]) -> Positions {
    // Negative floats: all bits but the sign flipped, so that larger magnitudes order
    // lower; then the sign flipped, so that they sort below the positive ones.
    let key = |t: f32| {
        let b = t.to_bits();
        (b ^ ((((b as i32) >> 31) as u32) >> 1)) ^ 0x8000_0000
    };
    let unkey = |k: u32| {
        let b = k ^ 0x8000_0000;
        f32::from_bits(b ^ ((((b as i32) >> 31) as u32) >> 1))
    };
    let mut keys: Vec<u64> = Vec::with_capacity(curves.iter().map(|c| c.samples.len()).sum());
    let mut runs = vec![0];
    for c in curves {
        let start = keys.len();
        keys.extend(c.samples.iter().enumerate().map(|(j, s)| (key(s.0) as u64) << 32 | (start + j) as u64));
        if !keys[start..].is_sorted() {
            keys[start..].sort_unstable();
        }
        runs.push(keys.len());
    }
    let merged = merge_runs(keys, runs);
    let mut ts: Vec<f32> = Vec::with_capacity(merged.len());
    let mut ranks = vec![0u32; merged.len()];
    for k in merged {
        let t = unkey((k >> 32) as u32);
        // `Vec::dedup`'s rule: a position equal to the last one kept goes (NaN stays).
        if ts.last() != Some(&t) {
            ts.push(t);
        }
        ranks[k as u32 as usize] = (ts.len() - 1) as u32;
    }
    Positions { ts, ranks }
}

/// Merges the sorted runs `keys[runs[i]..runs[i + 1]]` into one sorted list, two by two.
fn merge_runs(mut keys: Vec<u64>, mut runs: Vec<usize>) -> Vec<u64> {
    let mut out = vec![0u64; keys.len()];
    while runs.len() > 2 {
        for pair in runs.windows(3).step_by(2) {
            let (a, b) = keys[pair[0]..pair[2]].split_at(pair[1] - pair[0]);
            merge_two(a, b, &mut out[pair[0]..pair[2]]);
        }
        // An odd run out moves over as it is.
        let odd_out = runs.len().is_multiple_of(2);
        if odd_out {
            let (a, b) = (runs[runs.len() - 2], runs[runs.len() - 1]);
            out[a..b].copy_from_slice(&keys[a..b]);
        }
        std::mem::swap(&mut keys, &mut out);
        runs = runs.iter().copied().step_by(2).chain(odd_out.then(|| runs[runs.len() - 1])).collect();
    }
    keys
}

/// The sorted `a` and `b` merged into `out` (as long as both), without a branch on
/// which run gives the next key (the runs interleave at random).
#[inline]
fn merge_two(a: &[u64], b: &[u64], out: &mut [u64]) {
    let (mut i, mut j) = (0, 0);
    while i < a.len() && j < b.len() {
        let (x, y) = (a[i], b[j]);
        let take_a = x <= y;
        out[i + j] = if take_a { x } else { y };
        i += take_a as usize;
        j += !take_a as usize;
    }
    // Past either end, the other run's rest.
    out[i + j..i + j + a.len() - i].copy_from_slice(&a[i..]);
    out[a.len() + j..].copy_from_slice(&b[j..]);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `fixed_sample` as it was first written (PVR `makeFixedSample`, line by line).
    fn fixed_sample_reference(c: &ColorCurve, n: usize) -> Result<ColorCurve, ColorCurve> {
        let s = &c.samples;
        let n = n.max(2);
        let constant = |v: Color| ColorCurve { samples: vec![(0.0, v); n] };
        if s.is_empty() {
            return Ok(constant([0.0; 3]));
        }
        if s.len() == 1 || s.iter().all(|x| x.1 == s[0].1) {
            return Ok(constant(s[0].1));
        }
        let (first, last) = (s[0].1, s[s.len() - 1].1);
        let sign = if first[0] >= last[0] { 1.0f32 } else { -1.0 };
        if s[1..].iter().any(|x| (0..3).any(|k| x.1[k] > sign * first[k])) {
            return Err(constant([0.0; 3]));
        }
        let mut out = vec![s[0]];
        let (mut last_val, mut p) = (s[0].1, 0usize);
        for i in 1..n {
            let value = lerp_color(first, last, i as f32 / (n - 1) as f32);
            while p < s.len() - 1 && avg3(s[p].1) > avg3(value) * sign {
                last_val = s[p].1;
                p += 1;
            }
            let factor = lerpfactor32(avg3(value), avg3(last_val), avg3(s[p].1));
            let position = lerp32(s[p.saturating_sub(1)].0, s[p].0, factor);
            out.push((position, lerp_color(last_val, s[p].1, factor)));
        }
        Ok(ColorCurve { samples: out })
    }

    /// A `fixed_sample` result as its Ok-ness and its samples' bits.
    fn bits(r: Result<ColorCurve, ColorCurve>) -> (bool, Vec<(u32, [u32; 3])>) {
        let (ok, c) = match r {
            Ok(c) => (true, c),
            Err(c) => (false, c),
        };
        (ok, c.samples.iter().map(|(t, v)| (t.to_bits(), v.map(f32::to_bits))).collect())
    }

    /// `fixed_sample` gives the reference's bits: falling and rising curves, grey and
    /// coloured, with flat stretches, repeated positions, ±0, NaN, a rise, constants.
    #[test]
    fn fixed_samples_are_the_references() {
        let mut rng = crate::util::rand::Rand48::new(12);
        let (mut resampled, mut failed) = (0, 0);
        for case in 0..3000 {
            let len = 1 + (rng.nextf() * 120.0) as usize;
            let rising = case % 5 == 0;
            let (mut t, mut v) = (0.0f32, [1.0f32, 0.9, 0.8]);
            let mut c = ColorCurve::default();
            for _ in 0..len {
                c.samples.push((t, if case % 2 == 0 { [v[0]; 3] } else { v }));
                t += [0.0, 0.01, rng.nextf() as f32][(rng.nextf() * 3.0) as usize];
                let f = [1.0, rng.nextf() as f32, 0.5][(rng.nextf() * 3.0) as usize];
                v = if rising { v.map(|x| x / f.max(0.3)) } else { v.map(|x| x * f) };
            }
            match case % 97 {
                1 => c.samples[len / 2].1[1] = f32::NAN,
                2 => c.samples[len / 2].1 = [2.0; 3],
                3 => c.samples.iter_mut().for_each(|s| s.1 = [0.5; 3]),
                4 => c.samples.iter_mut().for_each(|s| s.1 = [-0.0; 3]),
                // Constant in the first channel only.
                5 => c.samples.iter_mut().for_each(|s| s.1[0] = 1.0),
                _ => {}
            }
            for n in [2, 7, 32] {
                let (got, want) = (bits(c.fixed_sample(n)), bits(fixed_sample_reference(&c, n)));
                assert_eq!(got, want, "case {case}, n {n}");
                if got.0 {
                    resampled += 1;
                } else {
                    failed += 1;
                }
            }
        }
        // Rising curves fail PVR's test (a value above −first) unless constant.
        assert!(resampled > 5000 && failed > 1000, "{resampled} resampled, {failed} not monotonic");
    }

    /// The merge gives `sort_by(total_cmp)` then `dedup`'s list, bit for bit, and each
    /// sample's rank in it: for 1 to 17 curves built by `add` (sorted, ±0 in either
    /// order), with repeats, and with a curve of ±0, NaNs of both signs, ±∞ and
    /// subnormals out of order.
    #[test]
    fn positions_union_as_the_total_order_sort() {
        let specials = [
            0.0f32,
            -0.0,
            f32::NAN,
            -f32::NAN,
            f32::from_bits(0x7fc0_0001),
            f32::INFINITY,
            f32::NEG_INFINITY,
            1e-45,
            -1e-45,
            f32::MIN_POSITIVE,
            f32::MAX,
            f32::MIN,
            1.0,
            -1.0,
        ];
        let mut rng = crate::util::rand::Rand48::new(3);
        for n in 1..=17 {
            let mut curves: Vec<ColorCurve> = (0..n)
                .map(|_| {
                    let mut c = ColorCurve::default();
                    for _ in 0..(rng.nextf() * 90.0) as usize {
                        let t = (rng.nextf_range(-4.0, 4.0) * 8.0).round() as f32 / 32.0;
                        c.add(if rng.nextf() < 0.1 { -t } else { t }, [0.0; 3]);
                    }
                    c
                })
                .collect();
            if n % 3 == 0 {
                let odd = specials.iter().chain(&specials).map(|&t| (t, [0.0; 3]));
                curves.insert(n / 2, ColorCurve { samples: odd.collect() });
            }
            let mut want: Vec<f32> = curves.iter().flat_map(|c| c.samples.iter().map(|s| s.0)).collect();
            want.sort_by(f32::total_cmp);
            want.dedup();
            let Positions { ts: got, ranks } = union_of_positions(&curves);
            let bits = |v: &[f32]| v.iter().map(|t| t.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&got), bits(&want), "{n} curves");
            // Each sample's rank is the first position equal to it (its own, for a NaN).
            let samples = curves.iter().flat_map(|c| &c.samples);
            for (&r, &(t, _)) in ranks.iter().zip(samples) {
                let r = r as usize;
                let own = if t.is_nan() { got[r].to_bits() == t.to_bits() } else { got[r] == t };
                assert!(own && (r == 0 || t.is_nan() || got[r - 1] != t), "{t} at {r} ({n} curves)");
            }
            // Repeats went (65 positions and -0; the NaNs, never equal, kept).
            assert!(got.len() < 66 + 2 * specials.len(), "{}", got.len());
        }
    }

    /// A curve's sums from its ranks are the sweep's, bit for bit: 2 to 17 curves with
    /// repeated positions, ±0 in either order, ±∞, an empty curve, and values of every
    /// kind (NaN and ±∞ among them), in one channel and in three.
    #[test]
    fn ranked_sums_equal_the_sweep() {
        let mut rng = crate::util::rand::Rand48::new(23);
        let odd_t = [0.0f32, -0.0, f32::INFINITY, f32::NEG_INFINITY, 1e-40];
        let odd_v = [0.0f32, -0.0, 1.0, f32::NAN, f32::INFINITY, -2.5];
        for case in 0..300 {
            let curves: Vec<ColorCurve> = (0..2 + case % 16)
                .map(|_| {
                    let mut ts: Vec<f32> = (0..(rng.nextf() * 40.0) as usize)
                        .map(|_| match (rng.nextf() * 8.0) as usize {
                            0 => odd_t[(rng.nextf() * 5.0) as usize],
                            1..=2 => (rng.nextf() * 8.0).round() as f32 / 4.0,
                            _ => rng.nextf_range(-2.0, 3.0) as f32,
                        })
                        .collect();
                    // In order by `<=`, the ±0 left as they came.
                    ts.sort_by(|a, b| a.partial_cmp(b).unwrap());
                    let mut v =
                        || if rng.nextf() < 0.2 { odd_v[(rng.nextf() * 6.0) as usize] } else { rng.nextf() as f32 };
                    ColorCurve { samples: ts.into_iter().map(|t| (t, [v(), v(), v()])).collect() }
                })
                .collect();
            let p = union_of_positions(&curves);
            let mut ranks = &p.ranks[..];
            for c in &curves {
                let (mine, rest) = ranks.split_at(c.samples.len());
                ranks = rest;
                let bits = |v: &[Vec<f32>]| v.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>();
                let n = p.ts.len();
                let (mut swept, mut ranked) =
                    ([vec![0.5f32; n], vec![-1.0; n], vec![0.0; n]], [vec![0.5; n], vec![-1.0; n], vec![0.0; n]]);
                c.add_to(&p.ts, &mut swept);
                c.add_ranked(&p.ts, mine, &mut ranked);
                assert_eq!(bits(&swept), bits(&ranked), "case {case}, three channels");
                let (mut swept, mut ranked) = ([vec![0.25f32; n]], [vec![0.25f32; n]]);
                c.add_to(&p.ts, &mut swept);
                c.add_ranked(&p.ts, mine, &mut ranked);
                assert_eq!(bits(&swept), bits(&ranked), "case {case}, one channel");
            }
        }
    }

    /// Where a position is NaN, or a curve's are out of order, the sums are the sweep's.
    #[test]
    fn sums_sweep_past_a_nan_or_out_of_order_position() {
        let c = |ts: &[f32]| ColorCurve {
            samples: ts.iter().enumerate().map(|(i, &t)| (t, [1.0 / (1 + i) as f32; 3])).collect(),
        };
        for odd in [c(&[0.5, f32::NAN, 1.5]), c(&[f32::NAN]), c(&[2.0, 0.25, 1.0])] {
            let curves = [c(&[0.0, 1.0, 2.0, 3.0]), odd, c(&[0.1, 0.2, 2.5])];
            let p = union_of_positions(&curves);
            let mut swept = [vec![0.0f32; p.ts.len()]];
            curves.iter().for_each(|c| c.add_to(&p.ts, &mut swept));
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&sums_at::<1>(&curves, |_| 1, &p)[0]), bits(&swept[0]), "{:?}", curves[1]);
        }
    }

    /// A random curve of `len` samples from position `t` on, some steps repeating a
    /// position (a zero step): grey values from `value`, or `value`, 0.5 and a random one.
    fn random_curve(
        rng: &mut crate::util::rand::Rand48,
        mut t: f32,
        len: usize,
        grey: bool,
        value: impl Fn(&mut crate::util::rand::Rand48) -> f32,
    ) -> ColorCurve {
        let mut c = ColorCurve::default();
        for _ in 0..len {
            t += [0.0, 0.25, rng.nextf_range(0.01, 1.0) as f32][(rng.nextf() * 3.0) as usize];
            let v = value(rng);
            c.add(t, if grey { [v; 3] } else { [v, 0.5, rng.nextf() as f32] });
        }
        c
    }

    /// Grey curves (summed in one channel) and coloured ones, with repeated positions
    /// and an empty curve among them.
    #[test]
    fn average_equals_interpolating_every_curve() {
        let mut rng = crate::util::rand::Rand48::new(9);
        for grey_curves in [false, true] {
            let mut curves: Vec<ColorCurve> = (0..6)
                .map(|_| {
                    let len = 3 + rng.nextf_range(0.0, 20.0) as usize;
                    random_curve(&mut rng, 0.0, len, grey_curves, |r| r.nextf() as f32)
                })
                .collect();
            curves.insert(2, ColorCurve::default());
            let avg = ColorCurve::average(&curves);
            assert!(avg.samples.len() > 20);
            for &(t, v) in &avg.samples {
                let mut sum = [0.0f32; 3];
                for c in &curves {
                    let x = c.interpolate(t);
                    for k in 0..3 {
                        sum[k] += x[k];
                    }
                }
                let want = sum.map(|x| x / curves.len() as f32);
                assert_eq!(v.map(f32::to_bits), want.map(f32::to_bits), "at {t} (grey {grey_curves})");
            }
        }
    }

    fn grey(v: f32) -> Color {
        [v; 3]
    }

    /// Curves counted several times average as the list with each repeated, bit for
    /// bit: grey and coloured, with negative values (−0 sums among them) and an empty
    /// curve counted twice.
    #[test]
    fn counted_copies_average_as_the_repeated_list() {
        let mut rng = crate::util::rand::Rand48::new(17);
        for grey_curves in [false, true] {
            let mut curves: Vec<ColorCurve> = (0..5)
                .map(|_| {
                    let t = rng.nextf_range(-1.0, 1.0) as f32;
                    let len = 2 + rng.nextf_range(0.0, 30.0) as usize;
                    random_curve(&mut rng, t, len, grey_curves, |r| {
                        [r.nextf() as f32 / 3.0, -0.0, -(r.nextf() as f32)][(r.nextf() * 3.0) as usize]
                    })
                })
                .collect();
            curves.insert(1, ColorCurve::default());
            let counts = [3, 2, 1, 16, 1, 7];
            let repeated: Vec<ColorCurve> =
                curves.iter().zip(counts).flat_map(|(c, k)| std::iter::repeat_n(c.clone(), k)).collect();
            let want = ColorCurve::average(&repeated);
            let got = ColorCurve::average_copies(&curves, |i| counts[i]);
            let bits =
                |c: &ColorCurve| c.samples.iter().map(|(t, v)| (t.to_bits(), v.map(f32::to_bits))).collect::<Vec<_>>();
            assert!(want.samples.len() > 20, "{}", want.samples.len());
            assert_eq!(bits(&got), bits(&want), "grey {grey_curves}");
            // One curve 16 times (a still scene's map pixel).
            let one = ColorCurve::average_copies(&curves[3..4], |_| 16);
            assert_eq!(bits(&one), bits(&ColorCurve::average(&vec![curves[3].clone(); 16])));
            assert_ne!(bits(&one), bits(&curves[3]), "the mean of 16 copies rounds: not the curve itself");
        }
    }

    #[test]
    fn interpolates_linearly_and_extrapolates_constant() {
        let c = ColorCurve { samples: vec![(1.0, grey(1.0)), (3.0, grey(0.0))] };
        assert_eq!(c.interpolate(0.0), grey(1.0));
        assert_eq!(c.interpolate(2.0), grey(0.5));
        assert_eq!(c.interpolate(5.0), grey(0.0));
        assert_eq!(ColorCurve::default().interpolate(1.0), grey(0.0));
    }

    #[test]
    fn remove_duplicates_keeps_ends_of_flat_runs() {
        let mut c = ColorCurve {
            samples: vec![(0.0, grey(1.0)), (1.0, grey(1.0)), (2.0, grey(1.0)), (3.0, grey(0.5)), (4.0, grey(0.5))],
        };
        c.remove_duplicates();
        let ts: Vec<f32> = c.samples.iter().map(|s| s.0).collect();
        assert_eq!(ts, vec![0.0, 2.0, 3.0, 4.0]);
    }

    /// In place, it keeps exactly what judging every sample against its original
    /// neighbours keeps, on curves full of flat runs of every length.
    #[test]
    fn remove_duplicates_in_place_matches_the_copying_rule() {
        let mut rng = crate::util::rand::Rand48::new(17);
        // Coloured curves too, whose runs end in one channel only, with ±0 (equal) and NaN
        // (never equal) values.
        let coloured = [0.0f32, -0.0, 1.0, f32::NAN];
        for case in 0..4000 {
            let n = (rng.nextf() * 12.0) as usize;
            let mut value = || match case % 2 {
                0 => grey((rng.nextf() * 3.0) as u32 as f32),
                _ => [0, 1, 2].map(|k| {
                    if k == 0 || rng.nextf() < 0.3 {
                        coloured[(rng.nextf() * 4.0) as usize]
                    } else {
                        1.0
                    }
                }),
            };
            let samples: Vec<(f32, Color)> = (0..n).map(|i| (i as f32, value())).collect();
            let s = &samples;
            let want: Vec<(f32, Color)> = (0..n)
                .filter(|&i| match i {
                    _ if n <= 1 => true,
                    0 => s[0] != s[1],
                    i if i == n - 1 => s[n - 1] != s[n - 2],
                    i => s[i].1 != s[i - 1].1 || s[i].1 != s[i + 1].1,
                })
                .map(|i| s[i])
                .collect();
            let mut c = ColorCurve { samples: samples.clone() };
            c.remove_duplicates();
            let bits =
                |v: &[(f32, Color)]| v.iter().map(|(t, c)| (t.to_bits(), c.map(f32::to_bits))).collect::<Vec<_>>();
            assert_eq!(bits(&c.samples), bits(&want), "{samples:?}");
        }
    }

    #[test]
    fn fixed_sample_spaces_evenly_in_transmittance() {
        // T falls linearly from 1 at t=0 to 0 at t=4: resampled T values are 1, 2/3, 1/3, 0
        // at depths 0, 4/3, 8/3, 4.
        let c = ColorCurve { samples: vec![(0.0, grey(1.0)), (2.0, grey(0.5)), (4.0, grey(0.0))] };
        let f = c.fixed_sample(4).unwrap();
        assert_eq!(f.samples.len(), 4);
        for (i, (t, v)) in f.samples.iter().enumerate() {
            assert!((v[0] - (1.0 - i as f32 / 3.0)).abs() < 1e-6);
            assert!((t - 4.0 * i as f32 / 3.0).abs() < 1e-5, "{t}");
        }
    }

    #[test]
    fn fixed_sample_of_constant_curve_is_constant() {
        let c = ColorCurve { samples: vec![(1.0, grey(1.0)), (2.0, grey(1.0))] };
        let f = c.fixed_sample(8).unwrap();
        assert!(f.samples.iter().all(|s| s.1 == grey(1.0)));
        assert!(ColorCurve { samples: vec![(0.0, grey(0.5)), (1.0, grey(0.9))] }.fixed_sample(4).is_err());
    }

    /// `fixed_sample` reads past the samples `remove_duplicates` drops: the same bits with
    /// or without them, for curves full of flat runs (±0, NaN, repeated positions), unless
    /// the first two samples are the same (only then can dropping empty the curve).
    #[test]
    fn fixed_samples_pass_over_duplicates() {
        let mut rng = crate::util::rand::Rand48::new(41);
        let (mut shorter, mut emptied) = (0, 0);
        for case in 0..6000 {
            let len = (rng.nextf() * 40.0) as usize;
            let (mut t, mut v) = (0.0f32, [1.0f32, 0.9, 0.8]);
            let mut c = ColorCurve::default();
            for _ in 0..len {
                let grey = case % 2 == 0;
                c.samples.push((t, if grey { [v[0]; 3] } else { v }));
                t += [0.0, 0.25, rng.nextf() as f32][(rng.nextf() * 3.0) as usize];
                // Mostly flat: runs of every length, some of −0 among +0.
                v = match (rng.nextf() * 6.0) as usize {
                    0 => v.map(|x| x * rng.nextf() as f32),
                    1 => v.map(|x| if x == 0.0 { -x } else { x }),
                    2 if case % 5 == 0 => [0.0; 3],
                    _ => v,
                };
            }
            if case % 31 == 1 && len > 2 {
                c.samples[len / 2].1[0] = f32::NAN;
            }
            if case % 37 == 2 {
                let s0 = c.samples.first().copied().unwrap_or((0.0, [0.5; 3]));
                c.samples = vec![s0; len.max(2)];
            }
            let mut deduped = c.clone();
            deduped.remove_duplicates();
            if c.samples.len() >= 2 && c.samples[0] == c.samples[1] {
                emptied += usize::from(deduped.samples.is_empty());
                continue;
            }
            shorter += usize::from(deduped.samples.len() < c.samples.len());
            for n in [2, 7, 32] {
                assert_eq!(bits(c.fixed_sample(n)), bits(deduped.fixed_sample(n)), "case {case}, n {n}");
            }
        }
        assert!(shorter > 2000 && emptied > 50, "{shorter} shortened, {emptied} emptied");
    }
}
