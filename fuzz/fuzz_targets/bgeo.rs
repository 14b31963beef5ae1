//! Fuzzes the Houdini .bgeo reader: any input must give geometry or an error, never a
//! panic. `cargo fuzz run bgeo` (seed it with the reference .bgeo files).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = pvr_nodes::geo::bgeo::read_bgeo(data);
});
