//! Deep transmittance maps (PVR 15.7–15.8).
//!
//! * `TransmittanceMap` (inputs light, volume, optional camera, raymarcher): renders the
//!   map eagerly; its output is cached on disk by content hash.
//! * `TransmittanceMapOccluder` (inputs light, map): shadows a light with a map.
//! * `OtfTransmittanceMapOccluder` (inputs light, volume, optional camera, raymarcher):
//!   computes map pixels lazily, the first time a shadow lookup needs them; its values
//!   equal the eager map's.
//!
//! Params: `resolution` ([w, h] of the default camera, 640×480), `samples` (deep samples
//! per pixel, PVR's numSamples, 32), `pixel_samples` (N for N² rays per pixel, 1); the
//! OTF occluder also has `memory_mb` (20), the memory its traced pixels may hold before
//! tiles are let go and traced again when needed (same values; in no key). The
//! default camera is a SphericalCamera at a point light. Lookups use the Euclidean
//! distance to the camera as depth; outside the map (or behind a perspective camera)
//! transmittance is 1.

use std::sync::Arc;

use glam::{DQuat, DVec3};
use pvr_engine::{
    ComputeCtx, Data, Decoder, Encoder, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, Params, PortSpec, Value,
};
use rayon::prelude::*;
use serde_json::json;

use super::camera::{Camera, CameraLine, Curve, Projection};
use super::camera_nodes::CameraValue;
use super::deep_image::{LookupDeepImage, Quad};
use super::light::{input_light, light_port, light_value, Light, Occluder};
use super::otf_tiles::TileCache;
use super::raymarcher::{input_raymarcher, Raymarcher, Scratch};
use super::volume::{RayState, Volume};
use super::voxel_volume::as_volume;
use crate::util::curve::ColorCurve;
use crate::util::lookup_curve::LookupCurve;
use crate::util::rand::Rand48;
use crate::util::unpack_once::UnpackOnce;

fn map_params() -> Vec<ParamSpec> {
    vec![
        ParamSpec::new(
            "resolution",
            ParamKind::Int2 { min: 1, max: 1 << 15 },
            json!([640, 480]),
            "map size when the default camera is used",
        ),
        ParamSpec::new(
            "samples",
            ParamKind::Int { min: 2, max: 4096 },
            json!(32),
            "deep samples per pixel (PVR numSamples)",
        ),
        ParamSpec::new("pixel_samples", ParamKind::Int { min: 1, max: 64 }, json!(1), "N: N² rays per map pixel"),
    ]
}

/// The map's params and the memory budget of its traced pixels.
fn otf_params() -> Vec<ParamSpec> {
    let mut p = map_params();
    p.push(
        ParamSpec::new(
            "memory_mb",
            ParamKind::Float { min: 0.0, max: f64::INFINITY },
            json!(20.0),
            "memory for traced pixels, in MB; past it, tiles are let go and traced again when needed (same values)",
        )
        .resource(),
    );
    p
}

fn map_inputs() -> Vec<PortSpec> {
    vec![
        light_port(),
        PortSpec::one("volume", "Volume", "the scene volume that casts shadows"),
        PortSpec::optional("camera", "Camera", "shadow camera (default: spherical at the light)"),
        PortSpec::optional("raymarcher", "Raymarcher", "raymarcher for shadow rays (default: PVR's)"),
    ]
}

/// What both map nodes share: the shadow camera, the volume and how to trace a pixel.
pub struct MapSetup {
    camera: Camera,
    volume: Arc<dyn Volume>,
    raymarcher: Raymarcher,
    samples: usize,
    pixel_samples: usize,
}

impl MapSetup {
    fn from_ctx(ctx: &ComputeCtx, light: &Light) -> Result<MapSetup, NodeError> {
        if light.direction.is_some() {
            return Err(NodeError::msg(format!(
                "a {} has no position to render a transmittance map from; shadow it with a RaymarchOccluder or VoxelOccluder",
                light.kind
            )));
        }
        let volume = ctx
            .values("volume")
            .first()
            .and_then(as_volume)
            .ok_or_else(|| NodeError::msg("input 'volume' is not a volume"))?;
        let camera = match ctx.input_opt::<CameraValue>("camera")? {
            Some(c) => c.camera.clone(),
            None => default_camera(light, ctx.params),
        };
        Ok(MapSetup {
            camera,
            volume,
            raymarcher: input_raymarcher(ctx)?,
            samples: ctx.params.i64("samples") as usize,
            pixel_samples: ctx.params.i64("pixel_samples") as usize,
        })
    }

