//! Lights (PVR 14.4–14.6) and the occluder interface (PVR 14.8). A shadowed light is a light
//! passed through an occluder node, which returns the same light with its occluder set.
//!
//! `PointLight` params: `position` (vec3, 0), `intensity` (color, 1), `falloff` (bool,
//! false). Intensity is stored ×4π as PVR's `Light::setIntensity` does, so with the
//! isotropic phase function L_sc = σs·I·T. PVR's `setFalloffEnabled` always enables
//! falloff (a bug); here `falloff` is a real switch.
//!
//! `DistantLight` (not in PVR; vdb_render's and most renderers' sun): parallel light from
//! `direction` (the unit vector toward the light), `intensity` (color, 1), no falloff.
//! Shadow rays march toward the light until they leave the volume. Transmittance maps
//! need a light position, so they refuse it; raymarch and voxel occluders shadow it.
//!
//! `SpotLight` (PVR 14.6) has a camera (`position`, `rotation` in degrees, `fov`,
//! `resolution` of its shadow maps) and a cone: `cone_width` and `cone_start` in
//! degrees (default 90 each: PVR's hemisphere). With cosθ the camera-space z of the
//! direction to the sample, the cone term is 0 below cos(width), 1 above cos(start), and
//! ((cosθ - cosW)/(cosS - cosW))⁴ between.

use std::sync::Arc;

use glam::DVec3;
use pvr_engine::{
    CheckCtx, ComputeCtx, Data, Diagnostic, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, Params, PortSpec,
    Value,
};
use serde_json::json;

use super::camera::{euler_xyz, Camera, CameraLine, Curve, Projection};
use super::phase::K_ISOTROPIC;
use super::volume::RayState;
use crate::model::modeler::fmt_g;

/// Returns the transmittance from a point toward a light.
pub trait Occluder: Send + Sync {
    fn sample(&self, ws_p: DVec3, light_pos: DVec3, ray: &RayState) -> [f32; 3];
    fn name(&self) -> &'static str;
    /// How the occluder's camera sees `ray`, found once per ray for `sample_on`; `None`:
    /// sample point by point.
    fn line(&self, _ray: &RayState) -> Option<CameraLine> {
        None
    }
    /// Whether `line` is always the line of the cone camera of the light this occluder
    /// shadows (a map rendered from the spot light's own camera): `LightRay::of` then
    /// finds one line for both.
    fn line_is_cones(&self) -> bool {
        false
    }
    /// `sample` at `ws_p` = `ray.at(t)`, through this occluder's `line` of the ray.
    fn sample_on(&self, _line: &CameraLine, _t: f64, ws_p: DVec3, light_pos: DVec3, ray: &RayState) -> [f32; 3] {
        self.sample(ws_p, light_pos, ray)
    }
    /// A line of statistics for the log (what the occluder has done so far), for those
    /// that keep counters.
    fn stats(&self) -> Option<String> {
        None
    }
}

/// A light's and its occluder's views of one ray (`Camera::line`), found once per ray.
#[derive(Clone, Copy, Debug)]
pub struct LightRay {
    cone: Option<CameraLine>,
    occluder: Option<CameraLine>,
}

impl LightRay {
    /// Once per ray, out of line: inlined, it crowds the raymarcher's step loop.
    #[inline(never)]
    pub fn of(light: &Light, ray: &RayState) -> Self {
        let cone = light.cone.as_ref().and_then(|c| c.camera.line(ray));
        let same = light.cone.is_some() && light.occluder.line_is_cones();
        LightRay { cone, occluder: if same { cone } else { light.occluder.line(ray) } }
    }

    /// Binds nothing: the light samples point by point.
    pub fn is_none(&self) -> bool {
        self.cone.is_none() && self.occluder.is_none()
    }
}

/// No shadows (PVR `NullOccluder`).
pub struct NullOccluder;

impl Occluder for NullOccluder {
    fn sample(&self, _: DVec3, _: DVec3, _: &RayState) -> [f32; 3] {
        [1.0; 3]
    }
    fn name(&self) -> &'static str {
        "NullOccluder"
    }
}

