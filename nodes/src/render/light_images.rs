//! Light images: a render kept apart per light, so that an intensity edit re-mixes
//! cached images instead of raymarching again (sub-results, `pvr_engine::sub_result`).
//!
//! Single scattering is linear in each light's intensity (PVR 10.2):
//! L = L_emission + Σ_j I_j ⊙ L_j, where L_j is the image light j gives at unit intensity.
//! One march gives them all: transmittance, early termination and holdouts do not depend
//! on the lights. `Render` caches L_emission (with alpha) and each L_j under sub-keys that
//! name the camera, the volume, the raymarcher and, for L_j, that light's unlit key
//! (everything about it and its occluder but intensity), then mixes. Editing intensities
//! finds every image cached; moving one light re-marches for that light alone. Images
//! read from disk stay compressed (`PackedImage`) and are mixed a chunk at a time, so an
//! edit faults in the output's memory alone.
//!
//! Deep outputs and the AdaptiveRaymarcher (whose trapezoid rule keeps the previous
//! sample's luminance) render directly, as does a render outside an engine.

use std::sync::Arc;

use pvr_engine::codec::CHUNK;
use pvr_engine::{downcast, ComputeCtx, Decoder, Key, NodeError, Value};
use rayon::prelude::*;

use super::light::Light;
use super::lum_sink::{PerLight, PerLightFew, FEW_GROUPS};
use super::raymarcher::{Raymarcher, Scratch, UniformRaymarcher};
use super::render_node::{Image, PackedImage, Shot};
use super::volume::{Attr, RayState};
use crate::util::zeroed::zeroed;

/// The render as a mix of light images, cached or marched; `None` when this render
/// cannot be split (see the module notes).
pub(crate) fn render(ctx: &ComputeCtx, shot: &Shot, lights: &[Arc<Light>]) -> Result<Option<Image>, NodeError> {
    let Raymarcher::Uniform(rm) = &shot.raymarcher else { return Ok(None) };
    let light_keys = ctx.input_unlit_keys("lights");
    if lights.is_empty() || light_keys.len() != lights.len() {
        return Ok(None);
    }
    let shared: Vec<Key> =
        ["camera", "volume", "raymarcher"].iter().flat_map(|p| ctx.input_unlit_keys(p)).copied().collect();
    let Some(base_key) = ctx.sub_key("emission", &shared) else { return Ok(None) };
    let keys: Vec<Key> =
        light_keys.iter().filter_map(|k| ctx.sub_key("light", &[shared.as_slice(), &[*k]].concat())).collect();
    // Read side by side, their pixels left compressed for the mix.
    let size @ [w, h] = shot.camera.resolution;
    let cached = |k: &Key| ctx.sub_result_decoded(k, &decode_packed).and_then(|v| Pixels::of(&v, w, h));
    let (mut base, mut images): (Option<Pixels>, Vec<Option<Pixels>>) =
        rayon::join(|| cached(&base_key), || keys.par_iter().map(cached).collect());
    let missing: Vec<usize> = (0..lights.len()).filter(|&j| images[j].is_none()).collect();
    ctx.detail(format!("Light images: {} of {} cached", lights.len() - missing.len(), lights.len()));
    if base.is_none() || !missing.is_empty() {
        let unit: Vec<Arc<Light>> =
            missing.iter().map(|&j| Arc::new(Light { intensity: [1.0; 3], ..(*lights[j]).clone() })).collect();
        let mut marched = march(ctx, shot, rm, &unit)?.into_iter();
        let emission = Arc::new(marched.next().expect("the emission image"));
        ctx.store_sub_result(&base_key, &(emission.clone() as Value));
        for (&j, image) in missing.iter().zip(marched) {
            let image = Arc::new(image);
            ctx.store_sub_result(&keys[j], &(image.clone() as Value));
            images[j] = Some(Pixels::Decoded(image));
        }
        base = Some(Pixels::Decoded(emission));
    }
    let images: Vec<Pixels> = images.into_iter().flatten().collect();
    match base {
        Some(b) => {
            mix(&b, &images, lights, size).map(Some).map_err(|e| NodeError::msg(format!("a cached light image: {e}")))
        }
        None => Ok(None),
    }
}

fn decode_packed(dec: &mut Decoder) -> Result<Value, String> {
    Ok(Arc::new(PackedImage::decode(dec)?))
}

/// A light image's pixels: decoded (just marched, or an image in the memory tier), or
/// packed (read from disk).
enum Pixels {
    Decoded(Arc<Image>),
    Packed(Arc<PackedImage>),
}

impl Pixels {
    /// Either form of a cached value, if it is an image of `width`×`height`.
    fn of(v: &Value, width: usize, height: usize) -> Option<Pixels> {
        if let Some(i) = downcast::<Image>(v) {
            let fits = i.width == width && i.height == height && i.rgba.len() == width * height;
            return fits.then_some(Pixels::Decoded(i));
        }
        let i = downcast::<PackedImage>(v)?;
        (i.width == width && i.height == height).then_some(Pixels::Packed(i))
    }

