//! Engine behaviour with toy node types (the engine knows nothing about volumes):
//! hashing, invalidation, caching tiers, partial evaluation, errors.

use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use pvr_engine::events::CollectSink;
use pvr_engine::scheduler::{compute_keys, PlanStatus};
use pvr_engine::*;
use serde_json::json;

mod common;
use common::{decode_num, Num};

static COMPUTES: AtomicUsize = AtomicUsize::new(0);

/// `Const`: outputs its `value` param. `Sum`: adds its list input. `Dt`: outputs dt.
/// `FileLen`: byte length of a file. `Fail`: always fails.
struct Toy(&'static str);

impl NodeType for Toy {
    fn decl(&self) -> NodeDecl {
        let (inputs, params, globals): (Vec<PortSpec>, Vec<ParamSpec>, &'static [&'static str]) = match self.0 {
            "Const" => (
                vec![],
                vec![ParamSpec::new("value", ParamKind::Float { min: -1e9, max: 1e9 }, json!(1.0), "the value")],
                &[],
            ),
            "Sum" => (
                vec![PortSpec::list("terms", "Num", "terms")],
                vec![ParamSpec::new("scale", ParamKind::Float { min: 0.0, max: 10.0 }, json!(1.0), "scale")],
                &[],
            ),
            "Pick" | "Slow" => (vec![PortSpec::one("x", "Num", "input")], vec![], &[]),
            "Dt" => (vec![], vec![], &["dt"]),
            "FileLen" => (vec![], vec![ParamSpec::required("path", ParamKind::InputPath, "file")], &[]),
            _ => (vec![], vec![], &[]),
        };
        NodeDecl {
            type_name: self.0,
            doc: "toy",
            version: 1,
            inputs,
            output: "Num",
            params,
            disk_cache: true,
            sink: false,
            globals,
        }
    }
    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError> {
        COMPUTES.fetch_add(1, Ordering::SeqCst);
        if self.0 == "Slow" {
            // Its input is a SlowToEncode computed here, or a Num decoded from disk.
            let x = &ctx.inputs[0][0];
            let x = downcast::<Num>(x).map(|n| n.0).or_else(|| downcast::<SlowToEncode>(x).map(|n| n.0));
            return Ok(Arc::new(SlowToEncode(x.ok_or_else(|| NodeError::msg("not a number"))? + 1.0)));
        }
        let v = match self.0 {
            "Const" => ctx.params.f64("value"),
            "Sum" => ctx.list::<Num>("terms")?.iter().map(|n| n.0).sum::<f64>() * ctx.params.f64("scale"),
            "Pick" => ctx.input::<Num>("x")?.0,
            "Dt" => ctx.globals.dt(),
            "FileLen" => std::fs::read(ctx.params.path("path"))?.len() as f64,
            _ => return Err(NodeError::msg("this node always fails")),
        };
        Ok(Arc::new(Num(v)))
    }
    fn decode(&self, dec: &mut Decoder) -> Result<Value, String> {
        decode_num(dec)
    }
}

/// A number whose disk encoding takes a while, so that the disk writer lags behind the
/// nodes that use it. It decodes as a `Num`.
struct SlowToEncode(f64);

impl Data for SlowToEncode {
    fn summary(&self) -> String {
        format!("{}", self.0)
    }
    fn size_bytes(&self) -> usize {
        8
    }
    fn encode(&self, enc: &mut Encoder) -> bool {
        std::thread::sleep(std::time::Duration::from_millis(100));
        enc.f64(self.0);
        true
    }
}

fn registry() -> Registry {
    let mut r = Registry::new();
    for t in ["Const", "Sum", "Pick", "Dt", "FileLen", "Fail", "Slow"] {
        r.register(Toy(t));
    }
    r
}

fn graph(v: serde_json::Value) -> ValidGraph {
    let doc = GraphDoc::from_json(&v, std::env::temp_dir()).unwrap();
    validate(&doc, &registry(), &ValidateOptions::default()).unwrap_or_else(|e| panic!("{e:?}"))
}

fn keys(v: serde_json::Value) -> HashMap<String, Key> {
    let g = graph(v);
    let k = compute_keys(&g).unwrap();
    g.nodes.iter().enumerate().map(|(i, n)| (n.id.clone(), k[i])).collect()
}

