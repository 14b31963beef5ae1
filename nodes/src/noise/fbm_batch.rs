//! Many bounded fBm evaluations at once (`BoundedFbm::eval_batch`): octave by octave
//! over the points still undecided, their noise eight points at a time
//! (`Kernel::perlin3_x8`), so that eight hash chains are in flight and a point's
//! early-out is a test on its lane's sum, not a branch around the next noise call.
//! Each point gets exactly what `BoundedFbm::eval` gives it: the same operations on the
//! same operands in the same order.

use super::fbm::{decided, Bounded, BoundedFbm, PERLIN_BOUND};
#[cfg(target_arch = "x86_64")]
use super::perlin::{has_avx2, Avx2};
use super::perlin::{Baseline, Kernel, NoiseKind};

/// The points of one batch, each with its bounds, and (after `eval_batch`) its result.
/// Kept and cleared between batches, so that its vectors are allocated once.
#[derive(Default)]
pub struct FbmBatch {
    /// Noise positions, divided by the scale and multiplied by the lacunarity as the
    /// octaves go on.
    ps: Vec<[f32; 3]>,
    below: Vec<f32>,
    above: Vec<f32>,
    sums: Vec<f32>,
    out: Vec<Bounded>,
    /// The points still undecided.
    active: Vec<u32>,
    noise: Vec<f32>,
}

impl FbmBatch {
    pub fn clear(&mut self) {
        self.ps.clear();
        self.below.clear();
        self.above.clear();
    }

    pub fn len(&self) -> usize {
        self.ps.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ps.is_empty()
    }

    /// Adds the evaluation `BoundedFbm::eval(|| p, below, above)`; its index is the
    /// count before.
    pub fn push(&mut self, p: [f32; 3], below: f32, above: f32) {
        self.ps.push(p);
        self.below.push(below);
        self.above.push(above);
    }

    /// Evaluation i's result (after `eval_batch`).
    pub fn result(&self, i: usize) -> Bounded {
        self.out[i]
    }
}

