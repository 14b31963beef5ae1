//! The steps of a uniform march (PVR 13.3.1): each interval in equal steps, the last one
//! shortened to end at tEnd, sampled at their midpoints; steps whose midpoints lie in
//! empty space are marked so. Handed out one at a time or in runs of four samples.

use super::raymarcher::UniformRaymarcher;
use super::volume::{Interval, RayState};

/// One step of a march (`UniformRaymarcher::walk`).
#[derive(Clone, Copy)]
pub(super) enum Step {
    /// A step whose midpoint lies in an empty range (`Volume::empty_ranges`), ending at t1.
    Empty { t1: f64 },
    /// A step to sample at `t_mid`, `dt` long, ending at t1.
    Sample { t_mid: f64, dt: f64, t1: f64 },
}

/// What a march does at its steps (`UniformRaymarcher::walk_runs`): `visit` one step, or
/// `four` samples in a row at once; each answers whether the march stops there.
pub(super) trait StepVisitor {
    fn visit(&mut self, step: Step) -> bool;

    /// The samples from t[k] to t[k + 1], k in 0..4, in order; by default `visit`'s four.
    /// A sample's t_mid and dt are (t[k] + t[k + 1]) · ½ and t[k + 1] − t[k].
    #[inline(always)]
    fn four(&mut self, t: [f64; 5]) -> bool {
        four_by_one(self, t)
    }

    /// The runs of four from `s` on, while they last (`RunSpan::next_run`), each `four`'s:
    /// the next step's ends, or None where the march stopped.
    #[inline(always)]
    fn runs(&mut self, s: RunSpan) -> Option<(f64, f64)> {
        runs_by_four(self, s)
    }
}

/// Where a walk stands in an interval (`walk_runs`): the next step from t0 to t1, steps
/// `base` long up to `t_end`, and the next empty range starting at `e0` (NaN past the
/// last).
#[derive(Clone, Copy)]
pub(super) struct RunSpan {
    pub t0: f64,
    pub t1: f64,
    pub base: f64,
    pub t_end: f64,
    pub e0: f64,
}

impl RunSpan {
    /// The next four steps' five ends where they are all samples: full steps, all before
    /// t_end, whose last midpoint comes before the next empty range (with the ends the
    /// steps one at a time would have). The negated test is the one-step test's, NaN
    /// included, in one compare (`e0.is_nan() || e0 > …` made two, and the march 4%
    /// slower).
    #[inline(always)]
    pub fn next_run(&self) -> Option<[f64; 5]> {
        let n1 = self.t1 + self.base;
        let n2 = n1 + self.base;
        let n3 = n2 + self.base;
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        let before_empty = !(self.e0 <= (n2 + n3) * 0.5);
        (n3 < self.t_end && before_empty).then_some([self.t0, self.t1, n1, n2, n3])
    }

    /// Past a run that ended at `n3`: the next step, as one step at a time would take it.
    #[inline(always)]
    pub fn after(&mut self, n3: f64) {
        self.t0 = n3;
        // t_end.min(n3 + base), in one instruction (t_end is not NaN in a walk).
        let next = n3 + self.base;
        self.t1 = if next < self.t_end { next } else { self.t_end };
    }
}

/// `StepVisitor::runs` as one `four` a run.
#[inline(always)]
pub(super) fn runs_by_four<V: StepVisitor + ?Sized>(v: &mut V, mut s: RunSpan) -> Option<(f64, f64)> {
    while let Some(t) = s.next_run() {
        if v.four(t) {
            return None;
        }
        s.after(t[4]);
    }
    Some((s.t0, s.t1))
}

/// `StepVisitor::four` as four `visit`s.
#[inline(always)]
pub(super) fn four_by_one<V: StepVisitor + ?Sized>(v: &mut V, t: [f64; 5]) -> bool {
    (0..4).any(|k| v.visit(Step::Sample { t_mid: (t[k] + t[k + 1]) * 0.5, dt: t[k + 1] - t[k], t1: t[k + 1] }))
}

/// A closure as a `StepVisitor` that takes its steps one at a time.
struct OneByOne<F>(F);

impl<F: FnMut(Step) -> bool> StepVisitor for OneByOne<F> {
    #[inline(always)]
    fn visit(&mut self, step: Step) -> bool {
        (self.0)(step)
    }
}

impl UniformRaymarcher {
    /// Walks the steps through `intervals` in order (each interval in equal steps, the
    /// last shortened to end at tEnd), telling `visit` which lie in the `empty` ranges,
    /// until `visit` asks to stop (returns true).
    #[inline(always)]
    pub(super) fn walk(
        &self,
        ray: &RayState,
        intervals: &[Interval],
        empty: &[(f64, f64)],
        visit: impl FnMut(Step) -> bool,
    ) {
        self.walk_in::<false>(ray, intervals, empty, &mut OneByOne(visit))
    }

    /// `walk`, handing `v` each run of four samples in a row at once (`StepVisitor::four`):
    /// the same steps in the same order.
    #[inline(always)]
    pub(super) fn walk_runs(
        &self,
        ray: &RayState,
        intervals: &[Interval],
        empty: &[(f64, f64)],
        v: &mut impl StepVisitor,
    ) {
        self.walk_in::<true>(ray, intervals, empty, v)
    }