/// A spot light's cone and the camera that orients it (and renders its shadow maps).
#[derive(Clone)]
pub struct Cone {
    pub camera: Camera,
    pub cos_width: f32,
    pub cos_start: f32,
    /// `term_certain`'s bounds, found once: the squared cosines moved out, and whether
    /// each test applies (NaN for a test that does not, which every compare fails).
    w_lo2: f64,
    s_hi2: f64,
}

impl Cone {
    /// The cone of `camera` between the cosines of its width and of its start angle.
    pub fn new(camera: Camera, cos_width: f32, cos_start: f32) -> Cone {
        let (w, s) = (cos_width as f64, cos_start as f64);
        let (w_lo, s_hi) = (w * (1.0 - 1e-6), s * (1.0 + 1e-6));
        let w_lo2 = if w > 0.0 { w_lo * w_lo } else { f64::NAN };
        let s_hi2 = if s >= w && s > 0.0 { s_hi * s_hi } else { f64::NAN };
        Cone { camera, cos_width, cos_start, w_lo2, s_hi2 }
    }

    #[inline]
    fn term(&self, ws_p: DVec3, time: f64) -> f32 {
        self.term_cs(self.camera.world_to_camera(ws_p, time))
    }

    /// The cone term at camera-space point `cs`.
    #[inline]
    fn term_cs(&self, cs: DVec3) -> f32 {
        self.term_certain(cs).unwrap_or_else(|| self.term_exact(cs))
    }

    /// `term_cs` from the cosine itself (PVR's computation).
    #[inline]
    fn term_exact(&self, cs: DVec3) -> f32 {
        // normalize_or_zero's z alone: the same reciprocal, the same product.
        let rcp = cs.length_recip();
        let c = if rcp.is_finite() && rcp > 0.0 { (cs.z * rcp) as f32 } else { 0.0 };
        if c < self.cos_width {
            0.0
        } else if c > self.cos_start {
            1.0
        } else {
            ((c - self.cos_width) / (self.cos_start - self.cos_width)).powi(4)
        }
    }

    /// `term_cs` where the point lies certainly outside the cone (0) or inside its start
    /// angle (1), found from squares without the square root and division: the cosine
    /// z/|cs| is compared with the cone's cosines moved out by 1e-6 of themselves, far
    /// beyond the few ulps either computation rounds by, so no answer differs. `None`
    /// near the edges, for negative cosines (cones wider than 90°), for a start wider
    /// than the width (whose test for 0 comes first), and for NaN or overflowing points.
    #[inline(always)]
    fn term_certain(&self, cs: DVec3) -> Option<f32> {
        let (z, l2) = (cs.z, cs.length_squared());
        // `w > 0 && (..)` and `s ≥ w && s > 0 && ..`, their first terms folded into the
        // bounds: a NaN bound fails the NaN test and the product's compare alike.
        let w_lo2 = self.w_lo2;
        if !w_lo2.is_nan() && (z <= 0.0 || z * z < l2 * w_lo2) {
            Some(0.0)
        } else if z > 0.0 && z * z > l2 * self.s_hi2 {
            Some(1.0)
        } else {
            None
        }
    }
}

#[derive(Clone)]
pub struct Light {
    pub kind: &'static str,
    pub position: DVec3,
    /// Spot lights only.
    pub cone: Option<Cone>,
    /// Stored intensity: the user's colour ×4π (`c / k_isotropic`).
    pub intensity: [f32; 3],
    pub falloff: bool,
    /// Distant lights: the unit vector toward the light (`position` is unused).
    pub direction: Option<DVec3>,
    pub occluder: Arc<dyn Occluder>,
}

/// How far a distant light's stand-in position is from the point it lights: beyond any
/// volume, and small enough that `p + d·FAR - p` keeps the direction to 1e-16.
const DISTANT: f64 = 1e9;

