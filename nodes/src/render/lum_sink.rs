//! The sinks of a march's luminance (the L sum of PVR 13.3.2), one for the image and two
//! for light images (one per light, in slices or, up to three lights, in arrays).

/// Where a ray's luminance goes, sample by sample: summed ([`Summed`]), or kept apart
/// per light ([`PerLight`], the light images a render re-mixes after an intensity edit).
pub trait LumSink {
    /// Starts a sample with its emission.
    fn begin(&mut self, emission: [f32; 3]);
    /// Adds light `j`'s single scattering at this sample.
    fn light(&mut self, j: usize, c: [f32; 3]);
    /// Adds this sample, attenuated by `att` over `dt`, to the ray's totals.
    fn accumulate(&mut self, att: [f32; 3], dt: f32);
    /// The ray's luminance so far, summed.
    fn total(&self) -> [f32; 3];
}

/// All luminance summed (the image itself).
#[derive(Default)]
pub struct Summed {
    sample: [f32; 3],
    total: [f32; 3],
}

impl Summed {
    /// The sample begun last: its emission and in-scattering, not yet accumulated.
    #[inline]
    pub fn current(&self) -> [f32; 3] {
        self.sample
    }
}

impl LumSink for Summed {
    #[inline(always)]
    fn begin(&mut self, emission: [f32; 3]) {
        self.sample = emission;
    }
    #[inline(always)]
    fn light(&mut self, _: usize, c: [f32; 3]) {
        for k in 0..3 {
            self.sample[k] += c[k];
        }
    }
    #[inline(always)]
    fn accumulate(&mut self, att: [f32; 3], dt: f32) {
        for k in 0..3 {
            self.total[k] += self.sample[k] * att[k] * dt;
        }
    }
    #[inline(always)]
    fn total(&self) -> [f32; 3] {
        self.total
    }
}

/// Luminance kept apart: group 0 is emission, group j + 1 light j. Sized by the caller
/// (`2 × (lights + 1)` values, reused across rays).
pub struct PerLight<'a> {
    sample: &'a mut [[f32; 3]],
    total: &'a mut [[f32; 3]],
}

impl<'a> PerLight<'a> {
    /// A sink over `buf` (2 × groups values), totals zeroed.
    pub fn new(buf: &'a mut [[f32; 3]]) -> Self {
        let (sample, total) = buf.split_at_mut(buf.len() / 2);
        total.fill([0.0; 3]);
        PerLight { sample, total }
    }
    /// Each group's luminance: emission, then the lights.
    pub fn groups(&self) -> &[[f32; 3]] {
        self.total
    }
}

impl LumSink for PerLight<'_> {
    #[inline]
    fn begin(&mut self, emission: [f32; 3]) {
        self.sample.fill([0.0; 3]);
        self.sample[0] = emission;
    }
    #[inline]
    fn light(&mut self, j: usize, c: [f32; 3]) {
        self.sample[j + 1] = c;
    }
    #[inline]
    fn accumulate(&mut self, att: [f32; 3], dt: f32) {
        for (t, s) in self.total.iter_mut().zip(self.sample.iter()) {
            for k in 0..3 {
                t[k] += s[k] * att[k] * dt;
            }
        }
    }
    fn total(&self) -> [f32; 3] {
        let mut sum = [0.0f32; 3];
        for t in self.total.iter() {
            for k in 0..3 {
                sum[k] += t[k];
            }
        }
        sum
    }
}

/// Most groups `PerLightFew` holds: emission and three lights.
pub const FEW_GROUPS: usize = 4;

/// `PerLight` for up to `FEW_GROUPS` groups, in arrays of its own: loops of a known
/// length, where the slices' iterators took 13% of a three-light holdout's instructions.
/// It always works all its groups: those past the render's stay zero and are not read.
/// A type of its own: one `PerLight` generic over slices or arrays (`AsMut`) took the
/// arrays' loops back to slice iterators (a three-light holdout 3.972 → 4.029 G).
pub struct PerLightFew {
    sample: [[f32; 3]; FEW_GROUPS],
    total: [[f32; 3]; FEW_GROUPS],
    groups: usize,
}

impl PerLightFew {
    /// A sink of `groups` groups (at most `FEW_GROUPS`), totals zeroed.
    pub fn new(groups: usize) -> Self {
        assert!(groups <= FEW_GROUPS, "{groups} groups in a sink for {FEW_GROUPS}");
        PerLightFew { sample: [[0.0; 3]; FEW_GROUPS], total: [[0.0; 3]; FEW_GROUPS], groups }
    }
    /// Each group's luminance: emission, then the lights.
    pub fn groups(&self) -> &[[f32; 3]] {
        &self.total[..self.groups]
    }
}

impl LumSink for PerLightFew {
    #[inline(always)]
    fn begin(&mut self, emission: [f32; 3]) {
        self.sample = [[0.0; 3]; FEW_GROUPS];
        self.sample[0] = emission;
    }
    #[inline(always)]
    fn light(&mut self, j: usize, c: [f32; 3]) {
        self.sample[j + 1] = c;
    }
    #[inline(always)]
    fn accumulate(&mut self, att: [f32; 3], dt: f32) {
        for (t, s) in self.total.iter_mut().zip(&self.sample) {
            for k in 0..3 {
                t[k] += s[k] * att[k] * dt;
            }
        }
    }
    #[inline(always)]
    fn total(&self) -> [f32; 3] {
        let mut sum = [0.0f32; 3];
        for t in self.groups() {
            for k in 0..3 {
                sum[k] += t[k];
            }
        }
        sum
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `PerLightFew` keeps what `PerLight` keeps, group by group and bit for bit, for one
    /// to four groups, with infinite and NaN steps among the samples (its spare groups
    /// must not reach the total).
    #[test]
    fn few_groups_in_arrays_keep_what_the_slices_keep() {
        let mut rng = crate::util::rand::Rand48::new(5);
        let mut v = || rng.nextf_range(-1.0, 2.0) as f32;
        for groups in 1..=FEW_GROUPS {
            let mut buf = vec![[0.0f32; 3]; 2 * groups];
            let (mut slices, mut arrays) = (PerLight::new(&mut buf), PerLightFew::new(groups));
            for step in 0..200 {
                let (emission, att) = ([v(), v(), v()], [v(), v(), v()]);
                let dt = match step % 50 {
                    7 => f32::INFINITY,
                    9 => f32::NAN,
                    _ => v(),
                };
                slices.begin(emission);
                arrays.begin(emission);
                for j in 0..groups - 1 {
                    let c = [v(), v(), v()];
                    slices.light(j, c);
                    arrays.light(j, c);
                }
                slices.accumulate(att, dt);
                arrays.accumulate(att, dt);
                let bits = |g: &[[f32; 3]]| g.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(arrays.groups()), bits(slices.groups()), "{groups} groups, step {step}");
                assert_eq!(arrays.total().map(f32::to_bits), slices.total().map(f32::to_bits));
            }
        }
    }
}