    /// Traces one map pixel: N² transmittance-only rays through its centre at the
    /// given shutter times, averaged and made fixed-sample (false where that gave the
    /// warning's 0).
    fn pixel(
        &self,
        x: usize,
        y: usize,
        times: impl ExactSizeIterator<Item = f64>,
        scratch: &mut Scratch,
    ) -> (LookupCurve, bool) {
        // A lone ray's curve goes to `fixed_sample` as it is, which reads past duplicates.
        let duplicates = times.len() == 1;
        let mut curves: Vec<ColorCurve> = Vec::with_capacity(times.len());
        // Through a still volume, a ray the same as the last one but for its time (a
        // still light's) marches the same way: its curve is the last one's again (`last`:
        // the last ray marched, and where its curve went, if it had one), counted in
        // `copies` rather than copied.
        let mut copies: Vec<usize> = Vec::with_capacity(times.len());
        let still = self.volume.still() && self.pixel_samples > 1;
        let mut last: Option<([u64; 6], Option<usize>)> = None;
        for time in times {
            let origin = self.camera.position_at(time);
            let target = self.camera.raster_to_world(DVec3::new(x as f64 + 0.5, y as f64 + 0.5, 1.0), time);
            let mut ray = RayState::primary(origin, (target - origin).normalize_or_zero(), time);
            ray.depth = 1;
            ray.transmittance_only = true;
            ray.deep_transmittance = true;
            ray.deep_duplicates = duplicates;
            let key = still.then(|| bits_of(ray.origin, ray.dir));
            match (key, last) {
                (Some(k), Some((same, at))) if k == same => {
                    if let Some(i) = at {
                        copies[i] += 1;
                    }
                }
                _ => {
                    let curve = self.raymarcher.integrate(&ray, self.volume.as_ref(), &[], scratch).deep_t;
                    last = key.map(|k| (k, curve.as_ref().map(|_| curves.len())));
                    copies.extend(curve.as_ref().map(|_| 1));
                    curves.extend(curve);
                }
            }
        }
        // One ray's curve is its own average (taken, not copied).
        let mut curve = match (curves.len(), copies.first()) {
            (0, _) => ColorCurve::constant([1.0; 3]),
            (1, Some(1)) => curves.pop().unwrap_or_default(),
            _ => ColorCurve::average_copies(&curves, |i| copies[i]),
        };
        // Duplicates change `fixed_sample`'s result only where dropping them empties the
        // curve, which needs its first two samples the same.
        if duplicates && matches!(&curve.samples[..], [a, b, ..] if a == b) {
            curve.remove_duplicates();
        }
        let fixed = LookupCurve::fixed_sample_of(&curve, self.samples);
        scratch.recycle(curve);
        match fixed {
            Ok(c) => (c, true),
            Err(c) => (c, false),
        }
    }
}

/// A ray's origin and direction, bit for bit.
fn bits_of(origin: DVec3, dir: DVec3) -> [u64; 6] {
    let [a, b, c] = origin.to_array().map(f64::to_bits);
    let [d, e, f] = dir.to_array().map(f64::to_bits);
    [a, b, c, d, e, f]
}