impl Light {
    /// Unshadowed radiance arriving at `ws_p` at shutter time `time` (PVR `LightSample`).
    #[inline]
    pub fn sample(&self, ws_p: DVec3, time: f64) -> [f32; 3] {
        let cone = self.cone.as_ref().map_or(1.0, |c| c.term(ws_p, time));
        self.sample_with_cone(cone, ws_p)
    }

    /// `sample` and the occluder's transmittance at `ws_p` = `ray.at(t)`, through the
    /// ray's `LightRay` where there is one. Outside the cone the light adds nothing and
    /// the occluder is not asked. Inlined into the raymarcher's light loop: as a call,
    /// its arguments, saved registers and the two colours returned through memory took
    /// 29 of its 70 instructions a sample.
    #[inline(always)]
    pub fn sample_and_occlusion(
        &self,
        lr: Option<&LightRay>,
        t: f64,
        ws_p: DVec3,
        light_p: DVec3,
        ray: &RayState,
    ) -> ([f32; 3], [f32; 3]) {
        let cone = match (&self.cone, lr.and_then(|l| l.cone.as_ref())) {
            (None, _) => 1.0,
            (Some(c), Some(line)) => c.term_cs(line.cs_at(t)),
            (Some(c), None) => c.term(ws_p, ray.time),
        };
        let ls = self.sample_with_cone(cone, ws_p);
        if ls == [0.0; 3] {
            return (ls, [1.0; 3]);
        }
        let tr = match lr.and_then(|l| l.occluder.as_ref()) {
            Some(line) => self.occluder.sample_on(line, t, ws_p, light_p, ray),
            None => self.occluder.sample(ws_p, light_p, ray),
        };
        (ls, tr)
    }

    #[inline]
    fn sample_with_cone(&self, cone: f32, ws_p: DVec3) -> [f32; 3] {
        if cone == 0.0 {
            return [0.0; 3];
        }
        let f = cone
            * if self.falloff && self.direction.is_none() {
                let d2 = (ws_p - self.position).length_squared();
                if d2 < 1.0 {
                    (1.0 / d2).powf(0.25) as f32
                } else {
                    (1.0 / d2) as f32
                }
            } else {
                1.0
            };
        [self.intensity[0] * f, self.intensity[1] * f, self.intensity[2] * f]
    }

    /// Where shadow rays from `ws_p` end: the light, or far along a distant light's direction.
    #[inline]
    pub fn position_for(&self, ws_p: DVec3) -> DVec3 {
        match self.direction {
            Some(d) => ws_p + d * DISTANT,
            None => self.position,
        }
    }

    pub fn with_occluder(&self, occluder: Arc<dyn Occluder>) -> Light {
        Light { occluder, ..self.clone() }
    }

    pub fn info(&self) -> Vec<String> {
        let c = self.intensity.map(|x| (x * K_ISOTROPIC) as f64);
        vec![format!("i ({} {} {})", fmt_g(c[0]), fmt_g(c[1]), fmt_g(c[2])), format!("o {}", self.occluder.name())]
    }
}

pub struct LightValue(pub Arc<Light>);

impl Data for LightValue {
    fn summary(&self) -> String {
        if let Some(d) = self.0.direction {
            let at = crate::model::modeler::fmt_v3(d);
            return format!("{} from {at}, occluder {}", self.0.kind, self.0.occluder.name());
        }
        format!(
            "{} at {}, occluder {}",
            self.0.kind,
            crate::model::modeler::fmt_v3(self.0.position),
            self.0.occluder.name()
        )
    }
    fn size_bytes(&self) -> usize {
        128
    }
}

pub fn light_value(l: Light) -> Value {
    Arc::new(LightValue(Arc::new(l)))
}

pub struct PointLightNode;

impl NodeType for PointLightNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "PointLight",
            doc: "An omnidirectional light at a point (PVR 14.5). Unshadowed until passed through an occluder.",
            version: 1,
            inputs: vec![],
            output: "Light",
            params: [
                vec![ParamSpec::new("position", ParamKind::Vec3, json!([0.0, 0.0, 0.0]), "world-space position")],
                emission_params(),
            ]
            .concat(),
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let p = ctx.params;
        let c = p.vec3("intensity");
        Ok(light_value(Light {
            kind: "PointLight",
            position: DVec3::from_array(p.vec3("position")),
            cone: None,
            intensity: stored_intensity(c),
            falloff: p.bool("falloff"),
            direction: None,
            occluder: Arc::new(NullOccluder),
        }))
    }
}

