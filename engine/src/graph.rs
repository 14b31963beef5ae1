//! The graph file, format `pvr-graph/1` (SPEC §2): parsing and structural checks.
//! Semantic checks against node declarations live in [`crate::validate`].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde_json::{Map, Value as J};

use crate::error::Diagnostic;

/// Format versions this build reads.
pub const FORMATS: &[&str] = &["pvr-graph/1"];

/// Scene globals, PVR's RenderGlobals: motion blur length `dt = shutter / fps`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Globals {
    pub fps: f64,
    pub shutter: f64,
}

impl Default for Globals {
    fn default() -> Self {
        Globals { fps: 24.0, shutter: 0.0 }
    }
}

impl Globals {
    pub fn dt(&self) -> f64 {
        self.shutter / self.fps
    }
    /// The value of a named global, as hashed into the keys of nodes that read it.
    pub fn get(&self, name: &str) -> Option<f64> {
        match name {
            "fps" => Some(self.fps),
            "shutter" => Some(self.shutter),
            "dt" => Some(self.dt()),
            _ => None,
        }
    }
}

/// An input connection: one node id, or a list of ids for a list port.
#[derive(Clone, Debug, PartialEq)]
pub enum InputRef {
    One(String),
    List(Vec<String>),
}

#[derive(Clone, Debug)]
pub struct NodeDoc {
    pub node_type: String,
    pub params: Map<String, J>,
    pub inputs: BTreeMap<String, InputRef>,
}

#[derive(Clone, Debug)]
pub struct GraphDoc {
    /// The graph file (absolute), if it came from a file.
    pub file: Option<PathBuf>,
    /// Folder that relative paths resolve against.
    pub base_dir: PathBuf,
    pub globals: Globals,
    /// Nodes by id, sorted: file order never matters.
    pub nodes: BTreeMap<String, NodeDoc>,
}

impl GraphDoc {
    /// Reads and parses a graph file.
    pub fn load(path: &Path) -> Result<GraphDoc, Vec<Diagnostic>> {
        let text = std::fs::read_to_string(path).map_err(|e| {
            vec![Diagnostic::new(None, path.display().to_string(), format!("cannot read graph file: {e}"))]
        })?;
        let abs = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
        let base = abs.parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("."));
        let mut doc = GraphDoc::parse(&text, base)?;
        doc.file = Some(abs);
        Ok(doc)
    }

    /// Parses graph text; relative paths resolve against `base_dir`.
    pub fn parse(text: &str, base_dir: PathBuf) -> Result<GraphDoc, Vec<Diagnostic>> {
        let root: J = crate::strict_json::from_str(text).map_err(|e| vec![syntax_error(text, &e)])?;
        Self::from_json(&root, base_dir)
    }

    pub fn from_json(root: &J, base_dir: PathBuf) -> Result<GraphDoc, Vec<Diagnostic>> {
        let mut errs = Vec::new();
        let obj = match root.as_object() {
            Some(o) => o,
            None => return Err(vec![Diagnostic::new(None, "(root)", "a graph file is a JSON object")]),
        };
        for k in obj.keys() {
            if !["format", "globals", "nodes"].contains(&k.as_str()) {
                errs.push(Diagnostic::new(
                    None,
                    k.clone(),
                    format!("unknown top-level key '{k}' (expected format, globals, nodes)"),
                ));
            }
        }
        match obj.get("format").and_then(J::as_str) {
            Some(f) if FORMATS.contains(&f) => {}
            Some(f) => errs.push(Diagnostic::new(
                None,
                "format",
                format!("unknown format version '{f}'; this build reads {}", FORMATS.join(", ")),
            )),
            None => errs.push(Diagnostic::new(
                None,
                "format",
                format!("missing \"format\": every graph file states its version ({})", FORMATS.join(", ")),
            )),
        }
        if !errs.is_empty() && obj.get("format").and_then(J::as_str).is_none_or(|f| !FORMATS.contains(&f)) {
            return Err(errs);
        }
        let globals = parse_globals(obj.get("globals"), &mut errs);
        let mut nodes = BTreeMap::new();
        match obj.get("nodes") {
            Some(J::Object(map)) => {
                for (id, node) in map {
                    if let Some(n) = parse_node(id, node, &mut errs) {
                        nodes.insert(id.clone(), n);
                    }
                }
            }
            Some(_) => errs.push(Diagnostic::new(None, "nodes", "\"nodes\" must be an object keyed by node id")),
            None => errs.push(Diagnostic::new(None, "nodes", "missing \"nodes\"")),
        }
        if errs.is_empty() {
            Ok(GraphDoc { file: None, base_dir, globals, nodes })
        } else {
            Err(errs)
        }
    }
}

/// A JSON syntax error with line and column, and a hint for NaN/Infinity.
fn syntax_error(text: &str, e: &serde_json::Error) -> Diagnostic {
    let (line, col) = (e.line(), e.column());
    let src_line = text.lines().nth(line.saturating_sub(1)).unwrap_or("");
    let hint = if ["NaN", "Infinity", "inf", "nan"].iter().any(|w| src_line.contains(w)) {
        " (NaN and Infinity are not valid JSON numbers; values must be finite)"
    } else {
        ""
    };
    let msg = e.to_string();
    let msg = msg.split(" at line").next().unwrap_or(&msg);
    Diagnostic::new(None, format!("line {line}, column {col}"), format!("JSON syntax error: {msg}{hint}"))
}