/// The shadow lookup both map occluders make (PVR `TransmittanceMapOccluder::sample`):
/// transmittance 1 behind a clipping camera or outside the map (`inclusive`: the far
/// edges count as inside), else `value` at the raster position and the distance to the
/// camera. Through the camera's `line` of the ray when there is one.
#[inline]
fn map_lookup(
    camera: &Camera,
    at: MapPoint,
    ws_p: DVec3,
    ray: &RayState,
    inclusive: bool,
    value: impl FnOnce(f32, f32, f32) -> [f32; 3],
) -> [f32; 3] {
    let [w, h] = camera.raster_size();
    let cs_z = || match at {
        MapPoint::On(line, t) => line.cs_at(t).z,
        MapPoint::Free => camera.world_to_camera(ws_p, ray.time).z,
    };
    if camera.clips_behind() && cs_z() < 0.0 {
        return [1.0; 3];
    }
    let rs = match at {
        MapPoint::On(line, t) => line.raster_at(camera, t),
        MapPoint::Free => camera.world_to_raster(ws_p, ray.time).truncate(),
    };
    // Written as "inside", NaN falls outside with the comparisons (as do ±∞).
    let inside = if inclusive {
        rs.x >= 0.0 && rs.x <= w && rs.y >= 0.0 && rs.y <= h
    } else {
        rs.x >= 0.0 && rs.x < w && rs.y >= 0.0 && rs.y < h
    };
    if !inside {
        return [1.0; 3];
    }
    let camera_p = match at {
        MapPoint::On(line, _) => line.position,
        MapPoint::Free => camera.position_at(ray.time),
    };
    value(rs.x as f32, rs.y as f32, (ws_p - camera_p).length() as f32)
}

/// Where a map lookup is: at distance t along the camera's line of the ray, or at a
/// world point transformed on its own.
#[derive(Clone, Copy)]
enum MapPoint<'a> {
    On(&'a CameraLine, f64),
    Free,
}

/// A spot light's own camera, else a spherical camera at the light.
fn default_camera(light: &Light, p: &Params) -> Camera {
    if let Some(cone) = &light.cone {
        return cone.camera.clone();
    }
    let r = p.int2("resolution");
    Camera::new(
        Projection::Spherical,
        Curve::constant(light.position),
        Curve::constant(DQuat::IDENTITY),
        [r[0] as usize, r[1] as usize],
        2,
    )
}

/// The `TransmittanceMap` output: the deep map and the camera it was rendered from.
pub struct TransmittanceMapValue {
    pub camera: Camera,
    /// Read from the cache, the pixels are unpacked on first lookup: an intensity edit
    /// never looks one up.
    map: UnpackOnce<LookupDeepImage>,
    size: [usize; 2],
    mean_samples: f64,
    bytes: usize,
}

impl TransmittanceMapValue {
    pub fn new(camera: Camera, map: LookupDeepImage) -> Self {
        let (size, mean_samples, bytes) = ([map.width, map.height], map.mean_samples(), map.bytes());
        TransmittanceMapValue { camera, map: UnpackOnce::ready(map), size, mean_samples, bytes }
    }

    pub fn map(&self) -> &LookupDeepImage {
        self.map.get()
    }
}

impl Data for TransmittanceMapValue {
    fn summary(&self) -> String {
        format!(
            "deep {}x{}, {:.1} samples/pixel, {:.1} MB",
            self.size[0],
            self.size[1],
            self.mean_samples,
            self.bytes as f64 / 1e6
        )
    }
    fn size_bytes(&self) -> usize {
        self.bytes
    }
    /// The camera, the summary's numbers (so that a cached map needs no unpacking for
    /// them), then the map.
    fn encode(&self, enc: &mut Encoder) -> bool {
        super::camera_nodes::encode_camera(&self.camera, enc);
        enc.f64(self.mean_samples);
        enc.u64(self.bytes as u64);
        self.map().encode_into(enc);
        true
    }
}

pub struct TransmittanceMapNode;

