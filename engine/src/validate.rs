//! Validation (SPEC §3): the whole graph is checked before anything runs, and every
//! problem is reported at once, each with its node id and JSON path.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use petgraph::graph::{DiGraph, NodeIndex};
use serde_json::{Map, Value as J};

use crate::error::Diagnostic;
use crate::graph::{Globals, GraphDoc, InputRef};
use crate::node::{CheckCtx, NodeDecl, NodeType};
use crate::param::{describe, normalize, suggest, ParamKind, Params};
use crate::registry::Registry;

pub struct ValidateOptions {
    /// Bytes a node may allocate (`--memory-limit`); resolutions beyond it are refused.
    pub memory_limit: u64,
}

impl Default for ValidateOptions {
    fn default() -> Self {
        ValidateOptions { memory_limit: u64::MAX }
    }
}

/// A validated node: its declaration, normalised params and resolved inputs.
pub struct VNode {
    pub id: String,
    pub decl: NodeDecl,
    pub node: Arc<dyn NodeType>,
    pub params: Params,
    /// Per declared port, the indices of the connected nodes.
    pub inputs: Vec<Vec<usize>>,
}

pub struct ValidGraph {
    pub nodes: Vec<VNode>,
    pub index: HashMap<String, usize>,
    /// Topological order (inputs before users).
    pub order: Vec<usize>,
    pub globals: Globals,
    pub file: Option<std::path::PathBuf>,
}

impl ValidGraph {
    pub fn sinks(&self) -> Vec<usize> {
        self.order.iter().copied().filter(|&i| self.nodes[i].decl.sink).collect()
    }
}

/// Applies a `--set ID.PARAM=JSON` override exactly as if the file said so.
pub fn apply_set(doc: &mut GraphDoc, spec: &str) -> Result<(), Diagnostic> {
    let bad = |m: &str| Diagnostic::new(None, format!("--set {spec}"), m.to_string());
    let (target, json) = spec.split_once('=').ok_or_else(|| bad("expected ID.PARAM=JSON"))?;
    let (id, param) = target.rsplit_once('.').ok_or_else(|| bad("expected ID.PARAM=JSON"))?;
    // Unquoted text that does not look like JSON is taken as a string (paths, enums).
    let looks_json = json.trim_start().starts_with(|c: char| c.is_ascii_digit() || "-[{\"".contains(c))
        || ["true", "false", "null"].contains(&json.trim());
    let value: J = match crate::strict_json::from_str(json) {
        Ok(v) => v,
        Err(_) if !looks_json => J::String(json.to_string()),
        Err(e) => {
            let msg = e.to_string();
            let msg = msg.split(" at line").next().unwrap_or(&msg).to_string();
            let hint = if msg.contains("out of range") { " (values must be finite numbers)" } else { "" };
            return Err(bad(&format!("value is not valid JSON: {msg}{hint}")));
        }
    };
    if !doc.nodes.contains_key(id) {
        let hint = suggest(id, doc_ids(doc)).map(|s| format!(" (did you mean '{s}'?)")).unwrap_or_default();
        return Err(Diagnostic::new(None, format!("--set {spec}"), format!("no node '{id}'{hint}")));
    }
    if let Some(node) = doc.nodes.get_mut(id) {
        node.params.insert(param.to_string(), value);
    }
    Ok(())
}

fn doc_ids(doc: &GraphDoc) -> impl Iterator<Item = &str> {
    doc.nodes.keys().map(String::as_str)
}

pub fn validate(doc: &GraphDoc, registry: &Registry, opts: &ValidateOptions) -> Result<ValidGraph, Vec<Diagnostic>> {
    let mut errs = Vec::new();
    let mut nodes = Vec::new();
    let mut index = HashMap::new();
    // Pass 1: types and params.
    for (id, nd) in &doc.nodes {
        let Some(entry) = registry.get(&nd.node_type) else {
            let hint =
                suggest(&nd.node_type, registry.names()).map(|s| format!(" (did you mean '{s}'?)")).unwrap_or_default();
            errs.push(Diagnostic::new(
                Some(id),
                format!("nodes.{id}.type"),
                format!("unknown node type '{}'{hint}", nd.node_type),
            ));
            continue;
        };
        let params = check_params(id, &entry.decl, &nd.params, &doc.base_dir, &mut errs);
        index.insert(id.clone(), nodes.len());
        nodes.push(VNode {
            id: id.clone(),
            decl: entry.decl.clone(),
            node: entry.node.clone(),
            params,
            inputs: Vec::new(),
        });
    }
    // Pass 2: inputs.
    for vn in nodes.iter_mut() {
        let nd = &doc.nodes[&vn.id];
        vn.inputs = check_inputs(vn, &nd.inputs, doc, registry, &index, &mut errs);
    }
    let order = match topo_order(&nodes) {
        Ok(o) => o,
        Err(cycle) => {
            let first = cycle[0].clone();
            errs.push(Diagnostic::new(
                Some(&first),
                format!("nodes.{first}.inputs"),
                format!("cycle: {}", cycle.join(" -> ")),
            ));
            Vec::new()
        }
    };
    // Pass 3: node-specific checks, only where params were valid.
    if errs.is_empty() {
        for vn in &nodes {
            let ctx = CheckCtx { node_id: &vn.id, memory_limit: opts.memory_limit, globals: &doc.globals };
            errs.extend(vn.node.check(&vn.params, &ctx));
        }
    }
    if errs.is_empty() {
        Ok(ValidGraph { nodes, index, order, globals: doc.globals, file: doc.file.clone() })
    } else {
        Err(errs)
    }
}

