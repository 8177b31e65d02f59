//! `viewdex verify INDEX [--json]`: runs every check of open (manifest
//! validation, each file against the manifest) and every checksum; exit 0
//! if clean, 1 if anything is bad, 2 for usage or I/O errors.

use anyhow::{Context, Result};
use std::path::PathBuf;

/// Flags of `viewdex verify`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Index directory.
    pub index: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: Args) -> Result<i32> {
    let t = std::time::Instant::now();
    let rep = viewdex::index::verify(&a.index)
        .with_context(|| format!("verifying index {}", a.index.display()))?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&rep)?);
    } else {
        for p in &rep.problems {
            // Errors of a whole file already start with its path.
            let file = p.file.display().to_string();
            if p.message.starts_with(&file) {
                println!("BAD  {}", p.message);
            } else {
                println!("BAD  {file}: {}", p.message);
            }
        }
        println!(
            "{}: {} files, {:.1} MiB checked in {:.2} s: {}",
            a.index.display(),
            rep.files_checked,
            rep.bytes_checked as f64 / 1048576.0,
            t.elapsed().as_secs_f64(),
            if rep.is_clean() {
                "all checksums match".to_string()
            } else {
                format!("{} problem(s)", rep.problems.len())
            }
        );
    }
    Ok(if rep.is_clean() { 0 } else { 1 })
}