impl NodeType for TransmittanceMapNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "TransmittanceMap",
            doc: "Renders a deep transmittance map from the light's shadow camera (PVR 15.7). Disk-cached.",
            // 2: grey pixels encoded with one value per sample. 3: LZ4-compressed. 4: the
            // summary's numbers ahead of the pixels.
            version: 4,
            inputs: map_inputs(),
            output: "DeepImage",
            params: map_params(),
            disk_cache: true,
            sink: false,
            globals: &[],
        }
    }

    /// The map is the same for any intensity of its light.
    fn lighting_invariant(&self) -> bool {
        true
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let light = input_light(ctx)?;
        let setup = MapSetup::from_ctx(ctx, &light)?;
        let [w, h] = setup.camera.resolution;
        let n2 = setup.pixel_samples * setup.pixel_samples;
        ctx.detail(format!(
            "Rendering transmittance map ({w} {h}) ({} x {})",
            setup.pixel_samples, setup.pixel_samples
        ));
        let done = std::sync::atomic::AtomicU64::new(0);
        // One job per row, so that an idle thread can take any of them (rows differ in work).
        let rows: Vec<Vec<(LookupCurve, bool)>> = (0..h)
            .into_par_iter()
            .with_max_len(1)
            .map(|y| {
                let mut scratch = Scratch::default();
                // The renderer's time stream: one Rand48(0) across all pixels in scanline order.
                let mut rng = Rand48::new(0);
                rng.skip((y * w * n2) as u64);
                let row = if ctx.cancelled() {
                    Vec::new()
                } else {
                    (0..w)
                        .map(|x| {
                            let times: Vec<f64> = (0..n2).map(|i| (i as f64 + rng.nextf()) / n2 as f64).collect();
                            setup.pixel(x, y, times.into_iter(), &mut scratch)
                        })
                        .collect()
                };
                ctx.progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1, h as u64);
                row
            })
            .collect();
        ctx.check_cancel()?;
        let mut pixels = Vec::with_capacity(w * h);
        let mut warned = 0;
        for (curve, ok) in rows.into_iter().flatten() {
            warned += (!ok) as usize;
            pixels.push(curve);
        }
        let map = LookupDeepImage { width: w, height: h, num_samples: setup.samples, pixels };
        if warned > 0 {
            ctx.warn(format!("{warned} non-monotonic transmittance curves set to 0 (DeepImage::makeFixedSample)"));
        }
        Ok(Arc::new(TransmittanceMapValue::new(setup.camera, map)))
    }

    fn decode(&self, dec: &mut Decoder) -> Result<Value, String> {
        let camera = super::camera_nodes::decode_camera(dec)?;
        let (mean_samples, bytes) = (dec.f64()?, dec.u64()? as usize);
        let ([w, h, _], map) = LookupDeepImage::decode_lazy(dec)?;
        let size = [w, h];
        Ok(Arc::new(TransmittanceMapValue { camera, map, size, mean_samples, bytes }))
    }
}

/// Shadows from a precomputed map.
struct MapOccluder {
    map: Arc<TransmittanceMapValue>,
    /// The map's camera is its light's cone's (`is_cone_camera`).
    line_is_cones: bool,
}

/// Whether `camera` is `light`'s cone's (a map rendered from the spot light itself): its
/// line of a ray is then the cone's (`Occluder::line_is_cones`).
fn is_cone_camera(light: &Light, camera: &Camera) -> bool {
    light.cone.as_ref().is_some_and(|c| c.camera == *camera)
}

impl MapOccluder {
    fn lookup(&self, at: MapPoint, ws_p: DVec3, ray: &RayState) -> [f32; 3] {
        map_lookup(&self.map.camera, at, ws_p, ray, true, |rs_x, rs_y, depth| self.map.map().lerp(rs_x, rs_y, depth))
    }
}

impl Occluder for MapOccluder {
    fn sample(&self, ws_p: DVec3, _light: DVec3, ray: &RayState) -> [f32; 3] {
        self.lookup(MapPoint::Free, ws_p, ray)
    }
    fn name(&self) -> &'static str {
        "TransmittanceMapOccluder"
    }
    fn line_is_cones(&self) -> bool {
        self.line_is_cones
    }
    fn line(&self, ray: &RayState) -> Option<CameraLine> {
        self.map.camera.line(ray)
    }
    fn sample_on(&self, line: &CameraLine, t: f64, ws_p: DVec3, _light: DVec3, ray: &RayState) -> [f32; 3] {
        self.lookup(MapPoint::On(line, t), ws_p, ray)
    }
}

pub struct TransmittanceMapOccluderNode;

impl NodeType for TransmittanceMapOccluderNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "TransmittanceMapOccluder",
            doc: "Shadows a light with a precomputed deep transmittance map (PVR 15.7).",
            version: 1,
            inputs: vec![light_port(), PortSpec::one("map", "DeepImage", "a TransmittanceMap")],
            output: "Light",
            params: vec![],
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let light = input_light(ctx)?;
        let map: Arc<TransmittanceMapValue> = ctx.input("map")?;
        let line_is_cones = is_cone_camera(&light, &map.camera);
        Ok(light_value(light.with_occluder(Arc::new(MapOccluder { map, line_is_cones }))))
    }
}

