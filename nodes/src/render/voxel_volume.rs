//! `VoxelVolume` (PVR 12.3): a voxel buffer as a renderable volume.
//!
//! | param | type | default | meaning |
//! |---|---|---|---|
//! | `attributes` | {name: color} | `{"scattering": 1}` | each attribute reads the buffer scaled by this colour (`scattering`, `absorption`, `emission`, `holdout`, `density`) |
//! | `interpolation` | none\|linear\|cubic\|monotonic_cubic\|gaussian\|mitchell | linear | voxel interpolation (PVR's kernels) |
//! | `empty_space_optimization` | bool | true | skip empty blocks of sparse buffers (dense buffers have none, so it is reported disabled) |
//! | `phase` | object | `{"type": "Isotropic"}` | phase function |
//!
//! Sampling reads 0 outside the continuous data window [0, res − 1] (PVR's last
//! half-voxel cut-off). Intervals: the local unit box, one voxel per step.

use std::sync::{Arc, OnceLock};

use glam::DVec3;
use pvr_engine::{
    ComputeCtx, Data, Decoder, Encoder, NodeDecl, NodeError, NodeType, ParamKind, ParamSpec, Params, PortSpec, Value,
};
use serde_json::{json, Map, Value as J};

use super::phase::{phase_param, Phase};
use super::volume::{
    attribute_info, physical_attrs, wanted_attrs, Attr, Interval, RaySampler, RayState, Volume, VolumeValue,
};
use super::voxel_intersect::{self, FrustumPlanes};
use super::voxel_ray::{physical_at, VoxelRay};
use crate::field::interp::{in_bounds, Interpolation};
use crate::field::occupancy::Occupancy;
use crate::field::VoxelBuffer;
use crate::util::bbox::BBox;

pub struct VoxelVolumeNode;

pub fn validate_attributes(v: &J) -> Result<J, Vec<(String, String)>> {
    let Some(obj) = v.as_object() else {
        return Err(vec![(String::new(), "expected {attribute: scale colour}".into())]);
    };
    let mut out = Map::new();
    let mut errs = Vec::new();
    for (name, scale) in obj {
        if Attr::from_name(name).is_none() {
            let names = Attr::ALL.map(Attr::name);
            let hint = pvr_engine::param::suggest(name, names.iter().copied())
                .map(|s| format!(" (did you mean '{s}'?)"))
                .unwrap_or_default();
            errs.push((
                format!(".{name}"),
                format!("unknown attribute '{name}'{hint}; volumes have {}", names.join(", ")),
            ));
            continue;
        }
        match pvr_engine::param::normalize(&ParamKind::Color, scale) {
            Ok(c) => {
                out.insert(name.clone(), c);
            }
            Err(e) => errs.extend(e.into_iter().map(|(p, m)| (format!(".{name}{p}"), m))),
        }
    }
    if errs.is_empty() {
        Ok(J::Object(out))
    } else {
        Err(errs)
    }
}

pub struct VoxelVolume {
    buffer: Arc<VoxelBuffer>,
    attrs: Vec<(Attr, [f32; 3])>,
    /// Absorption, emission and scattering scales, looked up once for `sample_physical`.
    physical: [Option<[f32; 3]>; 3],
    interp: Interpolation,
    /// Empty-space optimisation: on when asked for and the buffer is sparse.
    eso: bool,
    /// Clear tiles, for stepping over empty space inside intervals.
    occupancy: OnceLock<Occupancy>,
    /// A frustum buffer's planes, made once.
    frustum: Option<FrustumPlanes>,
    phase: Phase,
    params: Map<String, J>,
}

/// The `attributes` param as (attribute, value) pairs; zero values are dropped (PVR).
pub fn parse_attributes(p: &Params) -> Vec<(Attr, [f32; 3])> {
    let mut attrs = Vec::new();
    if let Some(J::Object(m)) = p.get("attributes") {
        for (name, c) in m {
            if let Some(a) = Attr::from_name(name) {
                let c = pvr_engine::param::json_vec3(c);
                let c = [c[0] as f32, c[1] as f32, c[2] as f32];
                if c != [0.0; 3] {
                    attrs.push((a, c));
                }
            }
        }
    }
    attrs
}

impl VoxelVolume {
    pub fn new(buffer: Arc<VoxelBuffer>, p: &Params) -> VoxelVolume {
        let attrs = parse_attributes(p);
        let interp = Interpolation::from_name(p.str("interpolation"));
        let phase = p.get("phase").map(Phase::from_json).unwrap_or(Phase::Isotropic);
        let eso = p.bool("empty_space_optimization") && buffer.is_sparse();
        let physical = physical_attrs(&attrs);
        let occupancy = OnceLock::new();
        let frustum = FrustumPlanes::of(&buffer.mapping);
        VoxelVolume { buffer, attrs, physical, interp, eso, occupancy, frustum, phase, params: p.values.clone() }
    }