fn base() -> serde_json::Value {
    json!({"format": "pvr-graph/1", "globals": {"shutter": 0.5}, "nodes": {
        "a": {"type": "Const", "params": {"value": 2}},
        "b": {"type": "Const", "params": {"value": 3}},
        "s": {"type": "Sum", "inputs": {"terms": ["a", "b"]}},
        "t": {"type": "Pick", "inputs": {"x": "s"}},
        "d": {"type": "Dt"},
        "u": {"type": "Sum", "inputs": {"terms": ["d"]}}
    }})
}

fn key_set(k: &HashMap<String, Key>) -> Vec<Key> {
    let mut v: Vec<Key> = k.values().copied().collect();
    v.sort();
    v
}

#[test]
fn renaming_a_node_changes_no_key() {
    let mut g = base();
    let a = g["nodes"]["a"].take();
    g["nodes"].as_object_mut().unwrap().remove("a");
    g["nodes"]["renamed"] = a;
    g["nodes"]["s"]["inputs"]["terms"] = json!(["renamed", "b"]);
    assert_eq!(key_set(&keys(base())), key_set(&keys(g)));
}

#[test]
fn reordering_nodes_changes_no_key() {
    let text = r#"{"format": "pvr-graph/1", "nodes": {"s": {"type": "Sum", "inputs": {"terms": ["a"]}}, "a": {"type": "Const"}}}"#;
    let text2 = r#"{"nodes": {"a": {"type": "Const"}, "s": {"inputs": {"terms": ["a"]}, "type": "Sum"}}, "format": "pvr-graph/1"}"#;
    let k = |t: &str| {
        let doc = GraphDoc::parse(t, ".".into()).unwrap();
        let g = validate(&doc, &registry(), &ValidateOptions::default()).unwrap();
        compute_keys(&g).unwrap().into_iter().collect::<std::collections::BTreeSet<_>>()
    };
    assert_eq!(k(text), k(text2));
}

#[test]
fn param_equal_to_default_changes_no_key() {
    let mut g = base();
    g["nodes"]["s"]["params"] = json!({"scale": 1});
    assert_eq!(keys(base()), keys(g));
}

#[test]
fn editing_a_param_changes_exactly_that_node_and_downstream() {
    let mut g = base();
    g["nodes"]["a"]["params"]["value"] = json!(7);
    let (k0, k1) = (keys(base()), keys(g));
    let mut changed: Vec<&String> = k0.keys().filter(|id| k0[*id] != k1[*id]).collect();
    changed.sort();
    assert_eq!(changed, vec!["a", "s", "t"]);
}

#[test]
fn changing_shutter_changes_only_nodes_that_read_dt() {
    let mut g = base();
    g["globals"]["shutter"] = json!(0.25);
    let (k0, k1) = (keys(base()), keys(g));
    let mut changed: Vec<&String> = k0.keys().filter(|id| k0[*id] != k1[*id]).collect();
    changed.sort();
    assert_eq!(changed, vec!["d", "u"]);
}

#[test]
fn file_bytes_not_path_key_the_reader() {
    let dir = tempfile::tempdir().unwrap();
    let (p1, p2) = (dir.path().join("one.txt"), dir.path().join("two.txt"));
    std::fs::write(&p1, b"hello").unwrap();
    std::fs::write(&p2, b"hello").unwrap();
    let g = |p: &std::path::Path| json!({"format": "pvr-graph/1", "nodes": {"f": {"type": "FileLen", "params": {"path": p.to_str().unwrap()}}}});
    let before = keys(g(&p1))["f"];
    assert_eq!(before, keys(g(&p2))["f"], "same bytes at another path: same key");
    std::fs::write(&p1, b"hello!").unwrap();
    assert_ne!(before, keys(g(&p1))["f"], "new bytes: new key");
}

fn engine(dir: Option<&std::path::Path>) -> (Engine, Arc<CollectSink>) {
    let sink = Arc::new(CollectSink::default());
    let opts = EngineOptions { cache_dir: dir.map(|d| d.to_path_buf()), threads: 2, ..EngineOptions::default() };
    (Engine::new(registry(), opts, sink.clone()).unwrap(), sink)
}

fn statuses(sink: &CollectSink) -> HashMap<String, Status> {
    sink.statuses().into_iter().collect()
}

