//! Helpers for node tests: evaluate a small graph in memory.

use std::sync::Arc;

use glam::DVec3;
use pvr_engine::events::CollectSink;
use pvr_engine::{Engine, EngineOptions, GraphDoc, ValidateOptions, Value};

use crate::render::phase::Phase;
use crate::render::volume::{Attr, Interval, RayState, Volume};
use crate::util::bbox::BBox;

/// Evaluates `targets` of an inline graph (no disk cache) and returns their values.
pub fn eval_graph(graph: serde_json::Value, targets: &[&str]) -> Vec<Value> {
    eval_graph_threads(graph, targets, 0)
}

/// The same on `threads` worker threads (0: one per core).
pub fn eval_graph_threads(graph: serde_json::Value, targets: &[&str], threads: usize) -> Vec<Value> {
    let doc = GraphDoc::from_json(&graph, std::env::temp_dir()).expect("graph parses");
    let vg = pvr_engine::validate(&doc, &crate::registry(), &ValidateOptions::default()).expect("graph is valid");
    let opts = EngineOptions { threads, ..EngineOptions::default() };
    let engine = Engine::new(crate::registry(), opts, Arc::new(CollectSink::default())).expect("engine");
    let ids: Vec<String> = targets.iter().map(|s| s.to_string()).collect();
    let report = engine.evaluate(&vg, &ids).expect("evaluation succeeds");
    ids.iter().map(|id| report.outputs[id].clone()).collect()
}

/// The params of a node type with defaults filled in.
pub fn params(decl: &pvr_engine::NodeDecl, given: serde_json::Value) -> pvr_engine::Params {
    pvr_engine::validate::node_params(decl, &given, &std::env::temp_dir()).expect("valid params")
}

/// Evaluates `target` of several graphs in turn in one engine (memory cache only, as an
/// artist's session edits a scene); returns each value and the engine's detail lines.
pub fn eval_session(graphs: &[serde_json::Value], target: &str) -> Vec<(Value, Vec<String>)> {
    let engine = |sink| Engine::new(crate::registry(), EngineOptions::default(), sink).expect("engine");
    let sink = Arc::new(CollectSink::default());
    let session = engine(sink.clone());
    graphs.iter().map(|g| eval_in(&session, &sink, g, target)).collect()
}

/// The same, each graph in a fresh engine over the disk cache in `dir`, as one CLI run
/// after another.
pub fn eval_runs(graphs: &[serde_json::Value], target: &str, dir: &std::path::Path) -> Vec<(Value, Vec<String>)> {
    let opts = || EngineOptions { cache_dir: Some(dir.to_path_buf()), ..EngineOptions::default() };
    let run = |g| {
        let sink = Arc::new(CollectSink::default());
        let engine = Engine::new(crate::registry(), opts(), sink.clone()).expect("engine");
        eval_in(&engine, &sink, g, target)
    };
    graphs.iter().map(run).collect()
}

fn eval_in(engine: &Engine, sink: &CollectSink, graph: &serde_json::Value, target: &str) -> (Value, Vec<String>) {
    let doc = GraphDoc::from_json(graph, std::env::temp_dir()).expect("graph parses");
    let vg = pvr_engine::validate(&doc, &crate::registry(), &ValidateOptions::default()).expect("graph is valid");
    let seen = sink.events().len();
    let report = engine.evaluate(&vg, &[target.to_string()]).expect("evaluation succeeds");
    let details = sink.events()[seen..]
        .iter()
        .filter_map(|e| match e {
            pvr_engine::Event::Detail { message, .. } => Some(message.clone()),
            _ => None,
        })
        .collect();
    (report.outputs[target].clone(), details)
}

/// A volume through only its required methods: every optional shortcut a volume may take
/// (`empty_ranges`, `sample_physical_positive`, `zero_outside`) falls back to the trait's
/// plain default, so tests can check that taking it changes no bit.
pub struct Plain(pub Arc<dyn Volume>);

impl Volume for Plain {
    fn type_name(&self) -> &'static str {
        "Plain"
    }
    fn sample(&self, attr: Attr, ws_p: DVec3, time: f64) -> [f32; 3] {
        self.0.sample(attr, ws_p, time)
    }
    fn sample_physical(&self, ws_p: DVec3, time: f64, absorption: bool, emission: bool) -> [[f32; 3]; 3] {
        self.0.sample_physical(ws_p, time, absorption, emission)
    }
    fn has(&self, attr: Attr) -> bool {
        self.0.has(attr)
    }
    fn intersect(&self, ray: &RayState, out: &mut Vec<Interval>) {
        self.0.intersect(ray, out)
    }
    fn ws_bounds(&self) -> BBox {
        self.0.ws_bounds()
    }
    fn phase(&self) -> &Phase {
        self.0.phase()
    }
    fn phase_ignores_angle(&self) -> bool {
        self.0.phase_ignores_angle()
    }
    fn phase_at(&self, ws_p: DVec3, time: f64, cos_theta: f32) -> f32 {
        self.0.phase_at(ws_p, time, cos_theta)
    }
    fn phase_at_each(&self, ws_p: DVec3, time: f64, cos_theta: &[f32], out: &mut [f32]) {
        self.0.phase_at_each(ws_p, time, cos_theta, out)
    }
    fn info(&self) -> Vec<String> {
        self.0.info()
    }
}