pub struct SpotLightNode;

impl NodeType for SpotLightNode {
    fn decl(&self) -> NodeDecl {
        let deg = ParamKind::Float { min: 0.0, max: 180.0 };
        NodeDecl {
            type_name: "SpotLight",
            doc: "A light with a cone, oriented by its own camera, which also renders its shadow maps (PVR 14.6).",
            version: 1,
            inputs: vec![],
            output: "Light",
            params: [
                vec![
                    ParamSpec::new("position", ParamKind::Vec3, json!([0.0, 0.0, 0.0]), "world-space position"),
                    ParamSpec::new(
                        "rotation",
                        ParamKind::Vec3,
                        json!([0.0, 0.0, 0.0]),
                        "Euler XYZ rotation, degrees; unrotated it points down -Z",
                    ),
                    ParamSpec::new(
                        "fov",
                        ParamKind::Float { min: 1e-3, max: 179.999 },
                        json!(45.0),
                        "vertical field of view of its camera, degrees",
                    ),
                    ParamSpec::new(
                        "resolution",
                        ParamKind::Int2 { min: 1, max: 1 << 15 },
                        json!([512, 512]),
                        "shadow map size",
                    ),
                    ParamSpec::new(
                        "cone_width",
                        deg.clone(),
                        json!(90.0),
                        "angle where the light reaches zero, degrees",
                    ),
                    ParamSpec::new("cone_start", deg, json!(90.0), "angle where the falloff starts, degrees"),
                ],
                emission_params(),
            ]
            .concat(),
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let p = ctx.params;
        let r = p.int2("resolution");
        let position = DVec3::from_array(p.vec3("position"));
        let rotation = euler_xyz(DVec3::from_array(p.vec3("rotation")) * (std::f64::consts::PI / 180.0));
        let camera = Camera::new(
            Projection::Perspective { fov_degrees: p.f64("fov"), near: 1.0, far: 100.0 },
            Curve::constant(position),
            Curve::constant(rotation),
            [r[0] as usize, r[1] as usize],
            2,
        );
        let c = p.vec3("intensity");
        let cos = |deg: f64| deg.to_radians().cos() as f32;
        Ok(light_value(Light {
            kind: "SpotLight",
            position,
            cone: Some(Cone::new(camera, cos(p.f64("cone_width")), cos(p.f64("cone_start")))),
            intensity: stored_intensity(c),
            falloff: p.bool("falloff"),
            direction: None,
            occluder: Arc::new(NullOccluder),
        }))
    }
}

pub struct DistantLightNode;

impl NodeType for DistantLightNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "DistantLight",
            doc: "Parallel light from a direction (a sun; vdb_render's light). Shadow it with a RaymarchOccluder or VoxelOccluder.",
            version: 1,
            inputs: vec![],
            output: "Light",
            params: vec![
                ParamSpec::new("direction", ParamKind::Vec3, json!([0.0, 0.0, 1.0]), "direction toward the light (normalized)"),
                emission_params().remove(0),
            ],
            disk_cache: false,
            sink: false,
            globals: &[],
        }
    }

    fn check(&self, p: &Params, ctx: &CheckCtx) -> Vec<Diagnostic> {
        let d = DVec3::from_array(p.vec3("direction"));
        if d.length() > 1e-12 {
            return vec![];
        }
        vec![ctx.error("direction", "direction must not be zero")]
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let p = ctx.params;
        Ok(light_value(Light {
            kind: "DistantLight",
            position: DVec3::ZERO,
            cone: None,
            intensity: stored_intensity(p.vec3("intensity")),
            falloff: false,
            direction: Some(DVec3::from_array(p.vec3("direction")).normalize()),
            occluder: Arc::new(NullOccluder),
        }))
    }
}

