//! `Render` (PVR 11, `Renderer::execute`): one ray per sub-pixel through the raymarcher.
//!
//! | param | type | default | meaning |
//! |---|---|---|---|
//! | `pixel_samples` | int | 1 | N: N² rays per pixel, stratified in time |
//! | `randomize_pixel_samples` | bool | false | jitter ray positions inside the pixel |
//! | `deep_transmittance` | bool | false | also output per-pixel transmittance curves |
//! | `deep_luminance` | bool | false | also output per-pixel luminance curves |
//!
//! Pixels run in scanline order from the bottom row in PVR; here rows run in parallel,
//! each starting the renderer's Rand48(0) stream where the sequential loop would be, so
//! the image is identical for any thread count. Time per sub-sample is
//! `(iX + iY·N + ξ) / N²`.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;

use glam::DVec3;
use pvr_engine::{
    Compressed, ComputeCtx, Data, Decoder, Encoder, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, PortSpec,
    Value,
};
use rayon::prelude::*;
use serde_json::json;

use super::camera::Camera;
use super::camera_nodes::CameraValue;
use super::deep_image::DeepImage;
use super::light::{Light, LightValue};
use super::raymarcher::{input_raymarcher, Raymarcher, Scratch};
use super::volume::{RayState, Volume};
use super::voxel_volume::as_volume;
use crate::util::curve::ColorCurve;
use crate::util::rand::Rand48;

/// A rendered image: linear RGBA, raster order (row 0 is the bottom), plus optional
/// deep curves.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: usize,
    pub height: usize,
    pub rgba: Vec<[f32; 4]>,
    pub deep_t: Option<DeepImage>,
    pub deep_l: Option<DeepImage>,
}

impl Image {
    pub fn pixel(&self, x: usize, y: usize) -> [f32; 4] {
        self.rgba[x + y * self.width]
    }
}

impl Data for Image {
    fn summary(&self) -> String {
        let deep = if self.deep_t.is_some() || self.deep_l.is_some() { " + deep" } else { "" };
        format!("image {}x{}{deep}, {:.1} MB", self.width, self.height, self.size_bytes() as f64 / 1e6)
    }
    fn size_bytes(&self) -> usize {
        self.rgba.len() * 16
            + self.deep_t.as_ref().map_or(0, DeepImage::bytes)
            + self.deep_l.as_ref().map_or(0, DeepImage::bytes)
    }
    fn encode(&self, enc: &mut Encoder) -> bool {
        enc.u64(self.width as u64);
        enc.u64(self.height as u64);
        enc.compressed(bytemuck::cast_slice(&self.rgba));
        for d in [&self.deep_t, &self.deep_l] {
            match d {
                Some(d) => {
                    enc.u8(1);
                    d.encode_into(enc);
                }
                None => enc.u8(0),
            }
        }
        true
    }
}

fn decode_image(dec: &mut Decoder) -> Result<Image, String> {
    let (width, height) = decode_size(dec)?;
    let mut rgba = crate::util::zeroed::zeroed::<[f32; 4]>(width * height);
    dec.compressed_into(bytemuck::cast_slice_mut(&mut rgba))?;
    let [deep_t, deep_l] = decode_deep(dec)?;
    Ok(Image { width, height, rgba, deep_t, deep_l })
}

fn decode_size(dec: &mut Decoder) -> Result<(usize, usize), String> {
    let (w, h) = (dec.u64()? as usize, dec.u64()? as usize);
    w.checked_mul(h).filter(|&n| n <= 1 << 30).ok_or("implausible image size")?;
    Ok((w, h))
}

fn decode_deep(dec: &mut Decoder) -> Result<[Option<DeepImage>; 2], String> {
    let mut deep = [None, None];
    for d in deep.iter_mut() {
        if dec.u8()? == 1 {
            *d = Some(DeepImage::decode_from(dec)?);
        }
    }
    Ok(deep)
}

