//! Node types: one declaration ([`NodeDecl`]) says everything about a node's interface;
//! `pvr-graph nodes`, `pvr-graph schema`, validation and keys are all derived from it.
//! Computing is separate from hashing: `compute` never decides what a key covers.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use crate::codec::Decoder;
use crate::data::Value;
use crate::error::{Diagnostic, NodeError};
use crate::events::{Event, EventSink};
use crate::graph::Globals;
use crate::key::Key;
use crate::param::{ParamSpec, Params};
use crate::sub_result::{sub_key, DecodeFn, Unlit};

#[derive(Clone, Debug)]
pub struct PortSpec {
    pub name: &'static str,
    /// Port type name, e.g. `VoxelBuffer`. Connections must match exactly.
    pub ty: &'static str,
    /// A list port takes a list of node ids; a single port takes one id.
    pub list: bool,
    pub required: bool,
    pub doc: &'static str,
}

impl PortSpec {
    pub fn one(name: &'static str, ty: &'static str, doc: &'static str) -> Self {
        PortSpec { name, ty, list: false, required: true, doc }
    }
    pub fn optional(name: &'static str, ty: &'static str, doc: &'static str) -> Self {
        PortSpec { name, ty, list: false, required: false, doc }
    }
    pub fn list(name: &'static str, ty: &'static str, doc: &'static str) -> Self {
        PortSpec { name, ty, list: true, required: true, doc }
    }
}

/// Everything the engine knows about a node type.
#[derive(Clone)]
pub struct NodeDecl {
    pub type_name: &'static str,
    pub doc: &'static str,
    /// Bump when the implementation's output changes for the same inputs: it is hashed.
    pub version: u32,
    pub inputs: Vec<PortSpec>,
    /// Output port type.
    pub output: &'static str,
    pub params: Vec<ParamSpec>,
    /// Whether outputs go to the disk cache (they always go to the memory cache).
    pub disk_cache: bool,
    /// Sinks write files; `eval` without `--node` evaluates every sink.
    pub sink: bool,
    /// Globals the node reads (`dt`, `fps`, `shutter`): only these enter its key.
    pub globals: &'static [&'static str],
}

/// Context for extra, node-specific validation (before anything is computed).
pub struct CheckCtx<'a> {
    pub node_id: &'a str,
    pub memory_limit: u64,
    pub globals: &'a Globals,
}

impl CheckCtx<'_> {
    pub fn error(&self, param: &str, message: impl Into<String>) -> Diagnostic {
        Diagnostic::new(Some(self.node_id), format!("nodes.{}.params.{}", self.node_id, param), message)
    }
}

pub trait NodeType: Send + Sync {
    fn decl(&self) -> NodeDecl;

    /// Extra validation beyond param kinds and ranges (e.g. memory needed by a
    /// resolution). Runs before anything is computed.
    fn check(&self, _params: &Params, _ctx: &CheckCtx) -> Vec<Diagnostic> {
        Vec::new()
    }

    fn compute(&self, ctx: &ComputeCtx) -> Result<Value, NodeError>;

    /// Whether the output is the same for any value of the lighting-only params upstream
    /// (a shadow map is the same for any intensity of its light). Such outputs are cached
    /// under the node's unlit key, so an intensity edit finds them cached
    /// ([`crate::sub_result`]).
    fn lighting_invariant(&self) -> bool {
        false
    }

    /// Rebuilds a value from its disk-cache payload.
    fn decode(&self, _dec: &mut Decoder) -> Result<Value, String> {
        Err("this node type has no disk encoding".into())
    }
}

/// What a node sees while it computes.
pub struct ComputeCtx<'a> {
    pub node_id: &'a str,
    pub params: &'a Params,
    /// Input values by port, in declaration order; a single port holds 0 or 1 values.
    pub inputs: Vec<Vec<Value>>,
    pub(crate) port_names: Vec<&'static str>,
    pub globals: &'a Globals,
    pub memory_limit: u64,
    pub(crate) cancel: Arc<AtomicBool>,
    pub(crate) events: &'a dyn EventSink,
    /// Unlit keys and the sub-result store; `None` outside an engine.
    pub(crate) unlit: Option<Unlit<'a>>,
}