    #[inline(always)]
    fn walk_in<const RUNS: bool>(
        &self,
        ray: &RayState,
        intervals: &[Interval],
        empty: &[(f64, f64)],
        v: &mut impl StepVisitor,
    ) {
        // The first empty range not yet behind the samples, and its ends: NaN past the
        // last, so that both tests fail there, as running off the list does.
        let mut next_empty = 0;
        let range = |i: usize| empty.get(i).copied().unwrap_or((f64::NAN, f64::NAN));
        let (mut e0, mut e1) = range(0);
        for iv in intervals {
            let t_start = iv.t0.max(ray.t_min);
            let t_end = iv.t1.min(ray.t_max);
            let step = self.step_of(iv);
            let base = step.min(t_end - t_start);
            let (mut t0, mut t1) = (t_start, t_start + base);
            if t0 == t1 || base.is_nan() || base <= 0.0 {
                continue;
            }
            while t0 < t_end {
                if RUNS {
                    // Runs of four while they last (e1 ≥ e0, or both NaN past the last, so
                    // the runs need only e0), in a loop of their own.
                    let Some(next) = v.runs(RunSpan { t0, t1, base, t_end, e0 }) else {
                        return;
                    };
                    (t0, t1) = next;
                    // The loop's own test, NaN included.
                    #[allow(clippy::neg_cmp_op_on_partial_ord)]
                    if !(t0 < t_end) {
                        break;
                    }
                }
                let t_mid = (t0 + t1) * 0.5;
                while e1 <= t_mid {
                    next_empty += 1;
                    (e0, e1) = range(next_empty);
                }
                let step = if e0 <= t_mid { Step::Empty { t1 } } else { Step::Sample { t_mid, dt: t1 - t0, t1 } };
                if v.visit(step) {
                    return;
                }
                t0 = t1;
                // t_end.min(t1 + base), in one instruction: t_end is not NaN here (t0 <
                // t_end held), and a NaN sum gives t_end, as min does.
                let next = t1 + base;
                t1 = if next < t_end { next } else { t_end };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    /// A visitor that records each step's bits, taking runs of four at once (counted),
    /// and stops after `stop_after` steps.
    struct Recorder {
        steps: Vec<[u64; 3]>,
        runs: usize,
        stop_after: usize,
    }

    impl Recorder {
        fn record(&mut self, step: Step) -> bool {
            self.steps.push(match step {
                Step::Empty { t1 } => [u64::MAX, 0, t1.to_bits()],
                Step::Sample { t_mid, dt, t1 } => [t_mid.to_bits(), dt.to_bits(), t1.to_bits()],
            });
            self.steps.len() >= self.stop_after
        }
    }

    impl StepVisitor for Recorder {
        fn visit(&mut self, step: Step) -> bool {
            self.record(step)
        }
        fn four(&mut self, t: [f64; 5]) -> bool {
            self.runs += 1;
            four_by_one(self, t)
        }
    }

    /// `walk_runs` hands out `walk`'s steps, bit for bit and in order, and stops where
    /// `walk` does: intervals of many steps, steps that do not divide them, ranges of
    /// empty space of every length (some behind the first sample, some touching), ends
    /// that rounding puts a hair before t_end, and stops inside runs.
    #[test]
    fn walk_runs_gives_walks_steps() {
        let mut rng = crate::util::rand::Rand48::new(5);
        let (mut runs, mut total) = (0, 0);
        for case in 0..400 {
            let mut t = rng.nextf_range(-1.0, 1.0);
            let intervals: Vec<Interval> = (0..1 + case % 3)
                .map(|_| {
                    let t0 = t + rng.nextf_range(0.0, 0.5);
                    t = t0 + rng.nextf_range(0.0, 5.0);
                    Interval { t0, t1: t, step: [0.1, 0.0625, 0.013, 1.0 / 3.0][case % 4] }
                })
                .collect();
            let mut e = -1.5;
            let empty: Vec<(f64, f64)> = (0..case % 6)
                .map(|_| {
                    let e0 = e + rng.nextf_range(0.0, 1.5);
                    e = e0 + rng.nextf_range(0.0, 0.8);
                    (e0, e)
                })
                .collect();
            let ray = RayState { t_min: rng.nextf_range(-1.0, 0.5), ..RayState::primary(DVec3::ZERO, DVec3::Z, 0.0) };
            let rm = UniformRaymarcher::default();
            let stop_after = if case % 5 == 0 { 1 + case % 37 } else { usize::MAX };
            let mut one = Recorder { steps: vec![], runs: 0, stop_after };
            rm.walk(&ray, &intervals, &empty, |step| one.record(step));
            let mut fours = Recorder { steps: vec![], runs: 0, stop_after };
            rm.walk_runs(&ray, &intervals, &empty, &mut fours);
            assert_eq!(fours.steps, one.steps, "case {case}: {intervals:?} {empty:?}");
            (runs, total) = (runs + fours.runs, total + one.steps.len());
        }
        assert!(runs * 4 > total / 2, "{runs} runs of four in {total} steps");
    }
}
