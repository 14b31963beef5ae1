//! Node output values: type-erased, shared, optionally encodable for the disk cache.

use std::any::Any;
use std::path::PathBuf;
use std::sync::Arc;

use crate::codec::Encoder;

/// Blanket helper that lets a `dyn Data` be downcast, by reference or by `Arc`.
pub trait AsAny: Any + Send + Sync {
    fn as_any(&self) -> &dyn Any;
    fn into_any_arc(self: Arc<Self>) -> Arc<dyn Any + Send + Sync>;
}

impl<T: Any + Send + Sync> AsAny for T {
    fn as_any(&self) -> &dyn Any {
        self
    }
    fn into_any_arc(self: Arc<Self>) -> Arc<dyn Any + Send + Sync> {
        self
    }
}

/// The output of a node.
pub trait Data: AsAny {
    /// One-line description for logs, e.g. `dense 200x200x200, 91.6 MB`.
    fn summary(&self) -> String;
    /// Bytes held in memory (for the memory-cache budget).
    fn size_bytes(&self) -> usize;
    /// Serialises the value for the disk cache. Returns false if the value cannot be
    /// encoded (then it is kept in memory only). Values held by reference (another node's
    /// output) are written with [`Encoder::put_ref`].
    fn encode(&self, _enc: &mut Encoder) -> bool {
        false
    }
}

/// A shared node output.
pub type Value = Arc<dyn Data>;

/// Downcasts a value to its concrete type.
pub fn downcast<T: Data>(value: &Value) -> Option<Arc<T>> {
    value.clone().into_any_arc().downcast::<T>().ok()
}

/// Address of the data behind a value (identity for reference encoding).
pub fn value_addr(value: &Value) -> usize {
    Arc::as_ptr(value) as *const () as usize
}

/// What a sink node wrote: files and the blake3 of their bytes. A sink whose record is
/// cached and whose files still hold those bytes is up to date and is not re-run.
#[derive(Debug, Clone, PartialEq)]
pub struct FileRecord {
    pub files: Vec<(PathBuf, [u8; 32])>,
}

impl FileRecord {
    /// True if every recorded file exists with the recorded content.
    pub fn is_current(&self) -> bool {
        self.files.iter().all(|(path, hash)| match std::fs::read(path) {
            Ok(bytes) => blake3::hash(&bytes).as_bytes() == hash,
            Err(_) => false,
        })
    }

    pub(crate) fn decode(dec: &mut crate::codec::Decoder) -> Result<FileRecord, String> {
        let n = dec.u32()? as usize;
        let mut files = Vec::with_capacity(n.min(1024));
        for _ in 0..n {
            let path = PathBuf::from(dec.string()?);
            let mut hash = [0u8; 32];
            hash.copy_from_slice(dec.bytes(32)?);
            files.push((path, hash));
        }
        Ok(FileRecord { files })
    }
}

impl Data for FileRecord {
    fn summary(&self) -> String {
        let names: Vec<String> = self.files.iter().map(|(p, _)| p.display().to_string()).collect();
        // Shown for computed and cached sinks alike, so it names the files without a verb.
        format!("file {}", names.join(", "))
    }
    fn size_bytes(&self) -> usize {
        64 * self.files.len()
    }
    fn encode(&self, enc: &mut Encoder) -> bool {
        enc.u32(self.files.len() as u32);
        for (path, hash) in &self.files {
            enc.string(&path.to_string_lossy());
            enc.raw(hash);
        }
        true
    }
}
