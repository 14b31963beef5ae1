//! `pvr-graph nodes`, `schema` and `dot`, generated from the node declarations.

use pvr_engine::scheduler::{Plan, PlanStatus};
use pvr_engine::{NodeDecl, ValidGraph};
use serde_json::{json, Map, Value as J};

pub fn nodes(which: Option<&str>) -> Result<(), String> {
    let reg = pvr_nodes::registry();
    match which {
        None => {
            for e in reg.entries() {
                println!("{:28} -> {:12} {}", e.decl.type_name, e.decl.output, e.decl.doc);
            }
            Ok(())
        }
        Some(t) => {
            let e = reg.get(t).ok_or_else(|| {
                let hint = pvr_engine::param::suggest(t, reg.names())
                    .map(|s| format!(" (did you mean '{s}'?)"))
                    .unwrap_or_default();
                format!("unknown node type '{t}'{hint}")
            })?;
            print_decl(&e.decl);
            Ok(())
        }
    }
}

fn print_decl(d: &NodeDecl) {
    println!("{} (version {}) -> {}", d.type_name, d.version, d.output);
    println!("  {}", d.doc);
    let cache = if d.disk_cache { "memory + disk" } else { "memory" };
    println!("  cache: {cache}{}", if d.sink { "; sink (evaluated by default)" } else { "" });
    if !d.globals.is_empty() {
        println!("  reads globals: {}", d.globals.join(", "));
    }
    if !d.inputs.is_empty() {
        println!("  inputs:");
        for p in &d.inputs {
            let kind = if p.list { format!("list of {}", p.ty) } else { p.ty.to_string() };
            println!("    {:14} {:22} {}{}", p.name, kind, if p.required { "" } else { "(optional) " }, p.doc);
        }
    }
    if !d.params.is_empty() {
        println!("  params:");
        for p in &d.params {
            let default = match (&p.default, p.required) {
                (_, true) => "required".to_string(),
                (Some(v), _) => format!("default {v}"),
                (None, _) => "optional".to_string(),
            };
            let range = p.kind.range_text().map(|r| format!(" in {r}")).unwrap_or_default();
            println!("    {:14} {:22} {default}{range}  {}", p.name, p.kind.type_name(), p.doc);
        }
    }
}

/// JSON Schema (draft 2020-12) of graph files and every node type.
pub fn schema() -> J {
    let reg = pvr_nodes::registry();
    let mut variants = Vec::new();
    for e in reg.entries() {
        let d = &e.decl;
        let mut params = Map::new();
        for p in &d.params {
            let mut s = p.kind.json_schema();
            if let (Some(obj), Some(def)) = (s.as_object_mut(), &p.default) {
                obj.insert("default".into(), def.clone());
                obj.insert("description".into(), json!(p.doc));
            }
            params.insert(p.name.to_string(), s);
        }
        let required_params: Vec<&str> = d.params.iter().filter(|p| p.required).map(|p| p.name).collect();
        let mut inputs = Map::new();
        for p in &d.inputs {
            let s = if p.list {
                json!({"oneOf": [{"type": "string"}, {"type": "array", "items": {"type": "string"}}], "description": format!("{} list", p.ty)})
            } else {
                json!({"type": "string", "description": p.ty})
            };
            inputs.insert(p.name.to_string(), s);
        }
        let required_inputs: Vec<&str> = d.inputs.iter().filter(|p| p.required).map(|p| p.name).collect();
        variants.push(json!({
            "type": "object",
            "description": d.doc,
            "required": ["type"],
            "additionalProperties": false,
            "properties": {
                "type": {"const": d.type_name},
                "params": {"type": "object", "additionalProperties": false, "properties": params, "required": required_params},
                "inputs": {"type": "object", "additionalProperties": false, "properties": inputs, "required": required_inputs},
            }
        }));
    }
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "pvr-graph graph file",
        "type": "object",
        "required": ["format", "nodes"],
        "additionalProperties": false,
        "properties": {
            "format": {"enum": pvr_engine::graph::FORMATS},
            "globals": {"type": "object", "additionalProperties": false, "properties": {
                "fps": {"type": "number", "exclusiveMinimum": 0, "default": 24},
                "shutter": {"type": "number", "minimum": 0, "maximum": 1, "default": 0}}},
            "nodes": {"type": "object",
                "propertyNames": {"pattern": "^[A-Za-z_][A-Za-z0-9_.-]*$"},
                "additionalProperties": {"oneOf": variants}}
        }
    })
}

pub fn dot(vg: &ValidGraph, plan: &Plan) -> String {
    let mut s = String::from("digraph pvr {\n  rankdir=LR;\n  node [shape=box, style=rounded, fontname=Helvetica];\n");
    for e in &plan.entries {
        let style = match e.status {
            PlanStatus::Compute { .. } => "style=\"rounded\"",
            _ => "style=\"rounded,filled\", fillcolor=\"#cfe8cf\"",
        };
        s.push_str(&format!("  \"{}\" [label=\"{}\\n{}\", {style}];\n", e.id, e.id, e.node_type));
    }
    for n in &vg.nodes {
        for (port, ids) in n.decl.inputs.iter().zip(&n.inputs) {
            for &i in ids {
                s.push_str(&format!("  \"{}\" -> \"{}\" [label=\"{}\"];\n", vg.nodes[i].id, n.id, port.name));
            }
        }
    }
    s.push_str("}\n");
    s
}
