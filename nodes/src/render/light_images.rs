//! Light images: a render kept apart per light, so that an intensity edit re-mixes
//! cached images instead of raymarching again (sub-results, `pvr_engine::sub_result`).
//!
//! Single scattering is linear in each light's intensity (PVR 12.2):
//! L = L_emission + Σ_j I_j ⊙ L_j, where L_j is the image light j gives at unit intensity.
//! One march gives them all: transmittance, early termination and holdouts do not depend
//! on the lights. `Render` caches L_emission (with alpha) and each L_j under sub-keys that
//! name the camera, the volume, the raymarcher and, for L_j, that light's unlit key
//! (everything about it and its occluder but intensity), then mixes. Editing intensities
//! finds every image cached; moving one light re-marches for that light alone.
//!
//! Deep outputs and the AdaptiveRaymarcher (whose trapezoid rule keeps the previous
//! sample's luminance) render directly, as does a render outside an engine.

use std::sync::Arc;

use pvr_engine::{downcast, ComputeCtx, Key, NodeError, Value};
use rayon::prelude::*;

use super::light::Light;
use super::raymarcher::{PerLight, PerLightFew, Raymarcher, Scratch, UniformRaymarcher, FEW_GROUPS};
use super::render_node::{Image, Shot};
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
    // Read (and decompressed) side by side.
    let cached = |k: &Key| ctx.sub_result(k).and_then(|v| downcast::<Image>(&v));
    let (mut base, mut images): (Option<Arc<Image>>, Vec<Option<Arc<Image>>>) =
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
            images[j] = Some(image);
        }
        base = Some(emission);
    }
    let images: Vec<Arc<Image>> = images.into_iter().flatten().collect();
    Ok(base.map(|b| mix(&b, &images, lights)))
}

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
fn mix(base: &Image, images: &[Arc<Image>], lights: &[Arc<Light>]) -> Image {
    const PIXELS: usize = 4096;
    let mut rgba = zeroed::<[f32; 4]>(base.rgba.len());
    rgba.par_chunks_mut(PIXELS).zip(base.rgba.par_chunks(PIXELS)).enumerate().for_each(|(chunk, (out, base))| {
        for (i, (px, b)) in (chunk * PIXELS..).zip(out.iter_mut().zip(base)) {
            *px = *b;
            for (image, light) in images.iter().zip(lights) {
                let l = image.rgba[i];
                for c in 0..3 {
                    px[c] += light.intensity[c] * l[c];
                }
            }
        }
    });
    Image { width: base.width, height: base.height, rgba, deep_t: base.deep_t.clone(), deep_l: base.deep_l.clone() }
}

#[cfg(test)]
mod tests {
    use serde_json::{json, Value as J};

    use super::*;
    use crate::testing::{eval_graph, eval_session};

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
}
