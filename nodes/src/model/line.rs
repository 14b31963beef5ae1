//! `Line` (PVR 7.6–7.7, `LineBase` + `Line`): tubes along open polygons, with radius,
//! density and velocity interpolated along each polyline.
//!
//! For each voxel the segment with the smallest distance/radius is chosen; the voxel is
//! written when its distance is below radius·(1 + displacement) + half the voxel
//! diagonal. At the first and last segment ends the unclamped parameter also
//! extrapolates the attributes. As in PVR, a uniform grid narrows the candidate segments
//! (`CandidateGrid`), and each candidate's padded bounding box rejects far points.
//!
//! Per-point attributes or params: `P`, `v`, `density` (vector), `radius` (float);
//! per-polygon: `antialiased` (int).

use std::sync::Arc;

use glam::DVec3;
use pvr_engine::{ComputeCtx, Data, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, Params, PortSpec, Value};
use serde_json::json;

use super::primitive::{Primitive, Rasterizer};
use super::raster::{rasterize, Sample};
use crate::field::VoxelBuffer;
use crate::geo::attr::{AttrTable, AttrType};
use crate::geo::geometry::Poly;
use crate::geo::Geometry;
use crate::util::bbox::BBox;

/// One polyline's points, resolved.
pub struct LinePoints {
    pub p: Vec<DVec3>,
    pub v: Vec<DVec3>,
    pub radius: Vec<f32>,
    pub density: Vec<[f32; 3]>,
    /// Per-point displacement padding (0 for plain lines).
    pub displ: Vec<f32>,
    /// Segment i, from point i to i + 1, as `closest` reads it.
    segments: Vec<SegmentGeom>,
    /// The segments each cell of a world grid may accept (`with_candidates`).
    grid: Option<CandidateGrid>,
}

/// A uniform world grid over the segments' boxes: cell c lists, in order, the segments
/// whose box, grown by the largest half voxel diagonal, overlaps c. `closest` rejects
/// every other segment at every point of c anyway (its box test is the same comparison,
/// with a reach no larger, and the cell of a point is monotone in it), so asking the
/// listed ones alone changes no bit.
struct CandidateGrid {
    min: DVec3,
    /// Cells per world unit, per axis.
    scale: DVec3,
    dims: [usize; 3],
    /// Cell c's segments are `segments[offsets[c]..offsets[c + 1]]`.
    offsets: Vec<u32>,
    segments: Vec<u32>,
}

/// Cells along the longest axis: four per segment (a quarter of a segment each, on a
/// straight polyline), at most this many.
const MAX_GRID_CELLS: usize = 64;

impl CandidateGrid {
    fn new(boxes: &[BBox], max_reach: f64) -> Option<CandidateGrid> {
        let reach = DVec3::splat(max_reach);
        let grown: Vec<BBox> = boxes.iter().map(|b| BBox { min: b.min - reach, max: b.max + reach }).collect();
        let mut all = BBox::EMPTY;
        grown.iter().for_each(|b| all.union(b));
        let size = all.max - all.min;
        if !(size.is_finite() && size.max_element() > 0.0) {
            return None;
        }
        let cells = (4 * boxes.len()).clamp(1, MAX_GRID_CELLS);
        let cell = size.max_element() / cells as f64;
        let dims = [size.x, size.y, size.z].map(|s| ((s / cell).ceil() as usize).clamp(1, cells));
        let scale = DVec3::new(
            dims[0] as f64 / size.x.max(cell),
            dims[1] as f64 / size.y.max(cell),
            dims[2] as f64 / size.z.max(cell),
        );
        let mut g = CandidateGrid { min: all.min, scale, dims, offsets: vec![], segments: vec![] };
        let ranges: Vec<([usize; 3], [usize; 3])> =
            grown.iter().map(|b| (g.cell_of(b.min), g.cell_of(b.max))).collect();
        let n = dims[0] * dims[1] * dims[2];
        let mut lists: Vec<Vec<u32>> = vec![vec![]; n];
        for (i, (lo, hi)) in ranges.iter().enumerate() {
            for z in lo[2]..=hi[2] {
                for y in lo[1]..=hi[1] {
                    for x in lo[0]..=hi[0] {
                        lists[x + dims[0] * (y + dims[1] * z)].push(i as u32);
                    }
                }
            }
        }
        g.offsets = std::iter::once(0)
            .chain(lists.iter().scan(0u32, |acc, l| {
                *acc += l.len() as u32;
                Some(*acc)
            }))
            .collect();
        g.segments = lists.concat();
        Some(g)
    }