    /// Chunk `c` (`MIX_PIXELS` pixels, the last fewer): the decoded slice, or the packed
    /// chunk decompressed into `scratch`.
    fn chunk<'a>(&'a self, c: usize, len: usize, scratch: &'a mut Vec<[f32; 4]>) -> Result<&'a [[f32; 4]], String> {
        if let Pixels::Decoded(i) = self {
            return Ok(&i.rgba[c * MIX_PIXELS..c * MIX_PIXELS + len]);
        }
        scratch.resize(len, [0.0; 4]);
        self.chunk_into(c, &mut scratch[..len])?;
        Ok(&scratch[..len])
    }

    /// Chunk `c` written into `out` (its size): copied, or decompressed straight in.
    fn chunk_into(&self, c: usize, out: &mut [[f32; 4]]) -> Result<(), String> {
        match self {
            Pixels::Decoded(i) => {
                out.copy_from_slice(&i.rgba[c * MIX_PIXELS..c * MIX_PIXELS + out.len()]);
                Ok(())
            }
            Pixels::Packed(i) => i.rgba.decompress_chunk(c, bytemuck::cast_slice_mut(out)),
        }
    }
}

/// Pixels per chunk of the mix: a compressed chunk's (whole pixels of 16 bytes).
const MIX_PIXELS: usize = CHUNK / 16;
const _: () = assert!(CHUNK.is_multiple_of(16));

/// One march with `lights` (at unit intensity): the emission image (with alpha), then
/// one image per light.
fn march(
    ctx: &ComputeCtx,
    shot: &Shot,
    rm: &UniformRaymarcher,
    lights: &[Arc<Light>],
) -> Result<Vec<Image>, NodeError> {
    let groups = lights.len() + 1;
    let [width, height] = shot.camera.resolution;
    // One light and no emission: the summed luminance is that light's, the same sums.
    let single = lights.len() == 1 && !shot.volume.has(Attr::Emission);
    // Per row: scratch, the sink's buffer, and the row's pixels (alpha, then each
    // group's luminance), written in place.
    let init = || Row {
        scratch: Scratch::default(),
        sink: vec![[0.0f32; 3]; 2 * groups],
        alpha: Vec::with_capacity(width),
        lum: Vec::with_capacity(width * groups),
    };
    let rows = shot.row_states(ctx, init, |row, rays| {
        let at = row.lum.len();
        row.lum.resize(at + groups, [0.0; 3]);
        let mut a = [0.0f32; 3];
        rays(&mut |ray: RayState| {
            let sums = &mut row.lum[at..];
            let r = if single {
                let r = rm.integrate(&ray, shot.volume, lights, &mut row.scratch);
                for c in 0..3 {
                    sums[1][c] += r.luminance[c];
                }
                r
            } else if groups <= FEW_GROUPS {
                let mut sink = PerLightFew::new(groups);
                let r = rm.integrate_into(&ray, shot.volume, lights, &mut row.scratch, &mut sink);
                add_groups(sums, sink.groups());
                r
            } else {
                let mut sink = PerLight::new(&mut row.sink);
                let r = rm.integrate_into(&ray, shot.volume, lights, &mut row.scratch, &mut sink);
                add_groups(sums, sink.groups());
                r
            };
            for c in 0..3 {
                a[c] += 1.0 - r.transmittance[c];
            }
        });
        for s in &mut row.lum[at..] {
            *s = shot.average(*s, [0.0; 3]).0;
        }
        row.alpha.push(shot.average([0.0; 3], a).1);
    })?;
    let mut images: Vec<Image> = (0..groups)
        .map(|_| Image { width, height, rgba: Vec::with_capacity(width * height), deep_t: None, deep_l: None })
        .collect();
    for row in rows {
        for (alpha, sums) in row.alpha.iter().zip(row.lum.chunks(groups)) {
            for (g, (image, s)) in images.iter_mut().zip(sums).enumerate() {
                image.rgba.push([s[0], s[1], s[2], if g == 0 { *alpha } else { 0.0 }]);
            }
        }
    }
    Ok(images)
}

/// A ray's luminance per group added to its pixel's sums.
fn add_groups(sums: &mut [[f32; 3]], groups: &[[f32; 3]]) {
    for (s, g) in sums.iter_mut().zip(groups) {
        for c in 0..3 {
            s[c] += g[c];
        }
    }
}

/// One row of a light-image march.
struct Row {
    scratch: Scratch,
    sink: Vec<[f32; 3]>,
    alpha: Vec<f32>,
    lum: Vec<[f32; 3]>,
}

/// L_emission + Σ_j I_j ⊙ L_j per pixel, in light order; alpha from the emission image.
/// A chunk at a time: the emission chunk straight into the output, each light's through
/// one scratch chunk per task, so that packed images never need memory of their own.
fn mix(base: &Pixels, images: &[Pixels], lights: &[Arc<Light>], [width, height]: [usize; 2]) -> Result<Image, String> {
    let mut rgba = zeroed::<[f32; 4]>(width * height);
    rgba.par_chunks_mut(MIX_PIXELS).enumerate().try_for_each_init(Vec::new, |scratch, (c, out)| {
        base.chunk_into(c, out)?;
        for (image, light) in images.iter().zip(lights) {
            let l = image.chunk(c, out.len(), scratch)?;
            for (px, l) in out.iter_mut().zip(l) {
                for c in 0..3 {
                    px[c] += light.intensity[c] * l[c];
                }
            }
        }
        Ok::<(), String>(())
    })?;
    Ok(Image { width, height, rgba, deep_t: None, deep_l: None })
}

