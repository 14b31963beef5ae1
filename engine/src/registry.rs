//! The registry of node types. Node crates register their types here; the engine looks
//! them up by name.

use std::collections::BTreeMap;
use std::sync::Arc;

use crate::node::{NodeDecl, NodeType};

#[derive(Clone)]
pub struct Entry {
    pub decl: NodeDecl,
    pub node: Arc<dyn NodeType>,
}

#[derive(Default, Clone)]
pub struct Registry {
    types: BTreeMap<&'static str, Entry>,
}

impl Registry {
    pub fn new() -> Self {
        Self::default()
    }

    /// Registers a node type. Panics on a duplicate name: that is a programming error in
    /// a node crate, caught by its tests, never by user input.
    pub fn register(&mut self, node: impl NodeType + 'static) {
        let decl = node.decl();
        let name = decl.type_name;
        assert!(!self.types.contains_key(name), "node type {name} registered twice");
        self.types.insert(name, Entry { decl, node: Arc::new(node) });
    }

    pub fn get(&self, name: &str) -> Option<&Entry> {
        self.types.get(name)
    }

    pub fn names(&self) -> impl Iterator<Item = &'static str> + '_ {
        self.types.keys().copied()
    }

    pub fn entries(&self) -> impl Iterator<Item = &Entry> {
        self.types.values()
    }
}