#[test]
fn second_evaluation_comes_from_memory_then_disk_in_a_fresh_engine() {
    let dir = tempfile::tempdir().unwrap();
    let g = graph(base());
    let targets = vec!["t".to_string()];
    let (e, sink) = engine(Some(dir.path()));
    let r = e.evaluate(&g, &targets).unwrap();
    assert_eq!(downcast::<Num>(&r.outputs["t"]).unwrap().0, 5.0);
    assert!(matches!(statuses(&sink)["s"], Status::Computed { .. }));
    e.evaluate(&g, &targets).unwrap();
    let last: HashMap<String, Status> = sink.statuses().into_iter().skip(4).collect();
    assert_eq!(last["t"], Status::Cached(Tier::Memory));
    let (fresh, fsink) = engine(Some(dir.path()));
    let r = fresh.evaluate(&g, &targets).unwrap();
    assert_eq!(downcast::<Num>(&r.outputs["t"]).unwrap().0, 5.0);
    let st = statuses(&fsink);
    assert_eq!(st["t"], Status::Cached(Tier::Disk));
    assert_eq!(st["s"], Status::Skipped, "inputs of a cached node are not even loaded");
}

#[test]
fn evaluation_returns_with_every_entry_written() {
    // Entries are written beside the evaluation (a node's users do not wait for its
    // entry), but all of them are on disk when evaluate returns: a fresh engine finds each.
    let dir = tempfile::tempdir().unwrap();
    let g = graph(json!({"format": "pvr-graph/1", "nodes": {
        "a": {"type": "Const", "params": {"value": 1}},
        "s1": {"type": "Slow", "inputs": {"x": "a"}},
        "s2": {"type": "Slow", "inputs": {"x": "s1"}},
        "s3": {"type": "Slow", "inputs": {"x": "s2"}}
    }}));
    let (e, _) = engine(Some(dir.path()));
    let r = e.evaluate(&g, &["s3".to_string()]).unwrap();
    assert_eq!(downcast::<SlowToEncode>(&r.outputs["s3"]).unwrap().0, 4.0);
    drop(e);
    for (id, want) in [("a", 1.0), ("s1", 2.0), ("s2", 3.0), ("s3", 4.0)] {
        let (fresh, fsink) = engine(Some(dir.path()));
        let r = fresh.evaluate(&g, &[id.to_string()]).unwrap();
        assert_eq!(statuses(&fsink)[id], Status::Cached(Tier::Disk), "{id}");
        assert_eq!(downcast::<Num>(&r.outputs[id]).unwrap().0, want, "{id}");
    }
}

#[test]
fn partial_evaluation_computes_only_what_the_target_needs() {
    let g = graph(base());
    let (e, sink) = engine(None);
    e.evaluate(&g, &["s".to_string()]).unwrap();
    let st = statuses(&sink);
    for id in ["a", "b", "s"] {
        assert!(matches!(st[id], Status::Computed { .. }), "{id}");
    }
    for id in ["t", "d", "u"] {
        assert_eq!(st[id], Status::Skipped, "{id}");
    }
}

#[test]
fn plan_names_what_changed_since_the_last_evaluation() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("g.json");
    std::fs::write(&file, base().to_string()).unwrap();
    let load = || validate(&GraphDoc::load(&file).unwrap(), &registry(), &ValidateOptions::default()).unwrap();
    let (e, _) = engine(Some(&dir.path().join("cache")));
    e.evaluate(&load(), &["t".into()]).unwrap();
    let mut g = base();
    g["nodes"]["b"]["params"]["value"] = json!(4);
    std::fs::write(&file, g.to_string()).unwrap();
    let (fresh, _) = engine(Some(&dir.path().join("cache")));
    let plan = fresh.plan(&load(), &["t".into()]).unwrap();
    assert_eq!(plan.computed_ids(), vec!["b", "s", "t"]);
    match plan.status("b").unwrap() {
        PlanStatus::Compute { reason } => assert_eq!(reason, "changed: param value"),
        other => panic!("{other:?}"),
    }
    match plan.status("s").unwrap() {
        PlanStatus::Compute { reason } => assert_eq!(reason, "changed: input terms"),
        other => panic!("{other:?}"),
    }
    assert_eq!(plan.status("a"), Some(&PlanStatus::Cached(Tier::Disk)));
}

