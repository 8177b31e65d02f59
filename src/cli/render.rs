//! `viewdex render` (not built yet).

use anyhow::{bail, Result};

/// Flags of `viewdex render`.
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> Result<i32> {
    bail!("`viewdex render` is not built yet")
}
