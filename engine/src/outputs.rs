//! One file, one writer: two nodes of an evaluation may not write the same path, and no
//! node may read a path another one writes.
//!
//! Output paths (`ParamKind::OutputPath`) are written by nodes that run in parallel, so
//! two writers of one file would leave whichever finished last, and a reader of it
//! (`ParamKind::InputPath`) would see the old bytes or the new depending on scheduling;
//! its key, made from the old bytes, would then name what it did not read. Only the
//! nodes an evaluation needs are checked, so a graph may keep alternative writers of one
//! file and evaluate one at a time (`--node`).

use std::collections::HashMap;
use std::path::{Component, Path, PathBuf};

use crate::error::Diagnostic;
use crate::param::ParamKind;
use crate::validate::ValidGraph;

/// Errors for every output path that a second node among `targets` and their inputs
/// writes, at the later node (in id order).
pub fn check_one_writer_each(vg: &ValidGraph, targets: &[usize]) -> Vec<Diagnostic> {
    let mut needed = vec![false; vg.nodes.len()];
    let mut stack = targets.to_vec();
    while let Some(i) = stack.pop() {
        if !std::mem::replace(&mut needed[i], true) {
            stack.extend(vg.nodes[i].inputs.iter().flatten().copied());
        }
    }
    let mut order: Vec<usize> = (0..vg.nodes.len()).filter(|&i| needed[i]).collect();
    order.sort_by(|&a, &b| vg.nodes[a].id.cmp(&vg.nodes[b].id));
    let paths = |kind: fn(&ParamKind) -> bool| {
        order.iter().flat_map(move |&i| {
            let node = &vg.nodes[i];
            node.decl.params.iter().filter(move |p| kind(&p.kind)).filter_map(move |spec| {
                node.params.values.get(spec.name)?.as_str()?;
                Some((node, spec.name, lexical_absolute(&node.params.path(spec.name))))
            })
        })
    };
    let mut writers: HashMap<PathBuf, &str> = HashMap::new();
    let mut errs = Vec::new();
    let at = |node: &crate::validate::VNode, param: &str, msg: String| {
        Diagnostic::new(Some(&node.id), format!("nodes.{}.params.{param}", node.id), msg)
    };
    for (node, param, path) in paths(|k| matches!(k, ParamKind::OutputPath)) {
        match writers.get(&path) {
            Some(first) => errs.push(at(
                node,
                param,
                format!(
                    "node '{first}' writes {} too; two writers of one file would leave whichever finished last",
                    path.display()
                ),
            )),
            None => {
                writers.insert(path, &node.id);
            }
        }
    }
    for (node, param, path) in paths(|k| matches!(k, ParamKind::InputPath)) {
        if let Some(writer) = writers.get(&path) {
            errs.push(at(
                node,
                param,
                format!(
                    "node '{writer}' writes {} in this evaluation; read it in a later one (or evaluate --node {writer} first)",
                    path.display()
                ),
            ));
        }
    }
    errs
}

/// `p` made absolute, with `.` and `..` taken out lexically (the file may not exist yet,
/// so the file system cannot be asked).
fn lexical_absolute(p: &Path) -> PathBuf {
    let abs = std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let mut out = PathBuf::new();
    for c in abs.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                out.pop();
            }
            other => out.push(other),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_are_compared_without_dots() {
        assert_eq!(lexical_absolute(Path::new("/a/./b/../c.exr")), PathBuf::from("/a/c.exr"));
        assert_eq!(lexical_absolute(Path::new("/a/b/c.exr")), PathBuf::from("/a/b/c.exr"));
        assert_eq!(lexical_absolute(Path::new("/../x")), PathBuf::from("/x"));
    }
}