/// Normalised params for one node type (defaults filled in), e.g. for node unit tests.
pub fn node_params(decl: &NodeDecl, given: &J, base: &Path) -> Result<Params, Vec<Diagnostic>> {
    let mut errs = Vec::new();
    let empty = Map::new();
    let p = check_params("test", decl, given.as_object().unwrap_or(&empty), base, &mut errs);
    if errs.is_empty() {
        Ok(p)
    } else {
        Err(errs)
    }
}

fn check_params(id: &str, decl: &NodeDecl, given: &Map<String, J>, base: &Path, errs: &mut Vec<Diagnostic>) -> Params {
    let mut values = Map::new();
    for (name, v) in given {
        let path = format!("nodes.{id}.params.{name}");
        let Some(spec) = decl.params.iter().find(|p| p.name == name) else {
            let hint = suggest(name, decl.params.iter().map(|p| p.name))
                .map(|s| format!(" (did you mean '{s}'?)"))
                .unwrap_or_default();
            errs.push(Diagnostic::new(
                Some(id),
                path,
                format!("unknown parameter '{name}' for {}{hint}", decl.type_name),
            ));
            continue;
        };
        match normalize(&spec.kind, v) {
            Ok(n) => {
                check_path(id, &path, &spec.kind, &n, base, errs);
                values.insert(name.clone(), n);
            }
            Err(problems) => {
                for (sub, m) in problems {
                    errs.push(Diagnostic::new(Some(id), format!("{path}{sub}"), m));
                }
            }
        }
    }
    for spec in &decl.params {
        if values.contains_key(spec.name) || given.contains_key(spec.name) {
            continue;
        }
        if spec.required {
            errs.push(Diagnostic::new(
                Some(id),
                format!("nodes.{id}.params.{}", spec.name),
                format!("missing required parameter '{}'", spec.name),
            ));
        } else if let Some(d) = &spec.default {
            values.insert(spec.name.to_string(), d.clone());
        }
    }
    Params::new(values, base.to_path_buf())
}

fn check_path(id: &str, path: &str, kind: &ParamKind, v: &J, base: &Path, errs: &mut Vec<Diagnostic>) {
    let Some(s) = v.as_str() else { return };
    let p = crate::param::resolve_path(base, s);
    match kind {
        ParamKind::InputPath if !p.is_file() => {
            errs.push(Diagnostic::new(Some(id), path, format!("file not found: {}", p.display())))
        }
        ParamKind::OutputPath => {
            if let Err(m) = writable_target(&p) {
                errs.push(Diagnostic::new(Some(id), path, format!("cannot write {}: {m}", p.display())));
            }
        }
        _ => {}
    }
}

/// An output path is writable if it is not a folder and its nearest existing ancestor
/// is a folder we can create files in (probed with a temporary file, removed at once).
fn writable_target(p: &Path) -> Result<(), String> {
    if p.is_dir() {
        return Err("it is a folder".into());
    }
    let mut anc = p.parent();
    while let Some(a) = anc {
        if a.as_os_str().is_empty() {
            break;
        }
        if a.exists() {
            if !a.is_dir() {
                return Err(format!("{} is not a folder", a.display()));
            }
            return tempfile::tempfile_in(a)
                .map(|_| ())
                .map_err(|e| format!("folder {} is not writable ({e})", a.display()));
        }
        anc = a.parent();
    }
    Ok(())
}

