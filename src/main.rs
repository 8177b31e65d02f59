//! The `viewdex` binary: parse flags, run one subcommand, print errors with
//! their context and exit 2 on failure (ripgrep's convention).

mod cli;

fn main() {
    // Mesa's device-select layer warns about XDG_RUNTIME_DIR on headless
    // machines at every wgpu probe; it has nothing to select here.
    if std::env::var_os("NODEVICE_SELECT").is_none() {
        std::env::set_var("NODEVICE_SELECT", "1");
    }
    env_logger::Builder::from_env(
        env_logger::Env::default().default_filter_or("info,wgpu_hal=off,wgpu_core=warn,naga=warn"),
    )
    .format_target(false)
    .format_timestamp(None)
    .init();
    match cli::run() {
        Ok(code) => std::process::exit(code),
        Err(err) => {
            eprintln!("viewdex: error: {}", chain(&err));
            std::process::exit(2);
        }
    }
}

/// The error and its causes joined by ": ", leaving out a cause whose text
/// the previous message already contains (library errors often quote their
/// source), so each fact is printed once.
fn chain(err: &anyhow::Error) -> String {
    let mut out = String::new();
    let mut prev = String::new();
    for cause in err.chain() {
        let s = cause.to_string();
        if !prev.is_empty() && prev.contains(&s) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&s);
        prev = s;
    }
    out
}