#[cfg(test)]
mod tests {
    use serde_json::{json, Value as J};

    use super::*;
    use crate::testing::{eval_graph, eval_runs, eval_session};

    /// An emissive, coloured ball lit by a shadowed point light and an unshadowed spot.
    fn scene(key: J, deep: bool) -> J {
        json!({"format": "pvr-graph/1", "nodes": {
            "points": {"type": "Particles", "params": {"points": {"P": [[0, 0, 0]]}}},
            "ball": {"type": "Point", "inputs": {"geometry": "points"}, "params": {"radius": 1.0, "density": 2.0}},
            "density": {"type": "Modeler", "inputs": {"primitives": ["ball"]}, "params": {"resolution": 24}},
            "volume": {"type": "VoxelVolume", "inputs": {"buffer": "density"},
                       "params": {"attributes": {"scattering": [1, 0.5, 0.25], "emission": [0.1, 0.2, 0.3]}}},
            "key": {"type": "PointLight", "params": {"position": [3, 3, 3], "intensity": key, "falloff": true}},
            "key_shadow": {"type": "RaymarchOccluder", "inputs": {"light": "key", "volume": "volume"}},
            "fill": {"type": "SpotLight", "params": {"position": [0, 0, 6], "fov": 40.0, "intensity": [0.2, 0.4, 0.6]}},
            "camera": {"type": "PerspectiveCamera", "params": {"position": [0, 0, 6], "fov": 30.0, "resolution": [20, 14]}},
            "render": {"type": "Render", "inputs": {"camera": "camera", "volume": "volume", "lights": ["key_shadow", "fill"]},
                       "params": {"pixel_samples": 2, "deep_transmittance": deep}}}})
    }

    fn image(v: &Value) -> Arc<Image> {
        downcast::<Image>(v).unwrap()
    }

    #[test]
    fn the_mix_of_light_images_is_the_direct_render() {
        let split = image(&eval_graph(scene(json!(1.5), false), &["render"])[0]);
        // Deep output renders directly: the same sums in another order.
        let direct = image(&eval_graph(scene(json!(1.5), true), &["render"])[0]);
        let mut lit = 0;
        for (a, b) in split.rgba.iter().zip(&direct.rgba) {
            for c in 0..4 {
                assert!((a[c] - b[c]).abs() <= 1e-6 + 1e-5 * b[c].abs(), "{a:?} vs {b:?}");
            }
            lit += (b[0] > 0.05) as usize;
        }
        assert!(lit > 20, "the ball is lit in {lit} pixels");
    }

    #[test]
    fn an_intensity_edit_remixes_without_marching() {
        let graphs = [scene(json!(1.5), false), scene(json!([0.3, 2.0, 1.0]), false), scene(json!(1.5), false)];
        let session = eval_session(&graphs, "render");
        let has = |i: usize, s: &str| session[i].1.iter().any(|d| d == s);
        assert!(has(0, "Light images: 0 of 2 cached"));
        assert!(has(1, "Light images: 2 of 2 cached"), "{:?}", session[1].1);
        // The re-mix is exactly what a fresh render with that intensity gives...
        let fresh = image(&eval_graph(scene(json!([0.3, 2.0, 1.0]), false), &["render"])[0]);
        assert_eq!(*image(&session[1].0), *fresh);
        assert_ne!(*image(&session[0].0), *fresh);
        // ...and going back gives the first image again (from the node cache).
        assert_eq!(*image(&session[2].0), *image(&session[0].0));
    }

    /// Run after run over one disk cache, the light images are read packed and mixed a
    /// chunk at a time (three here, the last partial): exactly the image a fresh render
    /// with the new intensity gives.
    #[test]
    fn an_intensity_edit_from_disk_mixes_packed_images() {
        let big = |key: J| {
            let mut g = scene(key, false);
            g["nodes"]["camera"]["params"]["resolution"] = json!([120, 100]);
            g
        };
        let dir = tempfile::tempdir().unwrap();
        let runs = eval_runs(&[big(json!(1.5)), big(json!([0.3, 2.0, 1.0]))], "render", dir.path());
        assert!(runs[0].1.iter().any(|d| d == "Light images: 0 of 2 cached"), "{:?}", runs[0].1);
        assert!(runs[1].1.iter().any(|d| d == "Light images: 2 of 2 cached"), "{:?}", runs[1].1);
        let fresh = image(&eval_graph(big(json!([0.3, 2.0, 1.0])), &["render"])[0]);
        assert_eq!(*image(&runs[1].0), *fresh);
        assert!(fresh.rgba.len() > 2 * MIX_PIXELS && !fresh.rgba.len().is_multiple_of(MIX_PIXELS));
        assert!(fresh.rgba.iter().filter(|p| p[0] > 0.05).count() > 1000);
    }
}
