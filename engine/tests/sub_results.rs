//! Unlit keys, lighting-invariant nodes and sub-results, with toy node types: a `Lamp`
//! whose `gain` is lighting-only, a `Shade` that is the same for any gain (like a shadow
//! map), and a `Mix` that caches one expensive part per lamp (like a render's light
//! images) and applies the gains after.

use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use pvr_engine::events::CollectSink;
use pvr_engine::scheduler::compute_all_keys;
use pvr_engine::*;
use serde_json::json;

/// A lamp: where it is, and its gain.
struct Lamp {
    pos: f64,
    gain: f64,
}

impl Data for Lamp {
    fn summary(&self) -> String {
        format!("lamp at {} × {}", self.pos, self.gain)
    }
    fn size_bytes(&self) -> usize {
        16
    }
}

mod common;
use common::{decode_num, Num};

static SHADES: AtomicUsize = AtomicUsize::new(0);
static PARTS: AtomicUsize = AtomicUsize::new(0);
static REMIX_PARTS: AtomicUsize = AtomicUsize::new(0);

/// A part as `Remix` reads it back from disk, with its own decoder (as a render keeps
/// its light images compressed).
struct Packed(f64);

impl Data for Packed {
    fn summary(&self) -> String {
        format!("packed {}", self.0)
    }
    fn size_bytes(&self) -> usize {
        8
    }
}

fn decode_packed(dec: &mut Decoder) -> Result<Value, String> {
    Ok(Arc::new(Packed(dec.f64()?)))
}

