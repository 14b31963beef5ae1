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
    /// `n` instances, all zero, to be filled (`runs_mut`).
    pub fn zeroed(n: usize) -> Columns {
        Columns { p: zeroed(n), v: zeroed(n), radius: zeroed(n), density: zeroed(n) }
    }

    /// Views of consecutive runs of `counts` instances (which add up to at most all).
    pub fn runs_mut(&mut self, counts: impl IntoIterator<Item = usize>) -> Vec<ColumnsMut<'_>> {
        let mut rest =
            ColumnsMut { p: &mut self.p, v: &mut self.v, radius: &mut self.radius, density: &mut self.density };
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
}