/// An image read from the cache with its pixels left compressed, to be streamed a chunk
/// at a time (the light images a render mixes: decoding each whole would fault in its
/// megabytes of fresh memory, only to be read once). It has no deep curves.
pub(super) struct PackedImage {
    pub width: usize,
    pub height: usize,
    /// `[f32; 4]` RGBA in raster order, LZ4 in chunks of [`pvr_engine::codec::CHUNK`] bytes.
    pub rgba: Compressed<'static>,
}

impl PackedImage {
    /// An [`Image`]'s encoding, its pixels kept compressed.
    pub(super) fn decode(dec: &mut Decoder) -> Result<PackedImage, String> {
        let (width, height) = decode_size(dec)?;
        let rgba = dec.compressed()?.into_owned();
        if rgba.checked_len()? != width * height * 16 {
            return Err(format!("an image of {width}x{height} holds {} bytes of pixels", rgba.checked_len()?));
        }
        if decode_deep(dec)?.iter().any(Option::is_some) {
            return Err("a packed image has no deep curves".into());
        }
        Ok(PackedImage { width, height, rgba })
    }
}

impl Data for PackedImage {
    fn summary(&self) -> String {
        format!("packed image {}x{}", self.width, self.height)
    }
    fn size_bytes(&self) -> usize {
        self.rgba.compressed_bytes()
    }
}

pub struct RenderNode;

impl NodeType for RenderNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "Render",
            doc: "Renders the volume through the camera with the lights (PVR 11). Disk-cached.",
            // 2: images are cached LZ4-compressed (entries of 1 are not read).
            version: 2,
            inputs: vec![
                PortSpec::one("camera", "Camera", "render camera"),
                PortSpec::one("volume", "Volume", "the scene volume"),
                PortSpec {
                    name: "lights",
                    ty: "Light",
                    list: true,
                    required: false,
                    doc: "lights (shadowed through occluder nodes)",
                },
                PortSpec::optional(
                    "raymarcher",
                    "Raymarcher",
                    "raymarcher (default: UniformRaymarcher with PVR defaults)",
                ),
            ],
            output: "Image",
            params: vec![
                ParamSpec::new(
                    "pixel_samples",
                    ParamKind::Int { min: 1, max: 64 },
                    json!(1),
                    "N: N² rays per pixel, stratified in time",
                ),
                ParamSpec::new(
                    "randomize_pixel_samples",
                    ParamKind::Bool,
                    json!(false),
                    "jitter ray positions inside the pixel",
                ),
                ParamSpec::new(
                    "deep_transmittance",
                    ParamKind::Bool,
                    json!(false),
                    "also output deep transmittance curves",
                ),
                ParamSpec::new("deep_luminance", ParamKind::Bool, json!(false), "also output deep luminance curves"),
            ],
            disk_cache: true,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let camera = ctx.input::<CameraValue>("camera")?;
        let volume = ctx
            .values("volume")
            .first()
            .and_then(as_volume)
            .ok_or_else(|| NodeError::msg("input 'volume' is not a volume"))?;
        let lights: Vec<Arc<Light>> = ctx.list::<LightValue>("lights")?.into_iter().map(|l| l.0.clone()).collect();
        let p = ctx.params;
        let shot = Shot {
            camera: &camera.camera,
            volume: volume.as_ref(),
            raymarcher: input_raymarcher(ctx)?,
            n: p.i64("pixel_samples") as usize,
            randomize: p.bool("randomize_pixel_samples"),
        };
        let (want_t, want_l) = (p.bool("deep_transmittance"), p.bool("deep_luminance"));
        log_scene(ctx, volume.as_ref(), &lights);
        let [w, h] = shot.camera.resolution;
        ctx.detail(format!("Rendering image ({w} {h}) ({n} x {n})", n = shot.n));
        if !want_t && !want_l {
            if let Some(image) = super::light_images::render(ctx, &shot, &lights)? {
                log_occluders(ctx, &lights);
                return Ok(Arc::new(image));
            }
        }
        let rows = shot.rows(ctx, Scratch::default, |scratch, rays| {
            let (mut l, mut a) = ([0.0f32; 3], [0.0f32; 3]);
            let (mut tfs, mut lfs) = (Vec::new(), Vec::new());
            rays(&mut |mut ray: RayState| {
                ray.deep_transmittance = want_t;
                ray.deep_luminance = want_l;
                let r = shot.raymarcher.integrate(&ray, shot.volume, &lights, scratch);
                for c in 0..3 {
                    l[c] += r.luminance[c];
                    a[c] += 1.0 - r.transmittance[c];
                }
                tfs.extend(r.deep_t);
                lfs.extend(r.deep_l);
            });
            let (l, alpha) = shot.average(l, a);
            let avg = |c: Vec<ColorCurve>| (!c.is_empty()).then(|| ColorCurve::average(&c));
            ([l[0], l[1], l[2], alpha], avg(tfs), avg(lfs))
        })?;
        log_occluders(ctx, &lights);
        Ok(Arc::new(assemble(w, h, rows, want_t, want_l)))
    }

    fn decode(&self, dec: &mut Decoder) -> Result<Value, String> {
        Ok(Arc::new(decode_image(dec)?))
    }
}