/// Shadows from a map whose pixels are traced on first use (PVR 15.8), in tiles held
/// under a memory budget (`otf_tiles`): a large map the volume covers a corner of costs
/// memory for that corner only, and a map larger than the budget retraces what it let go.
struct OtfMapOccluder {
    setup: MapSetup,
    tiles: TileCache,
    /// The map's camera is its light's cone's (`is_cone_camera`).
    line_is_cones: bool,
}

impl OtfMapOccluder {
    fn new(setup: MapSetup, budget: usize, line_is_cones: bool) -> Self {
        let [w, h] = setup.camera.resolution;
        OtfMapOccluder { setup, tiles: TileCache::new(w, h, budget), line_is_cones }
    }

    fn trace(&self, x: usize, y: usize) -> LookupCurve {
        let w = self.setup.camera.resolution[0];
        let n2 = self.setup.pixel_samples * self.setup.pixel_samples;
        let mut rng = Rand48::new((x + y * w) as u64);
        let times = (0..n2).map(move |i| (i as f64 + rng.nextf()) / n2 as f64);
        Scratch::with_thread_local(|s| self.setup.pixel(x, y, times, s).0)
    }
}

impl Occluder for OtfMapOccluder {
    fn sample(&self, ws_p: DVec3, _light: DVec3, ray: &RayState) -> [f32; 3] {
        self.lookup(MapPoint::Free, ws_p, ray)
    }
    fn name(&self) -> &'static str {
        "OtfTransmittanceMapOccluder"
    }
    fn line_is_cones(&self) -> bool {
        self.line_is_cones
    }
    fn line(&self, ray: &RayState) -> Option<CameraLine> {
        self.setup.camera.line(ray)
    }
    fn sample_on(&self, line: &CameraLine, t: f64, ws_p: DVec3, _light: DVec3, ray: &RayState) -> [f32; 3] {
        self.lookup(MapPoint::On(line, t), ws_p, ray)
    }
    fn stats(&self) -> Option<String> {
        let s = self.tiles.stats();
        let mb = |b: usize| b as f64 / 1e6;
        (s.traced > 0).then(|| {
            format!(
                "{} map pixels traced, {} tiles let go, at most {:.1} MB held (memory_mb {:.1})",
                s.traced,
                s.evicted,
                mb(s.peak_bytes),
                mb(self.tiles.budget())
            )
        })
    }
}

impl OtfMapOccluder {
    fn lookup(&self, at: MapPoint, ws_p: DVec3, ray: &RayState) -> [f32; 3] {
        let [w, h] = self.setup.camera.resolution;
        map_lookup(&self.setup.camera, at, ws_p, ray, false, |rs_x, rs_y, depth| {
            // updateCoordinate: make sure the 2x2 neighbourhood is traced, then blend.
            // SAFETY: `map_lookup` gives positions it found in [0, w) × [0, h) as f64;
            // rounded to f32 they may reach w or h, which `inside` allows.
            let q = unsafe { Quad::inside(w, h, rs_x, rs_y) };
            self.tiles.lookups(|l| {
                q.blend(l.quad(q.xs, q.ys, |x, y| self.trace(x, y), |c, hint| c.interpolate_hinted(depth, hint)))
            })
        })
    }
}

pub struct OtfTransmittanceMapOccluderNode;

