//! What the engine's integration tests share: a number value that encodes to disk.

use std::sync::Arc;

use pvr_engine::{Data, Decoder, Encoder, Value};

pub struct Num(pub f64);

impl Data for Num {
    fn summary(&self) -> String {
        format!("{}", self.0)
    }
    fn size_bytes(&self) -> usize {
        8
    }
    fn encode(&self, enc: &mut Encoder) -> bool {
        enc.f64(self.0);
        true
    }
}

pub fn decode_num(dec: &mut Decoder) -> Result<Value, String> {
    Ok(Arc::new(Num(dec.f64()?)))
}