fn check_inputs(
    vn: &VNode,
    given: &std::collections::BTreeMap<String, InputRef>,
    doc: &GraphDoc,
    registry: &Registry,
    index: &HashMap<String, usize>,
    errs: &mut Vec<Diagnostic>,
) -> Vec<Vec<usize>> {
    let id = vn.id.as_str();
    for port in given.keys() {
        if !vn.decl.inputs.iter().any(|p| p.name == port) {
            let hint = suggest(port, vn.decl.inputs.iter().map(|p| p.name))
                .map(|s| format!(" (did you mean '{s}'?)"))
                .unwrap_or_default();
            errs.push(Diagnostic::new(
                Some(id),
                format!("nodes.{id}.inputs.{port}"),
                format!("unknown input '{port}' for {}{hint}", vn.decl.type_name),
            ));
        }
    }
    let mut out = Vec::new();
    for spec in &vn.decl.inputs {
        let path = format!("nodes.{id}.inputs.{}", spec.name);
        let ids: Vec<(String, String)> = match given.get(spec.name) {
            None => {
                if spec.required {
                    errs.push(Diagnostic::new(
                        Some(id),
                        path,
                        format!(
                            "missing required input '{}' ({}{})",
                            spec.name,
                            spec.ty,
                            if spec.list { " list" } else { "" }
                        ),
                    ));
                }
                Vec::new()
            }
            Some(InputRef::One(s)) if spec.list => vec![(s.clone(), path.to_string())],
            Some(InputRef::One(s)) => vec![(s.clone(), path.clone())],
            Some(InputRef::List(list)) if !spec.list => {
                errs.push(Diagnostic::new(
                    Some(id),
                    path,
                    format!("input '{}' takes one {} (a node id), not a list", spec.name, spec.ty),
                ));
                Vec::new()
            }
            Some(InputRef::List(list)) => {
                list.iter().enumerate().map(|(i, s)| (s.clone(), format!("{path}[{i}]"))).collect()
            }
        };
        let mut resolved = Vec::new();
        for (target, p) in ids {
            match doc.nodes.get(&target) {
                None => {
                    let hint = suggest(&target, doc.nodes.keys().map(String::as_str))
                        .map(|s| format!(" (did you mean '{s}'?)"))
                        .unwrap_or_default();
                    errs.push(Diagnostic::new(Some(id), p, format!("input names a missing node '{target}'{hint}")));
                }
                Some(t) => {
                    let out_ty = registry.get(&t.node_type).map(|e| e.decl.output);
                    match (out_ty, index.get(&target)) {
                        (Some(ty), Some(&i)) if ty == spec.ty => resolved.push(i),
                        (Some(ty), _) => errs.push(Diagnostic::new(
                            Some(id),
                            p,
                            format!(
                                "wrong port type: input '{}' takes {}, but '{target}' ({}) gives {ty}",
                                spec.name, spec.ty, t.node_type
                            ),
                        )),
                        _ => {} // unknown type, already reported
                    }
                }
            }
        }
        out.push(resolved);
    }
    out
}

/// Topological order, or the node ids of one cycle.
fn topo_order(nodes: &[VNode]) -> Result<Vec<usize>, Vec<String>> {
    let mut g: DiGraph<usize, ()> = DiGraph::new();
    let idx: Vec<NodeIndex> = (0..nodes.len()).map(|i| g.add_node(i)).collect();
    for (i, n) in nodes.iter().enumerate() {
        for port in &n.inputs {
            for &src in port {
                g.add_edge(idx[src], idx[i], ());
            }
        }
    }
    match petgraph::algo::toposort(&g, None) {
        Ok(order) => Ok(order.into_iter().map(|ni| g[ni]).collect()),
        Err(cycle) => Err(cycle_path(nodes, g[cycle.node_id()])),
    }
}

/// Follows inputs from `start` until it returns, giving the cycle's ids in order.
fn cycle_path(nodes: &[VNode], start: usize) -> Vec<String> {
    fn dfs(nodes: &[VNode], at: usize, start: usize, seen: &mut Vec<usize>, path: &mut Vec<usize>) -> bool {
        for &src in nodes[at].inputs.iter().flatten() {
            if src == start {
                return true;
            }
            if !seen.contains(&src) {
                seen.push(src);
                path.push(src);
                if dfs(nodes, src, start, seen, path) {
                    return true;
                }
                path.pop();
            }
        }
        false
    }
    let mut path = vec![start];
    let mut seen = vec![start];
    dfs(nodes, start, start, &mut seen, &mut path);
    // path follows inputs (downstream → upstream); print in data-flow order.
    path.reverse();
    let mut ids: Vec<String> = path.iter().map(|&i| nodes[i].id.clone()).collect();
    ids.push(ids[0].clone());
    ids
}

/// Describes a JSON value (re-exported for node validators).
pub fn describe_value(v: &J) -> String {
    describe(v)
}