/// What every ray of a render shares.
pub(super) struct Shot<'a> {
    pub camera: &'a Camera,
    pub volume: &'a dyn Volume,
    pub raymarcher: Raymarcher,
    /// N: N² rays per pixel.
    pub n: usize,
    pub randomize: bool,
}

/// Rows a thread takes at a time: neighbouring rows, but far enough apart that threads
/// seldom wait for one another on the same lazily traced map pixel.
const ROW_CHUNK: usize = 8;

/// Pixels of each row a chunk renders before it goes on to the next row: an 8 × 8
/// block's rays are near one another, and so are the voxels and map pixels they read
/// (whole rows took 5–7% longer in rendering/phase_hg and multiple_constant_volumes).
const COLUMN_BLOCK: usize = 8;

/// A pixel's rays, given one at a time to the callback.
pub(super) type PixelRays<'r> = &'r mut dyn FnMut(&mut dyn FnMut(RayState));

impl Shot<'_> {
    /// Renders rows in parallel: `pixel` gets each pixel's rays (PVR's order: N²
    /// sub-samples stratified in time, from the renderer's Rand48(0) stream, each row
    /// starting where the sequential loop would be) and returns the pixel's value.
    /// `init` makes each row's working state (scratch buffers), reused across its pixels.
    pub fn rows<S: Send, P: Send>(
        &self,
        ctx: &ComputeCtx,
        init: impl Fn() -> S + Sync,
        pixel: impl Fn(&mut S, PixelRays) -> P + Sync,
    ) -> Result<Vec<Vec<P>>, NodeError> {
        let w = self.camera.resolution[0];
        let rows = self.row_states(
            ctx,
            || (init(), Vec::with_capacity(w)),
            |(state, row): &mut (S, Vec<P>), rays| row.push(pixel(state, rays)),
        )?;
        Ok(rows.into_iter().map(|(_, row)| row).collect())
    }

    /// `rows` for pixels that write into their row's state (no value per pixel): the
    /// states, one per row, bottom row first.
    pub fn row_states<S: Send>(
        &self,
        ctx: &ComputeCtx,
        init: impl Fn() -> S + Sync,
        pixel: impl Fn(&mut S, PixelRays) + Sync,
    ) -> Result<Vec<S>, NodeError> {
        let [w, h] = self.camera.resolution;
        let n = self.n;
        let draws = n * n * if self.randomize { 3 } else { 1 };
        let done = AtomicU64::new(0);
        // Rows are handed out in order from one counter (not split in halves), so the
        // threads work on neighbouring rows: one band of voxels and of lazily traced map
        // tiles at a time.
        let next = AtomicUsize::new(0);
        let render_chunk = |ys: std::ops::Range<usize>| {
            // Each row's state and random stream, starting where the sequential loop's is.
            let mut rows: Vec<(usize, S, Rand48)> = ys
                .map(|y| {
                    let mut rng = Rand48::new(0);
                    rng.skip((y * w * draws) as u64);
                    (y, init(), rng)
                })
                .collect();
            // Column blocks across the chunk's rows (`COLUMN_BLOCK`), each row still left to right.
            for x0 in (0..w).step_by(COLUMN_BLOCK) {
                for (y, state, rng) in &mut rows {
                    for x in x0..w.min(x0 + COLUMN_BLOCK) {
                        pixel(state, &mut |f: &mut dyn FnMut(RayState)| {
                            for ix in 0..n {
                                for iy in 0..n {
                                    f(self.ray(x, *y, ix + iy * n, rng));
                                }
                            }
                        });
                    }
                }
            }
            let chunk = rows.len() as u64;
            ctx.progress(done.fetch_add(chunk, Ordering::Relaxed) + chunk, h as u64);
            rows.into_iter().map(|(y, state, _)| (y, state))
        };
        let mut rows: Vec<(usize, S)> = (0..rayon::current_num_threads())
            .into_par_iter()
            .flat_map_iter(|_| {
                let mut out = Vec::new();
                loop {
                    let y0 = next.fetch_add(ROW_CHUNK, Ordering::Relaxed);
                    if y0 >= h || ctx.cancelled() {
                        return out;
                    }
                    out.extend(render_chunk(y0..h.min(y0 + ROW_CHUNK)));
                }
            })
            .collect();
        ctx.check_cancel()?;
        rows.sort_unstable_by_key(|r| r.0);
        Ok(rows.into_iter().map(|r| r.1).collect())
    }

    /// Sub-sample `i` of pixel (x, y).
    fn ray(&self, x: usize, y: usize, i: usize, rng: &mut Rand48) -> RayState {
        let (mut sx, mut sy) = (x as f64 + 0.5, y as f64 + 0.5);
        if self.randomize {
            sx += rng.nextf() - 0.5;
            sy += rng.nextf() - 0.5;
        }
        let time = (i as f64 + rng.nextf()) / (self.n * self.n) as f64;
        let origin = self.camera.position_at(time);
        let target = self.camera.raster_to_world(DVec3::new(sx, sy, 1.0), time);
        RayState::primary(origin, (target - origin).normalize_or_zero(), time)
    }

    /// A pixel's mean luminance and alpha from its sums over the N² rays (alpha is the
    /// mean of 1 − T over the channels).
    pub fn average(&self, l: [f32; 3], a: [f32; 3]) -> ([f32; 3], f32) {
        let k = 1.0 / (self.n * self.n) as f32;
        let a = a.map(|v| v * k);
        (l.map(|v| v * k), (a[0] + a[1] + a[2]) / 3.0)
    }
}

