//! `viewdex scan` (not built yet).

use anyhow::{bail, Result};

/// Flags of `viewdex scan`.
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> Result<i32> {
    bail!("`viewdex scan` is not built yet")
}
