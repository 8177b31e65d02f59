//! Query photos from arbitrary bytes (`cases::photo`).
#![no_main]
use libfuzzer_sys::fuzz_target;
#[path = "cases.rs"]
mod cases;
#[path = "support.rs"]
mod support;

fuzz_target!(|data: &[u8]| {
    support::quiet_caught_panics();
    cases::photo(data);
});