impl BoundedFbm {
    /// `eval(|| p, below, above)` for every point of `batch`, bit for bit.
    pub fn eval_batch(&self, batch: &mut FbmBatch) {
        #[cfg(target_arch = "x86_64")]
        if has_avx2() {
            // SAFETY: the processor has AVX2.
            return unsafe { self.eval_batch_avx2(batch) };
        }
        self.eval_batch_in::<Baseline>(batch)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn eval_batch_avx2(&self, batch: &mut FbmBatch) {
        self.eval_batch_in::<Avx2>(batch)
    }

    /// `eval`'s test before the first octave, then `Fbm::eval_bounded_in`'s octave loop,
    /// run across the batch: an octave's amplitude, rest and fraction are every
    /// point's, so they step once per octave.
    #[inline(always)]
    fn eval_batch_in<K: Kernel>(&self, b: &mut FbmBatch) {
        let fbm = &self.fbm;
        let signed = fbm.noise == NoiseKind::Perlin;
        let n = b.len();
        b.out.clear();
        b.out.resize(n, Bounded::Value(0.0));
        b.sums.clear();
        b.sums.resize(n, 0.0);
        b.active.clear();
        for i in 0..n {
            match (fbm.octaves > 0.0).then(|| decided(signed, 0.0, self.rest(), b.below[i], b.above[i])).flatten() {
                Some(d) => b.out[i] = d,
                None => b.active.push(i as u32),
            }
        }
        for p in &mut b.ps {
            *p = [p[0] / fbm.scale, p[1] / fbm.scale, p[2] / fbm.scale];
        }
        let (mut rest, mut amp, mut o) = (self.rest(), 1.0f32, fbm.octaves);
        while o > 1.0 && !b.active.is_empty() {
            noise_at::<K>(fbm.noise, &b.ps, &b.active, &mut b.noise);
            rest -= amp.abs() * PERLIN_BOUND;
            // Another octave follows (full or the fractional last) where o is still
            // above 0: then each point's sum is tested as it is made, and the undecided
            // are kept in order.
            let test = o - 1.0 > 0.0;
            let FbmBatch { ps, below, above, sums, out, active, noise } = b;
            let mut kept = 0;
            for k in 0..active.len() {
                let i = active[k] as usize;
                sums[i] += noise[k] * amp;
                let p = ps[i];
                ps[i] = [p[0] * fbm.lacunarity, p[1] * fbm.lacunarity, p[2] * fbm.lacunarity];
                match test.then(|| decided(signed, sums[i], rest, below[i], above[i])).flatten() {
                    Some(d) => out[i] = d,
                    None => {
                        active[kept] = i as u32;
                        kept += 1;
                    }
                }
            }
            active.truncate(kept);
            amp *= fbm.gain;
            o -= 1.0;
        }
        if o > 0.0 && !b.active.is_empty() {
            noise_at::<K>(fbm.noise, &b.ps, &b.active, &mut b.noise);
            for (&i, &v) in b.active.iter().zip(&b.noise) {
                b.sums[i as usize] += v * amp * o;
            }
        }
        for &i in &b.active {
            b.out[i as usize] = Bounded::Value(b.sums[i as usize]);
        }
    }
}

/// `noise.eval_with::<K>(ps[i])` for each i of `active`, into `out`, eight at a time
/// (`NoiseKind::eval8_with`; the last eight padded with copies of a point, whose
/// results go unused).
#[inline(always)]
fn noise_at<K: Kernel>(noise: NoiseKind, ps: &[[f32; 3]], active: &[u32], out: &mut Vec<f32>) {
    out.clear();
    for group in active.chunks(8) {
        let eight: [[f32; 3]; 8] = std::array::from_fn(|j| ps[group[j.min(group.len() - 1)] as usize]);
        out.extend_from_slice(&noise.eval8_with::<K>(&eight)[..group.len()]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::noise::Fbm;

    /// Every point's result is `eval`'s, bit for bit: signed and absolute noise, whole
    /// and fractional octaves, bounds that decide before any octave, after some, or
    /// never, batches of every length around eight, and points past the vector floor's
    /// range and NaN.
    #[test]
    fn a_batch_gives_each_point_what_eval_gives() {
        let mut rng = crate::util::rand::Rand48::new(31);
        let mut batch = FbmBatch::default();
        let (mut early, mut late, mut valued) = (0, 0, 0);
        for case in 0..400 {
            let noise = if case % 2 == 0 { NoiseKind::AbsPerlin } else { NoiseKind::Perlin };
            let octaves = [8.0, 6.5, 1.0, 0.5, 0.0, 3.25][case % 6];
            let f = BoundedFbm::new(Fbm { noise, scale: 0.8, octaves, gain: 0.5, lacunarity: 1.92 });
            batch.clear();
            let mut want = Vec::new();
            for k in 0..(case % 37) {
                let mut p = [0, 1, 2].map(|_| rng.nextf_range(-6.0, 6.0) as f32);
                match k % 29 {
                    7 => p[1] = 3.0e9,
                    11 => p[2] = f32::NAN,
                    _ => {}
                }
                let below = rng.nextf_range(-2.5, 2.5) as f32;
                let above = below + rng.nextf_range(0.0, 1.5) as f32;
                let pre = octaves > 0.0 && decided(noise == NoiseKind::Perlin, 0.0, f.rest(), below, above).is_some();
                want.push((f.eval(|| p, below, above), pre));
                batch.push(p, below, above);
            }
            f.eval_batch(&mut batch);
            for (i, &(w, pre)) in want.iter().enumerate() {
                let got = batch.result(i);
                let same = match (got, w) {
                    (Bounded::Value(a), Bounded::Value(b)) => a.to_bits() == b.to_bits(),
                    (a, b) => a == b,
                };
                assert!(same, "case {case}, point {i}: {got:?} against {w:?}");
                match (w, pre) {
                    (Bounded::Value(_), _) => valued += 1,
                    (_, true) => early += 1,
                    (_, false) => late += 1,
                }
            }
        }
        assert!(early > 100 && late > 100 && valued > 100, "{early} early, {late} late, {valued} valued");
    }
}