impl NodeType for OtfTransmittanceMapOccluderNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "OtfTransmittanceMapOccluder",
            doc: "Shadows a light with a deep transmittance map traced lazily during the render (PVR 15.8).",
            version: 1,
            inputs: map_inputs(),
            output: "Light",
            params: otf_params(),
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let light = input_light(ctx)?;
        let setup = MapSetup::from_ctx(ctx, &light)?;
        let budget = (ctx.params.f64("memory_mb") * 1e6) as usize;
        let line_is_cones = is_cone_camera(&light, &setup.camera);
        Ok(light_value(light.with_occluder(Arc::new(OtfMapOccluder::new(setup, budget, line_is_cones)))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::{Mapping, VoxelBuffer};
    use crate::render::voxel_volume::VoxelVolume;
    use crate::util::bbox::BBox;
    use serde_json::Map;

    fn slab_setup(camera: Camera) -> MapSetup {
        let m = Mapping::from_bounds(&BBox { min: DVec3::splat(-1.0), max: DVec3::splat(1.0) }, [8, 8, 8]);
        let mut b = VoxelBuffer::dense(m);
        crate::field::buffer::fill(&mut b, |_| [1.0; 3]);
        let mut p = Map::new();
        p.insert("attributes".into(), json!({"scattering": [0.5, 0.5, 0.5]}));
        let vol = VoxelVolume::new(Arc::new(b), &Params::new(p, ".".into()));
        MapSetup {
            camera,
            volume: Arc::new(vol),
            raymarcher: crate::render::raymarcher::UniformRaymarcher { early_termination: false, ..Default::default() }
                .into(),
            samples: 16,
            pixel_samples: 1,
        }
    }

    /// A map read from the cache has its summary at once and its pixels (the same) on
    /// first lookup.
    #[test]
    fn a_cached_map_has_its_summary_at_once_and_its_pixels_on_first_use() {
        let cam = spherical_camera([4, 2]);
        let curve = |v: f32| LookupCurve::from(&ColorCurve { samples: vec![(1.0, [1.0; 3]), (2.0, [v, v, 0.5])] });
        let map = LookupDeepImage {
            width: 4,
            height: 2,
            num_samples: 2,
            pixels: (0..8).map(|i| curve(i as f32 / 8.0)).collect(),
        };
        let value = TransmittanceMapValue::new(cam, map.clone());
        let mut enc = Encoder::standalone();
        assert!(value.encode(&mut enc));
        let bytes = enc.into_bytes();
        let back = TransmittanceMapNode.decode(&mut Decoder::new(&bytes, vec![])).unwrap();
        let back = pvr_engine::downcast::<TransmittanceMapValue>(&back).unwrap();
        assert_eq!((back.summary(), back.size_bytes()), (value.summary(), value.size_bytes()));
        assert!(back.map.if_unpacked().is_none(), "unpacked for its summary");
        assert_eq!(back.map(), &map);
    }

    /// A spherical shadow camera at (0, 0, 10).
    fn spherical_camera(resolution: [usize; 2]) -> Camera {
        super::tests_support::spherical_at(DVec3::new(0.0, 0.0, 10.0), resolution)
    }

    /// A spot light's own map camera (no camera given) is its cone's, so the two share
    /// a ray's line; a map camera given apart, or a point light's, is not.
    #[test]
    fn a_spot_lights_own_map_camera_is_its_cones() {
        use crate::render::light::{Cone, NullOccluder};
        let camera = Camera::new(
            Projection::Perspective { fov_degrees: 20.0, near: 1.0, far: 100.0 },
            Curve::constant(DVec3::new(-10.0, 10.0, 10.0)),
            Curve::constant(DQuat::from_rotation_y(-0.7)),
            [32, 32],
            2,
        );
        let point = Light {
            kind: "PointLight",
            position: DVec3::new(-10.0, 10.0, 10.0),
            cone: None,
            intensity: [1.0; 3],
            falloff: true,
            direction: None,
            occluder: Arc::new(NullOccluder),
        };
        let spot = Light { kind: "SpotLight", cone: Some(Cone::new(camera.clone(), 0.9, 0.95)), ..point.clone() };
        let params = Params::new(serde_json::Map::new(), ".".into());
        assert!(is_cone_camera(&spot, &default_camera(&spot, &params)));
        assert!(!is_cone_camera(&spot, &spherical_camera([4, 2])));
        assert!(!is_cone_camera(&point, &camera));
    }

    #[test]
    fn otf_map_transmittance_follows_beer_lambert() {
        let setup = slab_setup(spherical_camera([64, 32]));
        let occ = OtfMapOccluder::new(setup, usize::MAX, false);
        // Behind the slab: 8 one-voxel steps sampled at midpoints, of which the first
        // falls in the cut-off last half-voxel (reads 0), so T = exp(-σ · 7 · 0.25).
        let ray = RayState::primary(DVec3::ZERO, DVec3::Z, 0.0);
        let t = occ.sample(DVec3::new(0.0, 0.0, -1.5), DVec3::new(0.0, 0.0, 10.0), &ray);
        let expect = (-0.5f32 * 1.75).exp();
        assert!((t[0] - expect).abs() < 1e-2, "{t:?} vs {expect}");
        let front = occ.sample(DVec3::new(0.0, 0.0, 5.0), DVec3::new(0.0, 0.0, 10.0), &ray);
        assert!((front[0] - 1.0).abs() < 1e-6);
    }

    /// The log's statistics line: none before a lookup, then the four pixels one lookup
    /// traced, and the budget.
    #[test]
    fn an_otf_map_says_what_it_traced() {
        let occ = OtfMapOccluder::new(slab_setup(spherical_camera([64, 32])), 5_000_000, false);
        assert_eq!(occ.stats(), None);
        let ray = RayState::primary(DVec3::ZERO, DVec3::Z, 0.0);
        occ.sample(DVec3::new(0.3, 0.2, -1.5), DVec3::new(0.0, 0.0, 10.0), &ray);
        let stats = occ.stats().expect("a lookup traced pixels");
        assert!(stats.starts_with("4 map pixels traced, 0 tiles let go"), "{stats}");
        assert!(stats.ends_with("(memory_mb 5.0)"), "{stats}");
    }
}

#[cfg(test)]
mod still_tests {
    use std::sync::atomic::{AtomicUsize, Ordering};

    use super::tests_support::*;
    use super::*;
    use crate::render::phase::Phase;
    use crate::render::volume::{Attr, Interval, RaySampler};
    use crate::util::bbox::BBox;

    /// A volume as it is, but for what it says of `still`, counting the rays marched.
    struct Counted {
        inner: Arc<dyn Volume>,
        still: bool,
        marches: AtomicUsize,
    }

    impl Volume for Counted {
        fn type_name(&self) -> &'static str {
            "Counted"
        }
        fn sample(&self, attr: Attr, ws_p: DVec3, time: f64) -> [f32; 3] {
            self.inner.sample(attr, ws_p, time)
        }
        fn sample_physical(&self, ws_p: DVec3, time: f64, a: bool, e: bool) -> [[f32; 3]; 3] {
            self.inner.sample_physical(ws_p, time, a, e)
        }
        fn sample_physical_positive(&self, ws_p: DVec3, time: f64, a: bool, e: bool) -> [[f32; 3]; 3] {
            self.inner.sample_physical_positive(ws_p, time, a, e)
        }
        fn bind_ray(&self, ray: &RayState, a: bool, e: bool) -> Option<RaySampler<'_>> {
            self.inner.bind_ray(ray, a, e)
        }
        fn empty_ranges(&self, ray: &RayState, intervals: &[Interval], out: &mut Vec<(f64, f64)>) {
            self.inner.empty_ranges(ray, intervals, out)
        }
        fn still(&self) -> bool {
            self.still
        }
        fn has(&self, attr: Attr) -> bool {
            self.inner.has(attr)
        }
        fn intersect(&self, ray: &RayState, out: &mut Vec<Interval>) {
            self.marches.fetch_add(1, Ordering::Relaxed);
            self.inner.intersect(ray, out)
        }
        fn ws_bounds(&self) -> BBox {
            self.inner.ws_bounds()
        }
        fn phase(&self) -> &Phase {
            self.inner.phase()
        }
        fn info(&self) -> Vec<String> {
            vec![]
        }
    }

    /// Through a still volume, a pixel's 16 rays at 16 times (a still light's, all the
    /// same ray) are marched once, and the pixel has the bits it has when all 16 are.
    #[test]
    fn a_still_volume_marches_a_pixel_once_for_all_its_times() {
        let cam = spherical_at(DVec3::new(0.5, 0.8, 2.5), [48, 32]);
        let setup = |still: bool| {
            let mut s = slab(cam.clone());
            let counted = Arc::new(Counted { inner: s.volume, still, marches: AtomicUsize::new(0) });
            s.volume = counted.clone();
            s.pixel_samples = 4;
            (s, counted)
        };
        let ((once, once_count), (each, each_count)) = (setup(true), setup(false));
        let mut scratch = Scratch::default();
        let times = || (0..16).map(|i| (i as f64 + 0.5) / 16.0);
        let mut hit = 0;
        for i in 0..32 * 48 {
            let (x, y) = (i % 48, i / 48);
            let (a, a_ok) = once.pixel(x, y, times(), &mut scratch);
            let (b, b_ok) = each.pixel(x, y, times(), &mut scratch);
            let samples = |c: &LookupCurve| (0..c.len()).map(|i| c.sample(i)).collect::<Vec<_>>();
            let bits = |c: &LookupCurve| {
                samples(c).iter().map(|(t, v)| (t.to_bits(), v.map(f32::to_bits))).collect::<Vec<_>>()
            };
            assert_eq!((bits(&a), a_ok), (bits(&b), b_ok), "pixel ({x}, {y})");
            hit += usize::from(samples(&a).iter().any(|s| s.1[0] < 1.0));
        }
        let marches = |c: &Counted| c.marches.load(Ordering::Relaxed);
        assert!(hit > 30, "{hit} pixels see the slab");
        assert_eq!((marches(&once_count), marches(&each_count)), (32 * 48, 16 * 32 * 48));
    }
}

