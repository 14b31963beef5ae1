//! pvr-engine: a small, generic, typed node-graph engine.
//!
//! The engine knows ports, types, parameters, content-hash keys, a two-tier cache and a
//! scheduler. It knows nothing about volumes: node types register themselves into a
//! [`Registry`]. The life of an evaluation is: parse ([`graph`]) → validate
//! ([`validate`]) → key ([`key`]) → plan/resolve ([`scheduler`]) → evaluate → cache
//! ([`cache`]). See ARCHITECTURE.md at the repository root.

pub mod cache;
pub mod codec;
pub mod data;
pub mod error;
pub mod events;
pub mod graph;
pub mod key;
pub mod node;
pub mod outputs;
pub mod param;
pub mod registry;
pub mod scheduler;
pub mod strict_json;
pub mod sub_result;
pub mod validate;

pub use codec::{decompress_piece, Compressed, Decoder, Encoder};
pub use data::{downcast, AsAny, Data, FileRecord, Value};
pub use error::{Diagnostic, NodeError};
pub use events::{Event, EventSink, Status, Tier};
pub use graph::{Globals, GraphDoc};
pub use key::Key;
pub use node::{CheckCtx, ComputeCtx, NodeDecl, NodeType, PortSpec};
pub use param::{ParamKind, ParamSpec, Params};
pub use registry::Registry;
pub use scheduler::{Engine, EngineOptions, EvalReport, Plan, PlanEntry};
pub use validate::{validate, ValidGraph, ValidateOptions};