    /// The cell of a world point, clamped to the grid (monotone in each coordinate).
    #[inline]
    fn cell_of(&self, ws_p: DVec3) -> [usize; 3] {
        let c = (ws_p - self.min) * self.scale;
        // ⌊v⌋ clamped to the grid, without libm's floor: for v ≥ 0 (−0 included) the
        // truncation is the floor; below 0 (where ⌊v⌋ < 0) and NaN give cell 0. Written
        // per axis: an array `map` here was not always inlined.
        let axis = |v: f64, n: usize| if v >= 0.0 { (v as usize).min(n - 1) } else { 0 };
        [axis(c.x, self.dims[0]), axis(c.y, self.dims[1]), axis(c.z, self.dims[2])]
    }

    #[inline]
    fn candidates(&self, ws_p: DVec3) -> &[u32] {
        let [x, y, z] = self.cell_of(ws_p);
        let c = x + self.dims[0] * (y + self.dims[1] * z);
        &self.segments[self.offsets[c] as usize..self.offsets[c + 1] as usize]
    }
}

/// What `closest` reads of a segment, found once: its padded box (for candidate
/// selection), its start and direction, its end radii and its displacement padding. Each
/// is the value the search computed per voxel from the points, to the bit.
#[derive(Clone, Copy)]
struct SegmentGeom {
    bounds: BBox,
    p0: DVec3,
    d: DVec3,
    len2: f64,
    radius: [f64; 2],
    displacement: f64,
}

/// The closest segment (PVR `SegmentInfo`).
#[derive(Clone, Copy, Debug)]
pub struct Segment {
    pub index: usize,
    pub t: f64,
    pub radius: f64,
    pub distance: f64,
    pub displacement: f64,
}

fn to_d(v: [f32; 3]) -> DVec3 {
    DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)
}

impl LinePoints {
    pub fn new(
        t: &AttrTable,
        poly: &Poly,
        defaults: (&[f32; 3], &[f32; 3], f32),
        displ: impl Fn(usize) -> f32,
    ) -> LinePoints {
        let range = poly.start..poly.start + poly.count;
        let (pl, vl, rl, dl) = (
            t.lookup_vector("P", [0.0; 3]),
            t.lookup_vector("v", *defaults.1),
            t.lookup_float("radius", defaults.2),
            t.lookup_vector("density", *defaults.0),
        );
        let mut lp = LinePoints {
            p: range.clone().map(|i| to_d(pl.at(i))).collect(),
            v: range.clone().map(|i| to_d(vl.at(i))).collect(),
            radius: range.clone().map(|i| rl.at(i)).collect(),
            density: range.clone().map(|i| dl.at(i)).collect(),
            displ: (0..poly.count).map(displ).collect(),
            segments: vec![],
            grid: None,
        };
        lp.segments = (0..lp.p.len().saturating_sub(1)).map(|i| lp.segment_geom(i)).collect();
        lp
    }

    fn segment_geom(&self, i: usize) -> SegmentGeom {
        let (p0, p1) = (self.p[i], self.p[i + 1]);
        let displacement = self.displ[i].max(self.displ[i + 1]);
        let pad = (self.radius[i].max(self.radius[i + 1]) * (1.0 + displacement)) as f64;
        let mut bounds = BBox::EMPTY;
        for c in [p0, p1] {
            bounds.extend(c - DVec3::splat(pad));
            bounds.extend(c + DVec3::splat(pad));
        }
        let d = p1 - p0;
        SegmentGeom {
            bounds,
            p0,
            d,
            len2: d.length_squared(),
            radius: [self.radius[i] as f64, self.radius[i + 1] as f64],
            displacement: displacement as f64,
        }
    }

    /// Voxel-space bounds: the union of each point's sphere (PVR `LineBase::execute`).
    pub fn vs_bounds(&self, buf: &VoxelBuffer) -> BBox {
        let mut b = BBox::EMPTY;
        for i in 0..self.p.len() {
            b.union(&buf.mapping.vs_sphere_bounds(self.p[i], (self.radius[i] * (1.0 + self.displ[i])) as f64));
        }
        b
    }