impl<'a> ComputeCtx<'a> {
    /// A context for unit tests of nodes.
    pub fn for_test(
        params: &'a Params,
        inputs: Vec<(&'static str, Vec<Value>)>,
        globals: &'a Globals,
        events: &'a dyn EventSink,
    ) -> Self {
        let (port_names, inputs) = inputs.into_iter().unzip();
        ComputeCtx {
            node_id: "test",
            params,
            inputs,
            port_names,
            globals,
            memory_limit: u64::MAX,
            cancel: Arc::new(AtomicBool::new(false)),
            events,
            unlit: None,
        }
    }

    fn port(&self, name: &str) -> &[Value] {
        self.port_names.iter().position(|p| *p == name).map(|i| self.inputs[i].as_slice()).unwrap_or(&[])
    }

    /// The value on a single port, downcast to its concrete type.
    pub fn input<T: crate::data::Data>(&self, port: &str) -> Result<Arc<T>, NodeError> {
        self.input_opt(port)?.ok_or_else(|| NodeError::msg(format!("input '{port}' is not connected")))
    }

    pub fn input_opt<T: crate::data::Data>(&self, port: &str) -> Result<Option<Arc<T>>, NodeError> {
        match self.port(port).first() {
            None => Ok(None),
            Some(v) => crate::data::downcast::<T>(v)
                .map(Some)
                .ok_or_else(|| NodeError::msg(format!("input '{port}' has an unexpected value type"))),
        }
    }

    /// The unlit keys of a port's inputs, in order (empty outside an engine).
    pub fn input_unlit_keys(&self, port: &str) -> &[Key] {
        let i = self.port_names.iter().position(|p| *p == port);
        match (&self.unlit, i) {
            (Some(u), Some(i)) => &u.inputs[i],
            _ => &[],
        }
    }

    /// The key of a sub-result of this node that depends on `parts` (unlit keys of
    /// inputs) and on the node's type, version, params and globals, lighting-only params
    /// excepted. `None` outside an engine. See [`crate::sub_result`].
    pub fn sub_key(&self, tag: &str, parts: &[Key]) -> Option<Key> {
        self.unlit.as_ref().map(|u| sub_key(&u.base, tag, parts))
    }

    /// A cached sub-result (memory, then disk).
    pub fn sub_result(&self, key: &Key) -> Option<Value> {
        self.unlit.as_ref()?.store.get(key, None)
    }

    /// A cached sub-result, read from disk by `decode` rather than the node type's
    /// decoder (a lazy form that keeps bulk data compressed, say). From memory it is
    /// whatever was stored or read before, so the caller takes either form.
    pub fn sub_result_decoded(&self, key: &Key, decode: &DecodeFn) -> Option<Value> {
        self.unlit.as_ref()?.store.get(key, Some(decode))
    }

    /// Caches a sub-result (a value of this node's output type).
    pub fn store_sub_result(&self, key: &Key, value: &Value) {
        if let Some(u) = &self.unlit {
            u.store.put(key, value);
        }
    }

    /// The sub-result under `sub_key(tag, parts)`, computed and cached when absent (and
    /// just computed outside an engine).
    pub fn cached_sub(
        &self,
        tag: &str,
        parts: &[Key],
        compute: impl FnOnce() -> Result<Value, NodeError>,
    ) -> Result<Value, NodeError> {
        let Some(key) = self.sub_key(tag, parts) else { return compute() };
        if let Some(v) = self.sub_result(&key) {
            return Ok(v);
        }
        let v = compute()?;
        self.store_sub_result(&key, &v);
        Ok(v)
    }

    /// The raw values on a port (for list ports and reference encoding).
    pub fn values(&self, port: &str) -> &[Value] {
        self.port(port)
    }

    pub fn list<T: crate::data::Data>(&self, port: &str) -> Result<Vec<Arc<T>>, NodeError> {
        self.port(port)
            .iter()
            .map(|v| {
                crate::data::downcast::<T>(v)
                    .ok_or_else(|| NodeError::msg(format!("input '{port}' has an unexpected value type")))
            })
            .collect()
    }

    pub fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }

    /// Returns `Err(Cancelled)` once Ctrl-C was pressed; call it in long loops.
    pub fn check_cancel(&self) -> Result<(), NodeError> {
        if self.cancelled() {
            Err(NodeError::Cancelled)
        } else {
            Ok(())
        }
    }

    /// A shareable cancellation flag for work that outlives this call (lazy occluders).
    pub fn cancel_flag(&self) -> Arc<AtomicBool> {
        self.cancel.clone()
    }

    pub fn progress(&self, done: u64, total: u64) {
        self.events.emit(&Event::Progress { id: self.node_id.to_string(), done, total });
    }

    /// PVR-style detail line (shown with `-v`).
    pub fn detail(&self, message: impl Into<String>) {
        self.events.emit(&Event::Detail { id: self.node_id.to_string(), message: message.into() });
    }

    pub fn warn(&self, message: impl Into<String>) {
        self.events.emit(&Event::Warning { id: Some(self.node_id.to_string()), message: message.into() });
    }
}