#[cfg(test)]
mod equality_tests {
    use super::tests_support::*;
    use super::*;

    #[test]
    fn otf_occluder_matches_the_precomputed_map() {
        let cam = spherical_at(DVec3::new(3.0, 4.0, 5.0), [48, 32]);
        let setup = || slab(cam.clone());
        // Eager map: every pixel traced up front.
        let s = setup();
        let mut scratch = Scratch::default();
        let pixels = (0..32 * 48).map(|i| s.pixel(i % 48, i / 48, std::iter::once(0.5), &mut scratch).0).collect();
        let map = LookupDeepImage { width: 48, height: 32, num_samples: s.samples, pixels };
        let eager = MapOccluder { map: Arc::new(TransmittanceMapValue::new(cam.clone(), map)), line_is_cones: false };
        let otf = OtfMapOccluder::new(setup(), usize::MAX, false);
        // No room for even one tile in the shared table (threads keep a few at hand).
        let starved = OtfMapOccluder::new(setup(), 0, false);
        let ray = RayState::primary(DVec3::ZERO, DVec3::Z, 0.0);
        let mut rng = crate::util::rand::Rand48::new(7);
        for _ in 0..200 {
            let p = DVec3::new(rng.nextf_range(-1.2, 1.2), rng.nextf_range(-1.2, 1.2), rng.nextf_range(-1.2, 1.2));
            let (a, b) = (eager.sample(p, cam.position_at(0.0), &ray), otf.sample(p, cam.position_at(0.0), &ray));
            for c in 0..3 {
                assert!((a[c] - b[c]).abs() < 1e-6, "at {p}: {a:?} vs {b:?}");
            }
            assert_eq!(starved.sample(p, cam.position_at(0.0), &ray).map(f32::to_bits), b.map(f32::to_bits));
        }
        assert!(starved.tiles.stats().evicted > 0, "{:?}", starved.tiles.stats());
    }
}

