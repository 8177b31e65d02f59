//! `viewdex info` (not built yet).

use anyhow::{bail, Result};

/// Flags of `viewdex info`.
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> Result<i32> {
    bail!("`viewdex info` is not built yet")
}
