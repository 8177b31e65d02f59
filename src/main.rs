//! The `viewdex` binary: parse flags, run one subcommand, print errors with
//! their context and exit 2 on failure (ripgrep's convention).

mod cli;

fn main() {
    env_logger::Builder::from_env(
        env_logger::Env::default().default_filter_or("info,wgpu_hal=off,wgpu_core=warn,naga=warn"),
    )
    .format_target(false)
    .format_timestamp(None)
    .init();
    match cli::run() {
        Ok(code) => std::process::exit(code),
        Err(err) => {
            eprintln!("viewdex: error: {err:#}");
            std::process::exit(2);
        }
    }
}
