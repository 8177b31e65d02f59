//! glTF (JSON) and GLB from arbitrary bytes: the first byte picks which.
//! Buffers and images can only be data: URIs or the GLB chunk (there is no
//! folder), so every accessor, sparse, node-tree and image path is reached
//! from the bytes alone.
#![no_main]
use libfuzzer_sys::fuzz_target;
#[path = "support.rs"]
mod support;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    support::quiet_caught_panics();
    let Some((&pick, rest)) = data.split_first() else {
        return;
    };
    let name = if pick & 1 == 0 {
        "/nonexistent-fuzz/model.gltf"
    } else {
        "/nonexistent-fuzz/model.glb"
    };
    let opts = viewdex::mesh::LoadOptions {
        load_textures: pick & 2 != 0,
        limits: support::limits(),
        ..Default::default()
    };
    let _ = viewdex::mesh::load_bytes(Path::new(name), rest, &opts);
});
