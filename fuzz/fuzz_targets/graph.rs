//! Fuzzes graph-file parsing and validation: any bytes must validate or give errors.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(doc) = pvr_engine::GraphDoc::parse(text, std::env::temp_dir()) {
            let _ = pvr_engine::validate(&doc, &pvr_nodes::registry(), &Default::default());
        }
    }
});