#[cfg(test)]
mod tests_support {
    use super::*;
    use crate::field::{Mapping, VoxelBuffer};
    use crate::render::voxel_volume::VoxelVolume;
    use crate::util::bbox::BBox;

    /// A still spherical shadow camera at `p`.
    pub fn spherical_at(p: DVec3, resolution: [usize; 2]) -> Camera {
        Camera::new(Projection::Spherical, Curve::constant(p), Curve::constant(DQuat::IDENTITY), resolution, 2)
    }

    /// A slab of scattering 0.5 over [-1, 1]³, seen by `camera`.
    pub fn slab(camera: Camera) -> MapSetup {
        let m = Mapping::from_bounds(&BBox { min: DVec3::splat(-1.0), max: DVec3::splat(1.0) }, [8, 8, 8]);
        let mut b = VoxelBuffer::dense(m);
        crate::field::buffer::fill(&mut b, |i| [(i % 7) as f32 * 0.3; 3]);
        let p = crate::testing::params(
            &crate::render::voxel_volume::VoxelVolumeNode.decl(),
            json!({"attributes": {"scattering": 0.5}}),
        );
        MapSetup {
            camera,
            volume: Arc::new(VoxelVolume::new(Arc::new(b), &p)),
            raymarcher: Raymarcher::default(),
            samples: 16,
            pixel_samples: 1,
        }
    }
}