/// The `intensity` and `falloff` params every light has.
fn emission_params() -> Vec<ParamSpec> {
    vec![
        ParamSpec::new(
            "intensity",
            ParamKind::Color,
            json!([1.0, 1.0, 1.0]),
            "intensity (stored ×4π, PVR's convention); lighting-only: renders re-mix per-light images when it changes",
        )
        .lighting(),
        ParamSpec::new("falloff", ParamKind::Bool, json!(false), "inverse-square falloff (soft inside distance 1)"),
    ]
}

/// A user intensity as PVR stores it (divided by the isotropic phase constant).
fn stored_intensity(c: [f64; 3]) -> [f32; 3] {
    [c[0] as f32 / K_ISOTROPIC, c[1] as f32 / K_ISOTROPIC, c[2] as f32 / K_ISOTROPIC]
}

/// Reads the `light` input of an occluder node.
pub fn input_light(ctx: &ComputeCtx) -> Result<Arc<Light>, NodeError> {
    Ok(ctx.input::<LightValue>("light")?.0.clone())
}

pub fn light_port() -> PortSpec {
    PortSpec::one("light", "Light", "the light to shadow")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn light(falloff: bool) -> Light {
        Light {
            kind: "PointLight",
            position: DVec3::ZERO,
            cone: None,
            intensity: [2.0; 3],
            falloff,
            direction: None,
            occluder: Arc::new(NullOccluder),
        }
    }

    /// A spot light at the origin looking down −z: full to 20°, nothing past 40°.
    fn spot() -> Light {
        let camera = Camera::new(
            Projection::Perspective { fov_degrees: 45.0, near: 1.0, far: 100.0 },
            Curve::constant(DVec3::ZERO),
            Curve::constant(glam::DQuat::IDENTITY),
            [16, 16],
            2,
        );
        let cos = |d: f64| d.to_radians().cos() as f32;
        Light { kind: "SpotLight", cone: Some(Cone::new(camera, cos(40.0), cos(20.0))), ..light(false) }
    }

    /// Transmittance 0.5, counting its lookups.
    struct Half(std::sync::atomic::AtomicUsize);

    impl Occluder for Half {
        fn sample(&self, _: DVec3, _: DVec3, _: &RayState) -> [f32; 3] {
            self.0.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            [0.5; 3]
        }
        fn name(&self) -> &'static str {
            "Half"
        }
    }

    /// An occluder seeing through its light's cone camera, with a line of its own that
    /// is the cone camera's line (as a spot light's own map's is), or none at all.
    struct ConeSeen {
        camera: Camera,
        shares: bool,
    }

    impl Occluder for ConeSeen {
        fn sample(&self, _: DVec3, _: DVec3, _: &RayState) -> [f32; 3] {
            [1.0; 3]
        }
        fn name(&self) -> &'static str {
            "ConeSeen"
        }
        fn line_is_cones(&self) -> bool {
            self.shares
        }
        fn line(&self, ray: &RayState) -> Option<CameraLine> {
            assert!(!self.shares, "a shared line is the cone's, not found again");
            self.camera.line(ray)
        }
    }

    /// A ray's occluder line is the cone's, the same bits as the occluder's own, where the
    /// occluder says they are one; its own where not; none without a cone.
    #[test]
    fn an_occluder_seeing_through_the_cone_shares_its_line() {
        let ray = RayState::primary(DVec3::new(-8.0, 0.3, -5.0), DVec3::new(1.0, 0.1, 0.2).normalize(), 0.0);
        let camera = spot().cone.unwrap().camera;
        let bits = |l: Option<CameraLine>| format!("{l:?}");
        let own = bits(camera.line(&ray));
        for shares in [true, false] {
            let l = Light { occluder: Arc::new(ConeSeen { camera: camera.clone(), shares }), ..spot() };
            let lr = LightRay::of(&l, &ray);
            assert_eq!((bits(lr.cone), bits(lr.occluder)), (own.clone(), own.clone()), "shares {shares}");
        }
        // A point light has no cone: its occluder finds its own line.
        let l = Light { occluder: Arc::new(ConeSeen { camera: camera.clone(), shares: false }), ..light(false) };
        let lr = LightRay::of(&l, &ray);
        assert_eq!((bits(lr.cone), bits(lr.occluder)), (bits(None), own));
    }

    #[test]
    fn a_ray_bound_spot_light_agrees_and_skips_its_occluder_outside_the_cone() {
        let half = Arc::new(Half(Default::default()));
        let l = Light { occluder: half.clone(), ..spot() };
        // Across the cone at depth 5: x from -8 to 8.
        let ray = RayState::primary(DVec3::new(-8.0, 0.0, -5.0), DVec3::X, 0.0);
        let lr = LightRay::of(&l, &ray);
        assert!(lr.cone.is_some());
        let (mut lit, mut dark) = (0, 0);
        for i in 0..=32 {
            let t = i as f64 * 0.5;
            let ws_p = ray.at(t);
            let (ls, tr) = l.sample_and_occlusion(Some(&lr), t, ws_p, l.position, &ray);
            let want = l.sample(ws_p, 0.0);
            for c in 0..3 {
                assert!((ls[c] - want[c]).abs() <= 1e-6 * want[c].max(1.0), "t {t}: {ls:?} vs {want:?}");
            }
            assert_eq!(l.sample_and_occlusion(None, t, ws_p, l.position, &ray).0, want);
            if want == [0.0; 3] {
                dark += 1;
                assert_eq!(tr, [1.0; 3]);
            } else {
                lit += 1;
                assert_eq!(tr, [0.5; 3]);
            }
        }
        assert!(lit > 5 && dark > 5, "{lit} lit, {dark} dark");
        // Asked only where the light shines (twice: bound and unbound).
        assert_eq!(half.0.load(std::sync::atomic::Ordering::Relaxed), 2 * lit);
    }

    /// The cone's shortcut from squares answers as the cosine does, bit for bit, on
    /// points at every angle and scale, at the edges' angles and an ulp off them, and at
    /// zero, NaN and infinite points; and it answers most points.
    #[test]
    fn the_cone_term_from_squares_is_the_cosines() {
        let mut rng = crate::util::rand::Rand48::new(21);
        let (mut asked, mut certain) = (0, 0);
        for (width, start) in [(40.0, 20.0), (90.0, 90.0), (10.0, 5.0), (120.0, 60.0), (30.0, 50.0), (89.9, 0.0)] {
            let cone = Cone::new(spot().cone.unwrap().camera, cos_f32(width), cos_f32(start));
            let edges = [width, start].map(|d: f64| d.to_radians());
            let check = |cs: DVec3| {
                let (got, want) = (cone.term_cs(cs), cone.term_exact(cs));
                assert_eq!(got.to_bits(), want.to_bits(), "cone {width}/{start} at {cs}");
                cone.term_certain(cs).is_some() as usize
            };
            for i in 0..20_000 {
                let a = match i % 4 {
                    0 | 1 => rng.nextf() * std::f64::consts::PI,
                    // At an edge, within a few ulps of its cosine.
                    _ => edges[i % 2] * (1.0 + (rng.nextf() - 0.5) * 1e-6),
                };
                let r = 10f64.powf(rng.nextf_range(-300.0, 300.0));
                let phi = rng.nextf() * std::f64::consts::TAU;
                let cs = DVec3::new(a.sin() * phi.cos(), a.sin() * phi.sin(), a.cos()) * r;
                let answered = check(cs);
                if i % 4 < 2 {
                    asked += 1;
                    certain += answered;
                }
                // The cosine's own edge: z/|cs| rounded to exactly the cone's cosine.
                let c = [cone.cos_width, cone.cos_start][i % 2] as f64;
                check(DVec3::new((1.0 - c * c).sqrt(), 0.0, c) * r);
            }
            for cs in [DVec3::ZERO, DVec3::NAN, DVec3::new(0.0, 0.0, f64::INFINITY), DVec3::new(1.0, f64::NAN, -1.0)] {
                check(cs);
            }
        }
        // Of the points at random angles, all but those in a penumbra or past a cone
        // wider than 90° (60% here; all but the edges in the reference scenes' 90° cones).
        assert!(certain * 10 > asked * 5, "{certain} of {asked} answered from squares");
    }

    fn cos_f32(deg: f64) -> f32 {
        deg.to_radians().cos() as f32
    }

    #[test]
    fn falloff_is_a_real_switch() {
        assert_eq!(light(false).sample(DVec3::new(4.0, 0.0, 0.0), 0.0), [2.0; 3]);
        assert_eq!(light(true).sample(DVec3::new(4.0, 0.0, 0.0), 0.0), [2.0 / 16.0; 3]);
    }

    #[test]
    fn spot_light_is_zero_outside_its_cone_and_full_inside_its_start_angle() {
        let l = spot();
        let cos = |d: f64| d.to_radians().cos() as f32;
        let at = |deg: f64| {
            let a = deg.to_radians();
            l.sample(DVec3::new(a.sin(), 0.0, -a.cos()) * 5.0, 0.0)[0]
        };
        assert_eq!(at(0.0), 2.0);
        assert_eq!(at(19.0), 2.0, "full inside the start angle");
        assert_eq!(at(41.0), 0.0, "zero outside the cone");
        assert_eq!(at(120.0), 0.0, "zero behind");
        let mid = at(30.0);
        let expect = 2.0 * ((cos(30.0) - cos(40.0)) / (cos(20.0) - cos(40.0))).powi(4);
        assert!((mid - expect).abs() < 1e-5 && mid > 0.0 && mid < 2.0);
    }

    #[test]
    fn intensity_is_stored_times_four_pi_and_printed_back() {
        let s = 1.5f32 / K_ISOTROPIC;
        assert!((s - 1.5 * 4.0 * std::f32::consts::PI).abs() < 1e-4);
        let l = Light { intensity: [s; 3], ..light(false) };
        assert_eq!(l.info()[0], "i (1.5 1.5 1.5)");
    }
}