    /// The same lines, with a candidate grid for voxels whose half diagonal is at most
    /// that of `buf`'s largest (PVR's uniform grid of segments).
    pub fn with_candidates(mut self, buf: &VoxelBuffer) -> LinePoints {
        let max_reach = (0..buf.res()[2]).map(|k| buf.mapping.ws_voxel_size(k).length() * 0.5).fold(0.0f64, f64::max);
        let boxes: Vec<BBox> = self.segments.iter().map(|s| s.bounds).collect();
        self.grid = CandidateGrid::new(&boxes, max_reach);
        self
    }

    /// PVR `findClosestSegment`: of the segments whose padded box reaches `ws_p`, the
    /// first with the least distance/radius, if `ws_p` is within its padded radius.
    pub fn closest(&self, ws_p: DVec3, ws_voxel_diagonal: f64) -> Option<Segment> {
        let half_diag = ws_voxel_diagonal * 0.5;
        let reach = DVec3::splat(half_diag);
        let mut best: Option<(usize, f64, f64, f64)> = None;
        let mut min_rel = f64::MAX;
        let mut consider = |i: usize| {
            let g = &self.segments[i];
            if ws_p.cmplt(g.bounds.min - reach).any() || ws_p.cmpgt(g.bounds.max + reach).any() {
                return;
            }
            let t = if g.len2 > 0.0 { (ws_p - g.p0).dot(g.d) / g.len2 } else { 0.0 };
            let tc = t.clamp(0.0, 1.0);
            let on_line = g.p0 + g.d * tc;
            let radius = g.radius[0] * (1.0 - tc) + g.radius[1] * tc;
            let dist2 = (ws_p - on_line).length_squared();
            // Certainly farther than the best so far (rel > min_rel, by a margin far
            // above the rounding of the root and the quotients): the root and the
            // division are not needed. NaN and a first candidate fail the test.
            let bar = min_rel * radius;
            if radius > 0.0 && dist2 > bar * bar * (1.0 + 1e-9) {
                return;
            }
            let dist = dist2.sqrt();
            let rel = dist / radius;
            if rel < min_rel {
                min_rel = rel;
                best = Some((i, t, radius, dist));
            }
        };
        // Segments in index order, the grid's candidates or all of them.
        match &self.grid {
            Some(grid) => grid.candidates(ws_p).iter().for_each(|&i| consider(i as usize)),
            None => (0..self.segments.len()).for_each(consider),
        }
        let (index, t, radius, distance) = best?;
        let displacement = self.segments[index].displacement;
        // At the polyline's two ends the parameter is not clamped (attributes extrapolate).
        let ends = (index == 0 && t < 0.0) || (index + 1 == self.segments.len() && t > 1.0);
        let t = if ends { t } else { t.clamp(0.0, 1.0) };
        (distance < radius * (1.0 + displacement) + half_diag).then_some(Segment {
            index,
            t,
            radius,
            distance,
            displacement,
        })
    }

    pub fn lerp_density(&self, s: &Segment) -> [f32; 3] {
        let (a, b) = (self.density[s.index], self.density[s.index + 1]);
        let t = s.t as f32;
        [a[0] * (1.0 - t) + b[0] * t, a[1] * (1.0 - t) + b[1] * t, a[2] * (1.0 - t) + b[2] * t]
    }

    pub fn lerp_velocity(&self, s: &Segment) -> DVec3 {
        self.v[s.index].lerp(self.v[s.index + 1], s.t)
    }
}

/// PVR `Math::smoothStep`.
pub fn smooth_step(x: f64, a: f64, b: f64) -> f64 {
    if x < a {
        0.0
    } else if x > b {
        1.0
    } else {
        let v = (x - a) / (b - a);
        v * v * (3.0 - 2.0 * v)
    }
}

#[derive(Clone, Debug)]
pub struct Line {
    radius: f32,
    density: [f32; 3],
    v: [f32; 3],
    antialiased: i32,
}

impl Line {
    pub fn from_params(p: &Params) -> Line {
        let f3 = |v: [f64; 3]| [v[0] as f32, v[1] as f32, v[2] as f32];
        Line {
            radius: p.f32("radius"),
            density: f3(p.vec3("density")),
            v: f3(p.vec3("v")),
            antialiased: p.bool("antialiased") as i32,
        }
    }