    fn scale(&self, attr: Attr) -> Option<[f32; 3]> {
        self.attrs.iter().find(|(a, _)| *a == attr).map(|(_, c)| *c)
    }
}

impl Volume for VoxelVolume {
    fn type_name(&self) -> &'static str {
        "VoxelVolume"
    }

    #[inline]
    fn sample(&self, attr: Attr, ws_p: DVec3, time: f64) -> [f32; 3] {
        let Some(s) = self.scale(attr) else {
            return [0.0; 3];
        };
        let vs = self.buffer.mapping.world_to_voxel_at(ws_p, time);
        if !in_bounds(&self.buffer, vs) {
            return [0.0; 3];
        }
        let v = self.interp.sample(&self.buffer, vs);
        [s[0] * v[0], s[1] * v[1], s[2] * v[2]]
    }

    /// One buffer lookup scaled per attribute (the same products `sample` makes).
    #[inline]
    fn sample_physical(&self, ws_p: DVec3, time: f64, absorption: bool, emission: bool) -> [[f32; 3]; 3] {
        let wanted = wanted_attrs(&self.physical, absorption, emission);
        if wanted.iter().all(Option::is_none) {
            return [[0.0; 3]; 3];
        }
        let vs = self.buffer.mapping.world_to_voxel_at(ws_p, time);
        let scales = wanted.map(Option::unwrap_or_default);
        physical_at(&self.buffer, self.interp, vs, &scales, wanted.map(|s| s.is_some()))
    }

    fn bind_ray(&self, ray: &RayState, absorption: bool, emission: bool) -> Option<RaySampler<'_>> {
        Some(RaySampler::Voxels(VoxelRay::new(&self.buffer, self.interp, &self.physical, ray, absorption, emission)))
    }

    fn has(&self, attr: Attr) -> bool {
        self.scale(attr).is_some()
    }

    /// The buffer moves only where its frustum's camera does.
    fn still(&self) -> bool {
        !self.buffer.mapping.moves()
    }

    fn intersect(&self, ray: &RayState, out: &mut Vec<Interval>) {
        let Some(iv) = voxel_intersect::intersect(&self.buffer, ray, self.frustum.as_ref()) else { return };
        match (self.eso, self.buffer.blocks()) {
            (true, Some(blocks)) if self.buffer.mapping.is_frustum() => {
                if !voxel_intersect::optimize_frustum(&self.buffer, blocks, ray, iv, out) {
                    out.push(iv);
                }
            }
            (true, Some(blocks)) => voxel_intersect::optimize_uniform(&self.buffer, blocks, ray, iv, out),
            _ => out.push(iv),
        }
    }

    /// Exactly zero in the buffer's clear tiles (the map is built on first use). Runs of
    /// touching intervals are walked once; runs too short to skip much are not walked,
    /// nor are a sparse uniform buffer's (its optimiser already leaves out empty blocks
    /// for every ray, and the walk would cost more than it finds).
    fn empty_ranges(&self, ray: &RayState, intervals: &[Interval], out: &mut Vec<(f64, f64)>) {
        const MIN_STEPS: f64 = 12.0;
        if self.eso && !self.buffer.mapping.is_frustum() {
            return;
        }
        let mut i = 0;
        while i < intervals.len() {
            let (t0, mut t1, mut steps) = (intervals[i].t0, intervals[i].t1, 0.0);
            while i < intervals.len() && intervals[i].t0 <= t1 {
                t1 = t1.max(intervals[i].t1);
                steps += (intervals[i].t1 - intervals[i].t0) / intervals[i].step;
                i += 1;
            }
            if steps >= MIN_STEPS {
                let occupancy = self.occupancy.get_or_init(|| Occupancy::of(&self.buffer));
                voxel_intersect::empty_ranges(&self.buffer, occupancy, ray, t0, t1, out);
            }
        }
    }

    fn ws_bounds(&self) -> BBox {
        self.buffer.mapping.ws_bounds()
    }

    fn phase(&self) -> &Phase {
        &self.phase
    }

    fn info(&self) -> Vec<String> {
        let mut lines = attribute_info(&self.attrs);
        lines.push(match (self.eso, self.buffer.mapping.is_frustum()) {
            (true, false) => "i Empty space optimization: SparseUniformOptimizer".into(),
            (true, true) => "i Empty space optimization: SparseFrustumOptimizer".into(),
            _ => "i Empty space optimization disabled".into(),
        });
        lines.push(format!("p {}", self.phase.name()));
        lines
    }
}