struct Toy(&'static str);

impl NodeType for Toy {
    fn decl(&self) -> NodeDecl {
        let float = || ParamKind::Float { min: -1e9, max: 1e9 };
        let (inputs, params, output, disk_cache) = match self.0 {
            "Lamp" => (
                vec![],
                vec![
                    ParamSpec::new("pos", float(), json!(1.0), "position"),
                    ParamSpec::new("gain", float(), json!(1.0), "gain").lighting(),
                    ParamSpec::new("budget", float(), json!(1.0), "memory budget").resource(),
                ],
                "Lamp",
                false,
            ),
            "Shade" => (vec![PortSpec::one("lamp", "Lamp", "lamp")], vec![], "Num", true),
            "Remix" => (vec![PortSpec::list("lamps", "Lamp", "lamps")], vec![], "Lamp", true),
            _ => (vec![PortSpec::list("lamps", "Lamp", "lamps")], vec![], "Num", true),
        };
        NodeDecl {
            type_name: self.0,
            doc: "toy",
            version: 1,
            inputs,
            output,
            params,
            disk_cache,
            sink: false,
            globals: &[],
        }
    }

    fn lighting_invariant(&self) -> bool {
        self.0 == "Shade"
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        match self.0 {
            "Lamp" => Ok(Arc::new(Lamp { pos: ctx.params.f64("pos"), gain: ctx.params.f64("gain") })),
            "Shade" => {
                SHADES.fetch_add(1, Ordering::SeqCst);
                Ok(Arc::new(Num(ctx.input::<Lamp>("lamp")?.pos * 10.0)))
            }
            "Remix" => {
                // Σ gain × part(pos), parts read back packed, and how many were: a lamp
                // with pos = the sum, gain = the count packed.
                let lamps = ctx.list::<Lamp>("lamps")?;
                let (mut sum, mut packed) = (0.0, 0.0);
                for (lamp, key) in lamps.iter().zip(ctx.input_unlit_keys("lamps")) {
                    let key = ctx.sub_key("part", &[*key]).unwrap();
                    let part = ctx.sub_result_decoded(&key, &decode_packed).unwrap_or_else(|| {
                        REMIX_PARTS.fetch_add(1, Ordering::SeqCst);
                        let v: Value = Arc::new(Num(lamp.pos * lamp.pos));
                        ctx.store_sub_result(&key, &v);
                        v
                    });
                    let (v, p) = match downcast::<Packed>(&part) {
                        Some(p) => (p.0, 1.0),
                        None => (downcast::<Num>(&part).unwrap().0, 0.0),
                    };
                    sum += lamp.gain * v;
                    packed += p;
                }
                Ok(Arc::new(Lamp { pos: sum, gain: packed }))
            }
            _ => {
                // Σ gain × part(pos), each part a sub-result keyed by its lamp alone.
                let lamps = ctx.list::<Lamp>("lamps")?;
                let mut sum = 0.0;
                for (lamp, key) in lamps.iter().zip(ctx.input_unlit_keys("lamps")) {
                    let part = ctx.cached_sub("part", &[*key], || {
                        PARTS.fetch_add(1, Ordering::SeqCst);
                        Ok(Arc::new(Num(lamp.pos * lamp.pos)))
                    })?;
                    sum += lamp.gain * downcast::<Num>(&part).unwrap().0;
                }
                Ok(Arc::new(Num(sum)))
            }
        }
    }

    fn decode(&self, dec: &mut Decoder) -> Result<Value, String> {
        decode_num(dec)
    }
}

fn registry() -> Registry {
    let mut r = Registry::new();
    for t in ["Lamp", "Shade", "Mix", "Remix"] {
        r.register(Toy(t));
    }
    r
}

fn graph(gains: [f64; 2], pos: [f64; 2]) -> ValidGraph {
    graph_with_budget(gains, pos, 1.0)
}

fn graph_with_budget(gains: [f64; 2], pos: [f64; 2], budget: f64) -> ValidGraph {
    let v = json!({"format": "pvr-graph/1", "nodes": {
        "l0": {"type": "Lamp", "params": {"pos": pos[0], "gain": gains[0], "budget": budget}},
        "l1": {"type": "Lamp", "params": {"pos": pos[1], "gain": gains[1]}},
        "shade": {"type": "Shade", "inputs": {"lamp": "l0"}},
        "mix": {"type": "Mix", "inputs": {"lamps": ["l0", "l1"]}}
    }});
    let doc = GraphDoc::from_json(&v, std::env::temp_dir()).unwrap();
    validate(&doc, &registry(), &ValidateOptions::default()).unwrap()
}

fn by_id(g: &ValidGraph, k: &[Key]) -> HashMap<String, Key> {
    g.nodes.iter().zip(k).map(|(n, k)| (n.id.clone(), *k)).collect()
}

fn eval(dir: &std::path::Path, g: &ValidGraph) -> (HashMap<String, f64>, HashMap<String, Status>) {
    let sink = Arc::new(CollectSink::default());
    let opts = EngineOptions { cache_dir: Some(dir.to_path_buf()), threads: 2, ..EngineOptions::default() };
    let e = Engine::new(registry(), opts, sink.clone()).unwrap();
    let r = e.evaluate(g, &["shade".to_string(), "mix".to_string()]).unwrap();
    let out = r.outputs.iter().map(|(id, v)| (id.clone(), downcast::<Num>(v).unwrap().0)).collect();
    (out, sink.statuses().into_iter().collect())
}

#[test]
fn unlit_keys_leave_out_lighting_params_only() {
    let (a, b, c) = (graph([1.0, 1.0], [2.0, 3.0]), graph([5.0, 1.0], [2.0, 3.0]), graph([1.0, 1.0], [4.0, 3.0]));
    let [ka, kb, kc] = [&a, &b, &c].map(|g| compute_all_keys(g).unwrap());
    let key = |k: &scheduler::NodeKeys, g: &ValidGraph| (by_id(g, &k.key), by_id(g, &k.unlit));
    let ((ka_key, ka_unlit), (kb_key, kb_unlit), (kc_key, kc_unlit)) = (key(&ka, &a), key(&kb, &b), key(&kc, &c));
    // A gain edit changes the lamp's key and everything below it, as any edit does...
    for id in ["l0", "shade", "mix"] {
        assert_ne!(ka_key[id], kb_key[id], "{id}");
    }
    assert_eq!(ka_key["l1"], kb_key["l1"]);
    // ...but no unlit key; a position edit changes both.
    assert_eq!(ka_unlit, kb_unlit);
    for id in ["l0", "shade", "mix"] {
        assert_ne!(ka_key[id], kc_key[id], "{id}");
        assert_ne!(ka_unlit[id], kc_unlit[id], "{id}");
    }
    // Unlit keys are not node keys.
    assert!(ka_unlit.values().all(|k| !ka_key.values().any(|n| n == k)));
}

#[test]
fn resource_params_are_in_no_key() {
    let (a, b) = (graph([1.0, 1.0], [2.0, 3.0]), graph_with_budget([1.0, 1.0], [2.0, 3.0], 64.0));
    let (ka, kb) = (compute_all_keys(&a).unwrap(), compute_all_keys(&b).unwrap());
    assert_eq!(by_id(&a, &ka.key), by_id(&b, &kb.key));
    assert_eq!(by_id(&a, &ka.unlit), by_id(&b, &kb.unlit));
    // Still validated and given to the node.
    let bad = json!({"format": "pvr-graph/1", "nodes": {"l0": {"type": "Lamp", "params": {"budget": "lots"}}}});
    let doc = GraphDoc::from_json(&bad, std::env::temp_dir()).unwrap();
    assert!(validate(&doc, &registry(), &ValidateOptions::default()).is_err());
    assert_eq!(b.nodes.iter().find(|n| n.id == "l0").unwrap().params.f64("budget"), 64.0);
}

#[test]
fn an_intensity_edit_reuses_invariant_nodes_and_sub_results() {
    let dir = tempfile::tempdir().unwrap();
    let (out, _) = eval(dir.path(), &graph([1.0, 2.0], [2.0, 3.0]));
    assert_eq!(out["mix"], 4.0 + 2.0 * 9.0);
    let (shades, parts) = (SHADES.load(Ordering::SeqCst), PARTS.load(Ordering::SeqCst));

    // New gains, in a fresh engine: the shade comes from disk under its unlit key, and the
    // mix is recomputed from its cached parts.
    let (out, st) = eval(dir.path(), &graph([3.0, 0.5], [2.0, 3.0]));
    assert_eq!(out["mix"], 3.0 * 4.0 + 0.5 * 9.0);
    assert_eq!(out["shade"], 20.0);
    assert_eq!(st["shade"], Status::Cached(Tier::Disk));
    assert!(matches!(st["mix"], Status::Computed { .. }));
    assert_eq!(SHADES.load(Ordering::SeqCst), shades);
    assert_eq!(PARTS.load(Ordering::SeqCst), parts);

    // Moving one lamp recomputes its part alone (and the shade it casts).
    let (out, st) = eval(dir.path(), &graph([3.0, 0.5], [2.0, 5.0]));
    assert_eq!(out["mix"], 3.0 * 4.0 + 0.5 * 25.0);
    assert_eq!(st["shade"], Status::Cached(Tier::Disk));
    assert_eq!(PARTS.load(Ordering::SeqCst), parts + 1);
}

#[test]
fn without_an_engine_sub_results_are_computed() {
    let params = Params::new(serde_json::Map::new(), ".".into());
    let globals = Globals::default();
    let sink = events::NullSink;
    let ctx = ComputeCtx::for_test(&params, vec![], &globals, &sink);
    assert!(ctx.sub_key("part", &[]).is_none());
    let v = ctx.cached_sub("part", &[], || Ok(Arc::new(Num(7.0)))).unwrap();
    assert_eq!(downcast::<Num>(&v).unwrap().0, 7.0);
}

/// A sub-result read with the node's own decoder: from disk it comes in that decoder's
/// form, from memory in whatever form was stored there; either way it is not recomputed.
#[test]
fn a_sub_result_is_read_with_the_nodes_own_decoder() {
    let dir = tempfile::tempdir().unwrap();
    let graph = |gain: f64| {
        let v = json!({"format": "pvr-graph/1", "nodes": {
            "l0": {"type": "Lamp", "params": {"pos": 2.0, "gain": gain}},
            "l1": {"type": "Lamp", "params": {"pos": 3.0}},
            "remix": {"type": "Remix", "inputs": {"lamps": ["l0", "l1"]}}
        }});
        validate(&GraphDoc::from_json(&v, std::env::temp_dir()).unwrap(), &registry(), &ValidateOptions::default())
            .unwrap()
    };
    let opts = || EngineOptions { cache_dir: Some(dir.path().to_path_buf()), threads: 2, ..EngineOptions::default() };
    let remix = |e: &Engine, gain: f64| {
        let r = e.evaluate(&graph(gain), &["remix".to_string()]).unwrap();
        let lamp = downcast::<Lamp>(&r.outputs["remix"]).unwrap();
        (lamp.pos, lamp.gain)
    };
    let first = Engine::new(registry(), opts(), Arc::new(CollectSink::default())).unwrap();
    let before = REMIX_PARTS.load(Ordering::SeqCst);
    // Computed: both parts as stored.
    assert_eq!(remix(&first, 1.0), (4.0 + 9.0, 0.0));
    // The same engine, a new gain: from memory, in the stored form.
    assert_eq!(remix(&first, 2.0), (8.0 + 9.0, 0.0));
    // A fresh engine: from disk, both read by the node's decoder.
    let second = Engine::new(registry(), opts(), Arc::new(CollectSink::default())).unwrap();
    assert_eq!(remix(&second, 3.0), (12.0 + 9.0, 2.0));
    assert_eq!(REMIX_PARTS.load(Ordering::SeqCst), before + 2);
}
