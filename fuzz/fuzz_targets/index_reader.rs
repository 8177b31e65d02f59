//! The index reader on mutated golden index files (`cases::index_reader`).
#![no_main]
use libfuzzer_sys::fuzz_target;
#[path = "cases.rs"]
mod cases;
#[path = "support.rs"]
mod support;

fuzz_target!(|data: &[u8]| {
    support::quiet_caught_panics();
    cases::index_reader(data);
});
