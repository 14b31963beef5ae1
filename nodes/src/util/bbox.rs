//! Axis-aligned boxes in world space (Imath `Box3d`) and the slab intersection test.

use glam::DVec3;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BBox {
    pub min: DVec3,
    pub max: DVec3,
}

impl BBox {
    pub const EMPTY: BBox = BBox { min: DVec3::splat(f64::MAX), max: DVec3::splat(f64::MIN) };
    /// [0, 1]³: a constant volume's local cube, a voxel buffer's local space.
    pub const UNIT: BBox = BBox { min: DVec3::ZERO, max: DVec3::ONE };

    pub fn is_empty(&self) -> bool {
        self.max.x < self.min.x || self.max.y < self.min.y || self.max.z < self.min.z
    }
    pub fn extend(&mut self, p: DVec3) {
        self.min = self.min.min(p);
        self.max = self.max.max(p);
    }
    pub fn union(&mut self, b: &BBox) {
        if !b.is_empty() {
            self.extend(b.min);
            self.extend(b.max);
        }
    }
    /// Whether `p` is outside the box (a NaN coordinate is not: callers that skip work
    /// for excluded points then fall back to their exact test).
    #[inline]
    pub fn excludes(&self, p: DVec3) -> bool {
        p.cmplt(self.min).any() || p.cmpgt(self.max).any()
    }
    pub fn size(&self) -> DVec3 {
        self.max - self.min
    }
    pub fn corners(&self) -> [DVec3; 8] {
        let (a, b) = (self.min, self.max);
        [
            DVec3::new(a.x, a.y, a.z),
            DVec3::new(b.x, a.y, a.z),
            DVec3::new(a.x, b.y, a.z),
            DVec3::new(b.x, b.y, a.z),
            DVec3::new(a.x, a.y, b.z),
            DVec3::new(b.x, a.y, b.z),
            DVec3::new(a.x, b.y, b.z),
            DVec3::new(b.x, b.y, b.z),
        ]
    }
}

/// Slab ray–box intersection (PVR `Math::intersect`): `(t0, t1)` with t0 < 0 when the
/// origin is inside. The direction need not be normalised; t is in its units.
pub fn intersect_box(origin: DVec3, dir: DVec3, b: &BBox) -> Option<(f64, f64)> {
    Slabs::new(origin, dir).intersect(b)
}

/// One ray against many boxes: `intersect_box` with the inverse direction found once.
#[derive(Clone, Copy)]
pub struct Slabs {
    origin: DVec3,
    dir: DVec3,
    inv: DVec3,
}

impl Slabs {
    pub fn new(origin: DVec3, dir: DVec3) -> Self {
        Slabs { origin, dir, inv: DVec3::ONE / dir }
    }

    /// `intersect_box(origin, dir, b)`, the same operations.
    #[inline]
    pub fn intersect(&self, b: &BBox) -> Option<(f64, f64)> {
        let mut t0 = f64::MIN;
        let mut t1 = f64::MAX;
        for a in 0..3 {
            let (o, d) = (self.origin[a], self.dir[a]);
            if d == 0.0 {
                if o < b.min[a] || o > b.max[a] {
                    return None;
                }
                continue;
            }
            let inv = self.inv[a];
            let (mut near, mut far) = ((b.min[a] - o) * inv, (b.max[a] - o) * inv);
            if near > far {
                std::mem::swap(&mut near, &mut far);
            }
            t0 = t0.max(near);
            t1 = t1.min(far);
            if t0 > t1 {
                return None;
            }
        }
        Some((t0, t1))
    }
}

/// Many boxes axis by axis, for one ray's `Slabs::meets_each`; every ray meets `None`
/// (no box).
#[derive(Clone, Debug, Default)]
pub struct BoxSet {
    min: [Vec<f64>; 3],
    max: [Vec<f64>; 3],
    unbounded: Vec<bool>,
}

impl BoxSet {
    pub fn new(boxes: &[Option<BBox>]) -> Self {
        let axis = |a: usize, f: fn(&BBox) -> DVec3| boxes.iter().map(|b| b.map_or(0.0, |b| f(&b)[a])).collect();
        BoxSet {
            min: [0, 1, 2].map(|a| axis(a, |b| b.min)),
            max: [0, 1, 2].map(|a| axis(a, |b| b.max)),
            unbounded: boxes.iter().map(Option::is_none).collect(),
        }
    }
}