impl NodeType for VoxelVolumeNode {
    fn decl(&self) -> NodeDecl {
        NodeDecl {
            type_name: "VoxelVolume",
            doc: "A voxel buffer rendered as a volume, each attribute a scaled read of the buffer (PVR 12.3).",
            version: 1,
            inputs: vec![PortSpec::one("buffer", "VoxelBuffer", "the voxel data")],
            output: "Volume",
            params: vec![
                ParamSpec::new(
                    "attributes",
                    ParamKind::Json { validator: validate_attributes, schema: "{attribute: colour}" },
                    json!({"scattering": [1.0, 1.0, 1.0]}),
                    "attribute scales",
                ),
                ParamSpec::new(
                    "interpolation",
                    ParamKind::Enum(Interpolation::NAMES),
                    json!("linear"),
                    "voxel interpolation",
                ),
                ParamSpec::new(
                    "empty_space_optimization",
                    ParamKind::Bool,
                    json!(true),
                    "skip empty blocks of sparse buffers",
                ),
                phase_param(),
            ],
            disk_cache: true,
            sink: false,
            globals: &[],
        }
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        let buffer: Arc<VoxelBuffer> = ctx.input("buffer")?;
        Ok(volume_value(VoxelVolume::new(buffer, ctx.params)))
    }

    fn decode(&self, dec: &mut Decoder) -> Result<Value, String> {
        let buffer =
            pvr_engine::downcast::<VoxelBuffer>(&dec.get_ref()?).ok_or("referenced value is not a voxel buffer")?;
        let params: Map<String, J> = serde_json::from_str(&dec.string()?).map_err(|e| e.to_string())?;
        Ok(volume_value(VoxelVolume::new(buffer, &Params::new(params, ".".into()))))
    }
}

fn volume_value(v: VoxelVolume) -> Value {
    Arc::new(VolumeEntry { volume: Arc::new(v) })
}

/// What the `Volume` port carries for a voxel volume: usable as a generic volume and
/// encodable by reference to its buffer.
pub struct VolumeEntry {
    pub volume: Arc<VoxelVolume>,
}

impl Data for VolumeEntry {
    fn summary(&self) -> String {
        let r = self.volume.buffer.res();
        format!("VoxelVolume over {}x{}x{}", r[0], r[1], r[2])
    }
    fn size_bytes(&self) -> usize {
        256
    }
    fn encode(&self, enc: &mut Encoder) -> bool {
        let buffer: Value = self.volume.buffer.clone();
        enc.put_ref(&buffer);
        enc.string(&J::Object(self.volume.params.clone()).to_string());
        true
    }
}

