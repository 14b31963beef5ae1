//! Fuzzes the ASCII Houdini .geo and PLY readers: any input must give geometry or an
//! error, never a panic. `cargo fuzz run geometry_text`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = pvr_nodes::geo::geo_ascii::read_geo_ascii(&String::from_utf8_lossy(data));
    let _ = pvr_nodes::geo::ply::read_ply(data);
});
