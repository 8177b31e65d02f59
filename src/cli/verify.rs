//! `viewdex verify` (not built yet).

use anyhow::{bail, Result};

/// Flags of `viewdex verify`.
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> Result<i32> {
    bail!("`viewdex verify` is not built yet")
}
