//! The two-tier cache (SPEC §3).
//!
//! # Design
//!
//! A node's output is stored under its [`Key`]. Keys are content hashes of everything
//! that determines the output, so an entry never goes stale: it is either present and
//! right, or absent. That makes both tiers simple:
//!
//! * **Memory** ([`memory::MemoryCache`]): a concurrent map bounded in bytes, evicting the
//!   least recently used entries. It holds `Arc`s, so eviction never invalidates a value
//!   that an evaluation still uses.
//! * **Disk** ([`disk::DiskCache`]): a content-addressed store, one file per key. An entry
//!   is written to a temporary file and renamed into place, so a reader sees either no
//!   entry or a whole one; a killed writer leaves only a temporary file, which `gc`
//!   removes (`killed_writer_leaves_nothing_valid`). Every entry carries a header (magic,
//!   format version, node type, key, payload length) and a blake3 checksum; any mismatch
//!   (truncation, bit flips, a foreign file) is reported, the entry deleted and the node
//!   recomputed (`truncated_entry_is_detected`, `bitflipped_entry_is_detected`,
//!   `foreign_entry_is_detected`). Concurrent processes are safe because entries are
//!   immutable and renames atomic: two writers of one key write identical bytes.
//!   The store is bounded in size; least recently read entries (by mtime, touched on
//!   read) go first.

pub mod disk;
pub mod memory;

pub use disk::{CacheStats, DiskCache, DiskEntry, EntryError};
pub use memory::MemoryCache;