    fn lines<'a>(&'a self, geo: &'a Geometry) -> impl Iterator<Item = (LinePoints, bool)> + 'a {
        geo.polygons.iter().flat_map(move |polys| {
            polys.polys.iter().enumerate().filter(|(_, p)| p.count >= 2).map(move |(pi, poly)| {
                let aa = polys.poly_attrs.lookup_int("antialiased", self.antialiased).at(pi) != 0;
                (LinePoints::new(&polys.points, poly, (&self.density, &self.v, self.radius), |_| 0.0), aa)
            })
        })
    }
}

impl Rasterizer for Line {
    fn type_name(&self) -> &'static str {
        "Line"
    }

    fn ws_bounds(&self, geo: &Geometry, dt: f64) -> BBox {
        let mut b = BBox::EMPTY;
        for (lp, _) in self.lines(geo) {
            for i in 0..lp.p.len() {
                let r = DVec3::splat(lp.radius[i] as f64);
                for c in [lp.p[i], lp.p[i] + lp.v[i] * dt] {
                    b.extend(c + r);
                    b.extend(c - r);
                }
            }
        }
        b
    }

    fn rasterize(&self, geo: &Geometry, buf: &mut VoxelBuffer, dt: f64, ctx: &ComputeCtx) -> Result<(), NodeError> {
        for (lp, aa) in self.lines(geo) {
            ctx.check_cancel()?;
            let lp = lp.with_candidates(buf);
            let bounds = lp.vs_bounds(buf);
            rasterize(buf, &bounds, dt, ctx, |ws_p, vsize| {
                let Some(s) = lp.closest(ws_p, vsize) else { return Sample::default() };
                let falloff = if aa {
                    let h = vsize * 0.5;
                    (1.0 - smooth_step(s.distance, s.radius - h, s.radius + h)) as f32
                } else if s.distance < s.radius {
                    1.0
                } else {
                    0.0
                };
                Sample { value: lp.lerp_density(&s).map(|d| d * falloff), ws_velocity: lp.lerp_velocity(&s) }
            })?;
        }
        Ok(())
    }

    fn describe(&self, geo: &Geometry) -> String {
        let (np, npts) = geo.polygons.as_ref().map_or((0, 0), |p| (p.polys.len(), p.points.len));
        format!("Line primitive processing {np} input polys, {npts} points")
    }
}

/// Warnings for same-named attributes of other types on the line's points.
pub fn line_type_warnings(t: &AttrTable, prim: &str) -> Vec<String> {
    let mut w: Vec<String> =
        ["P", "v", "density"].iter().filter_map(|n| t.mismatch_warning(n, AttrType::Vector, prim)).collect();
    w.extend(t.mismatch_warning("radius", AttrType::Float, prim));
    w
}

pub struct LineNode;

