//! OBJ (and, through `mtllib`, nothing outside: there is no folder) from
//! arbitrary bytes. Panics the loader catches are not crashes; aborts,
//! uncaught panics, timeouts and allocations over libFuzzer's limit are.
#![no_main]
use libfuzzer_sys::fuzz_target;
#[path = "support.rs"]
mod support;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    support::quiet_caught_panics();
    let opts = viewdex::mesh::LoadOptions {
        load_textures: true,
        limits: support::limits(),
        ..Default::default()
    };
    let _ = viewdex::mesh::load_bytes(Path::new("/nonexistent-fuzz/model.obj"), data, &opts);
});
