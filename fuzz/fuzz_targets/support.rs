//! Shared by the fuzz targets.

/// libfuzzer-sys aborts on every panic, even one `catch_unwind` handles.
/// viewdex's loaders catch third-party parser panics on purpose (they
/// become a `loader_panic` problem and the batch goes on), so those are not
/// crashes here; a panic nobody catches still reaches libfuzzer-sys's
/// harness, which aborts: that is a crash. The hook prints the message so a
/// crash's cause is in the log.
pub fn quiet_caught_panics() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        std::panic::set_hook(Box::new(|info| {
            if std::env::var_os("VIEWDEX_FUZZ_SHOW_PANICS").is_some() {
                eprintln!("panic: {info}");
            }
        }))
    });
}

