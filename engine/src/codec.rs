//! Little-endian byte encoding for disk-cache payloads, with references to other cached
//! values (by key) so that a cheap wrapper (a volume around a buffer) need not copy the
//! data it wraps.

use crate::data::{value_addr, Value};
use crate::key::Key;

/// Writes a payload. Bulk data goes through [`Encoder::raw`] as one copy.
pub struct Encoder<'a> {
    pub(crate) bytes: Vec<u8>,
    pub(crate) refs: Vec<Key>,
    inputs: &'a [(usize, Key)],
    pub(crate) failed: bool,
}

impl<'a> Encoder<'a> {
    /// An encoder whose buffer starts with room for `capacity` bytes: a value that
    /// knows its size is encoded without the buffer doubling (and briefly tripling the
    /// value's memory) as it grows.
    pub(crate) fn new(inputs: &'a [(usize, Key)], capacity: usize) -> Self {
        Encoder { bytes: Vec::with_capacity(capacity), refs: Vec::new(), inputs, failed: false }
    }
    /// A standalone encoder with no references (for file formats and tests).
    pub fn standalone() -> Encoder<'static> {
        Encoder { bytes: Vec::new(), refs: Vec::new(), inputs: &[], failed: false }
    }
    pub fn into_bytes(self) -> Vec<u8> {
        self.bytes
    }
    pub fn u8(&mut self, v: u8) {
        self.bytes.push(v);
    }
    pub fn u32(&mut self, v: u32) {
        self.bytes.extend_from_slice(&v.to_le_bytes());
    }
    pub fn u64(&mut self, v: u64) {
        self.bytes.extend_from_slice(&v.to_le_bytes());
    }
    pub fn f32(&mut self, v: f32) {
        self.bytes.extend_from_slice(&v.to_le_bytes());
    }
    pub fn f64(&mut self, v: f64) {
        self.bytes.extend_from_slice(&v.to_le_bytes());
    }
    pub fn f64s(&mut self, v: &[f64]) {
        for x in v {
            self.f64(*x);
        }
    }
    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32);
        self.bytes.extend_from_slice(s.as_bytes());
    }
    /// Appends raw bytes, first padding to an 8-byte boundary so bulk float data can be
    /// read back with one aligned copy.
    pub fn raw_aligned(&mut self, data: &[u8]) {
        self.u64(data.len() as u64);
        while !self.bytes.len().is_multiple_of(8) {
            self.bytes.push(0);
        }
        self.bytes.extend_from_slice(data);
    }
    pub fn raw(&mut self, data: &[u8]) {
        self.bytes.extend_from_slice(data);
    }
    /// Writes a reference to `value`, which must be one of the node's inputs.
    pub fn put_ref(&mut self, value: &Value) {
        let addr = value_addr(value);
        match self.inputs.iter().find(|(a, _)| *a == addr) {
            Some((_, key)) => {
                self.u32(self.refs.len() as u32);
                self.refs.push(*key);
            }
            None => self.failed = true,
        }
    }
}

/// Reads a payload written by [`Encoder`]. Every read is bounds-checked.
pub struct Decoder<'a> {
    data: &'a [u8],
    pos: usize,
    refs: Vec<Value>,
}

impl<'a> Decoder<'a> {
    pub fn new(data: &'a [u8], refs: Vec<Value>) -> Self {
        Decoder { data, pos: 0, refs }
    }
    pub fn bytes(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self.pos.checked_add(n).filter(|e| *e <= self.data.len());
        match end {
            Some(end) => {
                let s = &self.data[self.pos..end];
                self.pos = end;
                Ok(s)
            }
            None => Err(format!("truncated payload: wanted {n} bytes at offset {}", self.pos)),
        }
    }
    fn array<const N: usize>(&mut self) -> Result<[u8; N], String> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.bytes(N)?);
        Ok(a)
    }
    pub fn u8(&mut self) -> Result<u8, String> {
        Ok(self.bytes(1)?[0])
    }
    pub fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.array()?))
    }
    pub fn u64(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.array()?))
    }
    pub fn f32(&mut self) -> Result<f32, String> {
        Ok(f32::from_le_bytes(self.array()?))
    }
    pub fn f64(&mut self) -> Result<f64, String> {
        Ok(f64::from_le_bytes(self.array()?))
    }
    pub fn f64s<const N: usize>(&mut self) -> Result<[f64; N], String> {
        let mut out = [0.0; N];
        for v in out.iter_mut() {
            *v = self.f64()?;
        }
        Ok(out)
    }
    pub fn string(&mut self) -> Result<String, String> {
        let n = self.u32()? as usize;
        String::from_utf8(self.bytes(n)?.to_vec()).map_err(|_| "invalid UTF-8 string".to_string())
    }
    /// Reads a block written by [`Encoder::raw_aligned`].
    pub fn raw_aligned(&mut self) -> Result<&'a [u8], String> {
        let n = self.u64()? as usize;
        while !self.pos.is_multiple_of(8) {
            self.bytes(1)?;
        }
        self.bytes(n)
    }
    pub fn get_ref(&mut self) -> Result<Value, String> {
        let i = self.u32()? as usize;
        self.refs.get(i).cloned().ok_or_else(|| format!("reference {i} out of range"))
    }
    pub fn finish(&self) -> Result<(), String> {
        if self.pos == self.data.len() {
            Ok(())
        } else {
            Err(format!("{} trailing bytes in payload", self.data.len() - self.pos))
        }
    }
}