fn parse_globals(v: Option<&J>, errs: &mut Vec<Diagnostic>) -> Globals {
    let mut g = Globals::default();
    let Some(v) = v else { return g };
    let Some(m) = v.as_object() else {
        errs.push(Diagnostic::new(None, "globals", "\"globals\" must be an object"));
        return g;
    };
    for (k, val) in m {
        let path = format!("globals.{k}");
        let num = val.as_f64().filter(|f| f.is_finite());
        match (k.as_str(), num) {
            ("fps", Some(f)) if f > 0.0 => g.fps = f,
            ("fps", _) => errs.push(Diagnostic::new(None, path, "fps must be a number > 0")),
            ("shutter", Some(s)) if (0.0..=1.0).contains(&s) => g.shutter = s,
            ("shutter", _) => errs.push(Diagnostic::new(None, path, "shutter must be a number in [0, 1]")),
            _ => {
                let hint = crate::param::suggest(k, ["fps", "shutter"].into_iter())
                    .map(|s| format!(" (did you mean '{s}'?)"))
                    .unwrap_or_default();
                errs.push(Diagnostic::new(None, path, format!("unknown global '{k}'{hint}")))
            }
        }
    }
    g
}

pub fn valid_id(id: &str) -> bool {
    let mut chars = id.chars();
    match chars.next() {
        Some(c) if c.is_ascii_alphabetic() || c == '_' => {}
        _ => return false,
    }
    chars.all(|c| c.is_ascii_alphanumeric() || "_.-".contains(c))
}

fn parse_node(id: &str, v: &J, errs: &mut Vec<Diagnostic>) -> Option<NodeDoc> {
    let base = format!("nodes.{id}");
    let node = Some(id);
    if !valid_id(id) {
        errs.push(Diagnostic::new(node, base.clone(), "node ids are [A-Za-z_][A-Za-z0-9_.-]*"));
    }
    let Some(obj) = v.as_object() else {
        errs.push(Diagnostic::new(node, base, "a node is an object with \"type\", \"params\" and \"inputs\""));
        return None;
    };
    for k in obj.keys() {
        if !["type", "params", "inputs"].contains(&k.as_str()) {
            errs.push(Diagnostic::new(
                node,
                format!("{base}.{k}"),
                format!("unknown key '{k}' (expected type, params, inputs)"),
            ));
        }
    }
    let node_type = match obj.get("type").and_then(J::as_str) {
        Some(t) => t.to_string(),
        None => {
            errs.push(Diagnostic::new(node, format!("{base}.type"), "missing or non-string \"type\""));
            return None;
        }
    };
    let params = match obj.get("params") {
        None => Map::new(),
        Some(J::Object(m)) => m.clone(),
        Some(_) => {
            errs.push(Diagnostic::new(node, format!("{base}.params"), "\"params\" must be an object"));
            Map::new()
        }
    };
    let mut inputs = BTreeMap::new();
    match obj.get("inputs") {
        None => {}
        Some(J::Object(m)) => {
            for (port, r) in m {
                let path = format!("{base}.inputs.{port}");
                match r {
                    J::String(s) => {
                        inputs.insert(port.clone(), InputRef::One(s.clone()));
                    }
                    J::Array(items) => {
                        let ids: Option<Vec<String>> = items.iter().map(|i| i.as_str().map(str::to_string)).collect();
                        match ids {
                            Some(ids) => {
                                inputs.insert(port.clone(), InputRef::List(ids));
                            }
                            None => errs.push(Diagnostic::new(node, path, "a list input holds node ids (strings)")),
                        }
                    }
                    _ => errs.push(Diagnostic::new(node, path, "an input is a node id or a list of node ids")),
                }
            }
        }
        Some(_) => errs.push(Diagnostic::new(node, format!("{base}.inputs"), "\"inputs\" must be an object")),
    }
    Some(NodeDoc { node_type, params, inputs })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn syntax_errors_carry_line_and_column() {
        let e = GraphDoc::parse("{\n \"format\": \"pvr-graph/1\",\n \"nodes\": {,}\n}", ".".into()).unwrap_err();
        assert_eq!(e[0].path, "line 3, column 12");
        assert!(e[0].message.starts_with("JSON syntax error"));
    }

    #[test]
    fn unknown_format_lists_supported_versions() {
        let e = GraphDoc::parse(r#"{"format": "pvr-graph/9", "nodes": {}}"#, ".".into()).unwrap_err();
        assert_eq!(e[0].path, "format");
        assert!(e[0].message.contains("pvr-graph/1"));
    }

    #[test]
    fn dt_is_shutter_over_fps() {
        let g = Globals { fps: 24.0, shutter: 0.5 };
        assert_eq!(g.dt(), 0.5 / 24.0);
    }
}
