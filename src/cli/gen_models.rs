//! `viewdex gen-models` (not built yet).

use anyhow::{bail, Result};

/// Flags of `viewdex gen-models`.
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> Result<i32> {
    bail!("`viewdex gen-models` is not built yet")
}