impl Slabs {
    /// Whether `intersect(b).is_some()`, for boxes `first..first + out.len()` of `boxes`,
    /// into `out`, in fewer operations: the same t's per axis, the axes' early exits left
    /// to one test at the end (t0 only rises and t1 only falls), the NaN-skipping max and
    /// min as single compares (t0 and t1 are never NaN), and each axis's arms (a zero
    /// direction's test, or its slab) as selects, so that boxes go through in lanes.
    pub fn meets_each(&self, boxes: &BoxSet, first: usize, out: &mut [bool]) {
        let (o, d, inv) = (self.origin.to_array(), self.dir.to_array(), self.inv.to_array());
        let zero = d.map(|d| d == 0.0);
        let end = first + out.len();
        let (min, max) = (boxes.min.each_ref().map(|m| &m[first..end]), boxes.max.each_ref().map(|m| &m[first..end]));
        let unbounded = &boxes.unbounded[first..end];
        for (i, met) in out.iter_mut().enumerate() {
            let (mut t0, mut t1, mut inside) = (f64::MIN, f64::MAX, true);
            for a in 0..3 {
                let (lo_b, hi_b) = (min[a][i], max[a][i]);
                inside &= !zero[a] || !(o[a] < lo_b || o[a] > hi_b);
                let (near, far) = ((lo_b - o[a]) * inv[a], (hi_b - o[a]) * inv[a]);
                let (lo, hi) = if near > far { (far, near) } else { (near, far) };
                t0 = if !zero[a] && lo > t0 { lo } else { t0 };
                t1 = if !zero[a] && hi < t1 { hi } else { t1 };
            }
            // Neither is NaN: `<=` is `!(t0 > t1)`.
            *met = unbounded[i] || (inside && t0 <= t1);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::rand::Rand48;

    #[test]
    fn ray_through_unit_box() {
        let b = BBox { min: DVec3::ZERO, max: DVec3::ONE };
        let (t0, t1) = intersect_box(DVec3::new(0.5, 0.5, -1.0), DVec3::Z, &b).unwrap();
        assert_eq!((t0, t1), (1.0, 2.0));
        let (t0, _) = intersect_box(DVec3::splat(0.5), DVec3::X * 2.0, &b).unwrap();
        assert_eq!(t0, -0.25);
        assert!(intersect_box(DVec3::new(2.0, 2.0, -1.0), DVec3::Z, &b).is_none());
    }
    /// `meets_each` is `intersect(..).is_some()`: rays from inside, outside and on the faces,
    /// along the axes and diagonals, with zero, subnormal, huge, infinite and NaN
    /// components, against boxes thin, flat, inverted and unbounded.
    #[test]
    fn meets_each_is_whether_the_slabs_intersect() {
        let mut rng = Rand48::new(21);
        let specials = [0.0, -0.0, 1.0, -1.0, 0.5, 1e-310, -1e-310, 1e300, f64::INFINITY, f64::NEG_INFINITY, f64::NAN];
        let mut pick = || {
            if rng.nextf() < 0.3 {
                specials[(rng.nextf() * specials.len() as f64) as usize]
            } else {
                rng.nextf_range(-2.0, 2.0)
            }
        };
        let mut v = || DVec3::new(pick(), pick(), pick());
        let (mut met, mut missed) = (0, 0);
        for case in 0..200_000 {
            let (o, d, a, c) = (v(), v(), v(), v());
            let b = if case % 5 != 0 { BBox { min: a.min(c), max: a.max(c) } } else { BBox { min: a, max: c } };
            let slabs = Slabs::new(o, d);
            let want = slabs.intersect(&b).is_some();
            // Among others (and none, which every ray meets), at an offset.
            let flipped = BBox { min: c, max: a };
            let set = BoxSet::new(&[None, Some(b), Some(flipped), None]);
            let mut each = [false; 3];
            slabs.meets_each(&set, 1, &mut each);
            assert_eq!(each, [want, slabs.intersect(&flipped).is_some(), true], "ray {o} {d}, box {b:?}");
            if want {
                met += 1;
            } else {
                missed += 1;
            }
        }
        assert!(met > 20_000 && missed > 20_000, "{met} met, {missed} missed");
    }
}