impl NodeType for LineNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "Line",
            doc: "Tubes along polylines with interpolated radius, density and velocity (PVR 7.7).",
            version: 1,
            inputs: vec![PortSpec::one("geometry", "Geometry", "polygons (polylines)")],
            output: "Primitive",
            params: vec![
                ParamSpec::new("radius", ParamKind::Float { min: 0.0, max: f64::INFINITY }, json!(0.1), "tube radius"),
                ParamSpec::new("density", ParamKind::Color, json!([1.0, 1.0, 1.0]), "density"),
                ParamSpec::new("v", ParamKind::Vec3, json!([0.0, 0.0, 0.0]), "velocity"),
                ParamSpec::new("antialiased", ParamKind::Bool, json!(true), "smooth edge over one voxel"),
            ],
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let geometry: Arc<Geometry> = ctx.input("geometry")?;
        if let Some(p) = &geometry.polygons {
            for w in line_type_warnings(&p.points, "Line") {
                ctx.warn(w);
            }
        }
        Ok(Arc::new(Primitive::raster(geometry, Arc::new(Line::from_params(ctx.params)))) as Arc<dyn Data>)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Mapping;
    use crate::geo::inline::polygons_from;
    use pvr_engine::events::NullSink;
    use pvr_engine::Globals;

    /// `cell_of` is ⌊(p − min)·scale⌋ clamped to the grid, as with libm's floor, for
    /// points inside, on the edges, just outside, far outside, at ±0 and NaN.
    #[test]
    fn cells_are_the_clamped_floor() {
        let g = CandidateGrid {
            min: DVec3::new(-1.0, 0.0, 2.0),
            scale: DVec3::new(4.0, 0.5, 16.0),
            dims: [8, 3, 32],
            offsets: vec![],
            segments: vec![],
        };
        let old = |p: DVec3| {
            let c = (p - g.min) * g.scale;
            [0, 1, 2].map(|a| {
                let v = c[a].floor();
                if v >= 0.0 {
                    (v as usize).min(g.dims[a] - 1)
                } else {
                    0
                }
            })
        };
        let mut rng = crate::util::rand::Rand48::new(6);
        let specials = [
            -1.0,
            -1.0f64.next_down(),
            -0.99,
            0.0,
            -0.0,
            1.0,
            2.0,
            3.999,
            4.0,
            1e300,
            -1e300,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        for x in specials {
            for y in specials {
                for z in specials {
                    let p = DVec3::new(x, y, z);
                    assert_eq!(g.cell_of(p), old(p), "{p}");
                }
            }
        }
        for _ in 0..20_000 {
            let p = DVec3::new(rng.nextf_range(-2.0, 2.0), rng.nextf_range(-1.0, 8.0), rng.nextf_range(1.0, 5.0));
            assert_eq!(g.cell_of(p), old(p), "{p}");
        }
    }

    #[test]
    fn constant_radius_line_has_the_expected_density_at_a_known_distance() {
        let polys = polygons_from(&json!({"points": {"P": [[-0.8, 0.0, 0.0], [0.8, 0.0, 0.0]]}, "polygons": [[0, 1]]}))
            .unwrap();
        let geo = Geometry { polygons: Some(polys), ..Default::default() };
        let line = Line { radius: 0.3, density: [2.0; 3], v: [0.0; 3], antialiased: 1 };
        let mut buf = VoxelBuffer::dense(Mapping::from_bounds(
            &BBox { min: DVec3::splat(-1.0), max: DVec3::splat(1.0) },
            [40; 3],
        ));
        let params = pvr_engine::Params::new(Default::default(), ".".into());
        let g = Globals::default();
        let ctx = ComputeCtx::for_test(&params, vec![], &g, &NullSink);
        line.rasterize(&geo, &mut buf, 0.0, &ctx).unwrap();
        // Voxel (20, 20+k, 20): centre at y = 0.025 + 0.05k, on the axis's perpendicular.
        let h = 0.05 * 3f64.sqrt() * 0.5;
        for k in 0..8 {
            let y = 0.025 + 0.05 * k as f64;
            let d = (y * y + 0.025 * 0.025).sqrt();
            let expect = 2.0 * (1.0 - smooth_step(d, 0.3 - h, 0.3 + h));
            let got = buf.value(20, 20 + k, 20)[0] as f64;
            assert!((got - expect).abs() < 1e-5, "k={k}: {got} vs {expect}");
        }
        assert_eq!(buf.value(20, 20, 20)[0], 2.0, "full density on the axis");
        assert_eq!(buf.value(20, 35, 20)[0], 0.0, "nothing beyond the radius");
    }

    /// The candidate grid and the skipping of clearly farther segments change no answer:
    /// a helix of 120 segments, every point of a grid around it and voxel sizes up to the
    /// buffer's, with and without the grid, against the search as PVR writes it.
    #[test]
    fn the_candidate_grid_finds_what_the_full_search_finds() {
        let pts: Vec<serde_json::Value> = (0..121)
            .map(|i| {
                let a = i as f64 * 0.2;
                json!([a.cos(), a.sin(), i as f64 * 0.02 - 1.2])
            })
            .collect();
        let radius: Vec<f64> = (0..121).map(|i| 0.05 + 0.1 * ((i as f64) * 0.37).sin().abs()).collect();
        let polys =
            polygons_from(&json!({"points": {"P": pts, "radius": radius}, "polygons": [(0..121).collect::<Vec<_>>()]}))
                .unwrap();
        let full =
            LinePoints::new(&polys.points, &polys.polys[0], (&[1.0; 3], &[0.0; 3], 0.1), |i| (i % 3) as f32 * 0.2);
        let buf = VoxelBuffer::sparse(
            Mapping::from_bounds(&BBox { min: DVec3::splat(-1.5), max: DVec3::splat(1.5) }, [40; 3]),
            8,
        );
        let gridded =
            LinePoints::new(&polys.points, &polys.polys[0], (&[1.0; 3], &[0.0; 3], 0.1), |i| (i % 3) as f32 * 0.2)
                .with_candidates(&buf);
        assert!(gridded.grid.is_some() && full.grid.is_none());
        let (mut hits, vsize) = (0, buf.mapping.ws_voxel_size(0).length());
        for k in 0..50 {
            for j in 0..50 {
                for i in 0..50 {
                    let p = DVec3::new(i as f64, j as f64, k as f64) / 49.0 * 3.2 - DVec3::splat(1.6);
                    for v in [vsize, vsize * 0.25] {
                        let (a, b) = (full.closest(p, v), gridded.closest(p, v));
                        assert_eq!(format!("{a:?}"), format!("{b:?}"), "at {p}");
                        assert_eq!(format!("{a:?}"), format!("{:?}", closest_by_definition(&full, p, v)), "at {p}");
                        hits += a.is_some() as usize;
                    }
                }
            }
        }
        assert!(hits > 5000, "{hits}");
    }

    /// PVR's `findClosestSegment` as written: every segment in order, each with its root
    /// and division (no grid, no skipping of the clearly farther).
    fn closest_by_definition(lp: &LinePoints, ws_p: DVec3, diag: f64) -> Option<Segment> {
        let h = diag * 0.5;
        // (index, t, radius, distance, distance / radius) of every segment whose padded
        // box holds the point, then the first of the least ratio.
        let (index, t, radius, distance, _) = lp
            .segments
            .iter()
            .enumerate()
            .filter(|(_, g)| (0..3).all(|a| !(ws_p[a] < g.bounds.min[a] - h || ws_p[a] > g.bounds.max[a] + h)))
            .map(|(i, g)| {
                let t = if g.len2 > 0.0 { (ws_p - g.p0).dot(g.d) / g.len2 } else { 0.0 };
                let tc = t.clamp(0.0, 1.0);
                let r = g.radius[0] * (1.0 - tc) + g.radius[1] * tc;
                let d = (ws_p - (g.p0 + g.d * tc)).length();
                (i, t, r, d, d / r)
            })
            .fold(
                None,
                |best: Option<(usize, f64, f64, f64, f64)>, c| {
                    if c.4 < best.map_or(f64::MAX, |b| b.4) {
                        Some(c)
                    } else {
                        best
                    }
                },
            )?;
        let displacement = lp.segments[index].displacement;
        let ends = (index == 0 && t < 0.0) || (index + 1 == lp.segments.len() && t > 1.0);
        let t = if ends { t } else { t.clamp(0.0, 1.0) };
        (distance < radius * (1.0 + displacement) + h).then_some(Segment { index, t, radius, distance, displacement })
    }

    /// Four cells a segment along the longest axis, at most `MAX_GRID_CELLS`.
    #[test]
    fn the_grid_has_four_cells_a_segment() {
        let boxes = |n: usize| -> Vec<BBox> {
            (0..n)
                .map(|i| BBox { min: DVec3::new(i as f64, 0.0, 0.0), max: DVec3::new(i as f64 + 1.0, 0.5, 0.25) })
                .collect()
        };
        assert_eq!(CandidateGrid::new(&boxes(3), 0.0).unwrap().dims, [12, 2, 1]);
        assert_eq!(CandidateGrid::new(&boxes(1), 0.0).unwrap().dims, [4, 2, 1]);
        assert_eq!(CandidateGrid::new(&boxes(100), 0.0).unwrap().dims, [64, 1, 1]);
    }

    #[test]
    fn end_attributes_extrapolate_with_the_unclamped_parameter() {
        let polys = polygons_from(&json!({"points": {"P": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]], "radius": [0.2, 0.4, 0.6]}, "polygons": [[0, 1, 2]]})).unwrap();
        let lp = LinePoints::new(&polys.points, &polys.polys[0], (&[1.0; 3], &[0.0; 3], 0.1), |_| 0.0);
        // The radius comes from the clamped parameter; attributes extrapolate at the ends.
        let s = lp.closest(DVec3::new(-0.1, 0.05, 0.0), DVec3::splat(0.01).length()).unwrap();
        assert_eq!(s.index, 0);
        assert!((s.t + 0.1).abs() < 1e-12 && (s.radius - 0.2).abs() < 1e-7, "{s:?}");
        let s = lp.closest(DVec3::new(1.2, 0.05, 0.0), DVec3::splat(0.01).length()).unwrap();
        assert_eq!(s.index, 1);
        assert!((s.t - 0.2).abs() < 1e-12);
    }
}
