//! PVR's `Curve<Color>` (deep pixel functions): samples `(t: f32, value)` sorted by t,
//! linear interpolation with constant extrapolation, and the fixed-sample resampling of
//! `DeepImage::makeFixedSample` (PVR 15.6).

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
        match curves.len() {
            0 => ColorCurve::default(),
            1 => curves[0].clone(),
            n => {
                let mut ts: Vec<f32> = curves.iter().flat_map(|c| c.samples.iter().map(|s| s.0)).collect();
                ts.sort_by(f32::total_cmp);
                ts.dedup();
                // Curve by curve, each adding its value at every t to that t's sum: per t
                // the same additions in the same order (curve 0 first) as summing across
                // the curves, and a curve's values between two of its samples are one
                // loop the compiler vectorises. Grey curves (the usual white scattering)
                // sum one channel, the same operations as each of three.
                let nf = n as f32;
                let samples: Vec<(f32, Color)> = if curves.iter().all(ColorCurve::is_grey) {
                    let [acc] = Self::sum_over(curves, &ts, [0]);
                    ts.iter().zip(acc).map(|(&t, a)| (t, [a / nf; 3])).collect()
                } else {
                    let [r, g, b] = Self::sum_over(curves, &ts, [0, 1, 2]);
                    let rgb = r.into_iter().zip(g).zip(b);
                    ts.iter().zip(rgb).map(|(&t, ((r, g), b))| (t, [r / nf, g / nf, b / nf])).collect()
                };
                ColorCurve { samples }
            }
        }
    }

    /// The sums over `curves` (in order) of their channels `chans` at each position of `ts`.
    fn sum_over<const C: usize>(curves: &[ColorCurve], ts: &[f32], chans: [usize; C]) -> [Vec<f32>; C] {
        let mut acc = [(); C].map(|_| vec![0.0f32; ts.len()]);
        for c in curves {
            c.add_to(ts, chans, &mut acc);
        }
        acc
    }

    /// Whether every sample has equal channels.
    pub fn is_grey(&self) -> bool {
        self.samples.iter().all(|(_, v)| v[0] == v[1] && v[1] == v[2])
    }

    /// Adds `interpolate(t)`'s channels `chans` at each of the sorted positions `ts` to
    /// `acc`. One forward sweep: a cursor (the first sample past t) only moves on, and
    /// each stretch of t it stays on is interpolated in one loop.
    fn add_to<const C: usize>(&self, ts: &[f32], chans: [usize; C], acc: &mut [Vec<f32>; C]) {
        let s = &self.samples;
        let (mut cursor, mut u) = (0, 0);
        while u < ts.len() {
            while cursor < s.len() && s[cursor].0 <= ts[u] {
                cursor += 1;
            }
            // The t's that would not move the cursor on.
            let end = match s.get(cursor) {
                Some(&(next, _)) => u + ts[u..].iter().position(|&t| next <= t).unwrap_or(ts.len() - u),
                None => ts.len(),
            };
            match cursor {
                i if i == 0 || i == s.len() => {
                    // Constant beyond the ends; an empty curve reads 0, added like any value
                    // (so −0 sums become +0).
                    let v = s.get(i.saturating_sub(1)).map_or([0.0; 3], |x| x.1);
                    for (a, &k) in acc.iter_mut().zip(&chans) {
                        a[u..end].iter_mut().for_each(|x| *x += v[k]);
                    }
                }
                i => Self::add_lerps(s[i - 1], s[i], &ts[u..end], chans, acc, u),
            }
            u = end;
        }
    }

    /// Adds the lerp between samples (t0, v0) and (t1, v1) at each of `ts` to each
    /// `acc[..][at..]`: the factor is found once per t for all channels, in chunks on the
    /// stack.
    #[inline]
    fn add_lerps<const C: usize>(
        (t0, v0): (f32, Color),
        (t1, v1): (f32, Color),
        ts: &[f32],
        chans: [usize; C],
        acc: &mut [Vec<f32>; C],
        at: usize,
    ) {
        const CHUNK: usize = 64;
        let mut fs = [0.0f32; CHUNK];
        for (c, tc) in ts.chunks(CHUNK).enumerate() {
            let fs = &mut fs[..tc.len()];
            for (f, &t) in fs.iter_mut().zip(tc) {
                *f = lerpfactor32(t, t0, t1);
            }
            let start = at + c * CHUNK;
            for (a, &k) in acc.iter_mut().zip(&chans) {
                for (x, &f) in a[start..start + tc.len()].iter_mut().zip(fs.iter()) {
                    *x += lerp32(v0[k], v1[k], f);
                }
            }
        }
    }

    /// Resamples into `n` samples evenly spaced in transmittance (`makeFixedSample`).
    /// An empty curve gives 0; a single sample or a constant curve gives a constant
    /// (PVR indexes `samples[-1]` for a constant curve: that bug is not copied); a
    /// non-monotonic curve gives 0 with a warning (returned as `Err`).
    pub fn fixed_sample(&self, n: usize) -> Result<ColorCurve, ColorCurve> {
        let s = &self.samples;
        let n = n.max(2);
        let constant = |v: Color| ColorCurve { samples: vec![(0.0, v); n] };
        if s.is_empty() {
            return Ok(constant([0.0; 3]));
        }
        if s.len() == 1 || s.iter().all(|x| x.1 == s[0].1) {
            return Ok(constant(s[0].1));
        }
        let first = s[0].1;
        let last = s[s.len() - 1].1;
        let sign = if first[0] >= last[0] { 1.0f32 } else { -1.0 };
        let base = s[0].1;
        if s[1..].iter().any(|x| (0..3).any(|k| x.1[k] > sign * base[k])) {
            return Err(constant([0.0; 3]));
        }
        let mut out = Vec::with_capacity(n);
        out.push(s[0]);
        let mut last_val = s[0].1;
        let mut p = 0usize;
        for i in 1..n {
            let t = i as f32 / (n - 1) as f32;
            let value = lerp_color(first, last, t);
            while p < s.len() - 1 && avg3(s[p].1) > avg3(value) * sign {
                last_val = s[p].1;
                p += 1;
            }
            let p_prev = p.saturating_sub(1);
            let factor = lerpfactor32(avg3(value), avg3(last_val), avg3(s[p].1));
            let interp = lerp_color(last_val, s[p].1, factor);
            let position = lerp32(s[p_prev].0, s[p].0, factor);
            out.push((position, interp));
        }
        Ok(ColorCurve { samples: out })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Grey curves (summed in one channel) and coloured ones, with repeated positions
    /// and an empty curve among them.
    #[test]
    fn average_equals_interpolating_every_curve() {
        let mut rng = crate::util::rand::Rand48::new(9);
        for grey_curves in [false, true] {
            let mut curves: Vec<ColorCurve> = (0..6)
                .map(|_| {
                    let mut c = ColorCurve::default();
                    let mut t = 0.0f32;
                    for _ in 0..(3 + rng.nextf_range(0.0, 20.0) as usize) {
                        // Some steps repeat a position (a zero step).
                        t += [0.0, 0.25, rng.nextf_range(0.01, 1.0) as f32][(rng.nextf() * 3.0) as usize];
                        let v = rng.nextf() as f32;
                        c.add(t, if grey_curves { [v; 3] } else { [v, 0.5, rng.nextf() as f32] });
                    }
                    c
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
        for _ in 0..2000 {
            let n = (rng.nextf() * 12.0) as usize;
            let samples: Vec<(f32, Color)> =
                (0..n).map(|i| (i as f32, grey((rng.nextf() * 3.0) as u32 as f32))).collect();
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
            assert_eq!(c.samples, want, "{samples:?}");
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
}
