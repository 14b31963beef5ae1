//! A ray's intervals through a volume, split so that every sub-interval has the smallest
//! step of those covering it (PVR 13.4.1, `splitIntervals`), and the buffers a march keeps
//! them in.

use super::volume::{Interval, RayState, Volume};

/// PVR `splitIntervals`: non-overlapping sub-intervals, each with the minimum step of
/// the inputs that cover it.
pub fn split_intervals(input: &[Interval], out: &mut Vec<Interval>) {
    out.clear();
    if input.len() == 1 {
        out.push(input[0]);
        return;
    }
    // Sorted, non-overlapping intervals (one volume's empty-space runs) split into
    // themselves; the general sweep below would give exactly these, minus empty ones.
    if input.windows(2).all(|w| w[0].t0 <= w[0].t1 && w[0].t1 <= w[1].t0) && input.iter().all(|i| i.t0 <= i.t1) {
        out.extend(input.iter().filter(|i| i.t0 < i.t1 && i.step.is_finite()));
        return;
    }
    let mut ts: Vec<f64> = input.iter().flat_map(|i| [i.t0, i.t1]).collect();
    ts.sort_by(f64::total_cmp);
    ts.dedup();
    for w in ts.windows(2) {
        let (a, b) = (w[0], w[1]);
        let step = input.iter().filter(|i| i.t0 <= a && i.t1 >= b).map(|i| i.step).fold(f64::INFINITY, f64::min);
        if step.is_finite() {
            out.push(Interval { t0: a, t1: b, step });
        }
    }
}

/// A ray's intervals and empty ranges.
#[derive(Default)]
pub(super) struct Intervals {
    raw: Vec<Interval>,
    split: Vec<Interval>,
    empty: Vec<(f64, f64)>,
}

impl Intervals {
    pub(super) fn intervals(&mut self, ray: &RayState, volume: &dyn Volume) -> &[Interval] {
        self.raw.clear();
        volume.intersect(ray, &mut self.raw);
        split_intervals(&self.raw, &mut self.split);
        &self.split
    }

    pub(super) fn intervals_and_empty(&mut self, ray: &RayState, volume: &dyn Volume) -> (&[Interval], &[(f64, f64)]) {
        self.intervals(ray, volume);
        self.empty.clear();
        if !self.split.is_empty() {
            volume.empty_ranges(ray, &self.split, &mut self.empty);
        }
        (&self.split, &self.empty)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disjoint_intervals_split_into_themselves_as_the_sweep_would() {
        let runs = [
            Interval { t0: 0.0, t1: 1.0, step: 0.1 },
            Interval { t0: 1.0, t1: 1.0, step: 0.1 },
            Interval { t0: 1.0, t1: 2.5, step: 0.2 },
            Interval { t0: 4.0, t1: 5.0, step: 0.3 },
        ];
        let mut fast = Vec::new();
        split_intervals(&runs, &mut fast);
        // The general sweep, on the same input with one overlap-free extra pass.
        let mut ts: Vec<f64> = runs.iter().flat_map(|i| [i.t0, i.t1]).collect();
        ts.sort_by(f64::total_cmp);
        ts.dedup();
        let sweep: Vec<Interval> = ts
            .windows(2)
            .filter_map(|w| {
                let step =
                    runs.iter().filter(|i| i.t0 <= w[0] && i.t1 >= w[1]).map(|i| i.step).fold(f64::INFINITY, f64::min);
                step.is_finite().then_some(Interval { t0: w[0], t1: w[1], step })
            })
            .collect();
        assert_eq!(fast, sweep);
        assert_eq!(fast.len(), 3);
    }

    #[test]
    fn split_intervals_takes_the_smallest_step() {
        let mut out = Vec::new();
        split_intervals(
            &[Interval { t0: 0.0, t1: 2.0, step: 0.5 }, Interval { t0: 1.0, t1: 3.0, step: 0.1 }],
            &mut out,
        );
        assert_eq!(
            out,
            vec![
                Interval { t0: 0.0, t1: 1.0, step: 0.5 },
                Interval { t0: 1.0, t1: 2.0, step: 0.1 },
                Interval { t0: 2.0, t1: 3.0, step: 0.1 }
            ]
        );
    }
}