/// Any value on a `Volume` port, as a volume.
pub fn as_volume(v: &Value) -> Option<Arc<dyn Volume>> {
    if let Some(e) = pvr_engine::downcast::<VolumeEntry>(v) {
        return Some(e.volume.clone());
    }
    pvr_engine::downcast::<VolumeValue>(v).map(|e| e.0.clone())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Mapping;

    fn unit_volume(value: f32) -> VoxelVolume {
        let m = Mapping::from_bounds(&BBox { min: DVec3::ZERO, max: DVec3::ONE }, [4, 4, 4]);
        let mut b = VoxelBuffer::dense(m);
        crate::field::buffer::fill(&mut b, |_| [value; 3]);
        let mut p = Map::new();
        p.insert("attributes".into(), json!({"scattering": [4.0, 6.0, 8.0]}));
        VoxelVolume::new(Arc::new(b), &Params::new(p, ".".into()))
    }

    #[test]
    fn samples_are_scaled_and_cut_off_in_the_last_half_voxel() {
        let v = unit_volume(0.5);
        assert_eq!(v.sample(Attr::Scattering, DVec3::splat(0.5), 0.0), [2.0, 3.0, 4.0]);
        assert_eq!(v.sample(Attr::Scattering, DVec3::new(0.9, 0.5, 0.5), 0.0), [0.0; 3]);
        assert_eq!(v.sample(Attr::Absorption, DVec3::splat(0.5), 0.0), [0.0; 3]);
    }

    #[test]
    fn interval_step_is_one_voxel() {
        let v = unit_volume(1.0);
        let mut out = Vec::new();
        v.intersect(&RayState::primary(DVec3::new(0.5, 0.5, -1.0), DVec3::Z, 0.0), &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!((out[0].t0, out[0].t1), (1.0, 2.0));
        assert!((out[0].step - 0.25).abs() < 1e-12);
    }
}

#[cfg(test)]
mod skipping_tests {
    use super::*;
    use crate::render::light::{Light, NullOccluder};
    use crate::render::raymarcher::{Scratch, UniformRaymarcher};
    use crate::testing::{eval_graph, Plain};
    use crate::util::rand::Rand48;

    /// Two pyroclastic balls far apart, modeled sparse in a uniform and in a frustum
    /// buffer, and dense: empty space between and around them (block-level empty-space
    /// optimisation off, so that intervals cross it).
    fn volumes() -> Vec<Arc<dyn Volume>> {
        let modeler = [
            json!({"resolution": 48, "structure": "sparse", "block_size": 8}),
            json!({"mapping": "frustum", "structure": "sparse", "block_size": 8, "resolution": [40, 32, 24]}),
            json!({"resolution": 40}),
        ];
        modeler
            .into_iter()
            .map(|m| {
                let g = json!({"format": "pvr-graph/1", "nodes": {
                    "points": {"type": "Particles", "params": {"points": {"P": [[-1, -0.5, 0], [1, 0.5, -0.3]]}}},
                    "ball": {"type": "PyroclasticPoint", "inputs": {"geometry": "points"},
                             "params": {"radius": 0.3, "density": 3.0, "amplitude": 0.6, "scale": 0.6}},
                    "camera": {"type": "PerspectiveCamera", "params": {"position": [0, 0, 5], "fov": 30.0, "resolution": [40, 32]}},
                    "density": {"type": "Modeler", "inputs": {"primitives": ["ball"], "camera": "camera"}, "params": m},
                    "volume": {"type": "VoxelVolume", "inputs": {"buffer": "density"},
                               "params": {"attributes": {"scattering": [1, 0.5, 2], "emission": 0.3},
                                          "empty_space_optimization": false}}}});
                as_volume(&eval_graph(g, &["volume"])[0]).unwrap()
            })
            .collect()
    }

    #[test]
    fn skipped_samples_are_zero_and_skipping_changes_no_bit() {
        let light = Arc::new(Light {
            kind: "PointLight",
            position: DVec3::new(3.0, 4.0, 5.0),
            cone: None,
            intensity: [1.0; 3],
            falloff: false,
            direction: None,
            occluder: Arc::new(NullOccluder),
        });
        let rm = UniformRaymarcher { early_termination: false, ..Default::default() };
        let mut rng = Rand48::new(17);
        let mut scratch = Scratch::default();
        for volume in volumes() {
            let plain = Plain(volume.clone());
            let (mut skipped, mut marched) = (0.0, 0.0);
            for i in 0..400 {
                let dir = DVec3::new(rng.nextf() - 0.5, rng.nextf() - 0.5, rng.nextf() - 0.5).normalize();
                let target = DVec3::new(rng.nextf() - 0.5, rng.nextf() - 0.5, rng.nextf() - 0.5) * 2.0;
                let mut ray = RayState::primary(target - dir * 4.0, dir, 0.0);
                if i % 2 == 1 {
                    ray.depth = 1;
                    ray.transmittance_only = true;
                }
                ray.deep_transmittance = true;
                let lights = if i % 2 == 0 { vec![light.clone()] } else { vec![] };
                let a = rm.integrate(&ray, volume.as_ref(), &lights, &mut scratch);
                let b = rm.integrate(&ray, &plain, &lights, &mut scratch);
                assert_eq!(a.luminance.map(f32::to_bits), b.luminance.map(f32::to_bits), "ray {i}");
                assert_eq!(a.transmittance.map(f32::to_bits), b.transmittance.map(f32::to_bits), "ray {i}");
                assert_eq!(a.deep_t, b.deep_t, "ray {i}");
                let (intervals, empty) = scratch.intervals_and_empty(&ray, volume.as_ref());
                marched += intervals.iter().map(|iv| iv.t1 - iv.t0).sum::<f64>();
                for &(t0, t1) in empty {
                    assert!(t0 < t1);
                    skipped += t1 - t0;
                    for k in 0..=20 {
                        let p = ray.at(t0 + (t1 - t0) * k as f64 / 20.0);
                        assert_eq!(volume.sample_physical(p, 0.0, true, true), [[0.0; 3]; 3], "ray {i} at {p}");
                    }
                }
                assert!(empty.windows(2).all(|w| w[0].1 <= w[1].0), "ordered: {empty:?}");
            }
            // Not vacuous: a good part of every buffer's rays is skipped.
            assert!(skipped > 0.2 * marched, "{skipped} of {marched}");
        }
    }
}