#[allow(clippy::type_complexity)]
fn assemble(
    w: usize,
    h: usize,
    rows: Vec<Vec<([f32; 4], Option<ColorCurve>, Option<ColorCurve>)>>,
    want_t: bool,
    want_l: bool,
) -> Image {
    let mut rgba = Vec::with_capacity(w * h);
    let mut deep_t = want_t.then(|| DeepImage::new(w, h, 32));
    let mut deep_l = want_l.then(|| DeepImage::new(w, h, 32));
    for (y, row) in rows.into_iter().enumerate() {
        for (x, (px, tf, lf)) in row.into_iter().enumerate() {
            rgba.push(px);
            if let (Some(d), Some(c)) = (deep_t.as_mut(), tf) {
                d.pixels[x + y * w] = c.fixed_sample(32).unwrap_or_else(|e| e);
            }
            if let (Some(d), Some(c)) = (deep_l.as_mut(), lf) {
                d.pixels[x + y * w] = c;
            }
        }
    }
    Image { width: w, height: h, rgba, deep_t, deep_l }
}

/// PVR `printSceneInfo`.
fn log_scene(ctx: &ComputeCtx, volume: &dyn super::volume::Volume, lights: &[Arc<Light>]) {
    ctx.detail("Scene info:");
    ctx.detail(format!("  ({})", volume.type_name()));
    for line in volume.info() {
        ctx.detail(format!("    {line}"));
    }
    for l in lights {
        ctx.detail(format!("  ({})", l.kind));
        for line in l.info() {
            ctx.detail(format!("    {line}"));
        }
    }
}

