//! Fuzzes the OpenVDB reader end to end (header, grids, decompression, buffer building):
//! any input must give buffers or an error, never a panic or an allocation past the
//! memory limit. `cargo fuzz run vdb` (seed it with small .vdb files: WriteVDB output and
//! tests/vdb_fixtures.py files re-saved by vdb_tool with each codec).
#![no_main]

use libfuzzer_sys::fuzz_target;
use pvr_nodes::field::vdb::{ReadOptions, Structure};

fuzz_target!(|data: &[u8]| {
    let Ok(file) = pvr_nodes::field::vdb::open(data) else { return };
    let opts = ReadOptions { structure: Structure::Auto, block_size: 8, scale: 1.0, memory_limit: 64 << 20 };
    for name in file.names() {
        if let Ok(grid) = file.read_grid(name) {
            let _ = pvr_nodes::field::vdb::grid_to_buffer(&grid, &opts);
        }
    }
});