#[cfg(test)]
mod distant_tests {
    use super::*;
    use crate::testing::eval_graph;
    use serde_json::json;

    /// A distant light through a slab of constant σ = 0.5, 2 thick, along its direction:
    /// Beer's law, e^-1, wherever the point is, and the same intensity everywhere.
    #[test]
    fn distant_light_is_parallel_and_shadows_by_beers_law() {
        let g = json!({"format": "pvr-graph/1", "nodes": {
            "slab": {"type": "ConstantVolume", "params": {"transform": {"translate": [0, 0, 1], "scale": [10, 10, 2]}, "attributes": {"scattering": 0.5}}},
            "sun": {"type": "DistantLight", "params": {"direction": [0, 0, 2], "intensity": 3}},
            "shadow": {"type": "RaymarchOccluder", "inputs": {"light": "sun", "volume": "slab"}}}});
        let v = eval_graph(g, &["shadow"]);
        let sun = pvr_engine::downcast::<LightValue>(&v[0]).unwrap().0.clone();
        assert_eq!(sun.direction, Some(DVec3::Z));
        let ray = RayState::primary(DVec3::ZERO, DVec3::Z, 0.0);
        for p in [DVec3::new(0.0, 0.0, -1.0), DVec3::new(3.0, -2.0, -1.0), DVec3::new(0.0, 0.0, -0.5)] {
            let l = sun.sample(p, 0.0);
            assert!((l[0] * K_ISOTROPIC - 3.0).abs() < 1e-5, "{l:?}");
            let t = sun.occluder.sample(p, sun.position_for(p), &ray)[0];
            assert!((t - (-1.0f32).exp()).abs() < 2e-3, "T = {t} at {p}");
        }
        let above = DVec3::new(0.0, 0.0, 3.0);
        assert_eq!(sun.occluder.sample(above, sun.position_for(above), &ray)[0], 1.0);
    }
}
