//! A bounds-checked little-endian cursor over an untrusted file: every read either
//! succeeds or returns an error naming the byte offset, and counts read from the file
//! are checked against the bytes left before anything is allocated for them.

use std::fmt;

#[derive(Clone, Debug, PartialEq)]
pub struct VdbError {
    /// Byte offset in the file where the problem was found.
    pub offset: usize,
    pub msg: String,
}

impl fmt::Display for VdbError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} (at byte {})", self.msg, self.offset)
    }
}

pub type Result<T> = std::result::Result<T, VdbError>;

pub struct Cursor<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Cursor<'a> {
    pub fn new(bytes: &'a [u8]) -> Cursor<'a> {
        Cursor { bytes, pos: 0 }
    }

    pub fn pos(&self) -> usize {
        self.pos
    }

    pub fn remaining(&self) -> usize {
        self.bytes.len() - self.pos
    }

    pub fn err<T>(&self, msg: impl Into<String>) -> Result<T> {
        Err(VdbError { offset: self.pos, msg: msg.into() })
    }

    /// Moves to an absolute offset (a grid's stored position).
    pub fn seek(&mut self, pos: u64, what: &str) -> Result<()> {
        if pos > self.bytes.len() as u64 {
            let len = self.bytes.len();
            return self.err(format!("truncated: {what} points to byte {pos}, past the end of the file ({len} bytes)"));
        }
        self.pos = pos as usize;
        Ok(())
    }

    pub fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8]> {
        if n > self.remaining() {
            return self.err(format!("truncated: {what} needs {n} bytes, {} left", self.remaining()));
        }
        let s = &self.bytes[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N]> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N, what)?);
        Ok(a)
    }

    pub fn u8(&mut self, what: &str) -> Result<u8> {
        Ok(self.take(1, what)?[0])
    }
    pub fn u32(&mut self, what: &str) -> Result<u32> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }
    pub fn i32(&mut self, what: &str) -> Result<i32> {
        Ok(i32::from_le_bytes(self.array(what)?))
    }
    pub fn i64(&mut self, what: &str) -> Result<i64> {
        Ok(i64::from_le_bytes(self.array(what)?))
    }
    pub fn f64(&mut self, what: &str) -> Result<f64> {
        Ok(f64::from_le_bytes(self.array(what)?))
    }
    pub fn vec3d(&mut self, what: &str) -> Result<[f64; 3]> {
        Ok([self.f64(what)?, self.f64(what)?, self.f64(what)?])
    }
    pub fn coord(&mut self, what: &str) -> Result<[i32; 3]> {
        Ok([self.i32(what)?, self.i32(what)?, self.i32(what)?])
    }

    /// OpenVDB `readString`: a u32 length, then the bytes (not NUL-terminated).
    pub fn string(&mut self, what: &str) -> Result<String> {
        let n = self.u32(what)? as usize;
        let start = self.pos;
        let s = self.take(n, what)?;
        String::from_utf8(s.to_vec()).map_err(|_| VdbError { offset: start, msg: format!("{what} is not UTF-8") })
    }

    /// A count of items of at least `min_item_bytes` each, checked against the bytes left.
    pub fn count(&mut self, min_item_bytes: usize, what: &str) -> Result<usize> {
        let n = self.u32(what)? as usize;
        if n.saturating_mul(min_item_bytes.max(1)) > self.remaining() {
            return self.err(format!("{what} is {n}, more than the {} bytes left can hold", self.remaining()));
        }
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_are_bounds_checked_with_offsets() {
        let data = [7u8, 0, 0, 0, b'a', b'b'];
        let mut c = Cursor::new(&data);
        let e = c.string("name").unwrap_err(); // length 7, two bytes follow
        assert_eq!(e.offset, 4);
        assert!(e.msg.contains("truncated"), "{e}");
        let mut c = Cursor::new(&data);
        let e = c.count(4, "grid count").unwrap_err();
        assert!(e.to_string().contains("grid count is 7"), "{e}");
        assert!(c.seek(100, "grid position").unwrap_err().msg.contains("past the end"));
    }
}
