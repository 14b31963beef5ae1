//! The point columns an instancer outputs, and how they are filled in parallel.

use rayon::prelude::*;

use crate::geo::attr::{AttrData, AttrTable};
use crate::geo::Geometry;
use crate::util::zeroed::zeroed;

/// One instance: position, velocity, radius, density.
pub type Instance = ([f32; 3], [f32; 3], f32, [f32; 3]);

/// Output point columns of an instancer.
#[derive(Default)]
pub struct Columns {
    pub p: Vec<[f32; 3]>,
    pub v: Vec<[f32; 3]>,
    pub radius: Vec<f32>,
    pub density: Vec<[f32; 3]>,
}

/// Consecutive instances of `Columns`, to be filled in place.
pub struct ColumnsMut<'a> {
    p: &'a mut [[f32; 3]],
    v: &'a mut [[f32; 3]],
    radius: &'a mut [f32],
    density: &'a mut [[f32; 3]],
}

impl Columns {
    /// `n` instances, all zero, to be filled (`as_mut`, `runs_mut`).
    pub fn zeroed(n: usize) -> Columns {
        Columns { p: zeroed(n), v: zeroed(n), radius: zeroed(n), density: zeroed(n) }
    }

    /// All the instances, to be filled in place.
    pub fn as_mut(&mut self) -> ColumnsMut<'_> {
        ColumnsMut { p: &mut self.p, v: &mut self.v, radius: &mut self.radius, density: &mut self.density }
    }

    /// Views of consecutive runs of `counts` instances (which add up to at most all).
    pub fn runs_mut(&mut self, counts: impl IntoIterator<Item = usize>) -> Vec<ColumnsMut<'_>> {
        let mut rest = self.as_mut();
        let mut runs = vec![];
        for n in counts {
            let (run, after) = rest.split_at(n);
            runs.push(run);
            rest = after;
        }
        runs
    }

    /// `c`'s instances after these.
    pub fn append(&mut self, c: Columns) {
        self.p.extend(c.p);
        self.v.extend(c.v);
        self.radius.extend(c.radius);
        self.density.extend(c.density);
    }

    pub fn into_geometry(self) -> Geometry {
        Geometry::particles_only(AttrTable {
            len: self.p.len(),
            attrs: vec![
                ("P".into(), AttrData::Vector(self.p)),
                ("v".into(), AttrData::Vector(self.v)),
                ("radius".into(), AttrData::Float { size: 1, values: self.radius }),
                ("density".into(), AttrData::Vector(self.density)),
            ],
        })
    }
}

impl<'a> ColumnsMut<'a> {
    fn split_at(self, n: usize) -> (ColumnsMut<'a>, ColumnsMut<'a>) {
        let (p, p1) = self.p.split_at_mut(n);
        let (v, v1) = self.v.split_at_mut(n);
        let (radius, radius1) = self.radius.split_at_mut(n);
        let (density, density1) = self.density.split_at_mut(n);
        (ColumnsMut { p, v, radius, density }, ColumnsMut { p: p1, v: v1, radius: radius1, density: density1 })
    }

    pub fn len(&self) -> usize {
        self.p.len()
    }

    pub fn is_empty(&self) -> bool {
        self.p.is_empty()
    }

    /// Sets instance k.
    pub fn set(&mut self, k: usize, (p, v, radius, density): Instance) {
        (self.p[k], self.v[k], self.radius[k], self.density[k]) = (p, v, radius, density);
    }

    /// Runs of `run` instances (the last may be shorter), filled in parallel: run r by
    /// `fill(r, its instances)`, for work that goes in order within a run.
    pub fn par_runs(self, run: usize, fill: impl Fn(usize, ColumnsMut) + Sync) {
        let ColumnsMut { p, v, radius, density } = self;
        let runs = p.par_chunks_mut(run).zip(v.par_chunks_mut(run)).zip(radius.par_chunks_mut(run));
        runs.zip(density.par_chunks_mut(run))
            .enumerate()
            .for_each(|(r, (((p, v), radius), density))| fill(r, ColumnsMut { p, v, radius, density }));
    }

    /// Instance i is `instance(i)`, found in parallel.
    pub fn par_fill(self, instance: impl Fn(usize) -> Instance + Sync) {
        let ColumnsMut { p, v, radius, density } = self;
        let cols = p.par_iter_mut().zip(v.par_iter_mut()).zip(radius.par_iter_mut()).zip(density.par_iter_mut());
        cols.enumerate().for_each(|(i, (((p, v), r), d))| (*p, *v, *r, *d) = instance(i));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs split the columns in order; each fills its own instances only.
    #[test]
    fn runs_fill_their_own_instances() {
        let mut c = Columns::zeroed(10);
        let runs = c.runs_mut([3, 0, 6]);
        assert_eq!(runs.len(), 3);
        for (k, run) in runs.into_iter().enumerate() {
            run.par_fill(|i| ([k as f32, i as f32, 0.0], [1.0; 3], k as f32 + 0.5, [2.0; 3]));
        }
        let xs: Vec<[f32; 2]> = c.p.iter().map(|p| [p[0], p[1]]).collect();
        let expect =
            [[0., 0.], [0., 1.], [0., 2.], [2., 0.], [2., 1.], [2., 2.], [2., 3.], [2., 4.], [2., 5.], [0., 0.]];
        assert_eq!(xs, expect);
        assert_eq!(c.radius, [0.5, 0.5, 0.5, 2.5, 2.5, 2.5, 2.5, 2.5, 2.5, 0.0]);
        assert_eq!(c.v[9], [0.0; 3], "past the runs, untouched");
    }

    /// Runs of a fixed length cover every instance once, in order, the last one short.
    #[test]
    fn par_runs_fill_in_runs() {
        let mut c = Columns::zeroed(10);
        c.as_mut().par_runs(4, |r, mut run| {
            for k in 0..run.len() {
                run.set(k, ([r as f32, k as f32, 0.0], [0.0; 3], run.len() as f32, [0.0; 3]));
            }
        });
        let rk: Vec<[f32; 2]> = c.p.iter().map(|p| [p[0], p[1]]).collect();
        let expect =
            [[0., 0.], [0., 1.], [0., 2.], [0., 3.], [1., 0.], [1., 1.], [1., 2.], [1., 3.], [2., 0.], [2., 1.]];
        assert_eq!(rk, expect);
        assert_eq!(c.radius, [4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 2.0, 2.0]);
    }
}
