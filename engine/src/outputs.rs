//! One file, one writer: two nodes of an evaluation may not write the same path.
//!
//! Output paths (`ParamKind::OutputPath`) are written by nodes that run in parallel, so
//! two writers of one file would leave whichever finished last: an output that depends
//! on scheduling. Only the nodes an evaluation needs are checked, so a graph may keep
//! alternative writers of one file and evaluate one at a time (`--node`).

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
    let mut writers: HashMap<PathBuf, &str> = HashMap::new();
    let mut errs = Vec::new();
    for i in order {
        let node = &vg.nodes[i];
        for spec in node.decl.params.iter().filter(|p| matches!(p.kind, ParamKind::OutputPath)) {
            if node.params.values.get(spec.name).and_then(|v| v.as_str()).is_none() {
                continue;
            }
            let path = lexical_absolute(&node.params.path(spec.name));
            match writers.get(&path) {
                Some(first) => errs.push(Diagnostic::new(
                    Some(&node.id),
                    format!("nodes.{}.params.{}", node.id, spec.name),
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
