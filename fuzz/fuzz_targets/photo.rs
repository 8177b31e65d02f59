//! Query photos (PNG and JPEG, EXIF orientation, alpha) from arbitrary bytes.
#![no_main]
use libfuzzer_sys::fuzz_target;
#[path = "support.rs"]
mod support;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    support::quiet_caught_panics();
    if let Ok(img) = viewdex::render::image_io::decode_photo(Path::new("photo"), data) {
        assert_eq!(
            img.data.len(),
            img.width as usize * img.height as usize * 3,
            "decoded size does not match its dimensions"
        );
    }
});