#[test]
fn corrupt_entry_is_recomputed() {
    let dir = tempfile::tempdir().unwrap();
    let g = graph(base());
    let (e, _) = engine(Some(dir.path()));
    e.evaluate(&g, &["t".into()]).unwrap();
    let k = compute_keys(&g).unwrap()[g.index["t"]];
    let path = e.disk().unwrap().entry_path(&k);
    let mut bytes = std::fs::read(&path).unwrap();
    let n = bytes.len();
    bytes[n - 40] ^= 1;
    std::fs::write(&path, &bytes).unwrap();
    let (fresh, sink) = engine(Some(dir.path()));
    let r = fresh.evaluate(&g, &["t".into()]).unwrap();
    assert_eq!(downcast::<Num>(&r.outputs["t"]).unwrap().0, 5.0);
    assert!(matches!(statuses(&sink)["t"], Status::Computed { .. }));
    let warned = sink
        .events()
        .iter()
        .any(|e| matches!(e, Event::Warning { message, .. } if message.contains("checksum mismatch")));
    assert!(warned, "the corrupt entry is reported");
    assert!(fresh.disk().unwrap().read(&k).unwrap().is_some(), "and replaced by a good one");
}

#[test]
fn failing_node_is_named() {
    let g = graph(
        json!({"format": "pvr-graph/1", "nodes": {"x": {"type": "Fail"}, "y": {"type": "Pick", "inputs": {"x": "x"}}}}),
    );
    let (e, _) = engine(None);
    let err = e.evaluate(&g, &["y".into()]).err().expect("evaluation fails");
    assert_eq!(err.to_string(), "node 'x' (Fail) failed: this node always fails");
}

fn errors(v: serde_json::Value) -> Vec<String> {
    let doc = match GraphDoc::from_json(&v, ".".into()) {
        Ok(d) => d,
        Err(e) => return e.iter().map(|d| d.to_string()).collect(),
    };
    match validate(&doc, &registry(), &ValidateOptions::default()) {
        Ok(_) => vec![],
        Err(e) => e.iter().map(|d| d.to_string()).collect(),
    }
}

#[test]
fn all_validation_errors_are_reported_at_once() {
    let e = errors(json!({"format": "pvr-graph/1", "nodes": {
        "a": {"type": "Const", "params": {"valeu": 1}},
        "b": {"type": "Sum", "inputs": {"terms": ["nope"]}},
        "c": {"type": "Cnost"}
    }}));
    assert_eq!(
        e,
        vec![
            "node 'a' at nodes.a.params.valeu: unknown parameter 'valeu' for Const (did you mean 'value'?)",
            "node 'c' at nodes.c.type: unknown node type 'Cnost' (did you mean 'Const'?)",
            "node 'b' at nodes.b.inputs.terms[0]: input names a missing node 'nope'",
        ]
    );
}

#[test]
fn cycle_is_reported_with_its_path() {
    let e = errors(json!({"format": "pvr-graph/1", "nodes": {
        "a": {"type": "Pick", "inputs": {"x": "c"}},
        "b": {"type": "Pick", "inputs": {"x": "a"}},
        "c": {"type": "Pick", "inputs": {"x": "b"}}
    }}));
    assert_eq!(e.len(), 1);
    assert!(e[0].contains("cycle: ") && e[0].contains("->"), "{}", e[0]);
    let ids: Vec<&str> = e[0].split("cycle: ").nth(1).unwrap().split(" -> ").collect();
    assert_eq!(ids.len(), 4);
    assert_eq!(ids[0], ids[3]);
}

#[test]
fn evaluation_is_parallel_and_deterministic() {
    let mut nodes = serde_json::Map::new();
    let mut terms = Vec::new();
    for i in 0..64 {
        nodes.insert(format!("c{i}"), json!({"type": "Const", "params": {"value": i as f64 * 0.1}}));
        terms.push(json!(format!("c{i}")));
    }
    nodes.insert("sum".into(), json!({"type": "Sum", "inputs": {"terms": terms}}));
    let g = graph(json!({"format": "pvr-graph/1", "nodes": nodes}));
    let mut results = Vec::new();
    for threads in [1, 2, 4] {
        let e = Engine::new(
            registry(),
            EngineOptions { threads, ..Default::default() },
            Arc::new(pvr_engine::events::NullSink),
        )
        .unwrap();
        results.push(downcast::<Num>(&e.evaluate(&g, &["sum".into()]).unwrap().outputs["sum"]).unwrap().0.to_bits());
    }
    assert!(results.windows(2).all(|w| w[0] == w[1]));
}
