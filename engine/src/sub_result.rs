//! Sub-results: parts of a node's work, cached under keys of their own.
//!
//! # Design
//!
//! A node's key covers everything upstream, as it must: editing a light's intensity
//! changes the key of every node below the light, so each is recomputed. But much of
//! that work does not depend on the edit. A transmittance map is the same for any
//! intensity of its light; a render is the sum of one image per light, each scaled by
//! its light's intensity. Gaffer caches such parts by hashes of what they read; here a
//! node does the same with sub-results.
//!
//! * **Unlit keys.** Beside its key, every node gets an *unlit key*: the same hash with
//!   the lighting-only params ([`crate::ParamSpec::lighting`]) left out, over its inputs'
//!   unlit keys. Two graphs that differ only in light intensities give every node the
//!   same unlit key.
//! * **Sub-keys.** `ComputeCtx::sub_key(tag, parts)` hashes the node's type, version,
//!   params (lighting-only ones left out), globals, a tag and the unlit keys it names. The
//!   node chooses the parts: a render's image for light j names the camera, the volume,
//!   the raymarcher and light j only, so editing light k leaves it valid. Choosing them
//!   is the node's promise that the sub-result depends on nothing else; intensities in
//!   particular must be applied after, not baked in.
//! * **Storage.** A sub-result is a value of the node's own output type, so it is
//!   decoded like the node's outputs. It lives in the memory tier and, for disk-cached
//!   node types, on disk, with the same verification, eviction and atomic writes as any
//!   entry. Keys are domain-separated from node keys. A node may read one with a decoder
//!   of its own (`ComputeCtx::sub_result_decoded`), to keep bulk data compressed until
//!   it is used; the memory tier then holds what that decoder gave.
//! * **Outside an engine** (unit tests of nodes) there are no sub-keys, and nodes
//!   compute everything themselves.

use crate::codec::Decoder;
use crate::data::Value;
use crate::key::Key;

/// Decodes a disk entry's payload in place of the node type's decoder.
pub type DecodeFn = dyn Fn(&mut Decoder) -> Result<Value, String> + Sync;

/// The engine side of sub-results, for one node being computed.
pub(crate) trait SubStore: Sync {
    /// From memory, or from disk read by `decode` (the node type's decoder if `None`).
    fn get(&self, key: &Key, decode: Option<&DecodeFn>) -> Option<Value>;
    fn put(&self, key: &Key, value: &Value);
}

/// What a computing node knows of unlit keys: its own base hash (type, version, unlit
/// params, globals) and its inputs' unlit keys by port.
pub(crate) struct Unlit<'a> {
    pub(crate) base: Key,
    pub(crate) inputs: Vec<Vec<Key>>,
    pub(crate) store: &'a dyn SubStore,
}

/// A sub-key: the node's base hash, a tag and the parts, domain-separated.
pub(crate) fn sub_key(base: &Key, tag: &str, parts: &[Key]) -> Key {
    let mut h = blake3::Hasher::new();
    h.update(b"pvr-graph sub-result v1\0");
    h.update(&base.0);
    h.update(format!("\0{tag}\0{}", parts.len()).as_bytes());
    for p in parts {
        h.update(&p.0);
    }
    Key(*h.finalize().as_bytes())
}
