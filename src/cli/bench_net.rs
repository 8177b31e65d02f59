//! `viewdex bench --networks`: runs `viewdex::bench::networks`, prints its
//! table and writes `networks.json`.

use std::path::PathBuf;

use anyhow::{Context, Result};
use viewdex::bench::networks::{self, NetworksOptions};
use viewdex::embed::BackendChoice;

pub fn run(model_dir: &std::path::Path, out: &std::path::Path) -> Result<i32> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let backends = networks::available_backends();
    if backends == [BackendChoice::Tract] {
        eprintln!("ONNX Runtime not found: measuring tract only");
    }
    let rows = networks::run(&NetworksOptions {
        model_dir: model_dir.to_path_buf(),
        backends,
        threads,
        seconds: networks::SECONDS,
    })?;
    print!("{}", networks::markdown(&rows));
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let j: PathBuf = out.join("networks.json");
    std::fs::write(&j, serde_json::to_string_pretty(&rows)?)
        .with_context(|| format!("writing {}", j.display()))?;
    eprintln!("wrote {}", j.display());
    Ok(0)
}
