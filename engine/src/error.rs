//! Error types, one per layer. Every diagnostic names the node id (where there is one)
//! and the JSON path of the offending value.

use std::fmt;

/// A graph-file or validation problem.
#[derive(Debug, Clone, PartialEq)]
pub struct Diagnostic {
    /// Node id, if the problem belongs to a node.
    pub node: Option<String>,
    /// JSON path, e.g. `nodes.density.params.resolution`.
    pub path: String,
    pub message: String,
}

impl Diagnostic {
    pub fn new(node: Option<&str>, path: impl Into<String>, message: impl Into<String>) -> Self {
        Diagnostic { node: node.map(str::to_string), path: path.into(), message: message.into() }
    }
}

impl fmt::Display for Diagnostic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.node {
            Some(node) => write!(f, "node '{}' at {}: {}", node, self.path, self.message),
            None => write!(f, "{}: {}", self.path, self.message),
        }
    }
}

/// A failure while computing a node.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NodeError {
    #[error("{0}")]
    Failed(String),
    #[error("{path}: {message}")]
    Param { path: String, message: String },
    #[error("cancelled")]
    Cancelled,
}

impl NodeError {
    pub fn msg(m: impl Into<String>) -> Self {
        NodeError::Failed(m.into())
    }
}

impl From<std::io::Error> for NodeError {
    fn from(e: std::io::Error) -> Self {
        NodeError::Failed(e.to_string())
    }
}