/// Each light's occluder statistics (`Occluder::stats`: an on-the-fly map's traced
/// pixels and let-go tiles), after the render, for tuning `memory_mb`.
fn log_occluders(ctx: &ComputeCtx, lights: &[Arc<Light>]) {
    for (i, l) in lights.iter().enumerate() {
        if let Some(stats) = l.occluder.stats() {
            ctx.detail(format!("Light {i} ({}, {}): {stats}", l.kind, l.occluder.name()));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::{Mapping, VoxelBuffer};
    use crate::render::camera::{Camera, Curve, Projection};
    use crate::render::light::{light_value, NullOccluder};
    use crate::render::phase::K_ISOTROPIC;
    use crate::render::voxel_volume::{VolumeEntry, VoxelVolume};
    use crate::testing::params;
    use crate::util::bbox::BBox;
    use glam::DQuat;
    use pvr_engine::events::NullSink;
    use pvr_engine::{Globals, NodeType};

    #[test]
    fn one_pixel_of_a_tiny_render_matches_a_hand_computation() {
        // A 4³ buffer of ones over [-1, 1]³, scattering 1, lit by an unshadowed point light
        // of intensity 1; one pixel looking straight through the centre along -z.
        let mut buf = VoxelBuffer::dense(Mapping::from_bounds(
            &BBox { min: DVec3::splat(-1.0), max: DVec3::splat(1.0) },
            [4, 4, 4],
        ));
        crate::field::buffer::fill(&mut buf, |_| [1.0; 3]);
        let vp = params(&crate::render::voxel_volume::VoxelVolumeNode.decl(), json!({"attributes": {"scattering": 1}}));
        let volume: Value = Arc::new(VolumeEntry { volume: Arc::new(VoxelVolume::new(Arc::new(buf), &vp)) });
        let cam = Camera::new(
            Projection::Perspective { fov_degrees: 45.0, near: 1.0, far: 100.0 },
            Curve::constant(DVec3::new(0.0, 0.0, 5.0)),
            Curve::constant(DQuat::IDENTITY),
            [1, 1],
            2,
        );
        let light = light_value(Light {
            kind: "PointLight",
            position: DVec3::new(0.0, 0.0, 100.0),
            cone: None,
            intensity: [1.0 / K_ISOTROPIC; 3],
            falloff: false,
            direction: None,
            occluder: Arc::new(NullOccluder),
        });
        let rp = params(&RenderNode.decl(), json!({}));
        let globals = Globals::default();
        let ctx = ComputeCtx::for_test(
            &rp,
            vec![
                ("camera", vec![Arc::new(CameraValue { camera: cam })]),
                ("volume", vec![volume]),
                ("lights", vec![light]),
                ("raymarcher", vec![]),
            ],
            &globals,
            &NullSink,
        );
        let img = pvr_engine::downcast::<Image>(&RenderNode.compute(&ctx).unwrap()).unwrap();
        // Four one-voxel steps of 0.5; the first lies in the cut-off last half-voxel (σ = 0),
        // the others each attenuate themselves: L = Σ_{j=1..3} σs·I·e^{-0.5 j}·0.5.
        let expect_l: f32 = (1..=3).map(|j| (-0.5 * j as f32).exp() * 0.5).sum();
        let px = img.pixel(0, 0);
        assert!((px[0] - expect_l).abs() < 1e-5, "{} vs {expect_l}", px[0]);
        assert!((px[3] - (1.0 - (-1.5f32).exp())).abs() < 1e-5, "alpha {}", px[3]);
    }
}

#[cfg(test)]
mod motion_blur_tests {
    use super::*;
    use crate::render::camera::{Camera, Curve, Projection};
    use crate::render::constant_volume::{ConstantVolume, ConstantVolumeNode};
    use crate::render::volume::VolumeValue;
    use crate::testing::params;
    use glam::{DMat4, DQuat};
    use pvr_engine::events::NullSink;
    use pvr_engine::{Globals, NodeType};

    fn inverse_lerp(a: DMat4, b: DMat4, t: f64) -> DMat4 {
        let (x, y) = (a.inverse().to_cols_array(), b.inverse().to_cols_array());
        let mut m = [0.0; 16];
        for k in 0..16 {
            m[k] = x[k] * (1.0 - t) + y[k] * t;
        }
        DMat4::from_cols_array(&m)
    }

    /// A constant-velocity ConstantVolume rendered with pixel_samples 4 equals, per pixel,
    /// the average of 16 static renders at the same stratified times.
    #[test]
    fn motion_blur_is_the_average_of_static_renders_at_stratified_times() {
        let (t0, t1) =
            (json!({"translate": [-0.6, 0.0, 0.0], "scale": 1.5}), json!({"translate": [0.6, 0.3, 0.0], "scale": 1.5}));
        let attrs = json!({"absorption": 1.5, "emission": [1.0, 0.5, 0.25]});
        let moving = params(
            &ConstantVolumeNode.decl(),
            json!({"transform": {"curve": [[0, t0], [1, t1]]}, "attributes": attrs}),
        );
        let samples = crate::render::transform::samples(moving.get("transform").unwrap());
        let cam = Camera::new(
            Projection::Perspective { fov_degrees: 30.0, near: 1.0, far: 100.0 },
            Curve::constant(DVec3::new(0.0, 0.0, 6.0)),
            Curve::constant(DQuat::IDENTITY),
            [6, 4],
            2,
        );
        let rp = params(&RenderNode.decl(), json!({"pixel_samples": 4}));
        let globals = Globals::default();
        let vol: Value = Arc::new(VolumeValue(Arc::new(ConstantVolume::new(&moving))));
        let ctx = ComputeCtx::for_test(
            &rp,
            vec![
                ("camera", vec![Arc::new(CameraValue { camera: cam.clone() })]),
                ("volume", vec![vol]),
                ("lights", vec![]),
                ("raymarcher", vec![]),
            ],
            &globals,
            &NullSink,
        );
        let img = pvr_engine::downcast::<Image>(&RenderNode.compute(&ctx).unwrap()).unwrap();
        let rm = crate::render::raymarcher::UniformRaymarcher::default();
        let mut rng = Rand48::new(0);
        for y in 0..4 {
            for x in 0..6 {
                let (mut l, mut a) = ([0.0f32; 3], 0.0f32);
                for ix in 0..4 {
                    for iy in 0..4 {
                        let time = ((ix + iy * 4) as f64 + rng.nextf()) / 16.0;
                        // A static volume frozen at this time (world→local as PVR interpolates it).
                        let ltw = inverse_lerp(samples[0].1, samples[1].1, time).inverse();
                        let frozen = params(
                            &ConstantVolumeNode.decl(),
                            json!({"transform": {"matrix": ltw.to_cols_array_2d()}, "attributes": attrs}),
                        );
                        let origin = cam.position_at(time);
                        let dir = (cam.raster_to_world(DVec3::new(x as f64 + 0.5, y as f64 + 0.5, 1.0), time) - origin)
                            .normalize();
                        let r = rm.integrate(
                            &RayState::primary(origin, dir, time),
                            &ConstantVolume::new(&frozen),
                            &[],
                            &mut Scratch::default(),
                        );
                        for c in 0..3 {
                            l[c] += r.luminance[c] / 16.0;
                        }
                        a += (3.0 - r.transmittance.iter().sum::<f32>()) / 3.0 / 16.0;
                    }
                }
                let px = img.pixel(x, y);
                for c in 0..3 {
                    assert!((px[c] - l[c]).abs() < 1e-6, "pixel ({x}, {y}) channel {c}: {} vs {}", px[c], l[c]);
                }
                assert!((px[3] - a).abs() < 1e-6, "alpha ({x}, {y}): {} vs {a}", px[3]);
            }
        }
        assert!(img.rgba.iter().any(|p| p[0] > 0.01), "the volume is in view");
    }
}

#[cfg(test)]
mod deep_output_tests {
    use super::*;
    use crate::render::camera::{Camera, Curve, Projection};
    use crate::render::constant_volume::{ConstantVolume, ConstantVolumeNode};
    use crate::render::volume::VolumeValue;
    use crate::testing::params;
    use glam::DQuat;
    use pvr_engine::events::NullSink;
    use pvr_engine::{Globals, NodeType};

    /// Deep transmittance starts at 1 and ends at the pixel's 1 - alpha; deep luminance ends
    /// at the pixel's luminance; an Image with deep curves survives the cache encoding.
    #[test]
    fn deep_curves_end_at_the_pixel_values_and_round_trip() {
        let vol = params(
            &ConstantVolumeNode.decl(),
            json!({"transform": {"scale": 1.5}, "attributes": {"absorption": 1.2, "emission": [1.0, 0.5, 0.25]}}),
        );
        let cam = Camera::new(
            Projection::Perspective { fov_degrees: 30.0, near: 1.0, far: 100.0 },
            Curve::constant(DVec3::new(0.0, 0.0, 6.0)),
            Curve::constant(DQuat::IDENTITY),
            [6, 4],
            1,
        );
        let rp = params(&RenderNode.decl(), json!({"deep_transmittance": true, "deep_luminance": true}));
        let globals = Globals::default();
        let volume: Value = Arc::new(VolumeValue(Arc::new(ConstantVolume::new(&vol))));
        let inputs = vec![
            ("camera", vec![Arc::new(CameraValue { camera: cam }) as Value]),
            ("volume", vec![volume]),
            ("lights", vec![]),
            ("raymarcher", vec![]),
        ];
        let ctx = ComputeCtx::for_test(&rp, inputs, &globals, &NullSink);
        let out = RenderNode.compute(&ctx).unwrap();
        let img = pvr_engine::downcast::<Image>(&out).unwrap();
        let (dt, dl) = (img.deep_t.as_ref().unwrap(), img.deep_l.as_ref().unwrap());
        let (x, y) = (3, 2);
        let px = img.pixel(x, y);
        assert!(px[3] > 0.5, "the pixel sees the volume: {px:?}");
        let (t_curve, l_curve) = (&dt.pixels[x + y * 6].samples, &dl.pixels[x + y * 6].samples);
        assert_eq!(t_curve.len(), 32);
        assert!((t_curve[0].1[0] - 1.0).abs() < 1e-6, "{:?}", t_curve[0]);
        let (t_end, l_end) = (t_curve.last().unwrap().1, l_curve.last().unwrap().1);
        assert!((1.0 - t_end[0] - px[3]).abs() < 1e-6, "{t_end:?} vs alpha {}", px[3]);
        for c in 0..3 {
            assert!((l_end[c] - px[c]).abs() < 1e-6, "{l_end:?} vs {px:?}");
        }
        let mut enc = pvr_engine::Encoder::standalone();
        assert!(img.encode(&mut enc));
        let bytes = enc.into_bytes();
        let decoded = decode_image(&mut pvr_engine::Decoder::new(&bytes, vec![])).unwrap();
        assert_eq!(decoded, *img);
    }
}
